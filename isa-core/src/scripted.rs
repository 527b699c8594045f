//! Scripted team policies: fixed rules that play a task from each agent's own observation,
//! the yardstick of how hard a task is before any learning (SMACv2 was made because such
//! open-loop rules win SMAC maps).
//!
//! Each agent decides alone, from its own observation and its available actions (and a
//! little memory of its own on the grid), so the same [`ScriptedAgent`] runs inside the
//! trainer's `isa scripted` and as a decentralised node of `firmware-sim`. What an agent must
//! know of its task beyond its observation is a [`Layout`]: the observation's shape, the
//! grid task's target table, and for a skirmish the direction of the enemy side.
//!
//! ```
//! use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
//! use isa_core::task::{Task, TaskId};
//!
//! let mut env: Task = TaskId::M3.build(3).unwrap();
//! let layout = Layout::of_task(&env);
//! let mut team = [0, 1, 2].map(|i| ScriptedAgent::new(ScriptedPolicy::AttackNearest, layout, i).unwrap());
//! let out = play_episode(&mut env, &mut team, 7).unwrap();
//! assert!(out.steps >= 1 && out.steps <= 60);
//! assert_eq!(out.timed_out, !out.won && out.allies_alive != Some(0));
//! ```
//!
//! # The policies
//!
//! On every task:
//! - **random**: an available action drawn uniformly, from the agent's own PCG32 stream
//!   ([`ScriptedAgent::reset`] seeds it with the episode's seed on stream
//!   [`AGENT_STREAM`]` + agent`).
//!
//! On a skirmish (actions: 0 no-op, 1 stop, 2..5 north, south, east, west, 6 + j attack enemy
//! j). A dead agent's only action is the no-op, and every policy returns it.
//! - **stand**: stop, always (with `auto_acquire = on` the engine makes a stopped unit fire
//!   at enemies in its reach; with the default `off` a standing team never fires).
//! - **attack-nearest**: attack the nearest enemy it may attack (attack available: alive and
//!   within the shoot range 6; nearest by the observed distance, the lowest index on ties);
//!   with none, walk toward the nearest visible enemy; with none visible, advance toward the
//!   enemy side ([`Layout::Skirmish`]'s `advance`).
//! - **focus-fire**: attack the weakest enemy it may attack (lowest health + shield
//!   fraction as observed, then nearest, then lowest index), so agents that see the same
//!   enemies fire at the same one; otherwise as attack-nearest.
//!
//! A walk goes along the axis of the larger offset (x on a tie) if that move is available,
//! else along the other axis if it has an offset and its move is available, else stop.
//! This is JaxMARL SMAX's heuristic in spirit (attack the closest enemy in range, else chase
//! a visible one, else head for the other side), but deterministic: SMAX chases a random
//! visible enemy and keeps its last target while in range.
//!
//! On a grid task (actions: 0 stay, 1 y-1, 2 y+1, 3 x-1, 4 x+1, 5 shoot):
//! - **greedy**: walk to the nearest free target (Manhattan distance, the lowest index on
//!   ties), one step along the axis of the larger offset (x on a tie); once frozen on a
//!   target, stay (navigation, unlock) or shoot (shooting, every step). What *free* means
//!   from one agent's own view (`shared/spec/grid-tasks.md`):
//!   - navigation: a landmark (all n are in the observation) not known to be taken. An agent
//!     learns that a landmark is taken when it stands on it and is still not frozen (the task
//!     freezes an agent the moment it occupies a free landmark, so standing there unfrozen
//!     means another agent holds it). It remembers that for the rest of the episode; it
//!     cannot see landmarks taken elsewhere.
//!   - unlock: only the agent's own lock counts (other locks do nothing for it), and it is
//!     free until the agent unlocks it, when it freezes.
//!   - shooting: a position of the task's table P (the first n; the observation holds only
//!     the agent's cell and the shot count, so the rule knows the table as the task's
//!     constant), not known to be taken, learnt as on navigation.
//!
//! Since every agent starts on the same cell and walks the same way, a greedy team moves as
//! a convoy: the lowest index takes the first target, the rest learn it is taken one step
//! later and walk on to the next.
//!
//! # Cost
//!
//! A decision reads the observation once: *O*(obs_dim), no allocation; an agent is a few
//! dozen bytes. [`play_episode`] holds one observation and one joint action on its stack
//! ([`MAX_OBS`] values, [`MAX_TEAM`] agents).

