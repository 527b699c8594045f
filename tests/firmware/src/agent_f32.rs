// The body of the agent images (`src/bin/agent.rs`, `src/bin/agent-3m-f32.rs`), included by each.

use core::mem::size_of;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use isa_core::env::ActionMask;
use isa_core::policy::{AgentState, PolicyFile, PolicyRef};
use isa_tests::trace::Trace;

// The image's policy, weights, trace and capacities (`build.rs`, one set per image built
// from this file: `agent` navigation, `agent-3m-f32` 3m).
include!(concat!(env!("OUT_DIR"), "/", env!("CARGO_BIN_NAME"), ".rs"));

#[path = "stack.rs"]
mod stack;
use stack::{paint_stack, stack_used};


#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    fail("panic")
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    fail("hard fault")
}

/// Everything the agent changes while it runs.
struct Mutable {
    state: AgentState<H>,
    goal: [f32; GOAL_CAP],
    obs: [f32; OBS_CAP],
    input: [f32; INPUT_CAP],
}

fn fail(msg: &str) -> ! {
    markers::fail("agent", msg)
}

#[path = "markers.rs"]
mod markers;
use markers::{isa_decision_end, isa_decision_start};

#[entry]
fn main() -> ! {
    paint_stack();
    let file = match PolicyFile::parse(POLICY) {
        Ok(f) => f,
        Err(_) => fail("the embedded policy file does not parse"),
    };
    if !file
        .weights()
        .zip(WEIGHTS.iter())
        .all(|(a, b)| a.to_bits() == b.to_bits())
    {
        fail("the flash weights are not the file's");
    }
    let policy = match PolicyRef::<H>::new(*file.header(), &WEIGHTS) {
        Ok(p) => p,
        Err(_) => fail("the policy does not fit"),
    };
    let h = *policy.header();
    let trace = match Trace::parse(TRACE) {
        Ok(t) => t,
        Err(msg) => fail(msg),
    };
    let (agent, obs_dim, goal_len) = (trace.agent, trace.obs_dim, trace.goal_len);
    if obs_dim != h.obs_dim || goal_len != h.goal_len {
        fail("the trace is not this policy's");
    }
    if goal_len > GOAL_CAP || obs_dim > OBS_CAP || h.input > INPUT_CAP {
        fail("the trace does not fit");
    }
    let records = trace.len();
    let mut m = Mutable {
        state: AgentState::default(),
        goal: [0.0; GOAL_CAP],
        obs: [0.0; OBS_CAP],
        input: [0.0; INPUT_CAP],
    };
    let mut mismatches = 0usize;
    for r in 0..records {
        let d = match trace.decision(r, &mut m.goal[..goal_len], &mut m.obs[..obs_dim]) {
            Ok(d) => d,
            Err(msg) => fail(msg),
        };
        if d.first {
            m.state.reset();
        }
        isa_decision_start();
        let input = &mut m.input[..h.input];
        let decided = policy
            .write_input(
                agent,
                &m.state,
                &m.obs[..obs_dim],
                &m.goal[..goal_len],
                input,
            )
            .and_then(|()| policy.act(&mut m.state, input, ActionMask(d.avail), None));
        isa_decision_end();
        match decided {
            Ok(a) => markers::log_decision(r, a, d.action, &mut mismatches),
            Err(_) => fail("a decision failed"),
        }
    }
    let stack = stack_used();
    defmt::info!(
        "agent {=usize}: {=usize} decisions, {=usize} differ from the host's; mutable state \
         {=usize} bytes (recurrent state {=usize}, goal, observation and input buffers \
         {=usize}); stack used {=usize} bytes",
        agent,
        records,
        mismatches,
        size_of::<Mutable>(),
        size_of::<AgentState<H>>(),
        size_of::<Mutable>() - size_of::<AgentState<H>>(),
        stack
    );
    debug::exit(if mismatches == 0 {
        EXIT_SUCCESS
    } else {
        EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}
