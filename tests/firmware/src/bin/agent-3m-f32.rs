//! The f32 agent image of `src/agent_f32.rs` with the 3m policy (hidden 64, a 300k-step run:
//! `3m-goal.isa`) and agent 0's trace of it (`3m-goal-agent0.trace`), for the Cortex-M4F.
#![no_std]
#![no_main]

include!("../agent_f32.rs");
