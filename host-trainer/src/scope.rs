//! `isa scope`: the influence-scope phase of ISA (Algorithm 1, lines 2-15) on a task.
//!
//! For each agent i in turn, episodes are run in which every other agent keeps one action
//! drawn at the episode's first state (the *context*) while agent i acts uniformly at random;
//! the rows are scored by [`isa_core::mi::score_rollout`] and the sets are built by
//! [`isa_core::scope::Scopes`]. Everything ISA computes is done by isa-core; this module only
//! runs the task, stores rows in `Vec`s and formats the report.

use std::collections::HashMap;
use std::io::Write;
use std::sync::Mutex;

use crate::error::{bail, Context, Result};
use isa_core::env::MultiAgentEnv;
use isa_core::mi::{self, ActionScore, JointHistogram, Rollout, ScoreConfig, ScoreKind, NO_ACTION};
use isa_core::rng::Rng;
use isa_core::scope::{DimSet, Scopes};
use serde::Serialize;

use crate::task::{action_names, dim_names, make_task, TaskSpec};

/// Distinct contexts (fixed a_{-i} tuples) one agent's data may hold.
pub const MAX_CONTEXTS: usize = 512;
/// Distinct bins of one state dimension's change: a dimension in [-1, 1] (a skirmish unit's
/// position) changes by -2..=2, which w_bin 0.01 cuts into up to 401 bins (a unit's death
/// zeroes its position: one jump of any size).
pub const MAX_BINS: usize = 512;
/// Actions per agent (as many as an action mask holds).
pub const MAX_ACTIONS: usize = isa_core::env::ActionMask::CAPACITY;
/// Agents of a team.
pub const MAX_AGENTS: usize = 64;
/// Transitions collected per agent at most (the rows are held in memory).
pub const MAX_TRANSITIONS: usize = 1_000_000;
/// Episodes sharing one draw at most: a whole batch is played before the transition count is
/// checked, so the batch must stay bounded (the reference plays 8).
pub const MAX_EPISODES_PER_DRAW: usize = 1_024;

/// The histogram type used for every score.
pub type Histogram = JointHistogram<MAX_CONTEXTS, MAX_BINS, MAX_ACTIONS>;
/// The one histogram of the process: 32 MiB of zeros (pages a score never reaches stay
/// untouched), built at compile time in a `static` (isa-core's
/// `const fn new`), so it never passes through a stack. Scoring holds the lock for a few
/// milliseconds.
static HISTOGRAM: Mutex<Histogram> = Mutex::new(Histogram::new());

/// The scope sets type.
pub type TeamScopes = Scopes<MAX_AGENTS, MAX_ACTIONS>;

/// Which score is thresholded to build the sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scoring {
    /// Normalised conditional MI, I(X;Y|C) / mean(H(X|C), H(Y|C)): the paper's Equation (1).
    Conditioned,
    /// NMI over all contexts pooled (the reference code's behaviour, Fig. 4a).
    Pooled,
    /// Raw conditional MI I(X;Y|C) in nats.
    Mi,
}

impl Scoring {
    /// The core's name of this score.
    pub fn kind(self) -> ScoreKind {
        match self {
            Scoring::Conditioned => ScoreKind::Conditioned,
            Scoring::Pooled => ScoreKind::Pooled,
            Scoring::Mi => ScoreKind::ConditionalMi,
        }
    }

    /// This scoring's value out of the three scores of a cell.
    pub fn pick(self, s: &ActionScore) -> f32 {
        s.get(self.kind())
    }

    /// The default threshold for this score (isa-core's [`ScoreKind::default_delta`]).
    pub fn default_delta(self) -> f32 {
        self.kind().default_delta()
    }
}

pub use isa_core::mi::DEFAULT_MI_DELTA;

