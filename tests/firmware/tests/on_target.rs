//! The cross-target cases of `isa-tests` as a test binary for the target that speaks enough of
//! libtest's command line for `cargo test` and `cargo nextest run` (one QEMU per test):
//! `--list [--format terse] [--ignored]`, a name filter, `--exact`; other `--` flags are
//! accepted and ignored. Prints `test NAME ... ok|FAILED`, then `N passed, N failed`; exits 0
//! when every selected case passed, 101 otherwise.
#![no_std]
#![no_main]

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::hprintln;

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    semihosting::process::exit(101)
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    hprintln!("hard fault");
    semihosting::process::exit(101)
}

#[entry]
fn main() -> ! {
    let args = match semihosting::experimental::env::args::<1024>() {
        Ok(args) => args,
        Err(_) => {
            hprintln!("error: the command line does not fit in 1024 bytes");
            semihosting::process::exit(101)
        }
    };
    let (mut list, mut ignored, mut exact) = (false, false, false);
    let (mut filter, mut skip): (Option<&str>, Option<&str>) = (None, None);
    // argv[0] is the image's name. Flags that take a value (`--format terse`) consume it.
    let mut it = (&args).skip(1);
    while let Some(arg) = it.next() {
        let Ok(arg) = arg else {
            hprintln!("error: an argument is not UTF-8");
            semihosting::process::exit(101)
        };
        match arg {
            "--list" => list = true,
            "--ignored" => ignored = true,
            "--exact" => exact = true,
            "--skip" => skip = it.next().and_then(Result::ok),
            "--format" | "--test-threads" | "--color" | "--logfile" | "-Z" => {
                it.next();
            }
            a if a.starts_with('-') => {} // --nocapture, --test-threads=N, --format=terse, ...
            name => filter = Some(name),
        }
    }
    let selected = |name: &str| {
        let wanted = match filter {
            None => true,
            Some(f) if exact => name == f,
            Some(f) => name.contains(f),
        };
        wanted && skip.is_none_or(|s| !name.contains(s))
    };
    if list {
        // No case is ignored: `--ignored` lists nothing.
        if !ignored {
            for (name, _) in isa_tests::ALL.iter().filter(|(n, _)| selected(n)) {
                hprintln!("{}: test", name);
            }
        }
        semihosting::process::exit(0)
    }
    let (mut passed, mut failed) = (0u32, 0u32);
    // No case is ignored, so `--ignored` (run only the ignored ones) runs none.
    let run = |name: &str| !ignored && selected(name);
    for (name, case) in isa_tests::ALL.iter().filter(|(n, _)| run(n)) {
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
    semihosting::process::exit(if failed == 0 { 0 } else { 101 })
}
