//! One ISA agent as integer-only firmware, for a core without an FPU (the Cortex-M0 of QEMU's
//! `microbit` machine): the int8 form of the committed navigation policy (format version 3,
//! `firmware-sim quantize`), embedded (the file, checked at start, and its rows and weights
//! as `static` arrays in flash), replays agent 0's quantised observations and goals as the
//! host recorded them (`firmware-sim trace` of the int8 file, quantised by `build.rs`) and
//! checks that it makes every decision the host made. Exits 0 when all match.
//!
//! Each decision (building the input, the integer network step, the masked greedy choice)
//! runs between the markers `isa_decision_start` and `isa_decision_end`, so that
//! `count-instructions.sh` counts its instructions exactly. The stack is painted at start and
//! its deepest use read back at the end (stack painting, `src/stack.rs`), so that the image
//! reports the RAM it used, stack included.
#![no_std]
#![no_main]

include!("../agent_int8.rs");