/// Settings of one influence-scope estimate.
#[derive(Clone, Debug, Serialize)]
pub struct ScopeConfig {
    /// The task (written as `task`, its name, and for a scenario file `scenario`, the file's
    /// record: [`crate::task::ScenarioRecord`]).
    #[serde(flatten)]
    pub task: TaskSpec,
    /// Number of agents.
    pub agents: usize,
    /// Seed of the random interaction.
    pub seed: u64,
    /// Threshold on the chosen score (strict).
    pub delta: f32,
    /// Minimum transitions collected per agent (whole batches of episodes are kept).
    pub transitions: usize,
    /// Episodes that share one draw of the other agents' fixed actions.
    pub episodes_per_draw: usize,
    /// The score thresholded into the sets.
    pub scoring: Scoring,
    /// Bin width of state changes.
    pub w_bin: f32,
    /// Window W of state changes.
    pub windows: usize,
}

impl ScopeConfig {
    /// Checks the values a user can get wrong.
    pub fn validate(&self) -> Result<()> {
        if !(self.delta >= 0.0 && self.delta.is_finite()) {
            bail!(
                "--delta {}: the threshold must be a finite number >= 0",
                self.delta
            );
        }
        if self.transitions == 0 {
            bail!("--transitions 0: at least one transition per agent is needed");
        }
        if self.transitions > MAX_TRANSITIONS {
            bail!(
                "--transitions {}: at most {MAX_TRANSITIONS} transitions per agent are kept in memory",
                self.transitions
            );
        }
        if !(self.w_bin > 0.0 && self.w_bin.is_finite()) {
            bail!("bin width {}: must be a finite number > 0", self.w_bin);
        }
        if self.episodes_per_draw == 0 {
            bail!("--episodes-per-draw 0: each draw of the other agents' actions needs an episode");
        }
        if self.episodes_per_draw > MAX_EPISODES_PER_DRAW {
            bail!(
                "--episodes-per-draw {}: at most {MAX_EPISODES_PER_DRAW} (a whole batch is \
                 played before the transition count is checked)",
                self.episodes_per_draw
            );
        }
        if self.windows == 0 {
            bail!("window 0: the window W must be at least 1");
        }
        Ok(())
    }
}

/// One agent's random-interaction rows, in the layout of [`isa_core::mi::Rollout`].
#[derive(Clone, Debug, Default)]
pub struct AgentData {
    /// State dimensions.
    pub dims: usize,
    /// Row-major states, `rows * dims`.
    pub states: Vec<f32>,
    /// The agent's action at each row ([`NO_ACTION`] on an episode's last state).
    pub actions: Vec<u8>,
    /// Dense context index of each row.
    pub contexts: Vec<u16>,
    /// Episode index of each row.
    pub episodes: Vec<u32>,
    /// Transitions collected (rows with an action).
    pub transitions: usize,
    /// Distinct contexts seen.
    pub n_contexts: usize,
}

impl AgentData {
    /// The rows as an isa-core rollout view.
    pub fn rollout(&self) -> Result<Rollout<'_>> {
        Ok(Rollout::new_checked(
            self.dims,
            &self.states,
            &self.actions,
            &self.contexts,
            &self.episodes,
        )?)
    }
}

