//! The int8 agent's refusals, on the Cortex-M0: `refusals-int8 WHAT` meets a bad policy and
//! must refuse to start, saying why: `version` (the f32 form of the navigation policy, format
//! version 1: only its header is read), `task` (the int8 file, asked for unlock) or `size`
//! (the int8 file, on a build of 8 units). Logs `agent-int8: refused: REASON` (defmt) and exits 3
//! (1 if the bad policy was accepted, 2 on a bad command line). A separate image, so that the
//! agent's own carries no command-line parsing.
#![no_std]
#![no_main]

// The critical section of the defmt logger is cortex-m's (single core).
use cortex_m as _;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use isa_core::task::TaskId;

#[path = "../refuse.rs"]
mod refuse;
use refuse::{accept, log_refusal};

const POLICY: &[u8] =
    include_bytes!("../../../../firmware-sim/tests/fixtures/navigation-goal-int8.isa");
/// The first 32 bytes of the f32 (version 1) file of the same policy: enough for the parser
/// to read its version and refuse it.
const POLICY_F32_HEAD: [u8; 32] = {
    let all = include_bytes!("../../../../firmware-sim/tests/fixtures/navigation-goal.isa");
    let mut head = [0u8; 32];
    let mut k = 0;
    while k < 32 {
        head[k] = all[k];
        k += 1;
    }
    head
};

/// The agent's hidden-size capacity.
const H: usize = 12;

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    semihosting::process::exit(101)
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    semihosting::process::exit(101)
}

#[entry]
fn main() -> ! {
    let Ok(args) = semihosting::experimental::env::args::<64>() else {
        semihosting::process::exit(2)
    };
    let what = (&args).nth(1).and_then(Result::ok).unwrap_or("");
    let refused = match what {
        "version" => accept(&POLICY_F32_HEAD, TaskId::Navigation, H).err(),
        "task" => accept(POLICY, TaskId::Unlock, H).err(),
        "size" => accept(POLICY, TaskId::Navigation, 8).err(),
        _ => {
            defmt::error!("refusals-int8: refuse what? version, task or size");
            semihosting::process::exit(2)
        }
    };
    match refused {
        Some(e) => {
            log_refusal(&e);
            semihosting::process::exit(3)
        }
        None => {
            defmt::error!("refusals-int8: a bad policy was accepted");
            semihosting::process::exit(1)
        }
    }
}
