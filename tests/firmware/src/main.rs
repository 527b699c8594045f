//! A bare-metal image that links isa-core without a global allocator and runs the
//! cross-target cases of `isa-tests` on the target.
//!
//! In CI the link itself is the gate: any use of `alloc` in isa-core's dependency graph makes
//! this image fail to link ("no global memory allocator found"). Under QEMU (`mps2-an386`,
//! Cortex-M4F) it runs every case of `isa_tests::ALL`, prints `test NAME ... ok|FAILED` and
//! `N passed, N failed` through semihosting, and exits 0 when all pass, 1 otherwise.
#![no_std]
#![no_main]

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use cortex_m_semihosting::hprintln;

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

#[entry]
fn main() -> ! {
    let (mut passed, mut failed) = (0u32, 0u32);
    for (name, case) in isa_tests::ALL {
        match case() {
            Ok(()) => {
                passed += 1;
                hprintln!("test {} ... ok", name);
            }
            Err(msg) => {
                failed += 1;
                hprintln!("test {} ... FAILED: {}", name, msg);
            }
        }
    }
    hprintln!("{} passed, {} failed", passed, failed);
    debug::exit(if failed == 0 {
        EXIT_SUCCESS
    } else {
        EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}