/// Collects at least `transitions` transitions of agent `agent` under the protocol of
/// `isa-algorithm.md` section 1: whole batches of `episodes_per_draw` episodes, each batch
/// sharing one fixed a_{-i} drawn at its first state (1 = a fresh draw every episode; 8 = the
/// reference's 8 parallel environments). A step at which agent `agent` has a single
/// available action (in a skirmish, a dead unit's no-op; never on the grid) is stepped and
/// counted but recorded as [`NO_ACTION`], so that it enters no score: a forced action says
/// nothing of what the agent's choice moves, and scoring it would put whatever changes while
/// the agent is dead into D(no-op).
pub fn collect_agent<E: MultiAgentEnv>(
    env: &mut E,
    agent: usize,
    transitions: usize,
    episodes_per_draw: usize,
    rng: &mut Rng,
) -> Result<AgentData> {
    if episodes_per_draw == 0 {
        bail!("--episodes-per-draw 0: each draw of the other agents' actions needs an episode");
    }
    let n = env.n_agents();
    let dims = env.state_dim();
    let mut data = AgentData {
        dims,
        ..AgentData::default()
    };
    let mut contexts: HashMap<Vec<u8>, u16> = HashMap::new();
    let mut state = vec![0.0f32; dims];
    let mut fixed = vec![0u8; n];
    let mut actions = vec![0u8; n];
    let mut episode = 0u32;
    while data.transitions < transitions {
        env.reset(rng.next_u64());
        for (j, slot) in fixed.iter_mut().enumerate() {
            *slot = if j == agent {
                0
            } else {
                env.avail_actions(j).sample(rng)
            };
        }
        let next_index = contexts.len();
        let context = *contexts.entry(fixed.clone()).or_insert(next_index as u16);
        if contexts.len() > MAX_CONTEXTS {
            bail!(
                "agent {agent}: more than {MAX_CONTEXTS} distinct contexts after {} transitions; \
                 ask for fewer --transitions or more --episodes-per-draw",
                data.transitions
            );
        }
        for e in 0..episodes_per_draw {
            if e > 0 {
                env.reset(rng.next_u64());
            }
            loop {
                env.write_state(&mut state)?;
                data.states.extend_from_slice(&state);
                data.contexts.push(context);
                data.episodes.push(episode);
                if env.is_done() {
                    data.actions.push(NO_ACTION);
                    break;
                }
                for (j, a) in actions.iter_mut().enumerate() {
                    let avail = env.avail_actions(j);
                    *a = if j == agent {
                        avail.sample(rng)
                    } else if avail.contains(fixed[j]) {
                        fixed[j]
                    } else {
                        avail.first().unwrap_or(0)
                    };
                }
                // A step with a single available action (a dead unit's no-op) is no choice:
                // it is stepped and counted, but not scored (as an episode's last state).
                let forced = env.avail_actions(agent).count() == 1;
                data.actions
                    .push(if forced { NO_ACTION } else { actions[agent] });
                env.step(&actions)
                    .with_context(|| format!("stepping agent {agent}'s data collection"))?;
                data.transitions += 1;
            }
            episode += 1;
        }
    }
    data.n_contexts = contexts.len();
    Ok(data)
}

/// Scores of one agent, `[action][dim]`.
pub fn score_agent(
    data: &AgentData,
    n_actions: usize,
    cfg: &ScopeConfig,
    hist: &mut Histogram,
) -> Result<Vec<ActionScore>> {
    let mut out = vec![ActionScore::default(); n_actions * data.dims];
    let score_cfg = ScoreConfig {
        w_bin: cfg.w_bin,
        windows: cfg.windows,
        n_actions,
    };
    mi::score_rollout(&data.rollout()?, &score_cfg, hist, &mut out)?;
    Ok(out)
}

/// The influence-scope report: the settings, the scores and the sets.
#[derive(Clone, Debug, Serialize)]
pub struct ScopeReport {
    /// The settings it was computed with.
    pub config: ScopeConfig,
    /// State dimensions.
    pub state_dims: usize,
    /// Actions per agent.
    pub n_actions: usize,
    /// Transitions collected per agent.
    pub transitions: Vec<usize>,
    /// Distinct contexts per agent.
    pub contexts: Vec<usize>,
    /// Readable names of the actions.
    pub action_names: Vec<String>,
    /// Readable names of the state dimensions.
    pub dim_names: Vec<String>,
    /// D(a): `[agent][action]` -> ascending dimensions.
    pub d_action: Vec<Vec<Vec<usize>>>,
    /// D_i per agent.
    pub d_i: Vec<Vec<usize>>,
    /// D^c.
    pub d_c: Vec<usize>,
    /// D^(i-c) per agent.
    pub d_special: Vec<Vec<usize>>,
    /// Agents with an empty scope (the paper's "dummy agents").
    pub dummy_agents: Vec<usize>,
    /// Normalised conditional MI, `[agent][action][dim]`.
    pub scores_conditioned: Vec<Vec<Vec<f32>>>,
    /// Pooled NMI, `[agent][action][dim]`.
    pub scores_pooled: Vec<Vec<Vec<f32>>>,
    /// Conditional MI in nats, `[agent][action][dim]`.
    pub scores_mi: Vec<Vec<Vec<f32>>>,
    /// The sets, for the trainer (not serialised).
    #[serde(skip)]
    pub scopes: Box<TeamScopes>,
}

