//! The training configuration: per-task presets from `hyperparameters.md`, overridable from a
//! TOML file in which an unknown key or a wrong type is an error naming it.
//!
//! A run's configuration is laid together by [`resolve`] (preset or checkpoint, then file,
//! then flags) and checked once, into a [`ValidConfig`]: the only configuration the trainer
//! and the bench accept.

use std::ops::Deref;
use std::path::Path;

use crate::error::{bail, cut_echoes, err, excerpt, Context, Result};
use serde::{Deserialize, Serialize};

use crate::ppo::PpoParams;
use crate::scope::{ScopeConfig, Scoring};
use crate::task::{TaskPresets, TaskSpec};
use isa_core::task::TaskId;

/// Success states the goal buffer holds (the spec's 100).
pub const GOAL_CAPACITY: usize = 100;
/// Longest state a goal can have.
pub const GOAL_DIMS: usize = 256;

/// The learning algorithm of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// ISA: influence scope, focused exploration (Eq. 5), goal-conditioned credit (Eq. 4).
    #[default]
    Isa,
    /// The IPPO baseline: the same learner on the team reward alone, no scope phase, no goals.
    Ippo,
    /// The MAPPO baseline: IPPO with a centralised critic V(s) on the agent-specific global
    /// state (the environment's state, the agent's observation and its one-hot id); the
    /// actor is IPPO's, decentralised.
    Mappo,
    /// The QMIX baseline as pymarl2 runs it (the module `qmix`): on the team reward alone, no
    /// scope phase, no goals; its own keys are the `[qmix]` table.
    Qmix,
}

/// The ablations of ISA (the spec's section 6, the paper's Fig. 4c).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Ablation {
    /// The full method.
    #[default]
    None,
    /// Without influence scope: D_i = every dimension for every agent and action (count-based
    /// exploration over the full state, the goal = the full state); no scope phase.
    NoScope,
    /// Individual goal without segmentation: the reward is the distance change on the whole
    /// g_i, ungated.
    IndividualGoal,
    /// Without Eq. 4's gate: the goal reward is always R^c_i + alpha_1 R^(i-c)_i.
    NoEq4,
    /// Without Eq. 5's gate: the exploration bonus always has the common term.
    NoEq5,
}

impl Algo {
    /// The name used on the command line and in run names.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Isa => "isa",
            Algo::Ippo => "ippo",
            Algo::Mappo => "mappo",
            Algo::Qmix => "qmix",
        }
    }

    /// Whether the algorithm is a baseline on the team reward alone (IPPO, MAPPO, QMIX): no
    /// scope phase, no goals, one policy (phase `team`, stored as the exploration policy's
    /// file).
    pub fn is_baseline(self) -> bool {
        matches!(self, Algo::Ippo | Algo::Mappo | Algo::Qmix)
    }

    /// Whether the critic is centralised: V(s) on the global state (MAPPO) rather than
    /// V(tau_i) on the actor's input.
    pub fn central_critic(self) -> bool {
        self == Algo::Mappo
    }
}

impl Ablation {
    /// The name used on the command line and in run names.
    pub fn name(self) -> &'static str {
        match self {
            Ablation::None => "none",
            Ablation::NoScope => "no-scope",
            Ablation::IndividualGoal => "individual-goal",
            Ablation::NoEq4 => "no-eq4",
            Ablation::NoEq5 => "no-eq5",
        }
    }
}

/// The special term of Equation (5)'s exploration bonus (issue 19's study switch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpecialBonus {
    /// As the spec and the paper write it: beta_1 / sqrt(N^(i-c)_i), agent i's own count of
    /// its special projection.
    #[default]
    Count,
    /// As the authors' reference code computes it: it reads the per-agent count from the wrong
    /// table, which makes the term the constant [`REFERENCE_SPECIAL_BONUS`] for every agent
    /// and step (so the exploration bonus keeps only its gated common term). Not the paper's
    /// method; offered to measure against it.
    Reference,
}

