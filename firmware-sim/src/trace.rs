//! Decision traces: what one agent saw and chose in centralised, fault-free episodes, recorded
//! on the host so that the same agent on another target (the emulated Cortex-M4) can be held
//! to the same decisions.
//!
//! Format (version 1, little-endian): magic `ISATRACE` (8 bytes), version u16, agent u16,
//! observation length O u16, goal length G u16, records u32; then each record: a flag byte
//! (1 on an episode's first step), the agent's goal g_i (G f32), its observation (O f32), its
//! available actions (u32) and the action the host chose (u8).

use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::task::TaskDef;

use crate::node::{AnyFile, Net};
use crate::world::{draw_goals, make_env, RunError};

/// The trace's first bytes.
pub const MAGIC: [u8; 8] = *b"ISATRACE";

/// Plays `episodes` centralised greedy episodes (goals drawn as [`crate::world::run`] draws
/// them with `seed`) and records agent `agent`'s decisions.
pub fn record<'a>(
    file: impl Into<AnyFile<'a>>,
    task: impl Into<TaskDef>,
    agent: usize,
    episodes: u64,
    seed: u64,
) -> Result<Vec<u8>, RunError> {
    let file = &file.into();
    let mut env = make_env(file, task)?;
    let h = *file.header();
    let n = h.n_agents;
    if agent >= n {
        return Err(RunError::Agent { agent, n_agents: n });
    }
    let mut brains: Vec<Net> = (0..n).map(|_| Net::load(file)).collect::<Result<_, _>>()?;
    let mut rng = Rng::new(seed);
    let (mut body, mut records) = (Vec::new(), 0u32);
    let mut obs = vec![0.0; h.obs_dim];
    for episode in 0..episodes {
        env.reset(episode);
        let goals = draw_goals(file, &mut rng)?;
        brains.iter_mut().for_each(Net::reset);
        let mut first = true;
        while !env.is_done() {
            let mut acts = Vec::with_capacity(n);
            for i in 0..n {
                env.write_obs(i, &mut obs)?;
                let avail = env.avail_actions(i);
                let a = brains[i].decide(i, &obs, &goals[i], avail)?;
                if i == agent {
                    body.push(first as u8);
                    for v in goals[i].iter().chain(&obs) {
                        body.extend_from_slice(&v.to_le_bytes());
                    }
                    body.extend_from_slice(&avail.0.to_le_bytes());
                    body.push(a);
                    records += 1;
                }
                acts.push(a);
            }
            first = false;
            env.step(&acts)?;
        }
    }
    let mut out = MAGIC.to_vec();
    for v in [1u16, agent as u16, h.obs_dim as u16, h.goal_len as u16] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&records.to_le_bytes());
    out.extend(body);
    Ok(out)
}
