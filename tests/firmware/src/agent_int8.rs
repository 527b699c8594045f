// The body of the agent-int8 images (`src/bin/agent-int8.rs`, `src/bin/agent-3m-int8.rs`), included by each.

use core::mem::size_of;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use isa_core::env::ActionMask;
use isa_core::policy::quant::{QAgentState, QRow, QuantRef};
use isa_core::task::TaskId;

/// One decision of the trace, quantised.
struct Record {
    first: bool,
    goal: [i8; GOAL],
    obs: [i8; OBS],
    avail: u32,
    action: u8,
}

// The image's policy, rows, weights, quantised trace, capacities and task (`build.rs`, one
// set per image built from this file: `agent-int8` navigation, `agent-3m-int8` 3m).
include!(concat!(env!("OUT_DIR"), "/", env!("CARGO_BIN_NAME"), ".rs"));

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    fail("panic")
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    fail("hard fault")
}

fn fail(msg: &str) -> ! {
    markers::fail("agent-int8", msg)
}

#[path = "markers.rs"]
mod markers;
use markers::{isa_decision_end, isa_decision_start};

#[path = "stack.rs"]
mod stack;
use stack::{paint_stack, stack_used};

#[path = "refuse.rs"]
mod refuse;
use refuse::{accept, log_refusal};

#[entry]
fn main() -> ! {
    paint_stack();
    let file = match accept(POLICY, TASK, H) {
        Ok(f) => f,
        Err(e) => {
            log_refusal(&e);
            fail("the embedded policy is refused")
        }
    };
    let policy = match QuantRef::<H>::new(*file.header(), &QROWS, &QWEIGHTS) {
        Ok(p) => p,
        Err(_) => fail("the policy does not fit"),
    };
    if !file.rows().eq(QROWS.iter().copied()) || !file.weights().eq(QWEIGHTS.iter().copied()) {
        fail("the flash rows and weights are not the file's");
    }
    let h = *policy.header();
    if h.input > I {
        fail("the input does not fit");
    }
    let mut state = QAgentState::<H>::default();
    let mut input = [0i8; I];
    let input = &mut input[..h.input];
    let mut mismatches = 0usize;
    for (r, d) in TRACE.iter().enumerate() {
        if d.first {
            state.reset();
        }
        isa_decision_start();
        let decided = policy
            .write_input(TRACE_AGENT, &state, &d.obs, &d.goal, input)
            .and_then(|()| policy.act(&mut state, input, ActionMask(d.avail)));
        isa_decision_end();
        match decided {
            Ok(a) => markers::log_decision(r, a, d.action, &mut mismatches),
            Err(_) => fail("a decision failed"),
        }
    }
    let stack = stack_used();
    defmt::info!(
        "agent-int8 {=usize}: {=usize} decisions, {=usize} differ from the host's; recurrent \
         state {=usize} bytes; stack used {=usize} bytes",
        TRACE_AGENT,
        TRACE.len(),
        mismatches,
        size_of::<QAgentState<H>>(),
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