/// The special term the reference code's table mix-up gives (`isa-algorithm.md`, section 4).
pub const REFERENCE_SPECIAL_BONUS: f32 = 0.4;

/// How phase C's goal-conditioned actor starts (issue 19's study switch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalInit {
    /// A fresh network, initialised as the exploration policy's was (the spec's).
    #[default]
    Fresh,
    /// The exploration policy's actor as phase B left it, the weights of the goal inputs 0,
    /// so that the goal-conditioned policy starts acting as the exploration policy did; the
    /// critic and both optimisers start fresh (phase C's rewards are not phase B's).
    Exploration,
}

/// Equation (4)'s credit on the step that ends an episode in success (issue 19's study
/// switch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SuccessCredit {
    /// As on every step: the distances of s' to the goal as measured (the spec's Eq. 4).
    #[default]
    Distance,
    /// The task's success counts as reaching the goal: on that step the distances of s' to
    /// the goal's segments are 0, so that an episode's credit sums to the distance the team
    /// started from, however it got to success. (Not the paper's: offered to measure a task
    /// whose success state is not unique, as shooting's shot count beyond 51.)
    Reached,
}

fn default_update_chunk() -> usize {
    crate::fused::CHUNK_SEQUENCES
}

/// Every hyperparameter of an ISA run (CleanRL's names where it has one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The algorithm (`isa`, or the `ippo` or `mappo` baseline); runs written before it
    /// existed are ISA.
    #[serde(default)]
    pub algo: Algo,
    /// The ablation of ISA (`none` for the full method).
    #[serde(default)]
    pub ablation: Ablation,
    /// Number of agents.
    pub agents: usize,
    /// Influence-scope threshold on the normalised conditional score.
    pub delta: f32,
    /// Transitions collected per agent in the scope phase.
    pub scope_transitions: usize,
    /// Episodes sharing one draw of the other agents' actions in the scope phase.
    pub scope_episodes_per_draw: usize,
    /// Window W of state changes.
    pub window: usize,
    /// Bin width of state changes.
    pub w_bin: f32,
    /// lambda, the Hamming weight of the segment distance.
    pub hamming_lambda: f32,
    /// alpha_1, the weight of the special part of the goal reward (Eq. 4).
    pub alpha_1: f32,
    /// Eq. 4's credit on a success step: `distance` (the paper's, the default) or `reached`.
    /// Runs written before it existed read as `distance`.
    #[serde(default)]
    pub success_credit: SuccessCredit,
    /// beta_1, the weight of the special count bonus (Eq. 5).
    pub beta_1: f32,
    /// How Eq. 5's special term is computed: `count` (the paper's, the default) or
    /// `reference` (the authors' code's constant). Runs written before it existed read as
    /// `count`.
    #[serde(default)]
    pub special_bonus: SpecialBonus,
    /// alpha_2 = beta_2, the weight of the team reward.
    pub team_reward_weight: f32,
    /// Quantisation scale of the hashed counts.
    pub count_scale: f32,
    /// Goals needed before the goal-conditioned phase (L).
    pub goals_to_start: usize,
    /// How phase C's actor starts: `fresh` (the default) or from the `exploration` policy.
    /// Runs written before it existed read as `fresh`.
    #[serde(default)]
    pub goal_init: GoalInit,
    /// Hidden size H.
    pub hidden: usize,
    /// Parallel environments.
    pub num_envs: usize,
    /// Episodes each update trains on (the most recent ones).
    pub buffer_episodes: usize,
    /// New episodes between updates.
    pub episodes_per_update: usize,
    /// PPO epochs per update (full batch).
    pub update_epochs: usize,
    /// Sequences per chunk of an update's batch ([`crate::fused::UpdateBatch`]): the unit of
    /// work its threads share. Smaller chunks let more threads share an update (3m's 192
    /// sequences make 6 chunks of 32) at some cost on each; the partition sets the order of
    /// the update's sums, so runs with different values differ in the last bits. Runs written
    /// before it existed read as the default, 32.
    #[serde(default = "default_update_chunk")]
    pub update_chunk: usize,
    /// Discount.
    pub gamma: f32,
    /// GAE lambda.
    pub gae_lambda: f32,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Adam epsilon.
    pub adam_eps: f64,
    /// Policy and value clip.
    pub clip_coef: f64,
    /// Critic loss coefficient.
    pub vf_coef: f64,
    /// Entropy bonus coefficient.
    pub ent_coef: f64,
    /// Gradient-norm clip (per network).
    pub max_grad_norm: f64,
    /// Env steps between greedy tests.
    pub test_interval: usize,
    /// Greedy test episodes.
    pub test_episodes: usize,
    /// Total env-step budget, every phase counted.
    pub total_steps: usize,
    /// QMIX's own keys (`--algo qmix` only; a `[qmix]` table in a configuration file). Runs
    /// written before it existed read pymarl2's values.
    #[serde(default)]
    pub qmix: crate::qmix::QmixConfig,
}

