//! The trainer's side of the tasks: [`TaskSpec`], what a command plays (a built-in task,
//! [`TaskId`], the core's one list of them, which every crate names them by; or a skirmish
//! scenario read from a file, [`ScenarioFile`]); the presets of the built-in ones
//! ([`TaskPresets`]) and which of them a scenario file takes ([`ScenarioFile::preset`]);
//! building one ([`make_task`]); and readable names for their actions and state dimensions:
//! the three grid tasks and the skirmish scenarios (`isa_core::skirmish`, our light
//! StarCraft-style simulator, not SMAC). The command line parses `--task` with
//! [`firmware_sim::cli::task_parser`] and `--scenario` with [`crate::scenario_file`].

use std::fmt;
use std::path::Path;
use std::sync::Arc;

use crate::error::{bail, Context, Result};
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::skirmish::scenario::fnv1a64;
use isa_core::skirmish::{Scenario, ScenarioTag, Skirmish, SkirmishOptions, UnitKind};
use isa_core::task::{Task, TaskDef, TaskId};
use serde::{Deserialize, Serialize};

/// What a command plays: a built-in task, or a skirmish scenario read from a file (its text
/// kept, so that a run records it and plays it again without the file). Cheap to clone. Two
/// scenario files are equal when their names and hashes are (wherever they were read from).
#[derive(Clone, Debug)]
pub enum TaskSpec {
    /// A built-in task (`--task`).
    Builtin(TaskId),
    /// A scenario file (`--scenario FILE`).
    File(Arc<ScenarioFile>),
}

/// A skirmish scenario read from a file: its bytes, as parsed, and their [`fnv1a64`] hash.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioFile {
    /// Where it was read from, as given (for messages; a run records it beside the text).
    pub path: String,
    /// The file's text, exactly as read.
    pub text: String,
    /// The scenario it holds.
    pub scenario: Scenario,
    /// The [`fnv1a64`] hash of `text`'s bytes.
    pub hash: u64,
}

/// A scenario file as a run records it (`scope.json`'s `config.scenario`, the checkpoint's
/// `scenario`): its name, where it was read from, the hash of its bytes (16 hex digits) and
/// its text.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRecord {
    /// The scenario's `name`.
    pub name: String,
    /// The path it was read from when the run started.
    pub file: String,
    /// [`fnv1a64`] of the text's bytes, 16 lower-case hex digits.
    pub fnv1a64: String,
    /// The file's text.
    pub text: String,
}

impl ScenarioFile {
    /// Reads and validates the scenario file at `path`: an unreadable file is an error naming
    /// it; a bad one names the file and the line (`maps/duel.scn: line 3: unknown unit kind
    /// ...`), capacity limits included (`line 5: more than 16 units on the ally side`).
    pub fn read(path: &Path) -> Result<ScenarioFile> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        ScenarioFile::from_text(&path.display().to_string(), text)
    }

    /// The scenario file `text`, read from `path` (named in its errors).
    pub fn from_text(path: &str, text: String) -> Result<ScenarioFile> {
        let scenario = Scenario::parse(&text).with_context(|| path.to_string())?;
        Ok(ScenarioFile {
            path: path.to_string(),
            hash: fnv1a64(text.as_bytes()),
            text,
            scenario,
        })
    }

    /// The tag a policy file records of it: name and hash.
    pub fn tag(&self) -> ScenarioTag {
        ScenarioTag::of(&self.scenario, self.text.as_bytes())
    }

    /// The built-in map whose training presets a run of this file takes (`--config` keys
    /// over them as for any task): `2s_vs_1sc`'s when a unit of either side is not a marine;
    /// else `3m`'s for at most 4 agents and `8m`'s (as `8m_vs_9m` and `10m_vs_11m` take) for
    /// 5 or more. The agent count is always the file's.
    pub fn preset(&self) -> TaskId {
        let s = &self.scenario;
        let marines = s
            .allies()
            .iter()
            .chain(s.enemies())
            .all(|u| u.kind == UnitKind::Marine);
        match (marines, s.n_agents()) {
            (false, _) => TaskId::S2Vs1Sc,
            (true, ..=4) => TaskId::M3,
            (true, _) => TaskId::M8,
        }
    }

    /// What a run records of it.
    pub fn record(&self) -> ScenarioRecord {
        ScenarioRecord {
            name: self.scenario.name().to_string(),
            file: self.path.clone(),
            fnv1a64: format!("{:016x}", self.hash),
            text: self.text.clone(),
        }
    }
}