use core::fmt;

use crate::env::{ActionMask, MultiAgentEnv, StepError};
use crate::grid::{GridTaskKind, LANDMARKS, POSITIONS};
use crate::rng::Rng;
use crate::skirmish::{Direction, Scenario, MAX_ALLIES, N_BASE_ACTIONS};
use crate::task::Task;
use crate::LenMismatch;

/// The stream of agent 0's random generator; agent `i` uses `AGENT_STREAM + i`.
pub const AGENT_STREAM: u64 = 0x5c21_7000;
/// The longest observation [`play_episode`] holds (navigation with 50 agents has 102; a
/// skirmish of 16 against 16 with shields 192).
pub const MAX_OBS: usize = 256;
/// The most agents [`play_episode`] plays (a grid task's 50).
pub const MAX_TEAM: usize = crate::grid::GridTask::MAX_AGENTS;

const _: () = assert!(
    LANDMARKS.len() <= 64,
    "a grid agent's memory is a u64 bitmask"
);
const _: () = assert!(MAX_TEAM >= MAX_ALLIES);

/// A built-in scripted team policy (the module docs give each rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ScriptedPolicy {
    /// Uniformly random available actions (every task).
    Random,
    /// Stop, always (skirmish).
    Stand,
    /// Attack the nearest attackable enemy, else chase or advance (skirmish).
    AttackNearest,
    /// Attack the weakest attackable enemy, else chase or advance (skirmish).
    FocusFire,
    /// Walk to the nearest free target (grid tasks).
    Greedy,
}

impl ScriptedPolicy {
    /// Every policy, in declaration order.
    pub const ALL: [ScriptedPolicy; 5] = [
        ScriptedPolicy::Random,
        ScriptedPolicy::Stand,
        ScriptedPolicy::AttackNearest,
        ScriptedPolicy::FocusFire,
        ScriptedPolicy::Greedy,
    ];

    /// The name the command lines use: `random`, `stand`, `attack-nearest`, `focus-fire`,
    /// `greedy`.
    pub const fn name(self) -> &'static str {
        match self {
            ScriptedPolicy::Random => "random",
            ScriptedPolicy::Stand => "stand",
            ScriptedPolicy::AttackNearest => "attack-nearest",
            ScriptedPolicy::FocusFire => "focus-fire",
            ScriptedPolicy::Greedy => "greedy",
        }
    }

    /// The policy called `name` (exactly as [`name`](Self::name) spells it).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Whether the policy plays a skirmish.
    pub const fn plays_skirmish(self) -> bool {
        !matches!(self, ScriptedPolicy::Greedy)
    }

    /// Whether the policy plays a grid task.
    pub const fn plays_grid(self) -> bool {
        matches!(self, ScriptedPolicy::Random | ScriptedPolicy::Greedy)
    }
}

impl fmt::Display for ScriptedPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a scripted agent knows of its task beyond its observation: fixed for the task, so a
/// node is configured with it once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Layout {
    /// A grid task of `n_agents` agents (targets: the first `n_agents` of its table).
    Grid {
        /// The task.
        kind: GridTaskKind,
        /// Its agents.
        n_agents: u8,
    },
    /// A skirmish's observation layout.
    Skirmish {
        /// Allies (agents).
        n_allies: u8,
        /// Enemies.
        n_enemies: u8,
        /// Whether ally blocks have a shield slot.
        ally_shields: bool,
        /// Whether enemy blocks have a shield slot.
        enemy_shields: bool,
        /// Where to walk with no enemy in sight: from the allies' spawn centroid toward the
        /// enemies', along the axis of the larger offset (x on a tie).
        advance: Direction,
    },
}