impl TrainConfig {
    /// The method's name: `isa`, `ippo`, `mappo`, or `isa-` and the ablation (`isa-no-eq4`).
    pub fn method(&self) -> String {
        match (self.algo, self.ablation) {
            (Algo::Isa, Ablation::None) => "isa".to_string(),
            (Algo::Isa, a) => format!("isa-{}", a.name()),
            (baseline, _) => baseline.name().to_string(),
        }
    }

    /// The influence-scope phase's settings in a run of `task` with `agents` agents and
    /// `seed`.
    pub fn scope_config(&self, task: impl Into<TaskSpec>, agents: usize, seed: u64) -> ScopeConfig {
        ScopeConfig {
            task: task.into(),
            agents,
            seed,
            delta: self.delta,
            transitions: self.scope_transitions,
            episodes_per_draw: self.scope_episodes_per_draw,
            scoring: Scoring::Conditioned,
            w_bin: self.w_bin,
            windows: self.window,
        }
    }

    /// The PPO settings.
    pub fn ppo_params(&self) -> PpoParams {
        PpoParams {
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            clip_coef: self.clip_coef,
            vf_coef: self.vf_coef,
            ent_coef: self.ent_coef,
            max_grad_norm: self.max_grad_norm,
            update_epochs: self.update_epochs,
            chunk: self.update_chunk,
            threads: 1,
        }
    }

    /// Whether the run has a scope phase (ISA with measured scopes).
    pub fn measures_scope(&self) -> bool {
        self.algo == Algo::Isa && self.ablation != Ablation::NoScope
    }

    /// The preset of `task` (the authors' configs, `hyperparameters.md`; 8m_vs_9m and
    /// 10m_vs_11m, which have none, take 8m's; a scenario file takes its preset map's,
    /// [`crate::task::ScenarioFile::preset`], with its own agent count).
    pub fn preset(task: impl Into<TaskSpec>) -> Self {
        let spec = task.into();
        let task = spec.preset();
        let grid = TrainConfig {
            algo: Algo::Isa,
            ablation: Ablation::None,
            agents: spec.default_agents(),
            delta: 0.3,
            scope_transitions: 2_000,
            scope_episodes_per_draw: 8,
            window: 1,
            w_bin: 0.05,
            hamming_lambda: 0.0,
            alpha_1: 0.2,
            success_credit: SuccessCredit::Distance,
            beta_1: 0.2,
            special_bonus: SpecialBonus::Count,
            team_reward_weight: 1.0,
            count_scale: 1.0,
            goals_to_start: 1,
            goal_init: GoalInit::Fresh,
            hidden: 12,
            num_envs: 8,
            buffer_episodes: 32,
            episodes_per_update: 8,
            update_epochs: 8,
            update_chunk: crate::fused::CHUNK_SEQUENCES,
            gamma: 0.9,
            gae_lambda: 0.95,
            learning_rate: 5e-4,
            adam_eps: 1e-5,
            clip_coef: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.001,
            max_grad_norm: 10.0,
            test_interval: 2_000,
            test_episodes: 16,
            total_steps: 2_100_000,
            qmix: crate::qmix::QmixConfig::default(),
        };
        let combat = TrainConfig {
            alpha_1: 0.0,
            beta_1: 0.0,
            count_scale: 100.0,
            hidden: 64,
            buffer_episodes: 64,
            gamma: 0.99,
            test_interval: 10_000,
            test_episodes: 32,
            ..grid.clone()
        };
        let preset = task.scope_preset();
        let combat = TrainConfig {
            scope_transitions: preset.transitions,
            window: preset.windows,
            w_bin: preset.w_bin,
            ..combat
        };
        match task {
            TaskId::Navigation => TrainConfig {
                alpha_1: 0.5,
                ..grid
            },
            TaskId::Unlock | TaskId::Shooting => grid,
            TaskId::M3 | TaskId::S2Vs1Sc => TrainConfig {
                hamming_lambda: 50.0,
                team_reward_weight: 0.0,
                ..combat
            },
            TaskId::M8 | TaskId::M8Vs9M | TaskId::M10Vs11M => TrainConfig {
                hamming_lambda: 10.0,
                team_reward_weight: 10.0,
                learning_rate: 2e-4,
                ..combat
            },
        }
    }

