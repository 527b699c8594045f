//! `isa train`: Algorithm 1 of the paper on a grid task.
//!
//! A) the influence scope ([`crate::scope`]); B) the exploration policy pi^e, rewarded by the
//! focused count bonus of Equation (5), until the goal buffer holds `goals_to_start` success
//! states; C) the goal-conditioned policy pi, rewarded by the credit of Equation (4) on goals
//! drawn from the buffer, which successes keep filling. Both policies are IPPO learners
//! ([`crate::ppo::Learner`]). Every environment step of every phase counts in the budget;
//! greedy test episodes do not.

use std::collections::VecDeque;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::error::{bail, err, Context, Result};
use candle_core::Tensor;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use isa_core::counter::{
    hash_key, quantize, CounterError, CounterFull, QuantizeError, VisitCounter,
};
use isa_core::env::MultiAgentEnv;
use isa_core::goal::{exploration_bonus, goal_reward, individual_goal, segment_distance};
use isa_core::goal_buffer::GoalBuffer;
use isa_core::rng::Rng;
use isa_core::task::Task;
use isa_core::LenMismatch;
use serde::Serialize;

use crate::config::{Ablation, Algo, TrainConfig};
use crate::ppo::{Learner, PpoParams, Sequence, UpdateStats, MASKED_LOGIT};
use crate::scope::{self, ScopeConfig, ScopeReport, Scoring, TeamScopes};
use crate::task::{make_task, TaskName};

pub mod checkpoint;
pub use checkpoint::{Checkpoints, CHECKPOINT, DEFAULT_CHECKPOINT_EVERY};

/// The exploration policy's networks (actor and critic), written when phase C starts.
pub const EXPLORE_POLICY: &str = "explore.safetensors";
/// The goal-conditioned policy's networks, written at the end of the run.
pub const GOAL_POLICY: &str = "goal.safetensors";
/// The exploration (or IPPO) policy's networks as they were at its best greedy test,
/// rewritten at each test that beats the best before it.
pub const EXPLORE_BEST_POLICY: &str = "explore-best.safetensors";
/// The goal-conditioned policy's networks as they were at its best greedy test.
pub const GOAL_BEST_POLICY: &str = "goal-best.safetensors";
/// The goal buffer at the end of the run.
pub const GOALS: &str = "goals.json";
/// The run's summary, written at its end.
pub const SUMMARY: &str = "summary.json";
/// The goal buffer as it was at the goal-conditioned policy's best greedy test (the goals
/// `--policy goal-best` draws from).
pub const GOALS_BEST: &str = "goals-best.json";

/// Success states the goal buffer holds (the spec's 100).
pub const GOAL_CAPACITY: usize = 100;
/// Longest state a goal can have.
pub const GOAL_DIMS: usize = 256;
/// Slots of one shard of a visit counter (`Counts`).
pub const COUNTER_SLOTS: usize = 1 << 14;
/// Shards a visit counter may grow to: 67,108,864 slots of 12 bytes (768 MiB; each shard
/// 192 KiB). At the limit shards fill up to all their slots, lookups slowing past 5/8.
pub const MAX_COUNTER_SHARDS: usize = 1 << 12;

type Goals = GoalBuffer<GOAL_CAPACITY, GOAL_DIMS>;
type Counter = VisitCounter<COUNTER_SLOTS>;

/// Visit counts in isa-core [`VisitCounter`]s ("shards") of [`COUNTER_SLOTS`] each, a key's
/// shard picked by bits 48.. of its hash (the slot within a shard by its low bits, so the two
/// are independent). It starts with one shard and doubles them whenever a shard reaches 5/8
/// of its slots, moving each key to its shard among the new count: the counts are exact
/// whatever the number of shards, as the reference's Python dictionaries are (a 3m agent's
/// position, cooldown and last action take 10,000s of keys in a long exploration, and the
/// "w/o influence scope" ablation's whole states can be new at every env step). Beyond
/// [`MAX_COUNTER_SHARDS`] a new key is refused with [`CounterFull`].
struct Counts {
    shards: Vec<Box<Counter>>,
    max_shards: usize,
}

impl Counts {
    /// Keys a shard takes before the shards double.
    const GROW_AT: usize = COUNTER_SLOTS * 5 / 8;

    /// One empty shard, growing to at most `max_shards` (a power of two).
    fn new(max_shards: usize) -> Self {
        Counts {
            shards: vec![Box::new(Counter::new())],
            max_shards: max_shards.next_power_of_two(),
        }
    }

    /// [`VisitCounter::observe`] across the shards.
    fn observe(
        &mut self,
        values: &[f32],
        scale: f32,
        scratch: &mut [i32],
    ) -> Result<u32, CounterError> {
        let got = scratch.len();
        let Some(key) = scratch.get_mut(..values.len()) else {
            return Err(CounterError::Quantize(QuantizeError::Len(LenMismatch {
                what: "quantize scratch",
                expected: values.len(),
                got,
            })));
        };
        quantize(values, scale, key)?;
        Ok(self.add_hash(hash_key(key), 1)?)
    }

    /// Every counted key as `(hash, count)`, shard by shard (what a checkpoint stores).
    fn entries(&self) -> impl Iterator<Item = (u64, u32)> + '_ {
        self.shards.iter().flat_map(|s| s.entries())
    }

    /// Forgets every key (the shards stay).
    fn clear(&mut self) {
        for s in &mut self.shards {
            s.clear();
        }
    }

    /// [`VisitCounter::add_hash`] in the hash's shard, the shards doubled first if that one
    /// is 5/8 full (a checkpoint's restore, and every count).
    fn add_hash(&mut self, hash: u64, visits: u32) -> Result<u32, CounterFull> {
        let mut shard = hash_shard(hash, self.shards.len());
        if self.shards[shard].len() >= Self::GROW_AT && self.shards.len() < self.max_shards {
            self.grow()?;
            shard = hash_shard(hash, self.shards.len());
        }
        self.shards[shard].add_hash(hash, visits)
    }

    /// Doubles the shards: shard `s`'s keys stay or move to `s + n` by their next hash bit.
    fn grow(&mut self) -> Result<(), CounterFull> {
        let n = self.shards.len();
        self.shards.extend((0..n).map(|_| Box::new(Counter::new())));
        for s in 0..n {
            let keys: Vec<(u64, u32)> = self.shards[s].entries().collect();
            self.shards[s].clear();
            for (hash, visits) in keys {
                let to = hash_shard(hash, 2 * n);
                self.shards[to].add_hash(hash, visits)?;
            }
        }
        Ok(())
    }
}

/// The shard of `hash` among `shards` (a power of two): bits 48.. of the hash.
fn hash_shard(hash: u64, shards: usize) -> usize {
    (hash >> 48) as usize & (shards - 1)
}

/// The phases of Algorithm 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// A: estimating the influence scopes.
    Scope,
    /// B: exploring with the count bonus.
    Explore,
    /// C: goal-conditioned learning.
    Goal,
    /// The IPPO baseline's only phase: learning on the team reward alone.
    Team,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Phase::Scope => "scope",
            Phase::Explore => "explore",
            Phase::Goal => "goal",
            Phase::Team => "team",
        }
    }
}

/// One row of `metrics.csv` / `metrics.jsonl`.
#[derive(Debug, Clone, Serialize)]
pub struct MetricsRow {
    /// Env steps so far (every phase).
    pub env_step: usize,
    /// Phase when the test ran.
    pub phase: Phase,
    /// Greedy test success rate (`charts/test_success_rate`).
    pub test_success_rate: f32,
    /// Mean greedy test team return.
    pub test_return: f32,
    /// Mean greedy test episode length.
    pub test_length: f32,
    /// Success rate of the last 32 training episodes.
    pub train_success_rate: f32,
    /// Last update's policy loss.
    pub policy_loss: f32,
    /// Last update's value loss.
    pub value_loss: f32,
    /// Last update's entropy.
    pub entropy: f32,
    /// Env steps per second of wall time so far (`charts/SPS`).
    pub sps: f32,
    /// Goals in the buffer.
    pub goals: usize,
}

