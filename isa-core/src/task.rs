//! Every built-in task behind one type: a grid task or a skirmish; and [`TaskId`], the name
//! of each built-in one (what a policy file records).
//!
//! [`Task`] implements [`MultiAgentEnv`] by delegating to the task it holds, so code that
//! runs "any task" (the trainer's parallel environments, the decentralised executor) holds one
//! concrete type without generics or boxing. No allocation; the size is the larger variant's.
//!
//! ```
//! use isa_core::env::MultiAgentEnv;
//! use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
//! use isa_core::task::{Task, TaskId};
//!
//! let scenario = Scenario::builtin("3m").unwrap();
//! let mut env = Task::Skirmish(Skirmish::new(&scenario, SkirmishOptions::default()));
//! env.reset(7);
//! assert_eq!((env.n_agents(), env.state_dim()), (3, 48));
//!
//! // The same task by its identifier (a policy file's task code 3).
//! let id = TaskId::from_name("3m").unwrap();
//! assert_eq!((id.code(), TaskId::from_code(3)), (3, Some(id)));
//! let built = id.build(3).unwrap();
//! assert_eq!((built.obs_dim(), built.n_actions()), (30, 9));
//! ```

use core::fmt;

use crate::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use crate::grid::{GridError, GridTask, GridTaskKind};
use crate::skirmish::scenario::BUILTIN;
use crate::skirmish::{Scenario, ScenarioError, ScenarioTag, Skirmish, SkirmishOptions};
use crate::LenMismatch;

/// A built-in task: one of the three grid tasks or one of the five built-in skirmish
/// scenarios ([`BUILTIN`]). Its [`code`](Self::code) is the task field of a policy file
/// ([`crate::policy`]): 0 navigation, 1 unlock, 2 shooting (the codes of format version 1),
/// then the scenarios in [`BUILTIN`]'s order, 3 `3m`, 4 `8m`, 5 `8m_vs_9m`, 6 `10m_vs_11m`,
/// 7 `2s_vs_1sc`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TaskId {
    /// The grid task Navigation.
    Navigation,
    /// The grid task Unlock.
    Unlock,
    /// The grid task Shooting.
    Shooting,
    /// The skirmish `3m`: 3 marines against 3.
    M3,
    /// The skirmish `8m`: 8 marines against 8.
    M8,
    /// The skirmish `8m_vs_9m`: 8 marines against 9.
    M8Vs9M,
    /// The skirmish `10m_vs_11m`: 10 marines against 11.
    M10Vs11M,
    /// The skirmish `2s_vs_1sc`: 2 stalkers against a spine crawler.
    S2Vs1Sc,
}

impl TaskId {
    /// Every built-in task, in code order.
    pub const ALL: [TaskId; 8] = [
        TaskId::Navigation,
        TaskId::Unlock,
        TaskId::Shooting,
        TaskId::M3,
        TaskId::M8,
        TaskId::M8Vs9M,
        TaskId::M10Vs11M,
        TaskId::S2Vs1Sc,
    ];

    /// The task's code in a policy file (see the type's docs).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The task of code `code`, `None` for an unknown one.
    pub const fn from_code(code: u8) -> Option<TaskId> {
        if (code as usize) < Self::ALL.len() {
            Some(Self::ALL[code as usize])
        } else {
            None
        }
    }

    /// The grid task, if this is one.
    pub const fn grid_kind(self) -> Option<GridTaskKind> {
        match self {
            TaskId::Navigation => Some(GridTaskKind::Navigation),
            TaskId::Unlock => Some(GridTaskKind::Unlock),
            TaskId::Shooting => Some(GridTaskKind::Shooting),
            _ => None,
        }
    }

    /// The index of the scenario in [`BUILTIN`], if this is a skirmish.
    const fn scenario_index(self) -> Option<usize> {
        match self.grid_kind() {
            Some(_) => None,
            None => Some(self as usize - GridTaskKind::ALL.len()),
        }
    }

    /// Whether this is a skirmish scenario.
    pub const fn is_skirmish(self) -> bool {
        self.scenario_index().is_some()
    }

