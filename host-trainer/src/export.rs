//! `isa export`: a trained run's policy as an `.isa` file ([`isa_core::policy`]), for the
//! decentralised executor and the firmware.
//!
//! The file takes the actor of `goal.safetensors` (or `explore.safetensors`), the scopes of
//! `scope.json` (each agent's goal slots: D^c then D^(i-c), ascending, padded) and the goal
//! buffer of `goals.json`.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use candle_core::Device;
use isa_core::env::MultiAgentEnv;
use isa_core::policy::{encode, param_layout, PolicyHeader, PolicyKind, PAD};
use serde_json::Value;

use crate::task::{make_task, TaskName};
use crate::train::{EXPLORE_POLICY, GOAL_POLICY};

/// Which of a run's two policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Which {
    /// The goal-conditioned policy (phase C).
    Goal,
    /// The exploration policy (phase B).
    Explore,
}

/// What a run's `scope.json` says of the scopes.
#[derive(Debug, Clone)]
pub struct RunScopes {
    /// The task.
    pub task: TaskName,
    /// State length.
    pub state_dim: usize,
    /// D^c, ascending.
    pub d_c: Vec<usize>,
    /// D^(i-c) of each agent, ascending.
    pub d_special: Vec<Vec<usize>>,
}

impl RunScopes {
    /// Reads `scope.json` of the run directory `run`.
    pub fn read(run: &Path) -> Result<Self> {
        let path = run.join("scope.json");
        let text =
            fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let dims = |v: &Value, what: &str| -> Result<Vec<usize>> {
            let list = v
                .as_array()
                .ok_or_else(|| anyhow!("{}: {what} is not a list", path.display()))?;
            let mut out = Vec::with_capacity(list.len());
            for d in list {
                let d = d
                    .as_u64()
                    .ok_or_else(|| anyhow!("{}: {what} holds a non-index", path.display()))?;
                out.push(d as usize);
            }
            out.sort_unstable();
            Ok(out)
        };
        let task = match v["config"]["task"].as_str() {
            Some("navigation") => TaskName::Navigation,
            Some("shooting") => TaskName::Shooting,
            Some("unlock") => TaskName::Unlock,
            other => bail!("{}: unknown task {other:?}", path.display()),
        };
        let state_dim = v["state_dims"]
            .as_u64()
            .ok_or_else(|| anyhow!("{}: no state_dims", path.display()))?
            as usize;
        let d_c = dims(&v["d_c"], "d_c")?;
        let d_special = v["d_special"]
            .as_array()
            .ok_or_else(|| anyhow!("{}: no d_special", path.display()))?
            .iter()
            .map(|a| dims(a, "d_special"))
            .collect::<Result<Vec<_>>>()?;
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

/// The policy file of run `run`'s `which` policy, and its header.
pub fn export(run: &Path, which: Which) -> Result<(PolicyHeader, Vec<u8>)> {
    let scopes = RunScopes::read(run)?;
    let n = scopes.d_special.len();
    let env = make_task(scopes.task, Some(n))?;
    let (kind, file, goal_len) = match which {
        Which::Goal => (PolicyKind::GoalConditioned, GOAL_POLICY, scopes.goal_len()),
        Which::Explore => (PolicyKind::Exploration, EXPLORE_POLICY, 0),
    };
    let path = run.join(file);
    if !path.exists() {
        bail!(
            "{} does not exist: {}",
            path.display(),
            match which {
                Which::Goal => "the run never reached phase C (or has not finished)",
                Which::Explore => "the run has not written its exploration policy yet",
            }
        );
    }
    let tensors = candle_core::safetensors::load(&path, &Device::Cpu)
        .with_context(|| format!("reading {}", path.display()))?;
    let get = |name: &str| {
        tensors
            .get(&format!("actor.{name}"))
            .ok_or_else(|| anyhow!("{}: no tensor actor.{name}", path.display()))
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
    let goals: Vec<Vec<f32>> = match which {
        Which::Explore => Vec::new(),
        Which::Goal => {
            let gp = run.join("goals.json");
            let text =
                fs::read_to_string(&gp).with_context(|| format!("reading {}", gp.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", gp.display()))?
        }
    };
    if which == Which::Goal && goals.is_empty() {
        bail!(
            "{}: the goal buffer is empty, and a goal-conditioned policy needs goals to draw",
            run.join("goals.json").display()
        );
    }
    if let Some(bad) = goals.iter().find(|g| g.len() != scopes.state_dim) {
        bail!(
            "goals.json holds a state of {} values, the task's have {}",
            bad.len(),
            scopes.state_dim
        );
    }
    let header = PolicyHeader {
        task: scopes.task.kind(),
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
    let indices = match which {
        Which::Goal => scopes.goal_indices(),
        Which::Explore => Vec::new(),
    };
    let flat: Vec<f32> = goals.into_iter().flatten().collect();
    let mut bytes = vec![0u8; header.file_len()];
    encode(&header, &indices, &flat, &weights, &mut bytes)
        .map_err(|e| anyhow!("encoding the policy: {e}"))?;
    Ok((header, bytes))
}

/// The default output path: `DIR/policy-goal.isa` or `DIR/policy-explore.isa`.
pub fn default_out(run: &Path, which: Which) -> PathBuf {
    run.join(match which {
        Which::Goal => "policy-goal.isa",
        Which::Explore => "policy-explore.isa",
    })
}
