//! One ISA agent as firmware: the goal-conditioned navigation policy of a full training run,
//! embedded (the `.isa` file, checked at start, and its weights as a `static` array in flash),
//! replays the observations and goals of agent 0 recorded on the host (`firmware-sim trace`)
//! and checks that it makes every decision the host made. Exits 0 when all match.
//!
//! Each decision (building the input, the network step, the masked greedy choice) runs
//! between the markers `isa_decision_start` and `isa_decision_end`, so that
//! `count-instructions.sh` can count its instructions exactly.
#![no_std]
#![no_main]

use core::mem::size_of;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use cortex_m_semihosting::hprintln;
use isa_core::env::ActionMask;
use isa_core::policy::{AgentState, PolicyFile, PolicyRef};
use isa_tests::trace::Trace;

include!(concat!(env!("OUT_DIR"), "/policy_weights.rs"));

#[path = "../stack.rs"]
mod stack;
use stack::{paint_stack, stack_used};

const POLICY: &[u8] = include_bytes!("../../../../firmware-sim/tests/fixtures/navigation-goal.isa");
const TRACE: &[u8] =
    include_bytes!("../../../../firmware-sim/tests/fixtures/navigation-goal-agent0.trace");

/// Hidden-size capacity: the policy's own (12).
const H: usize = 12;

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    hprintln!("hard fault");
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Marks the start of a decision (for the instruction count).
#[no_mangle]
#[inline(never)]
pub extern "C" fn isa_decision_start() {
    cortex_m::asm::nop();
}

/// Marks the end of a decision. (Two `nop`s: a body unlike the start marker's, so that the
/// linker does not fold the two into one address.)
#[no_mangle]
#[inline(never)]
pub extern "C" fn isa_decision_end() {
    cortex_m::asm::nop();
    cortex_m::asm::nop();
}

/// Everything the agent changes while it runs.
struct Mutable {
    state: AgentState<H>,
    goal: [f32; 8],
    obs: [f32; 16],
    input: [f32; 32],
}

fn fail(msg: &str) -> ! {
    hprintln!("agent: {}", msg);
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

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
    if goal_len > 8 || obs_dim > 16 || h.input > 32 {
        fail("the trace does not fit");
    }
    let records = trace.len();
    let mut m = Mutable {
        state: AgentState::default(),
        goal: [0.0; 8],
        obs: [0.0; 16],
        input: [0.0; 32],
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
            Ok(a) if a == d.action => {}
            Ok(_) => mismatches += 1,
            Err(_) => fail("a decision failed"),
        }
    }
    let stack = stack_used();
    hprintln!(
        "agent {}: {} decisions, {} differ from the host's; mutable state {} bytes \
         (recurrent state {}, goal, observation and input buffers {}); stack used {} bytes",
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