    /// The name as the command lines spell it: `"navigation"`, ..., `"3m"`, `"2s_vs_1sc"`.
    pub const fn name(self) -> &'static str {
        match (self.grid_kind(), self.scenario_index()) {
            (Some(kind), _) => kind.name(),
            (None, Some(k)) => BUILTIN[k].0,
            (None, None) => "",
        }
    }

    /// The task called `name` (exactly as [`name`](Self::name) spells it).
    pub fn from_name(name: &str) -> Option<TaskId> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// One line on what the task is (what the command lines' help prints beside the name).
    pub const fn summary(self) -> &'static str {
        match self {
            TaskId::Navigation => "Navigation: n agents on a 20x20 grid occupy n landmarks",
            TaskId::Unlock => "Unlock: each of n agents opens its own lock",
            TaskId::Shooting => "Shooting: 3 agents take positions and fire more than 50 shots",
            TaskId::M3 => "Skirmish 3m: 3 marines against 3",
            TaskId::M8 => "Skirmish 8m: 8 marines against 8",
            TaskId::M8Vs9M => "Skirmish 8m_vs_9m: 8 marines against 9",
            TaskId::M10Vs11M => "Skirmish 10m_vs_11m: 10 marines against 11",
            TaskId::S2Vs1Sc => "Skirmish 2s_vs_1sc: 2 stalkers against a spine crawler",
        }
    }

    /// The scenario, parsed from its text in [`BUILTIN`], if this is a skirmish.
    pub fn scenario(self) -> Option<Result<Scenario, ScenarioError>> {
        self.scenario_index().map(|k| Scenario::parse(BUILTIN[k].1))
    }

    /// The task with `n_agents` agents: a grid task of that size, or the scenario's skirmish
    /// with the default options (super sparse, a time-out worth 0: the trainer's), whose
    /// agent count must be the scenario's.
    pub fn build(self, n_agents: usize) -> Result<Task, BuildError> {
        if let Some(kind) = self.grid_kind() {
            return GridTask::new(kind, n_agents)
                .map(Task::Grid)
                .map_err(BuildError::Grid);
        }
        let scenario = match self.scenario() {
            Some(Ok(s)) => s,
            Some(Err(e)) => return Err(BuildError::Scenario(e)),
            // Not reached: every task that is not a grid task is a scenario.
            None => {
                return Err(BuildError::AgentCount {
                    task: self,
                    expected: 0,
                    got: n_agents,
                })
            }
        };
        if scenario.n_agents() != n_agents {
            return Err(BuildError::AgentCount {
                task: self,
                expected: scenario.n_agents(),
                got: n_agents,
            });
        }
        Ok(Task::Skirmish(Skirmish::new(
            &scenario,
            SkirmishOptions::default(),
        )))
    }
}

impl From<GridTaskKind> for TaskId {
    fn from(kind: GridTaskKind) -> Self {
        match kind {
            GridTaskKind::Navigation => TaskId::Navigation,
            GridTaskKind::Unlock => TaskId::Unlock,
            GridTaskKind::Shooting => TaskId::Shooting,
        }
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a policy file says its policy was trained on: a built-in task, or a scenario read
/// from a file, named by its [`ScenarioTag`] (the scenario's name and the hash of the file's
/// bytes; format versions 4 and 5, see [`crate::policy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PolicyTask {
    /// A built-in task.
    Builtin(TaskId),
    /// A scenario file.
    Scenario(ScenarioTag),
}

impl PolicyTask {
    /// The name: the built-in task's, or the scenario's.
    pub fn name(&self) -> &str {
        match self {
            PolicyTask::Builtin(t) => t.name(),
            PolicyTask::Scenario(s) => s.name(),
        }
    }

    /// The built-in task, if this is one.
    pub const fn builtin(&self) -> Option<TaskId> {
        match self {
            PolicyTask::Builtin(t) => Some(*t),
            PolicyTask::Scenario(_) => None,
        }
    }

    /// The scenario file's tag, if this is one.
    pub const fn scenario(&self) -> Option<ScenarioTag> {
        match self {
            PolicyTask::Builtin(_) => None,
            PolicyTask::Scenario(s) => Some(*s),
        }
    }
}

impl From<TaskId> for PolicyTask {
    fn from(t: TaskId) -> Self {
        PolicyTask::Builtin(t)
    }
}

impl PartialEq<TaskId> for PolicyTask {
    fn eq(&self, other: &TaskId) -> bool {
        *self == PolicyTask::Builtin(*other)
    }
}

impl fmt::Display for PolicyTask {
    /// A built-in task's name (`3m`), or `scenario 5m_vs_6m (fnv1a64 5564c488c26f2e94)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyTask::Builtin(t) => write!(f, "{t}"),
            PolicyTask::Scenario(s) => write!(f, "scenario {s}"),
        }
    }
}

