//! The tasks a user can name on the command line, their presets, and readable names for
//! their actions and state dimensions: the three grid tasks and the five skirmish scenarios
//! of the paper (`isa_core::skirmish`, our light StarCraft-style simulator, not SMAC).

use crate::error::{bail, err, Context, Result};
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};
use serde::{Deserialize, Serialize};

/// A built-in task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskName {
    /// Navigation: n agents on a 20x20 grid occupy n landmarks.
    Navigation,
    /// Shooting: 3 agents take positions and fire more than 50 shots.
    Shooting,
    /// Unlock: each of n agents opens its own lock.
    Unlock,
    /// Skirmish 3m: 3 marines against 3.
    #[value(name = "3m")]
    #[serde(rename = "3m")]
    M3,
    /// Skirmish 2s_vs_1sc: 2 stalkers against a spine crawler.
    #[value(name = "2s_vs_1sc")]
    #[serde(rename = "2s_vs_1sc")]
    S2Vs1Sc,
    /// Skirmish 8m: 8 marines against 8.
    #[value(name = "8m")]
    #[serde(rename = "8m")]
    M8,
    /// Skirmish 8m_vs_9m: 8 marines against 9.
    #[value(name = "8m_vs_9m")]
    #[serde(rename = "8m_vs_9m")]
    M8Vs9M,
    /// Skirmish 10m_vs_11m: 10 marines against 11.
    #[value(name = "10m_vs_11m")]
    #[serde(rename = "10m_vs_11m")]
    M10Vs11M,
}

/// What a task name stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskKind {
    /// A grid task.
    Grid(GridTaskKind),
    /// A built-in skirmish scenario, by name.
    Skirmish(&'static str),
}

impl TaskName {
    /// Every task, grid tasks first.
    pub const ALL: [TaskName; 8] = [
        TaskName::Navigation,
        TaskName::Shooting,
        TaskName::Unlock,
        TaskName::M3,
        TaskName::S2Vs1Sc,
        TaskName::M8,
        TaskName::M8Vs9M,
        TaskName::M10Vs11M,
    ];

    /// The task this name stands for.
    pub fn kind(self) -> TaskKind {
        match self {
            TaskName::Navigation => TaskKind::Grid(GridTaskKind::Navigation),
            TaskName::Shooting => TaskKind::Grid(GridTaskKind::Shooting),
            TaskName::Unlock => TaskKind::Grid(GridTaskKind::Unlock),
            TaskName::M3 => TaskKind::Skirmish("3m"),
            TaskName::S2Vs1Sc => TaskKind::Skirmish("2s_vs_1sc"),
            TaskName::M8 => TaskKind::Skirmish("8m"),
            TaskName::M8Vs9M => TaskKind::Skirmish("8m_vs_9m"),
            TaskName::M10Vs11M => TaskKind::Skirmish("10m_vs_11m"),
        }
    }

    /// The core's identifier of the task (what a policy file records).
    pub fn id(self) -> TaskId {
        match self {
            TaskName::Navigation => TaskId::Navigation,
            TaskName::Shooting => TaskId::Shooting,
            TaskName::Unlock => TaskId::Unlock,
            TaskName::M3 => TaskId::M3,
            TaskName::S2Vs1Sc => TaskId::S2Vs1Sc,
            TaskName::M8 => TaskId::M8,
            TaskName::M8Vs9M => TaskId::M8Vs9M,
            TaskName::M10Vs11M => TaskId::M10Vs11M,
        }
    }

    /// The grid task, if this is one.
    pub fn grid_kind(self) -> Option<GridTaskKind> {
        match self.kind() {
            TaskKind::Grid(k) => Some(k),
            TaskKind::Skirmish(_) => None,
        }
    }

    /// Whether this is a skirmish scenario (the combat presets).
    pub fn is_skirmish(self) -> bool {
        matches!(self.kind(), TaskKind::Skirmish(_))
    }