impl ScenarioRecord {
    /// The scenario file recorded, checked: its text must parse, under the recorded name,
    /// to the recorded hash (`whose` names the record in the errors: a run's `scope.json`).
    pub fn load(&self, whose: &str) -> Result<ScenarioFile> {
        let scenario = Scenario::parse(&self.text)
            .with_context(|| format!("{whose}: the recorded scenario file {}", self.file))?;
        let f = ScenarioFile {
            path: self.file.clone(),
            text: self.text.clone(),
            scenario,
            hash: fnv1a64(self.text.as_bytes()),
        };
        let hash = format!("{:016x}", f.hash);
        if hash != self.fnv1a64 || f.scenario.name() != self.name {
            bail!(
                "{whose}: the recorded scenario `{}` (fnv1a64 {}) does not match its text                  (`{}`, fnv1a64 {hash}): the record is damaged",
                self.name,
                self.fnv1a64,
                f.scenario.name()
            );
        }
        Ok(f)
    }
}

impl PartialEq for TaskSpec {
    fn eq(&self, other: &TaskSpec) -> bool {
        match (self, other) {
            (TaskSpec::Builtin(a), TaskSpec::Builtin(b)) => a == b,
            (TaskSpec::File(a), TaskSpec::File(b)) => {
                a.hash == b.hash && a.scenario.name() == b.scenario.name()
            }
            _ => false,
        }
    }
}

impl From<TaskId> for TaskSpec {
    fn from(t: TaskId) -> Self {
        TaskSpec::Builtin(t)
    }
}

impl From<&TaskSpec> for TaskSpec {
    fn from(t: &TaskSpec) -> Self {
        t.clone()
    }
}

impl From<ScenarioFile> for TaskSpec {
    fn from(f: ScenarioFile) -> Self {
        TaskSpec::File(Arc::new(f))
    }
}

impl fmt::Display for TaskSpec {
    /// The task's name (a scenario file's `name`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl TaskSpec {
    /// The name: a built-in task's (`3m`), or the scenario file's `name`.
    pub fn name(&self) -> &str {
        match self {
            TaskSpec::Builtin(t) => t.name(),
            TaskSpec::File(f) => f.scenario.name(),
        }
    }

    /// The built-in task whose presets apply: the task itself, or the one a scenario file
    /// takes ([`ScenarioFile::preset`]).
    pub fn preset(&self) -> TaskId {
        match self {
            TaskSpec::Builtin(t) => *t,
            TaskSpec::File(f) => f.preset(),
        }
    }

    /// The built-in task, if this is one.
    pub fn builtin(&self) -> Option<TaskId> {
        match self {
            TaskSpec::Builtin(t) => Some(*t),
            TaskSpec::File(_) => None,
        }
    }

    /// The scenario file, if this is one.
    pub fn file(&self) -> Option<&ScenarioFile> {
        match self {
            TaskSpec::Builtin(_) => None,
            TaskSpec::File(f) => Some(f),
        }
    }

    /// Whether this is a skirmish (a built-in scenario or a file).
    pub fn is_skirmish(&self) -> bool {
        self.scenario().is_some()
    }

    /// The skirmish scenario: a built-in one's, or the file's; `None` for a grid task.
    pub fn scenario(&self) -> Option<Scenario> {
        match self {
            TaskSpec::Builtin(t) => scenario_of(*t),
            TaskSpec::File(f) => Some(f.scenario),
        }
    }

    /// The agents as the paper runs the task (a skirmish's are its scenario's).
    pub fn default_agents(&self) -> usize {
        match self {
            TaskSpec::Builtin(t) => t.default_agents(),
            TaskSpec::File(f) => f.scenario.n_agents(),
        }
    }

    /// The influence-scope preset (a scenario file's is its preset map's).
    pub fn scope_preset(&self) -> ScopePreset {
        self.preset().scope_preset()
    }

    /// The task as the executor takes it (a scenario file parsed, with its tag).
    pub fn def(&self) -> TaskDef {
        match self {
            TaskSpec::Builtin(t) => TaskDef::Builtin(*t),
            TaskSpec::File(f) => TaskDef::Scenario(f.scenario, f.tag()),
        }
    }

    /// What a run records of a scenario file (`None` for a built-in task).
    pub fn record(&self) -> Option<ScenarioRecord> {
        self.file().map(ScenarioFile::record)
    }

    /// The task a run recorded: the scenario file of `record` when it has one (checked, see
    /// [`ScenarioRecord::load`]), else the built-in task called `name`; `whose` names the
    /// record in the errors.
    pub fn recorded(name: &str, record: Option<&ScenarioRecord>, whose: &str) -> Result<TaskSpec> {
        match record {
            Some(r) => Ok(r.load(whose)?.into()),
            None => match TaskId::from_name(name) {
                Some(t) => Ok(t.into()),
                None => bail!(
                    "{whose}: a run of task `{name}`, which is neither a built-in task nor a                      recorded scenario file"
                ),
            },
        }
    }

