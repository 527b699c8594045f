//! Cross-target test cases of `isa-core`.
//!
//! Each case is a plain `fn() -> Result<(), &'static str>` that needs nothing but `core`, so
//! the very same cases run on the host (`tests/host.rs` turns each into a `#[test]`) and,
//! unchanged, on an emulated Cortex-M4 (`tests/firmware`, under QEMU `mps2-an386`). [`ALL`]
//! lists them by name.
#![no_std]
#![deny(unsafe_code)]
#![deny(missing_docs)]

pub mod cases;
pub mod trace;

/// The outcome of one case: `Err` carries a message saying what did not hold.
pub type CaseResult = Result<(), &'static str>;

/// A named case.
pub type Case = (&'static str, fn() -> CaseResult);

/// Every case, by name.
pub const ALL: &[Case] = cases::ALL;

/// Fails with `msg` unless `cond` holds.
#[inline]
pub fn check(cond: bool, msg: &'static str) -> CaseResult {
    if cond {
        Ok(())
    } else {
        Err(msg)
    }
}

/// Fails with `msg` unless `|a - b| <= tol`.
#[inline]
pub fn check_close(a: f32, b: f32, tol: f32, msg: &'static str) -> CaseResult {
    check(libm::fabsf(a - b) <= tol, msg)
}
