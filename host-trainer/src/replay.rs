//! `isa replay`: steps a task from joint actions read as JSON lines, writing one JSON object
//! per step. Users debug tasks with it; the tests drive the tasks through it.

use std::io::{BufRead, Write};

use crate::error::{bail, excerpt, Context, Result};
use isa_core::env::MultiAgentEnv;
use serde::Serialize;

/// One output line: what the task looks like after a step.
#[derive(Debug, Serialize)]
pub struct StepRecord {
    /// Episode index, from 0.
    pub episode: usize,
    /// The seed the episode was reset with (`--seed` + episode): on each episode's first
    /// line only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Steps taken in this episode, after this one.
    pub step: usize,
    /// The global state.
    pub state: Vec<f32>,
    /// Every agent's observation.
    pub obs: Vec<Vec<f32>>,
    /// Every agent's available actions, as 0/1 per action.
    pub avail: Vec<Vec<u8>>,
    /// The team reward of the step.
    pub reward: f32,
    /// Whether the episode ended with this step.
    pub done: bool,
    /// Whether it ended in success.
    pub success: bool,
}

/// Reads one JSON array of actions (one per agent) per line from `input`, steps `env`, and
/// writes a [`StepRecord`] per step to `output`. Episode `k` (from 0) is reset with seed
/// `seed + k`, as `isa eval` resets its episode `k` with `k` (so seed 0 replays its
/// episodes), and its first record carries that seed. After an episode ends, the next line
/// starts the next episode. Blank lines are skipped. A malformed line or an action out of
/// range stops with an error naming the line (records already written stay written).
pub fn run<E: MultiAgentEnv>(
    env: &mut E,
    seed: u64,
    input: impl BufRead,
    mut output: impl Write,
) -> Result<()> {
    let n = env.n_agents();
    let n_actions = env.n_actions();
    let mut actions = vec![0u8; n];
    let mut episode = 0;
    env.reset(seed);
    for (index, line) in input.lines().enumerate() {
        let number = index + 1;
        let line = line.with_context(|| format!("reading line {number}"))?;
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        let raw: Vec<i64> = serde_json::from_str(text).with_context(|| {
            format!(
                "line {number}: expected a JSON array of {n} integer actions, got `{}`",
                excerpt(text)
            )
        })?;
        if raw.len() != n {
            bail!(
                "line {number}: {} actions given, the task has {n} agents",
                raw.len()
            );
        }
        for (agent, (&a, slot)) in raw.iter().zip(actions.iter_mut()).enumerate() {
            if !(0..n_actions as i64).contains(&a) {
                bail!("line {number}: agent {agent}'s action {a} is out of range 0..{n_actions}");
            }
            *slot = a as u8;
        }
        if env.is_done() {
            episode += 1;
            env.reset(seed.wrapping_add(episode as u64));
        }
        let first = env.steps() == 0;
        let out = env
            .step(&actions)
            .with_context(|| format!("line {number}: stepping the task"))?;
        let mut record = record(env, episode, out.reward, out.done, out.success)?;
        record.seed = first.then_some(seed.wrapping_add(episode as u64));
        serde_json::to_writer(&mut output, &record)?;
        output.write_all(b"\n")?;
        output.flush()?;
    }
    Ok(())
}

fn record<E: MultiAgentEnv>(
    env: &E,
    episode: usize,
    reward: f32,
    done: bool,
    success: bool,
) -> Result<StepRecord> {
    let mut state = vec![0.0; env.state_dim()];
    env.write_state(&mut state)?;
    let obs = (0..env.n_agents())
        .map(|i| {
            let mut o = vec![0.0; env.obs_dim()];
            env.write_obs(i, &mut o).map(|_| o)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let avail = (0..env.n_agents())
        .map(|i| {
            let m = env.avail_actions(i);
            (0..env.n_actions())
                .map(|a| m.contains(a as u8) as u8)
                .collect()
        })
        .collect();
    Ok(StepRecord {
        episode,
        seed: None,
        step: env.steps(),
        state,
        obs,
        avail,
        reward,
        done,
        success,
    })
}
