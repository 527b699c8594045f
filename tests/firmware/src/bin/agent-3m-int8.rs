//! The int8 agent image of `src/agent_int8.rs` with the int8 form of the 3m policy (hidden 64:
//! `3m-goal-int8.isa`) and agent 0's trace of it (`3m-goal-int8-agent0.trace`), for the
//! Cortex-M4F.
#![no_std]
#![no_main]

include!("../agent_int8.rs");