impl MetricsRow {
    fn new(
        steps: usize,
        phase: Phase,
        (success, ret, len): (f32, f32, f32),
        train_success: &Rolling,
        trainee: &Trainee,
        isa: &Isa<'_>,
        start: Instant,
    ) -> Self {
        MetricsRow {
            env_step: steps,
            phase,
            test_success_rate: success,
            test_return: ret,
            test_length: len,
            train_success_rate: train_success.rate(),
            policy_loss: trainee.last.policy_loss,
            value_loss: trainee.last.value_loss,
            entropy: trainee.last.entropy,
            sps: steps as f32 / start.elapsed().as_secs_f32().max(1e-6),
            goals: isa.goals.len(),
        }
    }
}

/// Where the wall time went (the paper's overhead table).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct TimeShares {
    /// Influence-scope phase, seconds.
    pub influence_scope: f64,
    /// Acting in the environments (network forward passes and env steps), seconds.
    pub data_collection: f64,
    /// ISA rewards: counts, bonuses, goals and credit, seconds.
    pub credit_assignment: f64,
    /// PPO updates, seconds.
    pub training: f64,
    /// Greedy tests, seconds.
    pub evaluation: f64,
}

/// The end of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Last greedy test success rate.
    pub final_success_rate: f32,
    /// Env step at which the test success rate first reached 0.5, if it did.
    pub first_step_at_0_5: Option<usize>,
    /// Env step at which it first reached 0.9, if it did.
    pub first_step_at_0_9: Option<usize>,
    /// Env steps taken.
    pub env_steps: usize,
    /// Wall time, seconds.
    pub wall_seconds: f64,
    /// Where it went.
    pub time: TimeShares,
    /// The exploration (or IPPO) policy's best greedy test (its networks then:
    /// [`EXPLORE_BEST_POLICY`]).
    pub best_explore: Option<BestTest>,
    /// The goal-conditioned policy's best greedy test ([`GOAL_BEST_POLICY`]).
    pub best_goal: Option<BestTest>,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
}

/// A policy's best greedy test: the first test of the highest success rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BestTest {
    /// Its success rate.
    pub success_rate: f32,
    /// The env step it ran at.
    pub env_step: usize,
}

/// Whether a test of success rate `rate` is a new best after `best` (a tie is not).
fn beats(best: Option<BestTest>, rate: f32) -> bool {
    best.is_none_or(|b| rate > b.success_rate)
}

/// Writes the goal buffer, oldest first, as JSON (one array of state values per goal).
fn write_goals(isa: &Isa<'_>, path: &Path) -> Result<()> {
    let goals: Vec<Vec<f32>> = isa.goals.iter().map(|g| g.to_vec()).collect();
    fs::write(path, serde_json::to_string_pretty(&goals)?)
        .with_context(|| format!("writing {}", path.display()))
}

impl BestTest {
    /// (success rate's bits, env step), as a checkpoint holds it.
    fn to_parts(self) -> (u32, usize) {
        (self.success_rate.to_bits(), self.env_step)
    }

    fn from_parts((bits, env_step): (u32, usize)) -> Self {
        BestTest {
            success_rate: f32::from_bits(bits),
            env_step,
        }
    }
}

impl Summary {
    /// Keeps the trainee's networks (and, for the goal-conditioned policy, the goal buffer)
    /// as its best policy when `row`'s test beats every earlier test of the same policy (a
    /// tie keeps the earlier one).
    fn keep_best(
        &mut self,
        row: &MetricsRow,
        trainee: &Trainee,
        isa: &Isa<'_>,
        out: &Path,
    ) -> Result<()> {
        let (slot, file) = if trainee.with_goal {
            (&mut self.best_goal, GOAL_BEST_POLICY)
        } else {
            (&mut self.best_explore, EXPLORE_BEST_POLICY)
        };
        if !beats(*slot, row.test_success_rate) {
            return Ok(());
        }
        trainee
            .learner
            .save(&out.join(file))
            .with_context(|| format!("saving the best policy to {file}"))?;
        if trainee.with_goal {
            write_goals(isa, &out.join(GOALS_BEST))?;
        }
        *slot = Some(BestTest {
            success_rate: row.test_success_rate,
            env_step: row.env_step,
        });
        Ok(())
    }

    /// Folds one test into the final success rate and the first steps at 0.5 and 0.9.
    fn record(&mut self, row: &MetricsRow) {
        self.final_success_rate = row.test_success_rate;
        for (threshold, slot) in [
            (0.5, &mut self.first_step_at_0_5),
            (0.9, &mut self.first_step_at_0_9),
        ] {
            if row.test_success_rate >= threshold && slot.is_none() {
                *slot = Some(row.env_step);
            }
        }
    }
}

/// What a user asks of `isa train`.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The task.
    pub task: TaskName,
    /// The seed of everything random.
    pub seed: u64,
    /// The resolved configuration.
    pub config: TrainConfig,
    /// The run directory.
    pub out: PathBuf,
    /// Whether to draw a progress bar.
    pub progress: bool,
    /// Several runs at once ([`crate::seeds`]): their bars share the terminal, each labelled.
    pub shared_bars: Option<(MultiProgress, String)>,
}

/// One environment with its in-flight episode.
struct Slot {
    env: Task,
    /// Each agent's sequence so far.
    seqs: Vec<Sequence>,
    /// Previous action of each agent (for the input), `n_actions` = none yet.
    prev: Vec<usize>,
    /// The global goal of this episode (phase C) and each agent's individual goal and segments.
    goal: Option<EpisodeGoal>,
    /// The seed of this episode's reset (a checkpoint replays the episode from it).
    seed: u64,
}

#[derive(Clone)]
struct EpisodeGoal {
    /// Individual goal g_i, padded to G.
    padded: Vec<Vec<f32>>,
    /// Proj_{D^c}(g).
    common: Vec<f32>,
    /// Proj_{D^(i-c)}(g) per agent.
    special: Vec<Vec<f32>>,
}

/// Builds the agents' network inputs.
struct Features {
    n_agents: usize,
    n_actions: usize,
    obs_dim: usize,
    goal_len: usize,
}

impl Features {
    /// The inputs of `env`'s agents under `scopes` (G = the padded goal length).
    fn new(env: &Task, scopes: &TeamScopes) -> Self {
        Features {
            n_agents: env.n_agents(),
            n_actions: env.n_actions(),
            obs_dim: env.obs_dim(),
            goal_len: scopes.goal_len(),
        }
    }

    fn width(&self, with_goal: bool) -> usize {
        self.obs_dim + self.n_actions + self.n_agents + if with_goal { self.goal_len } else { 0 }
    }

