//! `isa export`: a trained run's policy as an `.isa` file ([`isa_core::policy`]), for the
//! decentralised executor and the firmware.
//!
//! The file takes the actor of `goal.safetensors` (or `explore.safetensors`, or either's
//! `-best` file: the policy at its best greedy test), the scopes of `scope.json` (each agent's
//! goal slots: D^c then D^(i-c), ascending, padded) and the goal buffer of `goals.json`
//! (`goals-best.json` for `goal-best`). It names the run's task by its
//! [`isa_core::task::TaskId`] code, a grid task or a built-in skirmish scenario (format
//! version 2), or, for a run of a scenario file, by the file's name and hash (task code 8
//! and a scenario record, format version 4: [`isa_core::policy`]), so that `firmware-sim`
//! refuses to run it on another file.

use std::fs;
use std::path::{Path, PathBuf};

use crate::error::{bail, err, Context, Result};
use isa_core::env::MultiAgentEnv;
use isa_core::policy::{encode, param_layout, PolicyHeader, PolicyKind, PAD};
use serde_json::Value;

use crate::config::Algo;
use crate::task::{make_task, ScenarioRecord, TaskSpec};
use crate::train::{
    EXPLORE_BEST_POLICY, EXPLORE_POLICY, GOALS, GOALS_BEST, GOAL_BEST_POLICY, GOAL_POLICY,
};

/// Which of a run's policies: the two at the end of their phases, or either at its best
/// greedy test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Which {
    /// The goal-conditioned policy (phase C) at the end of the run.
    Goal,
    /// The exploration policy (phase B) at the end of its phase; a baseline run's (IPPO,
    /// MAPPO, QMIX) only policy.
    Explore,
    /// The goal-conditioned policy as it was at its best greedy test.
    GoalBest,
    /// The exploration (or a baseline's) policy as it was at its best greedy test.
    ExploreBest,
}

/// What a run's `scope.json` says of the scopes.
#[derive(Debug, Clone)]
pub struct RunScopes {
    /// The task (a scenario file's from the run's record of it).
    pub task: TaskSpec,
    /// State length.
    pub state_dim: usize,
    /// D^c, ascending.
    pub d_c: Vec<usize>,
    /// D^(i-c) of each agent, ascending.
    pub d_special: Vec<Vec<usize>>,
    /// D_i of each agent, ascending.
    pub d_i: Vec<Vec<usize>>,
    /// D(a) of each agent and action, ascending.
    pub d_action: Vec<Vec<Vec<usize>>>,
    /// Names of the state dimensions.
    pub dim_names: Vec<String>,
}

impl Which {
    /// The run file holding this policy's networks.
    pub fn file(self) -> &'static str {
        match self {
            Which::Goal => GOAL_POLICY,
            Which::Explore => EXPLORE_POLICY,
            Which::GoalBest => GOAL_BEST_POLICY,
            Which::ExploreBest => EXPLORE_BEST_POLICY,
        }
    }

    /// Whether this policy takes a goal (the goal-conditioned one, at the end or its best).
    pub fn with_goal(self) -> bool {
        matches!(self, Which::Goal | Which::GoalBest)
    }

    /// The name `--policy` takes.
    pub fn name(self) -> &'static str {
        match self {
            Which::Goal => "goal",
            Which::Explore => "explore",
            Which::GoalBest => "goal-best",
            Which::ExploreBest => "explore-best",
        }
    }
}