fn dims_of<const W: usize>(d: Option<&DimSet<W>>) -> Vec<usize> {
    d.map_or_else(Vec::new, |d| d.iter().collect())
}

/// Collected data of every agent, ready to score.
#[derive(Clone, Debug)]
pub struct TeamData {
    /// One entry per agent.
    pub agents: Vec<AgentData>,
    /// Actions per agent.
    pub n_actions: usize,
}

/// Runs the data collection of the scope phase for every agent of `env`.
pub fn collect<E: MultiAgentEnv>(env: &mut E, cfg: &ScopeConfig) -> Result<TeamData> {
    let agents = (0..env.n_agents())
        .map(|i| {
            let mut rng = Rng::with_stream(cfg.seed, i as u64);
            collect_agent(env, i, cfg.transitions, cfg.episodes_per_draw, &mut rng)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(TeamData {
        agents,
        n_actions: env.n_actions(),
    })
}

/// Scores collected data and builds the sets.
pub fn analyse(data: &TeamData, cfg: &ScopeConfig) -> Result<ScopeReport> {
    let n_agents = data.agents.len();
    let n_actions = data.n_actions;
    let dims = data.agents.first().map_or(0, |a| a.dims);
    // A panic while the lock was held leaves nothing half-done: every use starts by clearing.
    let mut hist = HISTOGRAM
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut scores = Vec::with_capacity(n_agents);
    for (i, agent) in data.agents.iter().enumerate() {
        scores.push(
            score_agent(agent, n_actions, cfg, &mut hist)
                .with_context(|| format!("scoring agent {i}"))?,
        );
    }
    let flat: Vec<f32> = scores
        .iter()
        .flatten()
        .map(|s| cfg.scoring.pick(s))
        .collect();
    let scopes = Box::new(TeamScopes::from_scores(
        n_agents, n_actions, dims, &flat, cfg.delta,
    )?);
    let table = |f: fn(&ActionScore) -> f32| -> Vec<Vec<Vec<f32>>> {
        scores
            .iter()
            .map(|agent| {
                agent
                    .chunks(dims.max(1))
                    .map(|row| row.iter().map(f).collect())
                    .collect()
            })
            .collect()
    };
    Ok(ScopeReport {
        transitions: data.agents.iter().map(|a| a.transitions).collect(),
        contexts: data.agents.iter().map(|a| a.n_contexts).collect(),
        scores_conditioned: table(|s| s.conditioned),
        scores_pooled: table(|s| s.pooled),
        scores_mi: table(|s| s.conditional_mi),
        ..ScopeReport::of_sets(cfg, dims, n_actions, scopes)
    })
}

/// The report of the "w/o influence scope" ablation and of the IPPO and MAPPO baselines:
/// nothing measured, every action of every agent in the scope of every dimension (so D^c is
/// the whole state, every D^(i-c) is empty and every action touches D^c). No env step is
/// taken; the score tables and transition counts are empty.
pub fn unscoped(cfg: &ScopeConfig, state_dims: usize, n_actions: usize) -> Result<ScopeReport> {
    let n = cfg.agents;
    let every = vec![1.0f32; n * n_actions * state_dims];
    let scopes = Box::new(TeamScopes::from_scores(
        n, n_actions, state_dims, &every, 0.0,
    )?);
    Ok(ScopeReport {
        transitions: vec![0; n],
        contexts: vec![0; n],
        ..ScopeReport::of_sets(cfg, state_dims, n_actions, scopes)
    })
}

/// Collects and analyses: the whole scope phase for `cfg`.
pub fn estimate(cfg: &ScopeConfig) -> Result<ScopeReport> {
    cfg.validate()?;
    let mut env = make_task(&cfg.task, Some(cfg.agents))?;
    let data = collect(&mut env, cfg)?;
    analyse(&data, cfg)
}

impl ScopeReport {
    /// The report of the sets `scopes` with empty score tables.
    fn of_sets(cfg: &ScopeConfig, dims: usize, n_actions: usize, scopes: Box<TeamScopes>) -> Self {
        let n_agents = scopes.n_agents();
        ScopeReport {
            config: cfg.clone(),
            state_dims: dims,
            n_actions,
            transitions: Vec::new(),
            contexts: Vec::new(),
            action_names: action_names(&cfg.task, n_actions),
            dim_names: dim_names(&cfg.task, n_agents, dims),
            d_action: (0..n_agents)
                .map(|i| {
                    (0..n_actions)
                        .map(|a| dims_of(scopes.d_action(i, a)))
                        .collect()
                })
                .collect(),
            d_i: (0..n_agents).map(|i| dims_of(scopes.d_i(i))).collect(),
            d_c: dims_of(Some(scopes.d_c())),
            d_special: (0..n_agents)
                .map(|i| dims_of(scopes.d_special(i)))
                .collect(),
            dummy_agents: (0..n_agents).filter(|&i| scopes.is_dummy(i)).collect(),
            scores_conditioned: Vec::new(),
            scores_pooled: Vec::new(),
            scores_mi: Vec::new(),
            scopes,
        }
    }

    fn set_text(&self, dims: &[usize]) -> String {
        let names: Vec<&str> = dims.iter().map(|&k| self.dim_names[k].as_str()).collect();
        format!("{{{}}}", names.join(", "))
    }

    fn score_of(&self, agent: usize, action: usize, dim: usize) -> f32 {
        let t = match self.config.scoring {
            Scoring::Conditioned => &self.scores_conditioned,
            Scoring::Pooled => &self.scores_pooled,
            Scoring::Mi => &self.scores_mi,
        };
        t[agent][action][dim]
    }

    /// Writes the report for a reader: per agent D(a) for every action (with the scores of
    /// the included dimensions), D_i and D^(i-c); then D^c and any dummy agents.
    pub fn print(&self, mut w: impl Write) -> std::io::Result<()> {
        let c = &self.config;
        let score_name = match c.scoring {
            Scoring::Conditioned => "normalised conditional MI",
            Scoring::Pooled => "pooled NMI",
            Scoring::Mi => "conditional MI (nats)",
        };
        writeln!(
            w,
            "Influence scopes of {} ({} agents, {} state dims), seed {}, {} > {}",
            c.task.name(),
            c.agents,
            self.state_dims,
            c.seed,
            score_name,
            c.delta
        )?;
        writeln!(
            w,
            "  transitions per agent: {:?}, contexts per agent: {:?}",
            self.transitions, self.contexts
        )?;
        for i in 0..self.d_i.len() {
            writeln!(w, "agent {i}")?;
            // (label, set, detail) rows, aligned on the '='.
            let mut rows: Vec<(String, &[usize], String)> = Vec::new();
            for (a, name) in self.action_names.iter().enumerate() {
                let dims = &self.d_action[i][a];
                let scores: Vec<String> = dims
                    .iter()
                    .map(|&k| format!("{:.2}", self.score_of(i, a, k)))
                    .collect();
                let detail = if scores.is_empty() {
                    String::new()
                } else {
                    format!("  score {}", scores.join(", "))
                };
                rows.push((format!("D({name})"), dims, detail));
            }
            rows.push((format!("D_{i}"), &self.d_i[i], String::new()));
            rows.push((format!("D^({i}-c)"), &self.d_special[i], String::new()));
            let width = rows.iter().map(|r| r.0.len()).max().unwrap_or(0);
            for (label, dims, detail) in rows {
                writeln!(w, "  {label:width$} = {}{detail}", self.set_text(dims))?;
            }
        }
        writeln!(w, "D^c = {}", self.set_text(&self.d_c))?;
        if !self.dummy_agents.is_empty() {
            writeln!(
                w,
                "WARNING: dummy agents (empty influence scope, no goal reward): {:?}",
                self.dummy_agents
            )?;
        }
        Ok(())
    }
}