/// A task to play as the executor takes it: a built-in one, or a scenario read from a file
/// with the tag of the file's bytes (which a policy file of it must carry). `Copy`, about
/// 0.5 KiB.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[allow(clippy::large_enum_variant)] // held in place by design: no allocation
pub enum TaskDef {
    /// A built-in task.
    Builtin(TaskId),
    /// A scenario file: the scenario parsed, and the tag of the file.
    Scenario(Scenario, ScenarioTag),
}

impl TaskDef {
    /// The scenario file whose bytes are `text`: parsed (an error names the line) and tagged.
    pub fn from_scenario_text(text: &str) -> Result<TaskDef, ScenarioError> {
        let s = Scenario::parse(text)?;
        Ok(TaskDef::Scenario(s, ScenarioTag::of(&s, text.as_bytes())))
    }

    /// What a policy file of this task records.
    pub const fn policy_task(&self) -> PolicyTask {
        match self {
            TaskDef::Builtin(t) => PolicyTask::Builtin(*t),
            TaskDef::Scenario(_, tag) => PolicyTask::Scenario(*tag),
        }
    }

    /// The task with `n_agents` agents ([`TaskId::build`]; a scenario file's skirmish with
    /// the default options, whose agent count must be the scenario's).
    pub fn build(&self, n_agents: usize) -> Result<Task, BuildError> {
        match self {
            TaskDef::Builtin(t) => t.build(n_agents),
            TaskDef::Scenario(s, _) if s.n_agents() != n_agents => {
                Err(BuildError::ScenarioAgentCount {
                    expected: s.n_agents(),
                    got: n_agents,
                })
            }
            TaskDef::Scenario(s, _) => {
                Ok(Task::Skirmish(Skirmish::new(s, SkirmishOptions::default())))
            }
        }
    }
}

impl From<TaskId> for TaskDef {
    fn from(t: TaskId) -> Self {
        TaskDef::Builtin(t)
    }
}

impl fmt::Display for TaskDef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.policy_task())
    }
}

/// Why [`TaskId::build`] could not build a task.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BuildError {
    /// The grid task refused the agent count.
    Grid(GridError),
    /// A skirmish asked for another agent count than its scenario's.
    AgentCount {
        /// The scenario.
        task: TaskId,
        /// Its agents.
        expected: usize,
        /// The count asked for.
        got: usize,
    },
    /// The built-in scenario's text did not parse (a bug: the crate's tests parse them all).
    Scenario(ScenarioError),
    /// A scenario file's skirmish asked for another agent count than the file's.
    ScenarioAgentCount {
        /// The file's agents.
        expected: usize,
        /// The count asked for.
        got: usize,
    },
}

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::Grid(e) => write!(f, "{e}"),
            BuildError::AgentCount {
                task,
                expected,
                got,
            } => write!(f, "the scenario {task} has {expected} agents, not {got}"),
            BuildError::Scenario(e) => write!(f, "built-in scenario: {e}"),
            BuildError::ScenarioAgentCount { expected, got } => {
                write!(f, "the scenario file has {expected} agents, not {got}")
            }
        }
    }
}

impl core::error::Error for BuildError {}

/// A grid task or a skirmish.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // held in place by design: no allocation
pub enum Task {
    /// Navigation, Shooting or Unlock.
    Grid(GridTask),
    /// A combat scenario.
    Skirmish(Skirmish),
}

impl From<GridTask> for Task {
    fn from(t: GridTask) -> Self {
        Task::Grid(t)
    }
}

impl From<Skirmish> for Task {
    fn from(t: Skirmish) -> Self {
        Task::Skirmish(t)
    }
}

/// Calls `$body` with `$env` bound to the task inside `$self`.
macro_rules! delegate {
    ($self:expr, $env:ident => $body:expr) => {
        match $self {
            Task::Grid($env) => $body,
            Task::Skirmish($env) => $body,
        }
    };
}