impl Layout {
    /// The layout of a grid task with `n_agents` agents.
    pub const fn of_grid(kind: GridTaskKind, n_agents: usize) -> Layout {
        Layout::Grid {
            kind,
            n_agents: n_agents as u8,
        }
    }

    /// The layout of a skirmish scenario. *O*(units).
    pub fn of_scenario(s: &Scenario) -> Layout {
        let centroid = |spawns: &[crate::skirmish::Spawn]| {
            let k = spawns.len().max(1) as f32;
            let x: f32 = spawns.iter().map(|u| u.x).sum();
            let y: f32 = spawns.iter().map(|u| u.y).sum();
            (x / k, y / k)
        };
        let (a, e) = (centroid(s.allies()), centroid(s.enemies()));
        let (dx, dy) = (e.0 - a.0, e.1 - a.1);
        let advance = if dx.abs() >= dy.abs() {
            if dx >= 0.0 {
                Direction::East
            } else {
                Direction::West
            }
        } else if dy > 0.0 {
            Direction::North
        } else {
            Direction::South
        };
        Layout::Skirmish {
            n_allies: s.n_agents() as u8,
            n_enemies: s.n_enemies() as u8,
            ally_shields: s.ally_has_shields(),
            enemy_shields: s.enemy_has_shields(),
            advance,
        }
    }

    /// The layout of `task`.
    pub fn of_task(task: &Task) -> Layout {
        match task {
            Task::Grid(g) => Layout::of_grid(g.kind(), g.n_agents()),
            Task::Skirmish(s) => Layout::of_scenario(s.scenario()),
        }
    }

    /// The number of agents.
    pub const fn n_agents(&self) -> usize {
        match *self {
            Layout::Grid { n_agents, .. } => n_agents as usize,
            Layout::Skirmish { n_allies, .. } => n_allies as usize,
        }
    }

    /// The length of one agent's observation.
    pub const fn obs_dim(&self) -> usize {
        match *self {
            Layout::Grid { kind, n_agents } => kind.obs_dim(n_agents as usize),
            Layout::Skirmish {
                n_allies,
                n_enemies,
                ally_shields,
                enemy_shields,
                ..
            } => {
                let (sa, se) = (ally_shields as usize, enemy_shields as usize);
                4 + n_enemies as usize * (5 + se) + (n_allies as usize - 1) * (5 + sa) + 1 + sa
            }
        }
    }
}

/// Why a scripted agent could not be made, or an episode played.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ScriptedError {
    /// The policy does not play this kind of task (`greedy` on a skirmish, `stand`,
    /// `attack-nearest` or `focus-fire` on a grid task).
    WrongTask {
        /// The policy.
        policy: ScriptedPolicy,
        /// Whether the task is a skirmish.
        skirmish: bool,
    },
    /// An agent index the task does not have.
    Agent {
        /// The index.
        agent: usize,
        /// The task's agents.
        n_agents: usize,
    },
    /// A slice of the wrong length (an observation, or the team for [`play_episode`]).
    Len(LenMismatch),
    /// The task refused a step.
    Step(StepError),
    /// The task is larger than [`play_episode`]'s fixed buffers ([`MAX_OBS`], [`MAX_TEAM`]).
    TooLarge {
        /// What: `"observation"` or `"team"`.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The buffer's.
        max: usize,
    },
}

impl fmt::Display for ScriptedError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScriptedError::WrongTask { policy, skirmish } => {
                let (kind, plays) = if *skirmish {
                    ("a skirmish", "random, stand, attack-nearest, focus-fire")
                } else {
                    ("a grid task", "random, greedy")
                };
                write!(
                    f,
                    "the scripted policy `{policy}` does not play {kind} (those that do: {plays})"
                )
            }
            ScriptedError::Agent { agent, n_agents } => {
                write!(f, "agent {agent} of a task with {n_agents} agents")
            }
            ScriptedError::Len(e) => write!(f, "{e}"),
            ScriptedError::Step(e) => write!(f, "{e}"),
            ScriptedError::TooLarge { what, got, max } => {
                write!(
                    f,
                    "a {what} of {got} is more than the {max} the player holds"
                )
            }
        }
    }
}