    /// The preset of `task` with the keys of the TOML file `path` laid over it (checked).
    pub fn from_file(task: impl Into<TaskSpec>, path: &Path) -> Result<Self> {
        let cfg = Self::preset(task).merge_file(path)?;
        cfg.validate()
            .with_context(|| format!("in {}", path.display()))?;
        Ok(cfg)
    }

    /// The keys of the TOML document `text` laid over `self` (checked).
    pub fn overlay(&self, text: &str) -> Result<Self> {
        let cfg = self.merge(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The keys of the TOML file `path` laid over `self`, unchecked.
    fn merge_file(&self, path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        self.merge(&text)
            .with_context(|| format!("in {}", path.display()))
    }

    /// The keys of the TOML document `text` laid over `self`, unchecked: an unknown key or a
    /// value of the wrong type is an error naming it.
    fn merge(&self, text: &str) -> Result<Self> {
        let user: toml::Table = toml::from_str(text)
            .map_err(|e| err!("{}", cut_echoes(e.to_string().trim_end())))
            .context("not a valid TOML document")?;
        let mut merged = toml::Table::try_from(self).context("serialising the preset")?;
        for (key, value) in user {
            let Some(slot) = merged.get_mut(&key) else {
                bail!("unknown key `{}`", excerpt(&key));
            };
            // A table (`[qmix]`) is laid over key by key, so that it may set some keys alone.
            match (slot, value) {
                (toml::Value::Table(inner), toml::Value::Table(theirs)) => {
                    for (k, v) in theirs {
                        let Some(slot) = inner.get_mut(&k) else {
                            bail!("unknown key `{key}.{}`", excerpt(&k));
                        };
                        *slot = v;
                    }
                }
                (slot, value) => *slot = value,
            }
        }
        toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| err!("{}", cut_echoes(e.to_string().trim())))
    }

    /// Checks every key against its range ([`RANGES`]) and the keys that bound one another.
    pub fn validate(&self) -> Result<()> {
        if self.algo != Algo::Isa && self.ablation != Ablation::None {
            bail!(
                "the ablation `{}` is one of ISA; the `{}` baseline has none",
                self.ablation.name(),
                self.algo.name()
            );
        }
        self.qmix.validate()?;
        for range in RANGES {
            range.check((range.get)(self))?;
        }
        if self.episodes_per_update > self.buffer_episodes {
            bail!(
                "`episodes_per_update` ({}) exceeds `buffer_episodes` ({})",
                self.episodes_per_update,
                self.buffer_episodes
            );
        }
        Ok(())
    }
}

/// One end of a key's range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum End {
    /// The end itself is allowed.
    Closed(f64),
    /// Only values strictly inside are allowed.
    Open(f64),
}

