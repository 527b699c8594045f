//! `isa eval`: greedy episodes of a finished run's saved policy, on candle.
//!
//! Goals are drawn as the decentralised executor draws them (`firmware-sim run`): one stored
//! success state per episode, `Rng::new(seed).below(K)` in episode order from `goals.json`
//! (`goals-best.json` for `goal-best`), decomposed into each agent's slots (D^c, then
//! D^(i-c)). So with no faults, `firmware-sim` on the exported policy and `isa eval` on the
//! run play the same episodes, as long as no greedy choice hangs on logits tied within the
//! 1e-5 by which the two networks' arithmetic may differ (none did in the tests).

use std::path::Path;

use crate::error::{bail, err, Result};
use candle_core::Tensor;
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use serde::Serialize;

use crate::export::{policy_path, read_goals, RunScopes, Which};
use crate::input::agent_input;
use crate::ppo::Learner;
use crate::task::make_task;

/// What `isa eval` measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvalReport {
    /// Episodes played.
    pub episodes: u64,
    /// Episodes that succeeded.
    pub successes: u64,
    /// Mean team return per episode.
    pub mean_return: f64,
    /// Mean episode length.
    pub mean_steps: f64,
}

impl EvalReport {
    /// Share of successful episodes.
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }
}

/// A run's saved policy, loaded into the trainer's network, with what it needs to play.
pub struct Loaded {
    /// The run's scopes.
    pub scopes: RunScopes,
    /// The task, with the run's agents.
    pub env: isa_core::task::Task,
    /// The network (the actor holds the saved weights).
    pub learner: Learner,
    /// The goal buffer (empty for the exploration policy).
    pub goals: Vec<Vec<f32>>,
    /// The network's input width.
    pub width: usize,
}

/// Loads run `run`'s `which` policy.
pub fn load(run: &Path, which: Which) -> Result<Loaded> {
    let scopes = RunScopes::read(run)?;
    let n = scopes.d_special.len();
    let env = make_task(&scopes.task, Some(n))?;
    let a_n = env.n_actions();
    let goal_len = scopes.input_goal_len(which);
    let path = policy_path(run, which)?;
    let tensors = crate::weights::load(&path)?;
    let fc = tensors
        .get("actor.fc.weight")
        .ok_or_else(|| err!("{}: no actor.fc.weight", path.display()))?;
    let (hidden, width) = fc.dims2()?;
    let expected = env.obs_dim() + a_n + n + goal_len;
    if width != expected {
        bail!(
            "{}: an actor of input {width} does not fit {} with {n} agents (input {expected})",
            path.display(),
            scopes.task.name()
        );
    }
    let learner = Learner::new(width, hidden, a_n, 5e-4, 1e-5, &mut Rng::new(0))?;
    crate::weights::set_vars(&learner.actor_vars, &tensors, &path)?;
    let goals = read_goals(run, which, scopes.state_dim)?;
    Ok(Loaded {
        scopes,
        env,
        learner,
        goals,
        width,
    })
}

/// Each agent's greedy action: the highest available logit, the lowest index on ties, stay
/// (0) when none is available.
pub fn greedy_actions(env: &isa_core::task::Task, logits: &[Vec<f32>]) -> Vec<u8> {
    logits
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let mask = env.avail_actions(i);
            let mut best: Option<usize> = None;
            for a in (0..row.len()).filter(|&a| mask.contains(a as u8)) {
                if best.is_none_or(|b| row[a] > row[b]) {
                    best = Some(a);
                }
            }
            best.unwrap_or(0) as u8
        })
        .collect()
}

/// Plays `episodes` greedy episodes of run `run`'s `which` policy.
pub fn eval(run: &Path, which: Which, episodes: u64, seed: u64) -> Result<EvalReport> {
    if episodes == 0 {
        bail!("an evaluation needs at least one episode");
    }
    let Loaded {
        scopes,
        mut env,
        learner,
        goals,
        width,
    } = load(run, which)?;
    let n = scopes.d_special.len();
    let mut rng = Rng::new(seed);
    let (mut successes, mut ret, mut steps) = (0u64, 0.0f64, 0u64);
    for episode in 0..episodes {
        env.reset(episode);
        // Each agent's slots of this episode's goal.
        let agent_goals: Vec<Vec<f32>> = if which.with_goal() {
            scopes.agent_goals(&goals[rng.below(goals.len() as u32) as usize])
        } else {
            vec![Vec::new(); n]
        };
        let mut prev = vec![None; n];
        let mut h = learner.actor.zero_hidden(n)?;
        while !env.is_done() {
            let mut x = Vec::with_capacity(n * width);
            for i in 0..n {
                let goal = which.with_goal().then_some(&agent_goals[i][..]);
                agent_input(&env, i, prev[i], goal, &mut x)?;
            }
            let xt = Tensor::from_vec(x, (n, width), learner.device())?;
            let (logits, h_new) = learner.actor.step(&xt, &h)?;
            h = h_new;
            let acts = greedy_actions(&env, &logits.to_vec2::<f32>()?);
            for (p, &a) in prev.iter_mut().zip(&acts) {
                *p = Some(a);
            }
            let out = env.step(&acts)?;
            ret += out.reward as f64;
            steps += 1;
            if out.done {
                successes += out.success as u64;
            }
        }
    }
    let k = episodes.max(1) as f64;
    Ok(EvalReport {
        episodes,
        successes,
        mean_return: ret / k,
        mean_steps: steps as f64 / k,
    })
}
