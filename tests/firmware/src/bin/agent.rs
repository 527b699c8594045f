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

include!("../agent_f32.rs");