    /// The name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self.kind() {
            TaskKind::Grid(k) => k.name(),
            TaskKind::Skirmish(name) => name,
        }
    }

    /// The task of the command-line name `name`, if there is one.
    pub fn from_name(name: &str) -> Option<TaskName> {
        TaskName::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The agents of the task as the paper runs it (fixed by the scenario for a skirmish).
    pub fn default_agents(self) -> usize {
        match self.kind() {
            TaskKind::Grid(k) => k.default_agents(),
            TaskKind::Skirmish(name) => builtin(name).map_or(0, |s| s.n_agents()),
        }
    }

    /// The influence-scope preset of `hyperparameters.md` for this task.
    pub fn scope_preset(self) -> ScopePreset {
        let (transitions, windows, w_bin) = match self {
            TaskName::Navigation | TaskName::Shooting | TaskName::Unlock => (2_000, 1, 0.05),
            TaskName::M3 => (2_000, 1, 0.01),
            TaskName::S2Vs1Sc => (2_000, 2, 0.05),
            TaskName::M8 | TaskName::M8Vs9M | TaskName::M10Vs11M => (10_000, 1, 0.01),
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

fn builtin(name: &str) -> Option<Scenario> {
    Scenario::builtin(name)
}

/// Builds `task` with `agents` agents (the paper's count when `None`); an out-of-range count
/// is an error naming the flag and the limit. A skirmish's agents are its scenario's: another
/// count is an error. Skirmishes are super sparse with a time-out worth 0 (SMAC's rule).
pub fn make_task(task: TaskName, agents: Option<usize>) -> Result<Task> {
    match task.kind() {
        TaskKind::Grid(kind) => {
            let n = agents.unwrap_or(kind.default_agents());
            Ok(GridTask::new(kind, n)
                .with_context(|| format!("--agents {n}"))?
                .into())
        }
        TaskKind::Skirmish(name) => {
            let scenario = builtin(name)
                .ok_or_else(|| err!("the built-in scenario `{name}` does not parse"))?;
            if let Some(n) = agents.filter(|&n| n != scenario.n_agents()) {
                bail!(
                    "--agents {n}: the scenario {name} has {} agents",
                    scenario.n_agents()
                );
            }
            Ok(Skirmish::new(&scenario, SkirmishOptions::default()).into())
        }
    }
}

/// A short name for action `a` of `task`: `stay`, `y-1`, ..., `shoot` on the grid;
/// `noop`, `stop`, `north`, ..., `attack2` in a skirmish.
pub fn action_name(task: TaskName, a: usize) -> String {
    action_label(task, scenario_of(task).as_ref(), a)
}

/// [`action_name`] of actions `0..n` (a skirmish's scenario parsed once).
pub fn action_names(task: TaskName, n: usize) -> Vec<String> {
    let scenario = scenario_of(task);
    (0..n)
        .map(|a| action_label(task, scenario.as_ref(), a))
        .collect()
}

/// A short name for state dimension `k` of `task` with `n` agents: on the grid `x3`, `y3`
/// for agent 3's position, `Lx2`/`Ly2` for landmark or lock 2, `shots` for the shot counter;
/// in a skirmish `a0.health`, `a0.last.attack2`, `e1.health`, ...
pub fn dim_name(task: TaskName, n: usize, k: usize) -> String {
    dim_label(task, scenario_of(task).as_ref(), n, k)
}

/// [`dim_name`] of dimensions `0..dims` (a skirmish's scenario parsed once).
pub fn dim_names(task: TaskName, n: usize, dims: usize) -> Vec<String> {
    let scenario = scenario_of(task);
    (0..dims)
        .map(|k| dim_label(task, scenario.as_ref(), n, k))
        .collect()
}

/// The built-in scenario of a skirmish task; `None` for a grid task.
fn scenario_of(task: TaskName) -> Option<Scenario> {
    match task.kind() {
        TaskKind::Grid(_) => None,
        TaskKind::Skirmish(name) => builtin(name),
    }
}

fn action_label(task: TaskName, scenario: Option<&Scenario>, a: usize) -> String {
    match task.kind() {
        TaskKind::Grid(_) => {
            const NAMES: [&str; 6] = ["stay", "y-1", "y+1", "x-1", "x+1", "shoot"];
            NAMES.get(a).copied().unwrap_or("?").to_string()
        }
        TaskKind::Skirmish(_) => scenario
            .and_then(|s| s.action_label(a))
            .map_or_else(|| "?".to_string(), |l| l.to_string()),
    }
}

fn dim_label(task: TaskName, scenario: Option<&Scenario>, n: usize, k: usize) -> String {
    let kind = match task.kind() {
        TaskKind::Grid(kind) => kind,
        TaskKind::Skirmish(_) => {
            return scenario
                .and_then(|s| s.state_dim_label(k))
                .map_or_else(|| format!("d{k}"), |l| l.to_string());
        }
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
        for t in TaskName::ALL {
            assert_eq!(TaskName::from_name(t.name()), Some(t));
            assert_eq!(t.id().name(), t.name());
            let env = make_task(t, None).unwrap();
            assert_eq!(env.n_agents(), t.default_agents());
        }
        let env = make_task(TaskName::M3, None).unwrap();
        assert_eq!(env.state_dim(), 48);
        assert_eq!(dim_name(TaskName::M3, 3, 39), "e0.health");
        assert_eq!(action_name(TaskName::M3, 6), "attack0");
        assert_eq!(action_name(TaskName::Shooting, 5), "shoot");
        assert_eq!(dim_name(TaskName::Shooting, 3, 6), "shots");
        assert_eq!(dim_names(TaskName::M3, 3, 48)[39], "e0.health");
        assert_eq!(action_names(TaskName::Shooting, 6)[5], "shoot");
        let err = make_task(TaskName::M8, Some(3)).unwrap_err().to_string();
        assert!(err.contains("8m has 8 agents"), "{err}");
    }
}