impl MultiAgentEnv for Task {
    fn n_agents(&self) -> usize {
        delegate!(self, e => e.n_agents())
    }
    fn n_actions(&self) -> usize {
        delegate!(self, e => e.n_actions())
    }
    fn obs_dim(&self) -> usize {
        delegate!(self, e => e.obs_dim())
    }
    fn state_dim(&self) -> usize {
        delegate!(self, e => e.state_dim())
    }
    fn episode_limit(&self) -> usize {
        delegate!(self, e => e.episode_limit())
    }
    fn reset(&mut self, seed: u64) {
        delegate!(self, e => e.reset(seed))
    }
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError> {
        delegate!(self, e => e.step(actions))
    }
    fn avail_actions(&self, agent: usize) -> ActionMask {
        delegate!(self, e => e.avail_actions(agent))
    }
    fn write_obs(&self, agent: usize, out: &mut [f32]) -> Result<(), LenMismatch> {
        delegate!(self, e => e.write_obs(agent, out))
    }
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch> {
        delegate!(self, e => e.write_state(out))
    }
    fn steps(&self) -> usize {
        delegate!(self, e => e.steps())
    }
    fn is_done(&self) -> bool {
        delegate!(self, e => e.is_done())
    }
    fn is_success(&self) -> bool {
        delegate!(self, e => e.is_success())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::GridTaskKind;
    use crate::rng::Rng;
    use crate::skirmish::{Scenario, SkirmishOptions};

    /// A random episode of `a` and of `b` wrapped in a [`Task`]: the same trajectory.
    fn same_episode<E: MultiAgentEnv + Clone>(a: E, b: Task, seed: u64) {
        let (mut a, mut b) = (a, b);
        a.reset(seed);
        b.reset(seed);
        let mut rng = Rng::new(seed);
        let (mut sa, mut sb) = ([0.0f32; 256], [0.0f32; 256]);
        let n = a.n_agents();
        assert_eq!(
            (
                n,
                a.n_actions(),
                a.obs_dim(),
                a.state_dim(),
                a.episode_limit()
            ),
            (
                b.n_agents(),
                b.n_actions(),
                b.obs_dim(),
                b.state_dim(),
                b.episode_limit()
            )
        );
        let mut acts = [0u8; 16];
        while !a.is_done() {
            for (i, x) in acts.iter_mut().enumerate().take(n) {
                assert_eq!(a.avail_actions(i), b.avail_actions(i));
                *x = a.avail_actions(i).sample(&mut rng);
            }
            assert_eq!(a.step(&acts[..n]), b.step(&acts[..n]));
            a.write_state(&mut sa[..a.state_dim()]).unwrap();
            b.write_state(&mut sb[..b.state_dim()]).unwrap();
            assert_eq!(sa, sb);
            a.write_obs(n - 1, &mut sa[..a.obs_dim()]).unwrap();
            b.write_obs(n - 1, &mut sb[..b.obs_dim()]).unwrap();
            assert_eq!(sa, sb);
            assert_eq!((a.steps(), a.is_success()), (b.steps(), b.is_success()));
        }
        assert!(b.is_done());
    }

    #[test]
    fn delegates_every_method() {
        let grid = GridTask::new(GridTaskKind::Shooting, 3).unwrap();
        same_episode(grid.clone(), Task::from(grid), 3);
        let sk = Skirmish::new(
            &Scenario::builtin("2s_vs_1sc").unwrap(),
            SkirmishOptions::default(),
        );
        same_episode(sk.clone(), Task::from(sk), 4);
    }

    #[test]
    fn task_ids_round_trip_and_build() {
        for (code, id) in TaskId::ALL.into_iter().enumerate() {
            assert_eq!(id.code() as usize, code);
            assert_eq!(TaskId::from_code(code as u8), Some(id));
            assert_eq!(TaskId::from_name(id.name()), Some(id));
            let n = match id.grid_kind() {
                Some(kind) => {
                    assert_eq!(TaskId::from(kind), id);
                    kind.default_agents()
                }
                None => id.scenario().unwrap().unwrap().n_agents(),
            };
            let task = id.build(n).unwrap();
            assert_eq!(task.n_agents(), n);
            assert_eq!(matches!(task, Task::Skirmish(_)), id.is_skirmish());
        }
        assert_eq!(TaskId::from_code(8), None);
        let names: [&str; 8] = TaskId::ALL.map(TaskId::name);
        assert_eq!(
            names,
            [
                "navigation",
                "unlock",
                "shooting",
                "3m",
                "8m",
                "8m_vs_9m",
                "10m_vs_11m",
                "2s_vs_1sc"
            ]
        );
        assert_eq!(
            TaskId::M8.build(3).unwrap_err(),
            BuildError::AgentCount {
                task: TaskId::M8,
                expected: 8,
                got: 3
            }
        );
        assert!(matches!(
            TaskId::Shooting.build(9),
            Err(BuildError::Grid(GridError::TooManyAgents { .. }))
        ));
    }
}