/// A value of a key, as read for its range check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A count.
    Int(usize),
    /// A real number of an `f32` key.
    Single(f32),
    /// A real number of an `f64` key.
    Real(f64),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Int(v) => write!(f, "{v}"),
            Value::Single(v) => write!(f, "{v}"),
            Value::Real(v) => write!(f, "{v}"),
        }
    }
}

/// The valid range of one [`TrainConfig`] key (a row of [`RANGES`]).
#[derive(Debug, Clone, Copy)]
pub struct KeyRange {
    /// The key.
    pub key: &'static str,
    /// The lowest value.
    pub min: End,
    /// The highest value.
    pub max: End,
    /// Why the range is what it is.
    pub why: &'static str,
    /// The key's value in a configuration.
    pub get: fn(&TrainConfig) -> Value,
}

impl KeyRange {
    /// Whether `v` lies in the range (a NaN lies in none).
    pub fn contains(&self, v: Value) -> bool {
        let x = match v {
            Value::Int(v) => v as f64,
            Value::Single(v) => v as f64,
            Value::Real(v) => v,
        };
        let above = match self.min {
            End::Closed(m) => x >= m,
            End::Open(m) => x > m,
        };
        let below = match self.max {
            End::Closed(m) => x <= m,
            End::Open(m) => x < m,
        };
        above && below
    }

    /// `v`, or an error naming the key, the value and the range.
    pub fn check(&self, v: Value) -> Result<()> {
        if self.contains(v) {
            return Ok(());
        }
        bail!(
            "`{}` = {v} is outside its range {} ({})",
            self.key,
            self.describe(),
            self.why
        )
    }

    /// The range as `[1, 1024]` or `(0, 1)` (a bracket: the end is allowed).
    pub fn describe(&self) -> String {
        let (lo, l) = match self.min {
            End::Closed(m) => ('[', m),
            End::Open(m) => ('(', m),
        };
        let (hi, h) = match self.max {
            End::Closed(m) => (']', m),
            End::Open(m) => (')', m),
        };
        format!("{lo}{l}, {h}{hi}")
    }
}

/// The most env steps a run may be given (`total_steps`, `--steps`): 10^12, a thousand times
/// the longest run of the paper, far below where counts would overflow.
pub const MAX_TOTAL_STEPS: usize = 1_000_000_000_000;
/// The largest hidden size H: the networks' weights and the update's tapes grow with H^2.
pub const MAX_HIDDEN: usize = 1024;

const fn int(
    key: &'static str,
    min: usize,
    max: usize,
    why: &'static str,
    get: fn(&TrainConfig) -> Value,
) -> KeyRange {
    KeyRange {
        key,
        min: End::Closed(min as f64),
        max: End::Closed(max as f64),
        why,
        get,
    }
}

const fn real(
    key: &'static str,
    min: End,
    max: End,
    why: &'static str,
    get: fn(&TrainConfig) -> Value,
) -> KeyRange {
    KeyRange {
        key,
        min,
        max,
        why,
        get,
    }
}

use End::{Closed, Open};