    /// Every agent's input of one environment into `x` (agent-major), and, when asked, its
    /// availability (0/1 per action) into `avail`. `prevs` holds each agent's previous action.
    fn write_env(
        &self,
        env: &Task,
        prevs: &[usize],
        goal: Option<&EpisodeGoal>,
        x: &mut Vec<f32>,
        avail: Option<&mut Vec<f32>>,
    ) -> Result<()> {
        for (i, &prev) in prevs.iter().enumerate().take(self.n_agents) {
            agent_input(env, i, prev, goal.map(|g| g.padded[i].as_slice()), x)?;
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

/// Appends agent `agent`'s network input `[obs_i, onehot(prev, A), onehot(agent, N), g_i]`
/// to `out`: `prev` is its previous action (`A` or more before the first: an all-zero
/// one-hot) and `goal` its padded individual goal (phase C only). The layout of
/// [`isa_core::policy`]'s files, which the decentralised agents rebuild on their own.
pub fn agent_input(
    env: &Task,
    agent: usize,
    prev: usize,
    goal: Option<&[f32]>,
    out: &mut Vec<f32>,
) -> Result<()> {
    let start = out.len();
    out.resize(start + env.obs_dim(), 0.0);
    env.write_obs(agent, &mut out[start..])?;
    for a in 0..env.n_actions() {
        out.push((a == prev) as u8 as f32);
    }
    for i in 0..env.n_agents() {
        out.push((i == agent) as u8 as f32);
    }
    if let Some(g) = goal {
        out.extend_from_slice(g);
    }
    Ok(())
}

/// The ISA state shared by the phases.
struct Isa<'a> {
    cfg: &'a TrainConfig,
    scopes: &'a TeamScopes,
    common_counter: Counts,
    special_counters: Vec<Counts>,
    goals: Box<Goals>,
    scratch: Vec<i32>,
    proj: Vec<f32>,
    /// The individual-goal ablation's achieved vectors of s and s' (padded as g_i).
    achieved: [Vec<f32>; 2],
}

impl<'a> Isa<'a> {
    /// Empty visit counters and goal buffer for a state of `state_dim` values and `n` agents.
    fn new(
        cfg: &'a TrainConfig,
        scopes: &'a TeamScopes,
        state_dim: usize,
        n: usize,
    ) -> Result<Self> {
        Ok(Isa {
            cfg,
            scopes,
            common_counter: Counts::new(MAX_COUNTER_SHARDS),
            special_counters: (0..n).map(|_| Counts::new(MAX_COUNTER_SHARDS)).collect(),
            goals: Box::new(Goals::new(state_dim).map_err(|e| err!("{e}"))?),
            scratch: vec![0; state_dim.max(1)],
            proj: Vec::new(),
            achieved: [Vec::new(), Vec::new()],
        })
    }

    fn project(&mut self, dims: &isa_core::scope::DimSet, state: &[f32]) -> Result<usize> {
        self.proj.resize(state.len().max(1), 0.0);
        Ok(dims.project(state, &mut self.proj)?)
    }

    /// Each agent's training reward for the step `state` -> `next_state` under joint `actions`
    /// with team reward `team`: the IPPO baseline's team reward, else ISA's Equation (4) credit
    /// when the episode has a goal and its Equation (5) bonus when it has none.
    fn rewards(
        &mut self,
        state: &[f32],
        next_state: &[f32],
        goal: Option<&EpisodeGoal>,
        actions: &[usize],
        team: f32,
        out: &mut [f32],
    ) -> Result<()> {
        match (self.cfg.algo, goal) {
            (Algo::Ippo, _) => {
                out.fill(team);
                Ok(())
            }
            (Algo::Isa, Some(goal)) => {
                self.goal_rewards(state, next_state, goal, actions, team, out)
            }
            (Algo::Isa, None) => self.exploration_rewards(next_state, actions, team, out),
        }
    }

    /// Counts the visit of `next_state` and returns each agent's Equation (5) bonus plus the
    /// weighted team reward ("w/o Eq. 5": the common term ungated).
    fn exploration_rewards(
        &mut self,
        next_state: &[f32],
        actions: &[usize],
        team: f32,
        out: &mut [f32],
    ) -> Result<()> {
        let scale = self.cfg.count_scale;
        let n = self.project(self.scopes.d_c(), next_state)?;
        let n_common = self
            .common_counter
            .observe(&self.proj[..n], scale, &mut self.scratch)
            .context("the common visit counter")?;
        for (i, r) in out.iter_mut().enumerate() {
            let dims = *self
                .scopes
                .d_special(i)
                .context("agent beyond the scopes")?;
            let n = self.project(&dims, next_state)?;
            let n_special = self.special_counters[i]
                .observe(&self.proj[..n], scale, &mut self.scratch)
                .with_context(|| format!("agent {i}'s visit counter"))?;
            let gate =
                self.cfg.ablation == Ablation::NoEq5 || self.scopes.touches_common(i, actions[i]);
            let bonus = exploration_bonus(n_common, n_special, gate, self.cfg.beta_1)?;
            *r = bonus.with_team(team, self.cfg.team_reward_weight);
        }
        Ok(())
    }

    /// Each agent's Equation (4) credit plus the weighted team reward ("w/o Eq. 4": the common
    /// part ungated; "individual goal": the distance change on the whole g_i, ungated).
    fn goal_rewards(
        &mut self,
        state: &[f32],
        next_state: &[f32],
        goal: &EpisodeGoal,
        actions: &[usize],
        team: f32,
        out: &mut [f32],
    ) -> Result<()> {
        for (i, r) in out.iter_mut().enumerate() {
            let special = self
                .scopes
                .d_special(i)
                .context("agent beyond the scopes")?;
            let credit = if self.scopes.is_dummy(i) {
                0.0
            } else if self.cfg.ablation == Ablation::IndividualGoal {
                let d_c = self.scopes.d_c();
                let g_i = &goal.padded[i];
                let lambda = self.cfg.hamming_lambda;
                let mut d = [0.0f32; 2];
                for (k, s) in [state, next_state].into_iter().enumerate() {
                    let achieved = &mut self.achieved[k];
                    achieved.resize(g_i.len(), 0.0);
                    individual_goal(s, d_c, special, achieved)?;
                    d[k] = segment_distance(achieved, g_i, lambda)?;
                }
                d[0] - d[1]
            } else {
                goal_reward(
                    state,
                    next_state,
                    &goal.common,
                    &goal.special[i],
                    self.scopes.d_c(),
                    special,
                    self.cfg.ablation == Ablation::NoEq4
                        || self.scopes.touches_common(i, actions[i]),
                    self.cfg.alpha_1,
                    self.cfg.hamming_lambda,
                )?
                .total
            };
            *r = credit + self.cfg.team_reward_weight * team;
        }
        Ok(())
    }

    fn draw_goal(&self, rng: &mut Rng, goal_len: usize) -> Result<EpisodeGoal> {
        let g = self.goals.sample(rng).context("the goal buffer is empty")?;
        let n = self.scopes.n_agents();
        let mut padded = vec![vec![0.0f32; goal_len]; n];
        let mut special = Vec::with_capacity(n);
        let mut proj = vec![0.0f32; g.len().max(1)];
        let k = self.scopes.d_c().project(g, &mut proj)?;
        let common = proj[..k].to_vec();
        for (i, slot) in padded.iter_mut().enumerate() {
            let d_s = self
                .scopes
                .d_special(i)
                .context("agent beyond the scopes")?;
            individual_goal(g, self.scopes.d_c(), d_s, slot)?;
            let k = d_s.project(g, &mut proj)?;
            special.push(proj[..k].to_vec());
        }
        Ok(EpisodeGoal {
            padded,
            common,
            special,
        })
    }
}

/// The parallel environments, their episodes in flight and the acting policy's recurrent
/// states.
struct Collector {
    slots: Vec<Slot>,
    h_actor: Tensor,
    h_critic: Tensor,
    n: usize,
    n_actions: usize,
    rows: usize,
    state: Vec<f32>,
    next_state: Vec<f32>,
    rewards: Vec<f32>,
}

impl Collector {
    /// `num_envs` fresh environments of `task` with `n` agents, in phase B (no goals).
    fn new(
        task: TaskName,
        n: usize,
        n_actions: usize,
        num_envs: usize,
        trainee: &Trainee,
        rng: &mut Rng,
    ) -> Result<Self> {
        let mut slots: Vec<Slot> = (0..num_envs)
            .map(|_| -> Result<Slot> {
                Ok(Slot {
                    env: make_task(task, Some(n))?,
                    seqs: vec![Sequence::default(); n],
                    prev: vec![n_actions; n],
                    goal: None,
                    seed: 0,
                })
            })
            .collect::<Result<_>>()?;
        for s in &mut slots {
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
        }
        let rows = num_envs * n;
        let dims = slots.first().map_or(0, |s| s.env.state_dim());
        Ok(Collector {
            h_actor: trainee.learner.actor.zero_hidden(rows)?,
            h_critic: trainee.learner.critic.zero_hidden(rows)?,
            slots,
            n,
            n_actions,
            rows,
            state: vec![0.0; dims],
            next_state: vec![0.0; dims],
            rewards: vec![0.0; n],
        })
    }

    /// Restarts every environment with a goal for `trainee` (the switch to phase C): partial
    /// episodes are dropped (their steps stay counted), hidden states start from zero.
    fn restart(
        &mut self,
        trainee: &Trainee,
        isa: &Isa<'_>,
        features: &Features,
        rng: &mut Rng,
    ) -> Result<()> {
        for s in &mut self.slots {
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
            s.seqs = vec![Sequence::default(); self.n];
            s.prev.fill(self.n_actions);
            s.goal = Some(isa.draw_goal(rng, features.goal_len)?);
        }
        self.h_actor = trainee.learner.actor.zero_hidden(self.rows)?;
        self.h_critic = trainee.learner.critic.zero_hidden(self.rows)?;
        Ok(())
    }

    /// One step of every environment under `trainee`'s policy, rewarded as `phase` says;
    /// finished episodes go to `trainee`'s buffer. Returns the env steps taken.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        trainee: &mut Trainee,
        isa: &mut Isa<'_>,
        features: &Features,
        phase: Phase,
        rng: &mut Rng,
        time: &mut TimeShares,
        train_success: &mut Rolling,
    ) -> Result<usize> {
        let (n, n_actions, rows) = (self.n, self.n_actions, self.rows);
        let mut taken = 0;
        // Act in every environment at once.
        let t = Instant::now();
        let mut x = Vec::with_capacity(rows * features.width(trainee.with_goal));
        let mut avail = Vec::with_capacity(rows * n_actions);
        for s in &self.slots {
            features.write_env(&s.env, &s.prev, s.goal.as_ref(), &mut x, Some(&mut avail))?;
        }
        let width = features.width(trainee.with_goal);
        let xt = Tensor::from_slice(&x, (rows, width), trainee.learner.device())?;
        let (logits, h_a) = trainee.learner.actor.step(&xt, &self.h_actor)?;
        let (values, h_c) = trainee.learner.critic.step(&xt, &self.h_critic)?;
        // Stored denormalised: an episode is trained on in several updates, and the value
        // statistics move between them.
        let vn = trainee.learner.value_norm;
        let values: Vec<f32> = values
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(|v| vn.denormalize(v))
            .collect();
        let (actions, log_probs) = choose(&logits, &avail, n_actions, false, rng)?;
        // Detached: acting builds no gradient graph, and a carried hidden state that kept its
        // graph would chain every step of the run together (memory, and a stack overflow when
        // the chain is finally dropped).
        self.h_actor = h_a.detach();
        self.h_critic = h_c.detach();
        time.data_collection += t.elapsed().as_secs_f64();

        let mut keep = vec![1.0f32; rows];
        let mut timeouts: Vec<usize> = Vec::new();
        for (e, s) in self.slots.iter_mut().enumerate() {
            let t = Instant::now();
            let acts: Vec<u8> = actions[e * n..(e + 1) * n]
                .iter()
                .map(|&a| a as u8)
                .collect();
            s.env.write_state(&mut self.state)?;
            let out = s.env.step(&acts)?;
            s.env.write_state(&mut self.next_state)?;
            taken += 1;
            time.data_collection += t.elapsed().as_secs_f64();

            let t = Instant::now();
            let acts_usize = &actions[e * n..(e + 1) * n];
            isa.rewards(
                &self.state,
                &self.next_state,
                s.goal.as_ref(),
                acts_usize,
                out.reward,
                &mut self.rewards,
            )?;
            time.credit_assignment += t.elapsed().as_secs_f64();

            for (i, &a) in acts_usize.iter().enumerate() {
                let r = e * n + i;
                let seq = &mut s.seqs[i];
                seq.inputs.extend_from_slice(&x[r * width..(r + 1) * width]);
                seq.actions.push(a as u32);
                seq.avail
                    .extend_from_slice(&avail[r * n_actions..(r + 1) * n_actions]);
                seq.log_probs.push(log_probs[r]);
                seq.values.push(values[r]);
                seq.rewards.push(self.rewards[i]);
                s.prev[i] = a;
            }
            if out.done {
                if out.success {
                    isa.goals
                        .insert(&self.next_state)
                        .map_err(|e| err!("goal buffer: {e}"))?;
                }
                train_success.push(out.success);
                if out.terminal {
                    for seq in &mut s.seqs {
                        seq.terminal = true;
                    }
                } else {
                    timeouts.push(e);
                }
            }
        }
        // Time-outs bootstrap from the critic's value of the final state.
        if !timeouts.is_empty() {
            let t = Instant::now();
            let mut xb = Vec::new();
            for &e in &timeouts {
                let s = &self.slots[e];
                features.write_env(&s.env, &s.prev, s.goal.as_ref(), &mut xb, None)?;
            }
            let idx: Vec<u32> = timeouts
                .iter()
                .flat_map(|&e| (0..n).map(move |i| (e * n + i) as u32))
                .collect();
            let idx = Tensor::new(idx.as_slice(), trainee.learner.device())?;
            let hb = self.h_critic.index_select(&idx, 0)?;
            let xb = Tensor::from_vec(xb, (timeouts.len() * n, width), trainee.learner.device())?;
            let (vb, _) = trainee.learner.critic.step(&xb, &hb)?;
            let vb = vb.flatten_all()?.to_vec1::<f32>()?;
            let vn = trainee.learner.value_norm;
            for (k, &e) in timeouts.iter().enumerate() {
                for i in 0..n {
                    self.slots[e].seqs[i].bootstrap = vn.denormalize(vb[k * n + i]);
                }
            }
            time.data_collection += t.elapsed().as_secs_f64();
        }
        // Finished episodes go to the buffer; their environments start anew.
        for (e, s) in self.slots.iter_mut().enumerate() {
            if !s.env.is_done() {
                continue;
            }
            let episode = std::mem::replace(&mut s.seqs, vec![Sequence::default(); n]);
            trainee.push(episode, isa.cfg);
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
            s.prev.fill(n_actions);
            s.goal = if phase == Phase::Goal {
                Some(isa.draw_goal(rng, features.goal_len)?)
            } else {
                None
            };
            keep[e * n..(e + 1) * n].fill(0.0);
        }
        if keep.contains(&0.0) {
            let keep = Tensor::from_vec(keep, (rows, 1), trainee.learner.device())?;
            self.h_actor = self.h_actor.broadcast_mul(&keep)?;
            self.h_critic = self.h_critic.broadcast_mul(&keep)?;
        }
        Ok(taken)
    }
}

/// Samples (or, greedy, takes the argmax of) the masked policy for every row.
fn choose(
    logits: &Tensor,
    avail: &[f32],
    n_actions: usize,
    greedy: bool,
    rng: &mut Rng,
) -> Result<(Vec<usize>, Vec<f32>)> {
    let rows = logits.to_vec2::<f32>()?;
    let mut actions = Vec::with_capacity(rows.len());
    let mut log_probs = Vec::with_capacity(rows.len());
    for (r, row) in rows.iter().enumerate() {
        let mask = &avail[r * n_actions..(r + 1) * n_actions];
        let masked: Vec<f64> = row
            .iter()
            .zip(mask)
            .map(|(&l, &m)| if m > 0.0 { l as f64 } else { MASKED_LOGIT })
            .collect();
        let max = masked.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let exp: Vec<f64> = masked.iter().map(|&l| (l - max).exp()).collect();
        let z: f64 = exp.iter().sum();
        if !(z.is_finite() && z > 0.0) {
            bail!("the actor's logits are not finite (row {r}): {row:?}");
        }
        let a = if greedy {
            (0..n_actions)
                .filter(|&a| mask[a] > 0.0)
                .max_by(|&x, &y| masked[x].total_cmp(&masked[y]).then(y.cmp(&x)))
                .unwrap_or(0)
        } else {
            let u = rng.next_f32() as f64 * z;
            let mut acc = 0.0;
            let mut pick = n_actions - 1;
            for (a, &e) in exp.iter().enumerate() {
                acc += e;
                if u < acc {
                    pick = a;
                    break;
                }
            }
            pick
        };
        actions.push(a);
        log_probs.push(((exp[a] / z).max(1e-30)).ln() as f32);
    }
    Ok((actions, log_probs))
}

/// Rolling success of the latest training episodes.
#[derive(Default)]
struct Rolling(VecDeque<bool>);

impl Rolling {
    fn push(&mut self, success: bool) {
        self.0.push_back(success);
        if self.0.len() > 32 {
            self.0.pop_front();
        }
    }
    fn rate(&self) -> f32 {
        if self.0.is_empty() {
            0.0
        } else {
            self.0.iter().filter(|&&s| s).count() as f32 / self.0.len() as f32
        }
    }
}

/// A policy being trained: its learner and its buffer of finished episodes.
struct Trainee {
    learner: Learner,
    with_goal: bool,
    /// Finished episodes, each one `Sequence` per agent, newest last.
    episodes: VecDeque<Vec<Sequence>>,
    new_episodes: usize,
    last: UpdateStats,
}

impl Trainee {
    /// A fresh learner for the exploration policy, or (`with_goal`) the goal-conditioned one.
    fn new(features: &Features, cfg: &TrainConfig, with_goal: bool, rng: &mut Rng) -> Result<Self> {
        Ok(Trainee {
            learner: Learner::new(
                features.width(with_goal),
                cfg.hidden,
                features.n_actions,
                cfg.learning_rate,
                cfg.adam_eps,
                rng,
            )?,
            with_goal,
            episodes: VecDeque::new(),
            new_episodes: 0,
            last: UpdateStats::default(),
        })
    }

