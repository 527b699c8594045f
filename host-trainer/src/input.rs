//! The network input layout: `[obs_i, onehot(prev, A), onehot(i, N), g_i]` per agent, as the
//! trainer, `isa eval`, `isa explain`, `isa render` and the decentralised agents build it;
//! and a centralised critic's (MAPPO's V(s) on its agent-specific global state, training
//! only): `[s, obs_i, onehot(i, N)]`, `[0, 0, onehot(i, N)]` for a dead agent.

use isa_core::env::MultiAgentEnv;
use isa_core::task::Task;

use crate::error::Result;

/// Builds the agents' network inputs of one task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features {
    /// Agents N.
    pub n_agents: usize,
    /// Actions A.
    pub n_actions: usize,
    /// Values of one agent's observation.
    pub obs_dim: usize,
    /// Values of the environment's global state.
    pub state_dim: usize,
    /// Padded goal length G (the goal-conditioned policy's input only).
    pub goal_len: usize,
}

impl Features {
    /// The inputs of `env`'s agents with goals padded to `goal_len` values (the scopes'
    /// [`crate::scope::TeamScopes::goal_len`]).
    pub fn new(env: &Task, goal_len: usize) -> Self {
        Features {
            n_agents: env.n_agents(),
            n_actions: env.n_actions(),
            obs_dim: env.obs_dim(),
            state_dim: env.state_dim(),
            goal_len,
        }
    }

    /// Values of one agent's input, with or without the goal.
    pub fn width(&self, with_goal: bool) -> usize {
        self.obs_dim + self.n_actions + self.n_agents + if with_goal { self.goal_len } else { 0 }
    }

    /// Values of one agent's centralised-critic input (MAPPO's agent-specific global state):
    /// the global state, the agent's observation and its one-hot id.
    pub fn central_width(&self) -> usize {
        self.state_dim + self.obs_dim + self.n_agents
    }

    /// Every agent's centralised-critic input `[s, obs_i, onehot(i, N)]` of one environment
    /// into `x` (agent-major; `s` is the environment's [`MultiAgentEnv::write_state`], the
    /// same for every agent), with MAPPO's death masking: a dead agent's (a skirmish ally
    /// with no hit points left; a grid task has none) is `[0, 0, onehot(i, N)]`.
    pub fn write_central_inputs(&self, env: &Task, x: &mut Vec<f32>) -> Result<()> {
        let mut state = vec![0.0; self.state_dim];
        env.write_state(&mut state)?;
        for i in 0..self.n_agents {
            let at = x.len();
            x.resize(at + self.state_dim + self.obs_dim, 0.0);
            if !is_dead(env, i) {
                x[at..at + self.state_dim].copy_from_slice(&state);
                env.write_obs(i, &mut x[at + self.state_dim..])?;
            }
            x.extend((0..self.n_agents).map(|j| (i == j) as u8 as f32));
        }
        Ok(())
    }

    /// Every agent's input of one environment into `x` (agent-major), and, when asked, its
    /// availability (0/1 per action) into `avail`. `prevs` holds each agent's previous action
    /// (`None` before its first), `goals` (phase C) each agent's padded individual goal.
    pub fn write_env(
        &self,
        env: &Task,
        prevs: &[Option<u8>],
        goals: Option<&[Vec<f32>]>,
        x: &mut Vec<f32>,
        avail: Option<&mut Vec<f32>>,
    ) -> Result<()> {
        for (i, &prev) in prevs.iter().enumerate().take(self.n_agents) {
            agent_input(env, i, prev, goals.map(|g| g[i].as_slice()), x)?;
        }
        if let Some(avail) = avail {
            for i in 0..self.n_agents {
                let m = env.avail_actions(i);
                avail.extend((0..self.n_actions).map(|a| m.contains(a as u8) as u8 as f32));
            }
        }
        Ok(())
    }
}

/// Whether agent `agent` of `env` is dead: a skirmish ally with no hit points left (the grid
/// tasks' agents never are).
pub fn is_dead(env: &Task, agent: usize) -> bool {
    match env {
        Task::Skirmish(s) => s.allies().get(agent).is_some_and(|u| !u.is_alive()),
        Task::Grid(_) => false,
    }
}

/// Appends agent `agent`'s network input `[obs_i, onehot(prev, A), onehot(agent, N), g_i]`
/// to `out`: `prev` is its previous action (`None` before the first: an all-zero one-hot, as
/// the core's `PolicyState::prev_action`) and `goal` its padded individual goal (phase C
/// only). The layout of [`isa_core::policy`]'s files, which the decentralised agents rebuild
/// on their own.
pub fn agent_input(
    env: &Task,
    agent: usize,
    prev: Option<u8>,
    goal: Option<&[f32]>,
    out: &mut Vec<f32>,
) -> Result<()> {
    let start = out.len();
    out.resize(start + env.obs_dim(), 0.0);
    env.write_obs(agent, &mut out[start..])?;
    for a in 0..env.n_actions() {
        out.push((prev.map(usize::from) == Some(a)) as u8 as f32);
    }
    for i in 0..env.n_agents() {
        out.push((i == agent) as u8 as f32);
    }
    if let Some(g) = goal {
        out.extend_from_slice(g);
    }
    Ok(())
}