/// The valid range of every [`TrainConfig`] key but `algo`, `ablation`, `special_bonus`, `goal_init` and
/// `success_credit` (whose names are
/// checked as they are read), checked by [`TrainConfig::validate`]; `host-trainer/README.md`
/// gives the same table. `episodes_per_update` is also at most `buffer_episodes`.
pub const RANGES: &[KeyRange] = &[
    int(
        "agents",
        1,
        crate::scope::MAX_AGENTS,
        "agents of a team",
        |c| Value::Int(c.agents),
    ),
    real(
        "delta",
        Closed(0.0),
        Closed(1.0),
        "a threshold on a normalised score",
        |c| Value::Single(c.delta),
    ),
    int(
        "scope_transitions",
        1,
        crate::scope::MAX_TRANSITIONS,
        "the scope phase's rows are held in memory",
        |c| Value::Int(c.scope_transitions),
    ),
    int(
        "scope_episodes_per_draw",
        1,
        crate::scope::MAX_EPISODES_PER_DRAW,
        "a whole batch is played before the transition count is checked",
        |c| Value::Int(c.scope_episodes_per_draw),
    ),
    int(
        "window",
        1,
        1_000,
        "state changes over at most 1,000 steps",
        |c| Value::Int(c.window),
    ),
    real("w_bin", Open(0.0), Closed(1e3), "a bin width", |c| {
        Value::Single(c.w_bin)
    }),
    real(
        "hamming_lambda",
        Closed(0.0),
        Closed(1e6),
        "a weight",
        |c| Value::Single(c.hamming_lambda),
    ),
    real("alpha_1", Closed(0.0), Closed(1e6), "a weight", |c| {
        Value::Single(c.alpha_1)
    }),
    real("beta_1", Closed(0.0), Closed(1e6), "a weight", |c| {
        Value::Single(c.beta_1)
    }),
    real(
        "team_reward_weight",
        Closed(0.0),
        Closed(1e6),
        "a weight",
        |c| Value::Single(c.team_reward_weight),
    ),
    real(
        "count_scale",
        Closed(0.0),
        Closed(1e6),
        "a quantisation scale (value x scale is rounded to an i32)",
        |c| Value::Single(c.count_scale),
    ),
    int(
        "goals_to_start",
        1,
        GOAL_CAPACITY,
        "the goal buffer holds 100 goals",
        |c| Value::Int(c.goals_to_start),
    ),
    int(
        "hidden",
        1,
        MAX_HIDDEN,
        "weights and tapes grow with its square",
        |c| Value::Int(c.hidden),
    ),
    int(
        "num_envs",
        1,
        1_024,
        "environments stepped in one process",
        |c| Value::Int(c.num_envs),
    ),
    int(
        "buffer_episodes",
        1,
        4_096,
        "episodes held for an update",
        |c| Value::Int(c.buffer_episodes),
    ),
    int(
        "episodes_per_update",
        1,
        4_096,
        "at most `buffer_episodes`",
        |c| Value::Int(c.episodes_per_update),
    ),
    int("update_epochs", 1, 1_000, "passes over one batch", |c| {
        Value::Int(c.update_epochs)
    }),
    int(
        "update_chunk",
        1,
        4_096,
        "sequences per chunk of the update",
        |c| Value::Int(c.update_chunk),
    ),
    real("gamma", Closed(0.0), Closed(1.0), "a discount", |c| {
        Value::Single(c.gamma)
    }),
    real(
        "gae_lambda",
        Closed(0.0),
        Closed(1.0),
        "GAE's lambda",
        |c| Value::Single(c.gae_lambda),
    ),
    real(
        "learning_rate",
        Open(0.0),
        Closed(1.0),
        "Adam's step size",
        |c| Value::Real(c.learning_rate),
    ),
    real(
        "adam_eps",
        Closed(0.0),
        Closed(1.0),
        "Adam's epsilon",
        |c| Value::Real(c.adam_eps),
    ),
    real(
        "clip_coef",
        Open(0.0),
        Open(1.0),
        "PPO's ratio clip 1 +- eps",
        |c| Value::Real(c.clip_coef),
    ),
    real("vf_coef", Closed(0.0), Closed(1e6), "a loss weight", |c| {
        Value::Real(c.vf_coef)
    }),
    real("ent_coef", Closed(0.0), Closed(1e6), "a loss weight", |c| {
        Value::Real(c.ent_coef)
    }),
    real("max_grad_norm", Open(0.0), Closed(1e9), "a norm", |c| {
        Value::Real(c.max_grad_norm)
    }),
    int("test_interval", 1, MAX_TOTAL_STEPS, "env steps", |c| {
        Value::Int(c.test_interval)
    }),
    int(
        "test_episodes",
        1,
        100_000,
        "greedy episodes per test",
        |c| Value::Int(c.test_episodes),
    ),
    int("total_steps", 1, MAX_TOTAL_STEPS, "env steps", |c| {
        Value::Int(c.total_steps)
    }),
];