    fn push(&mut self, episode: Vec<Sequence>, cfg: &TrainConfig) {
        self.episodes.push_back(episode);
        while self.episodes.len() > cfg.buffer_episodes {
            self.episodes.pop_front();
        }
        self.new_episodes += 1;
    }

    fn maybe_update(&mut self, p: &PpoParams, cfg: &TrainConfig) -> Result<bool> {
        if self.new_episodes < cfg.episodes_per_update {
            return Ok(false);
        }
        let seqs: Vec<&Sequence> = self.episodes.iter().flatten().collect();
        self.last = self.learner.update(&seqs, p)?;
        self.new_episodes = 0;
        Ok(true)
    }
}

/// Everything a run writes, in its directory.
struct RunFiles {
    csv: fs::File,
    jsonl: fs::File,
    /// Rows written (the CSV's header not counted).
    rows: usize,
}

impl RunFiles {
    fn create(dir: &Path) -> Result<Self> {
        let open = |name: &str| {
            let path = dir.join(name);
            fs::File::create(&path).with_context(|| format!("creating {}", path.display()))
        };
        let mut csv = open("metrics.csv")?;
        writeln!(
            csv,
            "env_step,phase,test_success_rate,test_return,test_length,train_success_rate,\
             policy_loss,value_loss,entropy,sps,goals"
        )?;
        Ok(RunFiles {
            csv,
            jsonl: open("metrics.jsonl")?,
            rows: 0,
        })
    }