    /// Refuses `given` (`--task` or `--scenario` of a command on a recorded run) unless it is
    /// this task: the same built-in task, or a scenario file of the same name and bytes.
    /// `whose` names the run.
    pub fn check_same(&self, given: &TaskSpec, whose: &str) -> Result<()> {
        if self != given {
            bail!(
                "{whose} is a run of {}, not of {}",
                self.describe(),
                given.describe()
            );
        }
        Ok(())
    }

    /// The task for a message: `3m`, or `the scenario 5m_vs_6m (fnv1a64
    /// ..., file maps/5m.scn)`.
    pub fn describe(&self) -> String {
        match self {
            TaskSpec::Builtin(t) => t.name().to_string(),
            TaskSpec::File(f) => format!(
                "the scenario {} (fnv1a64 {:016x}, file {})",
                f.scenario.name(),
                f.hash,
                f.path
            ),
        }
    }
}

impl Serialize for TaskSpec {
    /// As the fields `task` (the name) and, for a scenario file, `scenario` (its
    /// [`ScenarioRecord`]): for `#[serde(flatten)]` into a run's configuration.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let record = self.record();
        let mut m = s.serialize_map(Some(1 + record.is_some() as usize))?;
        m.serialize_entry("task", self.name())?;
        if let Some(r) = &record {
            m.serialize_entry("scenario", r)?;
        }
        m.end()
    }
}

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

/// Builds `task` (a built-in task or a scenario file) with `agents` agents (the paper's count
/// when `None`); an out-of-range count is an error naming the flag and the limit. A
/// skirmish's agents are its scenario's: another count is an error. Skirmishes are super sparse with a time-out worth 0 (SMAC's rule).
pub fn make_task(task: impl Into<TaskSpec>, agents: Option<usize>) -> Result<Task> {
    let task = match task.into() {
        TaskSpec::Builtin(t) => t,
        TaskSpec::File(f) => {
            let s = &f.scenario;
            if let Some(n) = agents.filter(|&n| n != s.n_agents()) {
                bail!(
                    "--agents {n}: the scenario {} has {} agents",
                    s.name(),
                    s.n_agents()
                );
            }
            return Ok(Skirmish::new(s, SkirmishOptions::default()).into());
        }
    };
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
pub fn action_name(task: impl Into<TaskSpec>, a: usize) -> String {
    let task = task.into();
    action_label(&task, task.scenario().as_ref(), a)
}

/// [`action_name`] of actions `0..n` (a skirmish's scenario parsed once).
pub fn action_names(task: impl Into<TaskSpec>, n: usize) -> Vec<String> {
    let task = task.into();
    let scenario = task.scenario();
    (0..n)
        .map(|a| action_label(&task, scenario.as_ref(), a))
        .collect()
}

/// A short name for state dimension `k` of `task` with `n` agents: on the grid `x3`, `y3`
/// for agent 3's position, `Lx2`/`Ly2` for landmark or lock 2, `shots` for the shot counter;
/// in a skirmish `a0.health`, `a0.last.attack2`, `e1.health`, ...
pub fn dim_name(task: impl Into<TaskSpec>, n: usize, k: usize) -> String {
    let task = task.into();
    dim_label(&task, task.scenario().as_ref(), n, k)
}

/// [`dim_name`] of dimensions `0..dims` (a skirmish's scenario parsed once).
pub fn dim_names(task: impl Into<TaskSpec>, n: usize, dims: usize) -> Vec<String> {
    let task = task.into();
    let scenario = task.scenario();
    (0..dims)
        .map(|k| dim_label(&task, scenario.as_ref(), n, k))
        .collect()
}

/// The built-in scenario of a skirmish task; `None` for a grid task (or a scenario that does
/// not parse, which the core's tests rule out).
fn scenario_of(task: TaskId) -> Option<Scenario> {
    task.scenario().and_then(|s| s.ok())
}

fn action_label(task: &TaskSpec, scenario: Option<&Scenario>, a: usize) -> String {
    if scenario.is_none() && task.builtin().is_some_and(|t| t.grid_kind().is_some()) {
        const NAMES: [&str; 6] = ["stay", "y-1", "y+1", "x-1", "x+1", "shoot"];
        return NAMES.get(a).copied().unwrap_or("?").to_string();
    }
    scenario
        .and_then(|s| s.action_label(a))
        .map_or_else(|| "?".to_string(), |l| l.to_string())
}

fn dim_label(task: &TaskSpec, scenario: Option<&Scenario>, n: usize, k: usize) -> String {
    let Some(kind) = task.builtin().and_then(TaskId::grid_kind) else {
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
