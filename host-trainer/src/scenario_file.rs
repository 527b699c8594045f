//! `--scenario FILE`: a skirmish scenario read from a file in isa-core's text format
//! (`isa_core::skirmish::scenario`), the way to play a map that is not built in.
//!
//! [`TaskArgs`] is the pair `--task T | --scenario FILE` (one or the other: both is clap's
//! error) that every command playing a task flattens into its arguments (`isa scope`,
//! `train`, `bench`, `render`, `replay`, `scripted`; firmware-sim's commands too), and
//! [`TaskArgsExt::spec`] the task it names. A run records the file's text and hash
//! (`scope.json`, the checkpoint), so that `--resume`, `isa eval`, `export`, `explain` and
//! `render --run` play it without the file.

use std::path::Path;

use isa_core::skirmish::Scenario;
use isa_core::task::{Task, TaskId};

use crate::error::{bail, Result};
use crate::task::{make_task, ScenarioFile, TaskSpec};

/// Reads and validates the scenario in `path`. An unreadable file is an error naming it; a
/// bad text one naming the file and the line (`maps/duel.scn: line 3: unknown unit kind
/// ...`).
pub fn read(path: &Path) -> Result<Scenario> {
    Ok(ScenarioFile::read(path)?.scenario)
}

pub use firmware_sim::cli::TaskArgs;

/// The host's reading of [`TaskArgs`]: the task as a [`TaskSpec`] (a scenario file's text
/// kept for the run's record).
pub trait TaskArgsExt {
    /// The task named (the file read and checked), or `None` when neither flag is given.
    fn spec_if_given(&self) -> Result<Option<TaskSpec>>;

    /// The task named, or `default` when neither flag is given (`None`: an error asking
    /// for one).
    fn spec(&self, default: Option<TaskId>) -> Result<TaskSpec>;

    /// The task named, built with `agents` agents (the paper's count when `None`), or the
    /// file's skirmish with the trainer's options (super sparse, a time-out worth 0), whose
    /// agents are the file's. Neither given is an error.
    fn build(&self, agents: Option<usize>) -> Result<Task>;
}

impl TaskArgsExt for TaskArgs {
    fn spec_if_given(&self) -> Result<Option<TaskSpec>> {
        Ok(match (&self.task, &self.scenario) {
            (Some(task), _) => Some((*task).into()),
            (None, Some(path)) => Some(ScenarioFile::read(path)?.into()),
            (None, None) => None,
        })
    }

    fn spec(&self, default: Option<TaskId>) -> Result<TaskSpec> {
        match (self.spec_if_given()?, default) {
            (Some(spec), _) => Ok(spec),
            (None, Some(t)) => Ok(t.into()),
            (None, None) => bail!("name the task: --task T or --scenario FILE"),
        }
    }

    fn build(&self, agents: Option<usize>) -> Result<Task> {
        make_task(self.spec(None)?, agents)
    }
}