    fn write(&mut self, m: &MetricsRow) -> Result<()> {
        writeln!(
            self.csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            m.env_step,
            m.phase.name(),
            m.test_success_rate,
            m.test_return,
            m.test_length,
            m.train_success_rate,
            m.policy_loss,
            m.value_loss,
            m.entropy,
            m.sps,
            m.goals
        )?;
        serde_json::to_writer(&mut self.jsonl, m)?;
        writeln!(self.jsonl)?;
        self.csv.flush()?;
        self.jsonl.flush()?;
        self.rows += 1;
        Ok(())
    }
}

/// The influence-scope phase's settings in a run with `cfg`.
fn scope_config(task: TaskName, agents: usize, seed: u64, cfg: &TrainConfig) -> ScopeConfig {
    ScopeConfig {
        task,
        agents,
        seed,
        delta: cfg.delta,
        transitions: cfg.scope_transitions,
        episodes_per_draw: cfg.scope_episodes_per_draw,
        scoring: Scoring::Conditioned,
        w_bin: cfg.w_bin,
        windows: cfg.window,
    }
}

/// The PPO settings of `cfg`.
fn ppo_params(cfg: &TrainConfig) -> PpoParams {
    PpoParams {
        gamma: cfg.gamma,
        gae_lambda: cfg.gae_lambda,
        clip_coef: cfg.clip_coef,
        vf_coef: cfg.vf_coef,
        ent_coef: cfg.ent_coef,
        max_grad_norm: cfg.max_grad_norm,
        update_epochs: cfg.update_epochs,
    }
}

/// Runs Algorithm 1 and writes the run directory, with a checkpoint every
/// [`DEFAULT_CHECKPOINT_EVERY`] env steps; returns the summary.
pub fn train(opts: &TrainOptions) -> Result<Summary> {
    train_with(opts, &Checkpoints::default())
}

/// [`train`] with checkpoints as `ck` says: written every `ck.every` env steps and when the
/// budget is spent, and, with `ck.resume`, the run in `opts.out` continued from its
/// checkpoint (see [`checkpoint`]).
pub fn train_with(opts: &TrainOptions, ck: &Checkpoints) -> Result<Summary> {
    let cfg = &opts.config;
    cfg.validate()?;
    // A checkpoint that does not fit this run is refused before anything is written.
    let resumed = ck
        .resume
        .then(|| checkpoint::Saved::read(opts))
        .transpose()?;
    let start = resumed
        .as_ref()
        .map_or_else(Instant::now, checkpoint::Saved::start);
    let mut env = make_task(opts.task, Some(cfg.agents))?;
    let n = env.n_agents();
    let n_actions = env.n_actions();
    if cfg.measures_scope() && cfg.total_steps <= n * cfg.scope_transitions {
        bail!(
            "the budget of {} env steps is smaller than the influence-scope phase \
             ({} agents x {} transitions)",
            cfg.total_steps,
            n,
            cfg.scope_transitions
        );
    }

    let bar = if opts.progress {
        let bar = ProgressBar::new(cfg.total_steps as u64);
        let bar = match &opts.shared_bars {
            Some((multi, _)) => multi.add(bar),
            None => bar,
        };
        let label = opts
            .shared_bars
            .as_ref()
            .map_or("", |(_, label)| label.as_str());
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{label}{{prefix:>7}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} steps \
                 {{per_sec}} ETA {{eta}} {{msg}}"
            ))
            .expect("a valid progress template")
            .progress_chars("=> "),
        );
        bar
    } else {
        ProgressBar::hidden()
    };

    // ---- A) influence scope (none for IPPO and the w/o-scope ablation) --------------------
    bar.set_prefix(Phase::Scope.name());
    let t_scope = Instant::now();
    let scope_cfg = scope_config(opts.task, n, opts.seed, cfg);
    let report: ScopeReport = if cfg.measures_scope() {
        let data = scope::collect(&mut env, &scope_cfg)?;
        scope::analyse(&data, &scope_cfg)?
    } else {
        scope::unscoped(&scope_cfg, env.state_dim(), n_actions)?
    };
    let mut steps: usize = report.transitions.iter().sum();
    if steps >= cfg.total_steps {
        bail!(
            "the budget of {} env steps is used up by the influence-scope phase ({steps} steps)",
            cfg.total_steps
        );
    }
    // Nothing is written for a run refused above.
    fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating the run directory {}", opts.out.display()))?;
    let resolved = toml::to_string_pretty(cfg)?;
    fs::write(opts.out.join("config.toml"), resolved)
        .with_context(|| format!("writing {}", opts.out.join("config.toml").display()))?;
    let mut files = match &resumed {
        Some(saved) => RunFiles::reopen(&opts.out, saved.metrics_rows())?,
        None => {
            // A fresh run in the directory of an earlier one: its policies, goals and summary
            // would be taken for this run's.
            for f in [
                EXPLORE_POLICY,
                GOAL_POLICY,
                EXPLORE_BEST_POLICY,
                GOAL_BEST_POLICY,
                GOALS,
                GOALS_BEST,
                SUMMARY,
            ] {
                match fs::remove_file(opts.out.join(f)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(e).with_context(|| {
                            format!("removing the earlier run's {}", opts.out.join(f).display())
                        })
                    }
                    _ => {}
                }
            }
            RunFiles::create(&opts.out)?
        }
    };
    serde_json::to_writer_pretty(
        fs::File::create(opts.out.join("scope.json")).context("creating scope.json")?,
        &report,
    )?;
    let mut time = TimeShares {
        influence_scope: t_scope.elapsed().as_secs_f64(),
        ..TimeShares::default()
    };
    bar.set_position(steps as u64);
    let scopes = &*report.scopes;
    if !report.dummy_agents.is_empty() {
        bar.println(format!(
            "warning: dummy agents (empty influence scope, no goal reward): {:?}",
            report.dummy_agents
        ));
    }

    // ---- B) and C) --------------------------------------------------------------------------
    let mut rng = Rng::with_stream(opts.seed, 1_000);
    let mut test_rng = Rng::with_stream(opts.seed, 1_001);
    let features = Features::new(&env, scopes);
    let ppo = ppo_params(cfg);
    let new_trainee = |with_goal: bool, rng: &mut Rng| Trainee::new(&features, cfg, with_goal, rng);
    let mut trainee = new_trainee(false, &mut rng)?;
    let mut phase = match cfg.algo {
        Algo::Isa => Phase::Explore,
        Algo::Ippo => Phase::Team,
    };
    bar.set_prefix(phase.name());
    let mut isa = Isa::new(cfg, scopes, env.state_dim(), n)?;
    let mut collector = Collector::new(opts.task, n, n_actions, cfg.num_envs, &trainee, &mut rng)?;
    let mut train_success = Rolling::default();
    let mut next_test = steps;
    let mut last_test = None;
    let mut summary = Summary {
        final_success_rate: 0.0,
        first_step_at_0_5: None,
        first_step_at_0_9: None,
        env_steps: 0,
        wall_seconds: 0.0,
        time,
        best_explore: None,
        best_goal: None,
        error: None,
    };
    // Every piece of the run's state a checkpoint holds, borrowed for one call.
    macro_rules! run_state {
        () => {
            checkpoint::Run {
                opts,
                scopes,
                features: &features,
                start,
                steps: &mut steps,
                phase: &mut phase,
                rng: &mut rng,
                test_rng: &mut test_rng,
                trainee: &mut trainee,
                isa: &mut isa,
                collector: &mut collector,
                train_success: &mut train_success,
                next_test: &mut next_test,
                last_test: &mut last_test,
                summary: &mut summary,
                time: &mut time,
                files: &mut files,
            }
        };
    }
    // A greedy test of the current policy (not counted in the budget): its metrics row
    // written, folded into the summary, the policy kept if it is the best so far; the row.
    macro_rules! greedy_test {
        () => {{
            let t = Instant::now();
            let test = evaluate(&trainee, &isa, &features, opts.task, cfg, &mut test_rng)?;
            time.evaluation += t.elapsed().as_secs_f64();
            let row = MetricsRow::new(steps, phase, test, &train_success, &trainee, &isa, start);
            files.write(&row)?;
            summary.record(&row);
            summary.keep_best(&row, &trainee, &isa, &opts.out)?;
            row
        }};
    }
    if let Some(saved) = &resumed {
        saved.restore(&mut run_state!())?;
        bar.set_prefix(phase.name());
        bar.set_position(steps as u64);
    }
    let mut checkpoints = checkpoint::Checkpointer::new(ck, steps);

    // The loop and the last test run in a closure, so that a failure still leaves the goal
    // buffer and a summary naming the error beside the metrics already written.
    let outcome = (|| -> Result<()> {
        loop {
            // Greedy test (not counted in the budget).
            if steps >= next_test {
                let row = greedy_test!();
                last_test = Some(steps);
                bar.set_message(format!(
                    "test success {:.2}, goals {}",
                    row.test_success_rate,
                    isa.goals.len()
                ));
                next_test += cfg.test_interval;
            }
            // A loop boundary: the place of checkpoints, and where a resumed run continues.
            checkpoints.at_boundary(&mut run_state!())?;
            if steps >= cfg.total_steps {
                break;
            }

            steps += collector.step(
                &mut trainee,
                &mut isa,
                &features,
                phase,
                &mut rng,
                &mut time,
                &mut train_success,
            )?;

            // Update on the latest episodes.
            let t = Instant::now();
            trainee
                .maybe_update(&ppo, cfg)
                .with_context(|| format!("PPO update at env step {steps}"))?;
            time.training += t.elapsed().as_secs_f64();

            // B -> C once the buffer holds enough goals: a fresh goal-conditioned learner, and
            // every environment restarts with a goal (their partial episodes are dropped; their
            // steps stay counted).
            if phase == Phase::Explore && isa.goals.len() >= cfg.goals_to_start {
                phase = Phase::Goal;
                bar.set_prefix(Phase::Goal.name());
                trainee
                    .learner
                    .save(&opts.out.join(EXPLORE_POLICY))
                    .context("saving the exploration policy")?;
                trainee = new_trainee(true, &mut rng)?;
                collector.restart(&trainee, &isa, &features, &mut rng)?;
            }
            bar.set_position(steps as u64);
        }
        // A last greedy test at the end of the budget, if the grid did not just hold one.
        if last_test != Some(steps) {
            greedy_test!();
        }
        Ok(())
    })();
    bar.finish_and_clear();

    // The networks at the end: the goal-conditioned policy, or the exploration policy when
    // phase C never started.
    let last = if trainee.with_goal {
        GOAL_POLICY
    } else {
        EXPLORE_POLICY
    };
    let saved = trainee.learner.save(&opts.out.join(last));
    // The goal buffer at the end.
    write_goals(&isa, &opts.out.join(GOALS))?;
    summary.env_steps = steps;
    summary.wall_seconds = start.elapsed().as_secs_f64();
    summary.time = time;
    let outcome = outcome.and(saved.context("saving the final policy"));
    summary.error = outcome.as_ref().err().map(|e| format!("{e:#}"));
    fs::write(
        opts.out.join(SUMMARY),
        serde_json::to_string_pretty(&summary)?,
    )
    .context("writing summary.json")?;
    outcome?;
    Ok(summary)
}

