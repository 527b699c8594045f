//! The decentralised executor of exported ISA policies.
//!
//! After centralised training, ISA executes decentralised: each agent runs its own
//! goal-conditioned policy with only its own observation and its individual goal. Here one
//! world steps the task and one node per agent ([`node::Node`], each in its own thread) holds
//! its own copy of the policy (`isa_core::policy`) and its own recurrent state, and hears of
//! the world only through messages over a simulated link ([`link`]) with seeded faults:
//! dropped, delayed, duplicated and reordered messages, and nodes that restart mid-episode.
//! [`world::run`] plays episodes so; [`world::centralised`] plays the same episodes with the
//! same decisions made directly, the reference a fault-free run equals.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod cli;
pub mod link;
pub mod node;
pub mod quantize;
pub mod trace;
pub mod world;