impl core::error::Error for ScriptedError {}

impl From<LenMismatch> for ScriptedError {
    fn from(e: LenMismatch) -> Self {
        ScriptedError::Len(e)
    }
}

impl From<StepError> for ScriptedError {
    fn from(e: StepError) -> Self {
        ScriptedError::Step(e)
    }
}

/// One agent playing a [`ScriptedPolicy`]: the rule, its task's [`Layout`], its index, its
/// random stream and (on the grid) the targets it has learnt are taken.
///
/// Made by [`new`](Self::new), which checks the policy plays the task; after that
/// [`act`](Self::act) fails only on an observation of the wrong length. 32 bytes.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ScriptedAgent {
    policy: ScriptedPolicy,
    layout: Layout,
    agent: u8,
    rng: Rng,
    /// Bit k: target k is known to be taken (grid tasks).
    taken: u64,
}

// Skirmish actions.
const NO_OP: u8 = 0;
const STOP: u8 = 1;
// Grid actions.
const STAY: u8 = 0;
const SHOOT: u8 = 5;
/// The grid's move actions, as a mask: 1 y-1, 2 y+1, 3 x-1, 4 x+1.
const GRID_MOVES: u32 = 0b11110;

impl ScriptedAgent {
    /// Agent `agent` of a task of layout `layout`, playing `policy`; seeded as for an episode
    /// of seed 0 ([`reset`](Self::reset)).
    pub fn new(
        policy: ScriptedPolicy,
        layout: Layout,
        agent: usize,
    ) -> Result<ScriptedAgent, ScriptedError> {
        let skirmish = matches!(layout, Layout::Skirmish { .. });
        let plays = if skirmish {
            policy.plays_skirmish()
        } else {
            policy.plays_grid()
        };
        if !plays {
            return Err(ScriptedError::WrongTask { policy, skirmish });
        }
        let n_agents = layout.n_agents();
        if agent >= n_agents {
            return Err(ScriptedError::Agent { agent, n_agents });
        }
        let mut a = ScriptedAgent {
            policy,
            layout,
            agent: agent as u8,
            rng: Rng::new(0),
            taken: 0,
        };
        a.reset(0);
        Ok(a)
    }

    /// The policy.
    pub const fn policy(&self) -> ScriptedPolicy {
        self.policy
    }

    /// The agent's index.
    pub const fn agent(&self) -> usize {
        self.agent as usize
    }

    /// Starts an episode of seed `seed`: the random stream restarts as
    /// `Rng::with_stream(seed, AGENT_STREAM + agent)` and the memory of taken targets is
    /// cleared. Constant time.
    pub fn reset(&mut self, seed: u64) {
        self.rng = Rng::with_stream(seed, AGENT_STREAM + self.agent as u64);
        self.taken = 0;
    }

    /// The agent's action for observation `obs` (length [`Layout::obs_dim`]) with the
    /// actions `avail` available. Always an available action when any is (0 when none is).
    /// *O*(obs_dim).
    pub fn act(&mut self, obs: &[f32], avail: ActionMask) -> Result<u8, LenMismatch> {
        crate::error::check_len("observation", self.layout.obs_dim(), obs.len())?;
        let a = match (self.policy, self.layout) {
            (ScriptedPolicy::Random, _) => avail.sample(&mut self.rng),
            (_, Layout::Grid { kind, n_agents }) => {
                self.greedy(kind, n_agents as usize, obs, avail)
            }
            (policy, Layout::Skirmish { .. }) => self.fight(policy, obs, avail),
        };
        Ok(if avail.contains(a) {
            a
        } else {
            avail.first().unwrap_or(0)
        })
    }

