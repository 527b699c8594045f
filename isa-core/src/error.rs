//! Errors shared by several modules.
//!
//! Each operation has its own small error type where it can fail in more than one way; the
//! one failure that recurs everywhere, a caller's buffer of the wrong length, is this module's
//! [`LenMismatch`].
//!
//! ```
//! use isa_core::LenMismatch;
//! let e = LenMismatch { what: "observation buffer", expected: 4, got: 3 };
//! assert_eq!(e.to_string(), "observation buffer has length 3, expected 4");
//! ```

use core::fmt;

/// A caller's slice has the wrong length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LenMismatch {
    /// What the slice is for, e.g. `"state buffer"`.
    pub what: &'static str,
    /// The length the operation needs.
    pub expected: usize,
    /// The length it was given.
    pub got: usize,
}

impl fmt::Display for LenMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} has length {}, expected {}",
            self.what, self.got, self.expected
        )
    }
}

impl core::error::Error for LenMismatch {}

/// Checks that `got == expected`, naming the buffer in the error.
#[inline]
pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    got: usize,
) -> Result<(), LenMismatch> {
    if expected == got {
        Ok(())
    } else {
        Err(LenMismatch {
            what,
            expected,
            got,
        })
    }
}
