//! The tasks a user can name on the command line, their presets, and readable names for
//! their actions and state dimensions.

use anyhow::{anyhow, Result};
use isa_core::grid::{GridTask, GridTaskKind};
use serde::Serialize;

/// A built-in task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskName {
    /// Navigation: n agents on a 20x20 grid occupy n landmarks.
    Navigation,
    /// Shooting: 3 agents take positions and fire more than 50 shots.
    Shooting,
    /// Unlock: each of n agents opens its own lock.
    Unlock,
}

impl TaskName {
    /// The grid task this name stands for.
    pub fn kind(self) -> GridTaskKind {
        match self {
            TaskName::Navigation => GridTaskKind::Navigation,
            TaskName::Shooting => GridTaskKind::Shooting,
            TaskName::Unlock => GridTaskKind::Unlock,
        }
    }

    /// The name as the command line spells it.
    pub fn name(self) -> &'static str {
        self.kind().name()
    }

    /// The influence-scope preset of `hyperparameters.md` for this task.
    pub fn scope_preset(self) -> ScopePreset {
        ScopePreset {
            transitions: 2_000,
            episodes_per_draw: 8,
            windows: 1,
            w_bin: 0.05,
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

/// Builds `task` with `agents` agents (the paper's count when `None`); an out-of-range count
/// is an error naming the flag and the limit.
pub fn make_task(task: TaskName, agents: Option<usize>) -> Result<GridTask> {
    let kind = task.kind();
    let n = agents.unwrap_or(kind.default_agents());
    GridTask::new(kind, n).map_err(|e| anyhow!("--agents {n}: {e}"))
}

/// A short name for action `a` of a grid task.
pub fn action_name(a: usize) -> &'static str {
    const NAMES: [&str; 6] = ["stay", "y-1", "y+1", "x-1", "x+1", "shoot"];
    NAMES.get(a).copied().unwrap_or("?")
}

/// A short name for state dimension `k` of a grid task with `n` agents: `x3`, `y3` for agent
/// 3's position, `Lx2`/`Ly2` for landmark or lock 2, `shots` for the shot counter.
pub fn dim_name(kind: GridTaskKind, n: usize, k: usize) -> String {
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