    /// A skirmish rule (stand, attack-nearest, focus-fire).
    fn fight(&self, policy: ScriptedPolicy, obs: &[f32], avail: ActionMask) -> u8 {
        let Layout::Skirmish {
            n_enemies,
            enemy_shields,
            advance,
            ..
        } = self.layout
        else {
            return NO_OP;
        };
        if !avail.contains(STOP) {
            return NO_OP; // dead
        }
        if policy == ScriptedPolicy::Stand {
            return STOP;
        }
        let ef = 5 + enemy_shields as usize;
        let enemy = |j: usize| &obs[4 + j * ef..4 + (j + 1) * ef];
        // The enemy to attack: nearest, or (focus fire) weakest, then nearest.
        let mut best: Option<(f32, f32, usize)> = None;
        for j in 0..n_enemies as usize {
            if !avail.contains((N_BASE_ACTIONS + j) as u8) {
                continue;
            }
            let e = enemy(j);
            let health = if policy == ScriptedPolicy::FocusFire {
                e[4] + if enemy_shields { e[5] } else { 0.0 }
            } else {
                0.0
            };
            let key = (health, e[1], j);
            if best.is_none_or(|b| (key.0, key.1) < (b.0, b.1)) {
                best = Some(key);
            }
        }
        if let Some((_, _, j)) = best {
            return (N_BASE_ACTIONS + j) as u8;
        }
        // None in range: chase the nearest visible enemy (health shown only when visible).
        let mut chase: Option<(f32, usize)> = None;
        for j in 0..n_enemies as usize {
            let e = enemy(j);
            if e[4] > 0.0 && chase.is_none_or(|c| e[1] < c.0) {
                chase = Some((e[1], j));
            }
        }
        match chase {
            Some((_, j)) => walk(enemy(j)[2], enemy(j)[3], avail),
            None => {
                let a = move_action(advance);
                if avail.contains(a) {
                    a
                } else {
                    STOP
                }
            }
        }
    }

    /// The greedy grid rule.
    fn greedy(&mut self, kind: GridTaskKind, n: usize, obs: &[f32], avail: ActionMask) -> u8 {
        let (x, y) = (obs[0] as i32, obs[1] as i32);
        let frozen = avail.0 & GRID_MOVES == 0;
        if frozen {
            return if kind == GridTaskKind::Shooting && avail.contains(SHOOT) {
                SHOOT
            } else {
                STAY
            };
        }
        // Target k's cell: from the observation (navigation, unlock) or the task's table.
        let target = |k: usize| -> (i32, i32) {
            match kind {
                GridTaskKind::Navigation => (obs[2 + 2 * k] as i32, obs[3 + 2 * k] as i32),
                GridTaskKind::Unlock => (obs[2] as i32, obs[3] as i32),
                GridTaskKind::Shooting => (POSITIONS[k].0 as i32, POSITIONS[k].1 as i32),
            }
        };
        let n_targets = if kind == GridTaskKind::Unlock { 1 } else { n };
        // Standing on a target unfrozen: another agent holds it.
        if kind != GridTaskKind::Unlock {
            for k in 0..n_targets {
                if target(k) == (x, y) {
                    self.taken |= 1 << k;
                }
            }
        }
        let mut best: Option<(i32, usize)> = None;
        for k in (0..n_targets).filter(|&k| self.taken & (1 << k) == 0) {
            let (tx, ty) = target(k);
            let d = (tx - x).abs() + (ty - y).abs();
            if best.is_none_or(|b| d < b.0) {
                best = Some((d, k));
            }
        }
        let Some((_, k)) = best else {
            return STAY;
        };
        let (dx, dy) = (target(k).0 - x, target(k).1 - y);
        let step = if dx.abs() >= dy.abs() {
            if dx > 0 {
                4
            } else {
                3
            }
        } else if dy > 0 {
            2
        } else {
            1
        };
        // Standing on a free target would have frozen the agent; kept for safety. A step
        // toward a target never leaves the grid (targets lie on it).
        if (dx, dy) == (0, 0) {
            STAY
        } else {
            step
        }
    }
}

