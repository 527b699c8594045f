//! `--scenario FILE`: a skirmish scenario read from a file in isa-core's text format
//! (`isa_core::skirmish::scenario`), the way to play a map that is not built in.
//!
//! Only `isa scripted` takes it so far; [`TaskArgs`] is the pair `--task T | --scenario
//! FILE` for any command to flatten into its arguments, and [`TaskArgs::build`] the task it
//! names.

use std::path::{Path, PathBuf};

use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};

use crate::error::{bail, Context, Result};
use crate::task::make_task;
use firmware_sim::cli::task_parser;

/// Reads and validates the scenario in `path`. An unreadable file is an error naming it; a
/// bad text one naming the file and the line (`maps/duel.scn: line 3: unknown unit kind
/// ...`).
pub fn read(path: &Path) -> Result<Scenario> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Scenario::parse(&text).with_context(|| path.display().to_string())
}

/// Which task a command plays: a built-in one (`--task`) or a skirmish scenario file
/// (`--scenario`), one of the two.
#[derive(clap::Args, Debug, Clone, Default, PartialEq)]
pub struct TaskArgs {
    /// The task: a grid task or a built-in skirmish scenario.
    #[arg(long, value_parser = task_parser(), conflicts_with = "scenario")]
    pub task: Option<TaskId>,
    /// A skirmish scenario file (isa-core's text format, as `isa-core/scenarios/*.scn`)
    /// instead of a built-in task.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
}

impl TaskArgs {
    /// The task named: a built-in one with `agents` agents (the paper's count when `None`),
    /// or the file's skirmish with the trainer's options (super sparse, a time-out worth 0),
    /// whose agents are the file's. Neither given is an error.
    pub fn build(&self, agents: Option<usize>) -> Result<Task> {
        match (&self.task, &self.scenario) {
            (Some(task), _) => make_task(*task, agents),
            (None, Some(path)) => {
                let s = read(path)?;
                if let Some(n) = agents.filter(|&n| n != s.n_agents()) {
                    bail!(
                        "--agents {n}: the scenario {} has {} agents",
                        s.name(),
                        s.n_agents()
                    );
                }
                Ok(Task::Skirmish(Skirmish::new(
                    &s,
                    SkirmishOptions::default(),
                )))
            }
            (None, None) => bail!("name the task: --task T or --scenario FILE"),
        }
    }
}