impl RunScopes {
    /// Reads `scope.json` of the run directory `run`.
    pub fn read(run: &Path) -> Result<Self> {
        if !run.is_dir() {
            bail!(
                "{} is not a run directory (`isa train --out DIR` makes one)",
                run.display()
            );
        }
        let path = run.join("scope.json");
        let text =
            fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let dims = |v: &Value, what: &str| -> Result<Vec<usize>> {
            let list = v
                .as_array()
                .ok_or_else(|| err!("{}: {what} is not a list", path.display()))?;
            let mut out = Vec::with_capacity(list.len());
            for d in list {
                let d = d
                    .as_u64()
                    .ok_or_else(|| err!("{}: {what} holds a non-index", path.display()))?;
                out.push(d as usize);
            }
            out.sort_unstable();
            Ok(out)
        };
        let task = task_of_scope_json(&v, &path)?;
        let state_dim = v["state_dims"]
            .as_u64()
            .ok_or_else(|| err!("{}: no state_dims", path.display()))?
            as usize;
        let d_c = dims(&v["d_c"], "d_c")?;
        let per_agent = |key: &str| -> Result<Vec<Vec<usize>>> {
            v[key]
                .as_array()
                .ok_or_else(|| err!("{}: no {key}", path.display()))?
                .iter()
                .map(|a| dims(a, key))
                .collect()
        };
        let d_special = per_agent("d_special")?;
        let d_i = per_agent("d_i")?;
        let d_action = v["d_action"]
            .as_array()
            .ok_or_else(|| err!("{}: no d_action", path.display()))?
            .iter()
            .map(|agent| {
                agent
                    .as_array()
                    .ok_or_else(|| err!("{}: d_action is not a list of lists", path.display()))?
                    .iter()
                    .map(|a| dims(a, "d_action"))
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<_>>>()?;
        if d_i.len() != d_special.len() || d_action.len() != d_special.len() {
            bail!(
                "{}: the scopes do not cover the same agents",
                path.display()
            );
        }
        let dim_names = v["dim_names"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|n| n.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        if state_dim > PAD as usize {
            bail!(
                "{}: {state_dim} state dimensions, at most {}",
                path.display(),
                PAD
            );
        }
        if let Some(&d) = d_c
            .iter()
            .chain(d_special.iter().flatten())
            .chain(d_i.iter().flatten())
            .chain(d_action.iter().flatten().flatten())
            .find(|&&d| d >= state_dim)
        {
            bail!(
                "{}: scope dimension {d} is beyond the state's {state_dim}",
                path.display()
            );
        }
        Ok(RunScopes {
            task,
            state_dim,
            d_c,
            d_special,
            d_i,
            d_action,
            dim_names,
        })
    }

    /// The padded goal length G = max_i |D^c| + |D^(i-c)|.
    pub fn goal_len(&self) -> usize {
        self.d_special
            .iter()
            .map(|s| self.d_c.len() + s.len())
            .max()
            .unwrap_or(0)
    }

    /// The goal length in `which`'s input: G for the goal-conditioned policy, 0 for the
    /// exploration policy.
    pub fn input_goal_len(&self, which: Which) -> usize {
        if which.with_goal() {
            self.goal_len()
        } else {
            0
        }
    }

    /// Each agent's individual goal g_i of the success state `g`: its slots of
    /// [`RunScopes::goal_indices`], padding 0.
    pub fn agent_goals(&self, g: &[f32]) -> Vec<Vec<f32>> {
        let (len, slots) = (self.goal_len(), self.goal_indices());
        slots
            .chunks(len.max(1))
            .take(self.d_special.len())
            .map(|agent| {
                agent
                    .iter()
                    .map(|&d| if d == PAD { 0.0 } else { g[d as usize] })
                    .collect()
            })
            .collect()
    }

    /// Every agent's goal slots (agent-major, G each): D^c, then D^(i-c), then [`PAD`].
    pub fn goal_indices(&self) -> Vec<u16> {
        let g = self.goal_len();
        let mut out = Vec::with_capacity(self.d_special.len() * g);
        for special in &self.d_special {
            let slots = self.d_c.iter().chain(special).map(|&d| d as u16);
            let n = out.len();
            out.extend(slots);
            out.resize(n + g, PAD);
        }
        out
    }
}

/// Why a run has no `-best` policy file (or its goals).
const NO_BEST_YET: &str = "the run has held no greedy test of this policy yet, or was trained by \
                           a build that did not keep the best policy";

/// The networks file of run `run`'s `which` policy; an error naming why when it is missing.
pub fn policy_path(run: &Path, which: Which) -> Result<PathBuf> {
    let path = run.join(which.file());
    let baseline = run_algo(run).filter(|a| a.is_baseline());
    if let (false, true, Some(algo)) = (path.exists(), which.with_goal(), baseline) {
        bail!(
            "{} is {} baseline run: it has no goal-conditioned policy, only the one \
             trained on the team reward (`--policy explore` or `--policy explore-best`)",
            run.display(),
            match algo {
                Algo::Mappo => "a MAPPO",
                Algo::Qmix => "a QMIX",
                _ => "an IPPO",
            }
        );
    }
    if !path.exists() {
        bail!(
            "{} does not exist: {}",
            path.display(),
            match which {
                Which::Goal => "the run never reached phase C (or has not finished)",
                Which::Explore => "the run has not written its exploration policy yet",
                Which::GoalBest | Which::ExploreBest => NO_BEST_YET,
            }
        );
    }
    Ok(path)
}

/// The policy a command takes from `run` when none is named: the goal-conditioned one, or,
/// for a baseline run (IPPO, MAPPO, QMIX), its only policy (trained on the team reward, stored as the
/// exploration policy's file).
pub fn default_policy(run: &Path) -> Which {
    if run_algo(run).is_some_and(Algo::is_baseline) {
        Which::Explore
    } else {
        Which::Goal
    }
}

/// The algorithm a run's `config.toml` names (ISA for runs written before the key existed),
/// or `None` when the file cannot be read.
pub fn run_algo(run: &Path) -> Option<Algo> {
    let text = fs::read_to_string(run.join("config.toml")).ok()?;
    let table: toml::Table = toml::from_str(&text).ok()?;
    match table.get("algo") {
        None => Some(Algo::Isa),
        Some(v) => v.clone().try_into().ok(),
    }
}

/// The run's goal buffer for `which`: empty for the exploration policy; for the
/// goal-conditioned one, at least one state, each of `state_dim` values: the buffer at the
/// end (`goals.json`), or at the best test for `goal-best` (`goals-best.json`).
pub fn read_goals(run: &Path, which: Which, state_dim: usize) -> Result<Vec<Vec<f32>>> {
    if !which.with_goal() {
        return Ok(Vec::new());
    }
    let (file, missing) = if which == Which::GoalBest {
        (GOALS_BEST, NO_BEST_YET)
    } else {
        (GOALS, "the goal buffer is written at the end of the run")
    };
    let gp = run.join(file);
    let text = match fs::read_to_string(&gp) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("{} does not exist: {missing}", gp.display())
        }
        read => read.with_context(|| format!("reading {}", gp.display()))?,
    };
    let goals: Vec<Vec<f32>> =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", gp.display()))?;
    if goals.is_empty() {
        bail!(
            "{}: the goal buffer is empty, and a goal-conditioned policy needs goals to draw",
            gp.display()
        );
    }
    for (k, g) in goals.iter().enumerate() {
        crate::weights::check_finite(gp.display(), &format!("goal {k}"), g)?;
    }
    if let Some(bad) = goals.iter().find(|g| g.len() != state_dim) {
        bail!(
            "{}: a state of {} values, the task's have {state_dim}",
            gp.display(),
            bad.len()
        );
    }
    Ok(goals)
}

/// The task a run's `scope.json` (parsed as `v`, read from `path`) records: `config.task`,
/// and for a scenario file `config.scenario` (its text, checked against its hash).
pub fn task_of_scope_json(v: &Value, path: &Path) -> Result<TaskSpec> {
    let Some(name) = v["config"]["task"].as_str() else {
        bail!("{}: no config.task", path.display());
    };
    let record: Option<ScenarioRecord> = match v["config"].get("scenario") {
        None => None,
        Some(r) => Some(
            serde_json::from_value(r.clone())
                .with_context(|| format!("{}: config.scenario", path.display()))?,
        ),
    };
    TaskSpec::recorded(name, record.as_ref(), &path.display().to_string())
}

/// The policy file of run `run`'s `which` policy, and its header.
pub fn export(run: &Path, which: Which) -> Result<(PolicyHeader, Vec<u8>)> {
    let scopes = RunScopes::read(run)?;
    let n = scopes.d_special.len();
    let env = make_task(&scopes.task, Some(n))?;
    let kind = if which.with_goal() {
        PolicyKind::GoalConditioned
    } else {
        PolicyKind::Exploration
    };
    let goal_len = scopes.input_goal_len(which);
    let path = policy_path(run, which)?;
    let tensors = crate::weights::load(&path)?;
    let get = |name: &str| {
        tensors
            .get(&format!("actor.{name}"))
            .ok_or_else(|| err!("{}: no tensor actor.{name}", path.display()))
    };
    let (hidden, input) = get("fc.weight")?.dims2()?;
    let (actions, _) = get("head.weight")?.dims2()?;
    let obs_dim = env.obs_dim();
    if actions != env.n_actions() || input != obs_dim + actions + n + goal_len {
        bail!(
            "{}: an actor of input {input} and {actions} actions does not fit {} with {n} \
             agents (observation {obs_dim}, {} actions, goal {goal_len})",
            path.display(),
            scopes.task.name(),
            env.n_actions()
        );
    }
    let goals = read_goals(run, which, scopes.state_dim)?;
    let header = PolicyHeader {
        task: scopes.task.def().policy_task(),
        kind,
        n_agents: n,
        n_actions: actions,
        obs_dim,
        input,
        hidden,
        goal_len,
        state_dim: scopes.state_dim,
        n_goals: goals.len(),
    };
    let mut weights = Vec::with_capacity(header.param_count());
    for (name, len) in param_layout(input, hidden, actions) {
        let values = get(name)?.flatten_all()?.to_vec1::<f32>()?;
        if values.len() != len {
            bail!(
                "{}: actor.{name} has {} values, expected {len}",
                path.display(),
                values.len()
            );
        }
        weights.extend(values);
    }
    let indices = if which.with_goal() {
        scopes.goal_indices()
    } else {
        Vec::new()
    };
    let flat: Vec<f32> = goals.into_iter().flatten().collect();
    let mut bytes = vec![0u8; header.file_len()];
    encode(&header, &indices, &flat, &weights, &mut bytes).context("encoding the policy")?;
    Ok((header, bytes))
}

/// The default output path: `DIR/policy-goal.isa`, `DIR/policy-explore.isa`,
/// `DIR/policy-goal-best.isa` or `DIR/policy-explore-best.isa`.
pub fn default_out(run: &Path, which: Which) -> PathBuf {
    run.join(format!("policy-{}.isa", which.name()))
}