/// The skirmish move action of direction `d`.
const fn move_action(d: Direction) -> u8 {
    match d {
        Direction::North => 2,
        Direction::South => 3,
        Direction::East => 4,
        Direction::West => 5,
    }
}

/// A skirmish move toward offset `(dx, dy)` (any scale): along the larger axis (x on a
/// tie) if available, else the other axis if it has an offset and is available, else stop.
fn walk(dx: f32, dy: f32, avail: ActionMask) -> u8 {
    let along_x = if dx >= 0.0 { 4 } else { 5 };
    let along_y = if dy >= 0.0 { 2 } else { 3 };
    let (first, second, second_offset) = if dx.abs() >= dy.abs() {
        (along_x, along_y, dy)
    } else {
        (along_y, along_x, dx)
    };
    if avail.contains(first) {
        first
    } else if second_offset != 0.0 && avail.contains(second) {
        second
    } else {
        STOP
    }
}

/// How one scripted episode ended.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EpisodeOutcome {
    /// Whether the episode ended in success (a skirmish won).
    pub won: bool,
    /// Steps played.
    pub steps: usize,
    /// Whether it ended at the step limit rather than on a terminal state.
    pub timed_out: bool,
    /// Living allies at the end (a skirmish; `None` on a grid task).
    pub allies_alive: Option<usize>,
    /// The team's return.
    pub team_return: f32,
}

/// Plays one episode of seed `seed` with `team` (agent `i` is `team[i]`): the task is reset
/// with `seed`, every agent with [`ScriptedAgent::reset`]`(seed)`, and each step every agent
/// acts on its own observation. No allocation; fails on a team of the wrong size, a task
/// larger than [`MAX_OBS`] or [`MAX_TEAM`], or an agent that is not its index's.
pub fn play_episode(
    env: &mut Task,
    team: &mut [ScriptedAgent],
    seed: u64,
) -> Result<EpisodeOutcome, ScriptedError> {
    let n = env.n_agents();
    crate::error::check_len("scripted team", n, team.len())?;
    if n > MAX_TEAM {
        return Err(ScriptedError::TooLarge {
            what: "team",
            got: n,
            max: MAX_TEAM,
        });
    }
    let dim = env.obs_dim();
    if dim > MAX_OBS {
        return Err(ScriptedError::TooLarge {
            what: "observation",
            got: dim,
            max: MAX_OBS,
        });
    }
    if let Some((i, a)) = team.iter().enumerate().find(|(i, a)| a.agent() != *i) {
        return Err(ScriptedError::Agent {
            agent: a.agent(),
            n_agents: i,
        });
    }
    let mut obs = [0.0f32; MAX_OBS];
    let mut actions = [0u8; MAX_TEAM];
    env.reset(seed);
    for a in team.iter_mut() {
        a.reset(seed);
    }
    let mut team_return = 0.0;
    loop {
        for (i, a) in team.iter_mut().enumerate() {
            env.write_obs(i, &mut obs[..dim])?;
            actions[i] = a.act(&obs[..dim], env.avail_actions(i))?;
        }
        let out = env.step(&actions[..n])?;
        team_return += out.reward;
        if out.done {
            let allies_alive = match env {
                Task::Skirmish(s) => Some(s.info().allies_alive),
                Task::Grid(_) => None,
            };
            return Ok(EpisodeOutcome {
                won: out.success,
                steps: env.steps(),
                timed_out: !out.terminal,
                allies_alive,
                team_return,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for p in ScriptedPolicy::ALL {
            assert_eq!(ScriptedPolicy::from_name(p.name()), Some(p));
            assert!(p.plays_grid() || p.plays_skirmish());
        }
        assert_eq!(ScriptedPolicy::from_name("hold"), None);
    }

    #[test]
    fn an_agent_is_small() {
        assert!(core::mem::size_of::<ScriptedAgent>() <= 64);
    }
}