/// A [`TrainConfig`] that passed [`TrainConfig::validate`]: what the trainer
/// ([`crate::train::TrainOptions`]) and the bench take, so that they never check again.
/// Made by [`resolve`] or [`ValidConfig::new`]; read through `Deref`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(transparent)]
pub struct ValidConfig(TrainConfig);

impl ValidConfig {
    /// `cfg`, checked.
    pub fn new(cfg: TrainConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(ValidConfig(cfg))
    }

    /// The configuration, to change it (and check it again with [`ValidConfig::new`]).
    pub fn into_inner(self) -> TrainConfig {
        self.0
    }
}

impl Deref for ValidConfig {
    type Target = TrainConfig;

    fn deref(&self) -> &TrainConfig {
        &self.0
    }
}

impl TryFrom<TrainConfig> for ValidConfig {
    type Error = crate::Error;

    fn try_from(cfg: TrainConfig) -> Result<Self> {
        ValidConfig::new(cfg)
    }
}

/// The top-level keys a QMIX run reads (with its `[qmix]` table); the others are the PPO
/// methods' (and ISA's).
pub const QMIX_READS: [&str; 10] = [
    "algo",
    "ablation",
    "agents",
    "num_envs",
    "gamma",
    "max_grad_norm",
    "hidden",
    "test_interval",
    "test_episodes",
    "total_steps",
];

/// What a run of `algo` would not read of the configuration file `path`, as a warning's
/// sentence: the `[qmix]` table in a run of a PPO method, or the PPO methods' keys in a QMIX
/// run (`None` when it reads every key given). The file's errors are [`resolve`]'s to report.
pub fn unread_keys(path: &Path, algo: Algo) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let user: toml::Table = toml::from_str(&text).ok()?;
    let file = path.display();
    if algo == Algo::Qmix {
        let unread: Vec<String> = user
            .keys()
            .filter(|k| k.as_str() != "qmix" && !QMIX_READS.contains(&k.as_str()))
            .map(|k| format!("`{}`", excerpt(k)))
            .collect();
        (!unread.is_empty()).then(|| {
            format!(
                "{file}: {} {} of the PPO methods, which a QMIX run does not read (its own \
                 keys are the [qmix] table's)",
                unread.join(", "),
                if unread.len() == 1 {
                    "is a key"
                } else {
                    "are keys"
                }
            )
        })
    } else {
        user.contains_key("qmix").then(|| {
            format!(
                "{file}: the [qmix] table is read by QMIX runs only, not by this {} run",
                algo.name()
            )
        })
    }
}

/// What command-line flags set over a configuration file (the top layer).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// `--steps`.
    pub total_steps: Option<usize>,
    /// `--algo`.
    pub algo: Option<Algo>,
    /// `--ablation`.
    pub ablation: Option<Ablation>,
}

/// The configuration of a run of `task`, laid together from its layers, lowest first, and
/// checked once: the configuration of the `checkpoint` being resumed when it is one of `task`
/// (`(its task, its configuration)`), else the task's preset; the keys of the TOML `file`
/// (an unknown key or a wrong type is an error naming it); the `flags`.
pub fn resolve(
    task: &TaskSpec,
    checkpoint: Option<(&TaskSpec, &TrainConfig)>,
    file: Option<&Path>,
    flags: &Overrides,
) -> Result<ValidConfig> {
    let mut cfg = match checkpoint {
        Some((t, cfg)) if t == task => cfg.clone(),
        _ => TrainConfig::preset(task),
    };
    if let Some(path) = file {
        cfg = cfg.merge_file(path)?;
    }
    if let Some(steps) = flags.total_steps {
        cfg.total_steps = steps;
    }
    if let Some(algo) = flags.algo {
        cfg.algo = algo;
    }
    if let Some(ablation) = flags.ablation {
        cfg.ablation = ablation;
    }
    match file {
        Some(path) => ValidConfig::new(cfg).with_context(|| format!("in {}", path.display())),
        None => ValidConfig::new(cfg),
    }
}