/// `test_episodes` greedy episodes of the current policy: (success rate, mean team return,
/// mean length).
fn evaluate(
    trainee: &Trainee,
    isa: &Isa<'_>,
    features: &Features,
    task: TaskName,
    cfg: &TrainConfig,
    rng: &mut Rng,
) -> Result<(f32, f32, f32)> {
    let n = features.n_agents;
    let a_n = features.n_actions;
    let width = features.width(trainee.with_goal);
    let learner = &trainee.learner;
    let (mut successes, mut total_return, mut total_len) = (0usize, 0.0f32, 0usize);
    let mut done = 0;
    while done < cfg.test_episodes {
        let batch = (cfg.test_episodes - done).min(cfg.num_envs);
        let mut envs: Vec<Task> = (0..batch)
            .map(|_| make_task(task, Some(n)))
            .collect::<Result<_>>()?;
        let goals: Vec<Option<EpisodeGoal>> = (0..batch)
            .map(|_| {
                if trainee.with_goal {
                    isa.draw_goal(rng, features.goal_len).map(Some)
                } else {
                    Ok(None)
                }
            })
            .collect::<Result<_>>()?;
        let mut prev = vec![a_n; batch * n];
        let mut h = learner.actor.zero_hidden(batch * n)?;
        let mut finished = vec![false; batch];
        while finished.iter().any(|f| !f) {
            let mut x = Vec::with_capacity(batch * n * width);
            let mut avail = Vec::with_capacity(batch * n * a_n);
            for (e, env) in envs.iter().enumerate() {
                let prevs = &prev[e * n..(e + 1) * n];
                features.write_env(env, prevs, goals[e].as_ref(), &mut x, Some(&mut avail))?;
            }
            let xt = Tensor::from_vec(x, (batch * n, width), learner.device())?;
            let (logits, h_new) = learner.actor.step(&xt, &h)?;
            h = h_new.detach();
            let (actions, _) = choose(&logits, &avail, a_n, true, rng)?;
            for (e, env) in envs.iter_mut().enumerate() {
                if finished[e] {
                    continue;
                }
                let acts: Vec<u8> = actions[e * n..(e + 1) * n]
                    .iter()
                    .map(|&a| a as u8)
                    .collect();
                let out = env.step(&acts)?;
                prev[e * n..(e + 1) * n].copy_from_slice(&actions[e * n..(e + 1) * n]);
                total_return += out.reward;
                if out.done {
                    finished[e] = true;
                    successes += out.success as usize;
                    total_len += env.steps();
                }
            }
        }
        done += batch;
    }
    let k = cfg.test_episodes as f32;
    Ok((successes as f32 / k, total_return / k, total_len as f32 / k))
}

