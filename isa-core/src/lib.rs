#![doc = include_str!("../README.md")]
//!
//! # Layers
//!
//! The crate is built bottom-up; each layer uses only the ones above it in this list.
//!
//! 1. [`rng`]: a seeded PCG32 generator. Host and target produce identical streams.
//! 2. [`env`](mod@env): the multi-agent task interface ([`env::MultiAgentEnv`]), action masks and step
//!    outcomes; [`grid`] implements the paper's three grid tasks on it, [`skirmish`] a light
//!    StarCraft-style combat simulator for its SMAC tasks (scenarios as data), and [`task`]
//!    holds either behind one type; [`scripted`] has fixed team policies (random, stand,
//!    attack-nearest, focus-fire, greedy) that play them from each agent's own observation.
//! 3. [`mi`]: equal-width binning of state changes, plug-in entropies, mutual information and
//!    the normalised scores of ISA's Equation (1), over a fixed-capacity joint histogram.
//! 4. [`scope`]: dimension bitmasks ([`scope::DimSet`]) and the influence scopes D(a), D_i,
//!    D^c and D^(i-c) built from the scores and a threshold.
//! 5. [`goal`]: individual goals, the segment distance, the credit-assignment reward of
//!    Equation (4) and the exploration bonus of Equation (5).
//! 6. [`counter`] and [`goal_buffer`]: hashed visit counters and the set of success states.
//! 7. [`policy`]: the exported policy file, its validation, and one agent's decision (the
//!    actor's forward pass) in fixed storage.
//!
//! Every structure lives in fixed-size storage: a const generic capacity for the small hot
//! ones, a caller's slice for the large ones. No function allocates, no function panics on
//! bad input (errors are small `Copy` values implementing [`core::error::Error`]), and no
//! function reads a clock or an ambient RNG: seeds are arguments.
//!
//! # Toolchain
//!
//! The workspace pins Rust 1.95.0 (`rust-toolchain.toml`).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs)]
#![deny(missing_debug_implementations)]

pub mod counter;
pub mod env;
pub mod error;
pub mod goal;
pub mod goal_buffer;
pub mod grid;
pub mod mi;
pub mod policy;
pub mod rng;
pub mod scope;
pub mod scripted;
pub mod skirmish;
pub mod task;

pub use error::LenMismatch;
