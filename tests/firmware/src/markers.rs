//! What the agent images share besides the stack painting: the two decision markers the
//! instruction count looks for, the failure exit, and the log: defmt frames over semihosting
//! (`defmt-semihosting`, the global logger), which `qemu-run.sh` decodes with `defmt-print`.

use cortex_m_semihosting::debug::{self, EXIT_FAILURE};
use defmt_semihosting as _;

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

/// Logs decision `r`: the agent's action `a`, and the host's `host` when they differ (a
/// warning, counted in `mismatches`).
pub fn log_decision(r: usize, a: u8, host: u8, mismatches: &mut usize) {
    if a == host {
        defmt::info!("decision {=usize}: action {=u8}", r, a);
    } else {
        *mismatches += 1;
        defmt::warn!("decision {=usize}: action {=u8}, the host's {=u8}", r, a, host);
    }
}

/// Logs `who: msg` and ends the run with a failure.
pub fn fail(who: &str, msg: &str) -> ! {
    defmt::error!("{=str}: {=str}", who, msg);
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
