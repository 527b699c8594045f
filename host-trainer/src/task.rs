//! The trainer's side of the built-in tasks ([`TaskId`], the core's one list of them, which
//! every crate names them by): their presets ([`TaskPresets`]), building one ([`make_task`]),
//! and readable names for their actions and state dimensions: the three grid tasks and the
//! five skirmish scenarios of the paper (`isa_core::skirmish`, our light StarCraft-style
//! simulator, not SMAC). The command line parses `--task` with
//! [`firmware_sim::cli::task_parser`].

use crate::error::{bail, Context, Result};
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};
use serde::Serialize;

/// What the trainer presets for a built-in task ([`TaskId`], the core's one list of them):
/// its agents as the paper runs it and its influence-scope settings.
pub trait TaskPresets {
    /// The agents of the task as the paper runs it (fixed by the scenario for a skirmish).
    fn default_agents(self) -> usize;

    /// The influence-scope preset of `hyperparameters.md` for this task.
    fn scope_preset(self) -> ScopePreset;
}

impl TaskPresets for TaskId {
    fn default_agents(self) -> usize {
        match self.grid_kind() {
            Some(k) => k.default_agents(),
            None => scenario_of(self).map_or(0, |s| s.n_agents()),
        }
    }

    fn scope_preset(self) -> ScopePreset {
        let (transitions, windows, w_bin) = match self {
            TaskId::Navigation | TaskId::Shooting | TaskId::Unlock => (2_000, 1, 0.05),
            TaskId::M3 => (2_000, 1, 0.01),
            TaskId::S2Vs1Sc => (2_000, 2, 0.05),
            TaskId::M8 | TaskId::M8Vs9M | TaskId::M10Vs11M => (10_000, 1, 0.01),
        };
        ScopePreset {
            transitions,
            episodes_per_draw: 8,
            windows,
            w_bin,
        }
    }
}

/// The influence-scope settings of a task (`hyperparameters.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ScopePreset {
    /// Transitions collected per agent.
    pub transitions: usize,
    /// Episodes sharing one draw of the other agents' actions (the reference's 8 parallel
    /// environments).
    pub episodes_per_draw: usize,
    /// Window W of state changes.
    pub windows: usize,
    /// Bin width of state changes.
    pub w_bin: f32,
}

/// Serialises a task as its name (`"3m"`, what `--task` takes), for serde's
/// `serialize_with`.
pub fn serialize_name<S: serde::Serializer>(task: &TaskId, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(task.name())
}

/// Builds `task` with `agents` agents (the paper's count when `None`); an out-of-range count
/// is an error naming the flag and the limit. A skirmish's agents are its scenario's: another
/// count is an error. Skirmishes are super sparse with a time-out worth 0 (SMAC's rule).
pub fn make_task(task: TaskId, agents: Option<usize>) -> Result<Task> {
    if let Some(kind) = task.grid_kind() {
        let n = agents.unwrap_or(kind.default_agents());
        return Ok(GridTask::new(kind, n)
            .with_context(|| format!("--agents {n}"))?
            .into());
    }
    let scenario = task
        .scenario()
        .with_context(|| format!("the task {task} has no scenario"))?
        .with_context(|| format!("the built-in scenario `{task}` does not parse"))?;
    if let Some(n) = agents.filter(|&n| n != scenario.n_agents()) {
        bail!(
            "--agents {n}: the scenario {task} has {} agents",
            scenario.n_agents()
        );
    }
    Ok(Skirmish::new(&scenario, SkirmishOptions::default()).into())
}

/// A short name for action `a` of `task`: `stay`, `y-1`, ..., `shoot` on the grid;
/// `noop`, `stop`, `north`, ..., `attack2` in a skirmish.
pub fn action_name(task: TaskId, a: usize) -> String {
    action_label(task, scenario_of(task).as_ref(), a)
}

/// [`action_name`] of actions `0..n` (a skirmish's scenario parsed once).
pub fn action_names(task: TaskId, n: usize) -> Vec<String> {
    let scenario = scenario_of(task);
    (0..n)
        .map(|a| action_label(task, scenario.as_ref(), a))
        .collect()
}

/// A short name for state dimension `k` of `task` with `n` agents: on the grid `x3`, `y3`
/// for agent 3's position, `Lx2`/`Ly2` for landmark or lock 2, `shots` for the shot counter;
/// in a skirmish `a0.health`, `a0.last.attack2`, `e1.health`, ...
pub fn dim_name(task: TaskId, n: usize, k: usize) -> String {
    dim_label(task, scenario_of(task).as_ref(), n, k)
}

/// [`dim_name`] of dimensions `0..dims` (a skirmish's scenario parsed once).
pub fn dim_names(task: TaskId, n: usize, dims: usize) -> Vec<String> {
    let scenario = scenario_of(task);
    (0..dims)
        .map(|k| dim_label(task, scenario.as_ref(), n, k))
        .collect()
}

/// The built-in scenario of a skirmish task; `None` for a grid task (or a scenario that does
/// not parse, which the core's tests rule out).
fn scenario_of(task: TaskId) -> Option<Scenario> {
    task.scenario().and_then(|s| s.ok())
}

fn action_label(task: TaskId, scenario: Option<&Scenario>, a: usize) -> String {
    if task.grid_kind().is_some() {
        const NAMES: [&str; 6] = ["stay", "y-1", "y+1", "x-1", "x+1", "shoot"];
        return NAMES.get(a).copied().unwrap_or("?").to_string();
    }
    scenario
        .and_then(|s| s.action_label(a))
        .map_or_else(|| "?".to_string(), |l| l.to_string())
}

fn dim_label(task: TaskId, scenario: Option<&Scenario>, n: usize, k: usize) -> String {
    let Some(kind) = task.grid_kind() else {
        return scenario
            .and_then(|s| s.state_dim_label(k))
            .map_or_else(|| format!("d{k}"), |l| l.to_string());
    };
    let axis = |j: usize| if j.is_multiple_of(2) { "x" } else { "y" };
    if k < 2 * n {
        return format!("{}{}", axis(k), k / 2);
    }
    match kind {
        GridTaskKind::Shooting => "shots".to_string(),
        _ => {
            let j = k - 2 * n;
            format!("L{}{}", axis(j), j / 2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use isa_core::env::MultiAgentEnv;

    #[test]
    fn names_round_trip_and_tasks_build() {
        for t in TaskId::ALL {
            assert_eq!(TaskId::from_name(t.name()), Some(t));
            let env = make_task(t, None).unwrap();
            assert_eq!(env.n_agents(), t.default_agents());
        }
        let env = make_task(TaskId::M3, None).unwrap();
        assert_eq!(env.state_dim(), 48);
        assert_eq!(dim_name(TaskId::M3, 3, 39), "e0.health");
        assert_eq!(action_name(TaskId::M3, 6), "attack0");
        assert_eq!(action_name(TaskId::Shooting, 5), "shoot");
        assert_eq!(dim_name(TaskId::Shooting, 3, 6), "shots");
        assert_eq!(dim_names(TaskId::M3, 3, 48)[39], "e0.health");
        assert_eq!(action_names(TaskId::Shooting, 6)[5], "shoot");
        let err = make_task(TaskId::M8, Some(3)).unwrap_err().to_string();
        assert!(err.contains("8m has 8 agents"), "{err}");
    }
}
