//! What the agent images share besides the stack painting: the two decision markers the
//! instruction count looks for, and the failure exit.

use cortex_m_semihosting::debug::{self, EXIT_FAILURE};
use cortex_m_semihosting::hprintln;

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

/// Logs `who: msg` and ends the run with a failure.
pub fn fail(who: &str, msg: &str) -> ! {
    hprintln!("{}: {}", who, msg);
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