/// The default run directory, `runs/{task}__{method}__{seed}__{unix_time}` (CleanRL's
/// naming; `method` as [`TrainConfig::method`], `seed` a seed or a list's name).
pub fn default_run_dir(task: TaskName, method: &str, seed: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
        .as_secs();
    PathBuf::from("runs").join(format!("{}__{method}__{seed}__{secs}", task.name()))
}

/// What `isa bench` measured, medians over `repeats` rounds.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The task.
    pub task: String,
    /// Agents.
    pub agents: usize,
    /// Rounds measured.
    pub repeats: usize,
    /// One rollout batch: every environment stepped until `episodes_per_update` new episodes
    /// are in the buffer (the exploration policy, rewarded by the count bonus), seconds.
    pub rollout_batch_seconds: f64,
    /// Env steps in a rollout batch.
    pub rollout_batch_steps: usize,
    /// One PPO update on the `buffer_episodes` latest episodes, seconds.
    pub update_seconds: f64,
    /// Env steps per second of a round, rollout batch plus update.
    pub steps_per_second: f64,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    match xs.len() {
        0 => f64::NAN,
        k if k % 2 == 1 => xs[k / 2],
        k => 0.5 * (xs[k / 2 - 1] + xs[k / 2]),
    }
}

/// Times the two halves of a training round with `cfg`'s settings: one rollout batch and one
/// PPO update on a full buffer, `repeats` times each (after the scope phase and an untimed
/// filling of the buffer). The policy is phase B's; phase C's input is wider by the goal.
pub fn bench(task: TaskName, seed: u64, cfg: &TrainConfig, repeats: usize) -> Result<BenchReport> {
    cfg.validate()?;
    if repeats == 0 {
        bail!("bench: --repeats must be at least 1");
    }
    let mut env = make_task(task, Some(cfg.agents))?;
    let (n, n_actions) = (env.n_agents(), env.n_actions());
    let scope_cfg = scope_config(task, n, seed, cfg);
    let report = scope::analyse(&scope::collect(&mut env, &scope_cfg)?, &scope_cfg)?;
    let scopes = &*report.scopes;
    let features = Features::new(&env, scopes);
    let ppo = ppo_params(cfg);
    let mut rng = Rng::with_stream(seed, 1_000);
    let mut trainee = Trainee::new(&features, cfg, false, &mut rng)?;
    let mut isa = Isa::new(cfg, scopes, env.state_dim(), n)?;
    let mut collector = Collector::new(task, n, n_actions, cfg.num_envs, &trainee, &mut rng)?;
    let mut time = TimeShares::default();
    let mut success = Rolling::default();
    let mut step = |trainee: &mut Trainee, isa: &mut Isa<'_>, rng: &mut Rng| {
        collector.step(
            trainee,
            isa,
            &features,
            Phase::Explore,
            rng,
            &mut time,
            &mut success,
        )
    };
    while trainee.episodes.len() < cfg.buffer_episodes {
        step(&mut trainee, &mut isa, &mut rng)?;
    }
    trainee.new_episodes = 0;
    let (mut rollouts, mut sizes, mut updates) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..repeats {
        let t = Instant::now();
        let mut taken = 0;
        while trainee.new_episodes < cfg.episodes_per_update {
            taken += step(&mut trainee, &mut isa, &mut rng)?;
        }
        rollouts.push(t.elapsed().as_secs_f64());
        sizes.push(taken as f64);
        let t = Instant::now();
        trainee.maybe_update(&ppo, cfg)?;
        updates.push(t.elapsed().as_secs_f64());
    }
    let round: Vec<f64> = rollouts.iter().zip(&updates).map(|(r, u)| r + u).collect();
    let steps_per_second = median(
        sizes
            .iter()
            .zip(&round)
            .map(|(s, t)| s / t.max(1e-12))
            .collect(),
    );
    Ok(BenchReport {
        task: task.name().to_string(),
        agents: n,
        repeats,
        rollout_batch_seconds: median(rollouts),
        rollout_batch_steps: median(sizes) as usize,
        update_seconds: median(updates),
        steps_per_second,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two agents, three dims: D^c = {0}, D^(0-c) = {1}, D^(1-c) = {2}. Agent 0's action 1
    /// moves dims 0 and 1 (it touches D^c), its action 0 only dim 1; agent 1's action 0 moves
    /// dims 0 and 2.
    fn scopes() -> TeamScopes {
        #[rustfmt::skip]
        let scores = [
            0.0, 1.0, 0.0, /* agent 0, action 0 */ 1.0, 1.0, 0.0, /* action 1 */
            1.0, 0.0, 1.0, /* agent 1, action 0 */ 0.0, 0.0, 0.0, /* action 1 */
        ];
        TeamScopes::from_scores(2, 2, 3, &scores, 0.5).unwrap()
    }

    fn config(algo: Algo, ablation: Ablation) -> TrainConfig {
        TrainConfig {
            algo,
            ablation,
            alpha_1: 0.5,
            beta_1: 0.2,
            team_reward_weight: 1.0,
            hamming_lambda: 0.0,
            ..TrainConfig::preset(TaskName::Navigation)
        }
    }

    /// Agent 0 stays out of D^c (action 0), agent 1 moves it (action 0); team reward 0.25.
    fn rewards(algo: Algo, ablation: Ablation, with_goal: bool) -> [f32; 2] {
        let (cfg, scopes) = (config(algo, ablation), scopes());
        assert_eq!(scopes.d_c().iter().collect::<Vec<_>>(), [0]);
        let mut isa = Isa::new(&cfg, &scopes, 3, 2).unwrap();
        let g = [1.0, 2.0, 3.0];
        isa.goals.insert(&g).unwrap();
        let goal = isa.draw_goal(&mut Rng::new(0), scopes.goal_len()).unwrap();
        let (s, s_next) = ([0.0, 0.0, 0.0], [1.0, 1.0, 0.0]);
        let mut out = [0.0; 2];
        isa.rewards(
            &s,
            &s_next,
            with_goal.then_some(&goal),
            &[0, 0],
            0.25,
            &mut out,
        )
        .unwrap();
        out
    }

    fn close(a: [f32; 2], b: [f32; 2]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn goal_rewards_of_each_method() {
        // Agent 0: R^(0-c) = |0-2| - |1-2| = 1, gated (its action misses D^c): 0.5 * 1.
        // Agent 1: R^c = |0-1| - |1-1| = 1, R^(1-c) = |0-3| - |0-3| = 0: 1 + 0.
        // Both get the team term 0.25.
        let isa = rewards(Algo::Isa, Ablation::None, true);
        assert!(close(isa, [0.75, 1.25]), "{isa:?}");
        // w/o Eq. 4: agent 0's common part counts too.
        let no_eq4 = rewards(Algo::Isa, Ablation::NoEq4, true);
        assert!(close(no_eq4, [1.75, 1.25]), "{no_eq4:?}");
        // Individual goal: agent 0, |(0,0) - (1,2)| - |(1,1) - (1,2)| = sqrt 5 - 1, no alpha_1;
        // agent 1, |(0,0) - (1,3)| - |(1,0) - (1,3)| = sqrt 10 - 3.
        let whole = rewards(Algo::Isa, Ablation::IndividualGoal, true);
        let expected = [5f32.sqrt() - 1.0 + 0.25, 10f32.sqrt() - 3.0 + 0.25];
        assert!(close(whole, expected), "{whole:?} vs {expected:?}");
        // IPPO: the team reward alone, whatever the phase.
        assert_eq!(rewards(Algo::Ippo, Ablation::None, true), [0.25, 0.25]);
        assert_eq!(rewards(Algo::Ippo, Ablation::None, false), [0.25, 0.25]);
    }

    #[test]
    fn exploration_bonus_of_each_method() {
        // First visits: every count is 1. Agent 0 misses D^c: beta_1 only; agent 1: 1 + beta_1.
        let isa = rewards(Algo::Isa, Ablation::None, false);
        assert!(close(isa, [0.2 + 0.25, 1.2 + 0.25]), "{isa:?}");
        let no_eq5 = rewards(Algo::Isa, Ablation::NoEq5, false);
        assert!(close(no_eq5, [1.2 + 0.25, 1.2 + 0.25]), "{no_eq5:?}");
        // Eq. 4's ablations leave the exploration bonus alone, and Eq. 5's the goal reward.
        assert_eq!(rewards(Algo::Isa, Ablation::NoEq4, false), isa);
        assert_eq!(
            rewards(Algo::Isa, Ablation::NoEq5, true),
            rewards(Algo::Isa, Ablation::None, true)
        );
    }

    #[test]
    fn growing_counts_stay_exact() {
        let mut one = Counts::new(1);
        let mut many = Counts::new(MAX_COUNTER_SHARDS);
        let mut scratch = [0i32; 2];
        let mut rng = Rng::new(5);
        // More distinct keys than one table holds: the shards double (1 to 8) and every
        // count stays exact; a counter kept to one shard counts the same while it has room.
        let mut exact = std::collections::HashMap::new();
        for t in 0..4 * COUNTER_SLOTS {
            let v = [rng.below(1000) as f32, (t % 150) as f32];
            let c = many.observe(&v, 1.0, &mut scratch).unwrap();
            let e = exact.entry((v[0] as i32, v[1] as i32)).or_insert(0);
            *e += 1;
            assert_eq!(c, *e);
            if t < COUNTER_SLOTS / 2 {
                assert_eq!(one.observe(&v, 1.0, &mut scratch).unwrap(), c);
            }
        }
        assert!(exact.len() > 3 * COUNTER_SLOTS, "{} keys", exact.len());
        assert_eq!(many.shards.len(), 8);
        assert_eq!(many.entries().count(), exact.len());
        for (&(a, b), &n) in &exact {
            let hash = hash_key(&[a, b]);
            let s = hash_shard(hash, many.shards.len());
            assert_eq!(many.shards[s].get_hash(hash), n);
        }
        // Rebuilt from its entries (a checkpoint), it answers the same.
        let mut back = Counts::new(MAX_COUNTER_SHARDS);
        for (h, c) in many.entries() {
            back.add_hash(h, c).unwrap();
        }
        let sorted = |c: &Counts| {
            let mut e: Vec<(u64, u32)> = c.entries().collect();
            e.sort_unstable();
            e
        };
        assert_eq!(back.shards.len(), many.shards.len());
        assert_eq!(sorted(&back), sorted(&many));
        let v = [3.0, 4.0];
        assert_eq!(
            back.observe(&v, 1.0, &mut scratch).unwrap(),
            many.observe(&v, 1.0, &mut scratch).unwrap()
        );
        // At its shard limit, a full counter refuses a new key and keeps the old ones.
        for t in 0.. {
            let v = [t as f32, -1.0];
            match one.observe(&v, 1.0, &mut scratch) {
                Ok(_) => {}
                Err(CounterError::Full(_)) => break,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(one.shards.len(), 1);
        assert_eq!(one.entries().count(), COUNTER_SLOTS);
        let err = many
            .observe(&[1.0, 2.0, 3.0], 1.0, &mut scratch)
            .unwrap_err();
        assert!(err.to_string().contains("quantize scratch"), "{err}");
    }

    #[test]
    fn unscoped_sets_cover_the_state() {
        let cfg = config(Algo::Isa, Ablation::NoScope);
        let scope_cfg = scope_config(TaskName::Navigation, 2, 0, &cfg);
        let report = scope::unscoped(&scope_cfg, 3, 2).unwrap();
        let s = &report.scopes;
        assert_eq!(s.d_c().iter().collect::<Vec<_>>(), [0, 1, 2]);
        for i in 0..2 {
            assert!(s.d_special(i).unwrap().is_empty());
            assert!((0..2).all(|a| s.touches_common(i, a)));
        }
        assert_eq!(s.goal_len(), 3);
        assert_eq!(report.transitions, [0, 0]);
        assert!(report.dummy_agents.is_empty());
    }
    #[test]
    fn the_best_test_is_the_first_of_the_highest_rate() {
        let mut best = None;
        let mut kept = Vec::new();
        for (k, rate) in [0.0, 0.2, 0.5, 0.5, 0.3, 0.75, 0.0, 0.75]
            .into_iter()
            .enumerate()
        {
            if beats(best, rate) {
                best = Some(BestTest {
                    success_rate: rate,
                    env_step: k,
                });
                kept.push(k);
            }
        }
        assert_eq!(kept, [0, 1, 2, 5]);
        assert_eq!(best.map(BestTest::to_parts).map(BestTest::from_parts), best);
    }
}
