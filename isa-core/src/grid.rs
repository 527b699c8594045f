//! The paper's three sparse-reward grid tasks: Navigation, Unlock and Shooting.
//!
//! Each task is a small, fully deterministic grid world (fixed start, fixed targets, no
//! randomness) with the dynamics of the authors' reference code, reproduced step for step
//! (`shared/spec/grid-tasks.md`):
//! - **Navigation**: `n` agents start at (0, 0) on a 20 x 20 grid and must occupy the
//!   landmarks [`LANDMARKS`]`[0..n]`, any agent any landmark, first come first served.
//! - **Unlock**: the same grid and start; agent `i` must reach and open its own lock
//!   [`LANDMARKS`]`[i]`.
//! - **Shooting**: `n` agents start at (1, 1) on a 10 x 10 grid, must occupy the positions
//!   [`POSITIONS`]`[0..n]`, and the team must fire more than 50 shots (a shot needs y > 5).
//!
//! Within a step the agents act one after another in index order, each seeing the effect of
//! the ones before it; an unavailable action is replaced by 0 (stay); an agent that has
//! reached its target is frozen (it may only stay, or shoot). Observations and states are the
//! raw integer coordinates and shot counts as `f32`. An episode ends on success or after
//! [`EPISODE_LIMIT`] steps.
//!
//! [`GridTask`] implements [`MultiAgentEnv`]. It lives in a fixed ~0.5 KiB struct sized for
//! [`GridTask::MAX_AGENTS`] agents; a step costs a few compares and one table look-up per
//! agent, with no allocation and no panic on any input.
//!
//! ```
//! use isa_core::env::MultiAgentEnv;
//! use isa_core::grid::{GridTask, GridTaskKind, LANDMARKS};
//!
//! let mut env = GridTask::new(GridTaskKind::Navigation, 1).unwrap();
//! assert_eq!(LANDMARKS[0], (12, 5));
//! // Walk agent 0 from (0, 0) to its landmark: 12 times x+1 (action 4), 5 times y+1 (2).
//! let mut total = 0.0;
//! for a in [4u8; 12].into_iter().chain([2u8; 5]) {
//!     total += env.step(&[a]).unwrap().reward;
//! }
//! assert!(env.is_success() && env.is_done());
//! assert_eq!((total, env.steps()), (1.0, 17));
//! let mut obs = [0.0f32; 4];
//! env.write_obs(0, &mut obs).unwrap();
//! assert_eq!(obs, [12.0, 5.0, 12.0, 5.0]);
//! ```

use core::fmt;

use crate::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use crate::error::check_len;
use crate::LenMismatch;

/// The landmark table of Navigation and the lock table of Unlock, `(x, y)` in order: a task
/// with `n` agents uses the first `n` entries, and lock `i` belongs to agent `i`.
///
/// Every entry lies on the 20 x 20 grid, none is the start cell (0, 0), and no cell repeats
/// (all three checked at compile time), so a cell is the landmark of at most one index and
/// an agent's move can occupy at most one landmark.
pub const LANDMARKS: [(u8, u8); 50] = [
    (12, 5),
    (12, 14),
    (13, 5),
    (6, 1),
    (11, 13),
    (12, 8),
    (2, 6),
    (11, 6),
    (2, 8),
    (10, 13),
    (9, 11),
    (3, 4),
    (3, 3),
    (5, 3),
    (10, 2),
    (9, 4),
    (1, 4),
    (5, 8),
    (4, 1),
    (7, 1),
    (14, 2),
    (6, 3),
    (2, 12),
    (7, 11),
    (13, 8),
    (3, 8),
    (1, 14),
    (14, 3),
    (3, 2),
    (4, 10),
    (6, 7),
    (8, 10),
    (9, 5),
    (13, 3),
    (10, 4),
    (4, 13),
    (6, 4),
    (8, 13),
    (5, 14),
    (5, 1),
    (9, 13),
    (2, 5),
    (1, 9),
    (12, 11),
    (8, 12),
    (8, 7),
    (4, 11),
    (4, 4),
    (5, 5),
    (14, 4),
];

/// The positions of Shooting, `(x, y)` in order: a task with `n` agents uses the first `n`,
/// any agent may take any of them. All have y = 7, so an agent frozen on one can shoot.
pub const POSITIONS: [(u8, u8); 5] = [(5, 7), (3, 7), (7, 7), (1, 7), (9, 7)];

/// The step limit of every grid task: the episode ends when the step counter reaches it.
pub const EPISODE_LIMIT: usize = 60;

/// Shots Shooting needs for success: more than 50 in total.
pub const SUCCESS_SHOTS: u32 = 51;

/// The lowest y from which an agent may shoot (action 5 needs y > 5).
pub const SHOOT_MIN_Y: u8 = 6;

/// Row stride of the cell-to-target table: the side of the largest grid.
const STRIDE: usize = 20;
/// Change of x per action (indexed by action & 7; 255 is -1 in wrapping arithmetic).
const DX: [u8; 8] = [0, 0, 0, 255, 1, 0, 0, 0];
/// Change of y per action (indexed by action & 7).
const DY: [u8; 8] = [0, 255, 1, 0, 0, 0, 0, 0];
/// Entry of the cell-to-target table for a cell that is no target.
const NO_TARGET: u8 = u8::MAX;

/// Whether every entry of `t` lies in `0..side` on both axes, differs from `start`, and no
/// cell repeats.
const fn table_is_valid(t: &[(u8, u8)], side: u8, start: (u8, u8)) -> bool {
    let mut i = 0;
    while i < t.len() {
        if t[i].0 >= side || t[i].1 >= side || (t[i].0 == start.0 && t[i].1 == start.1) {
            return false;
        }
        let mut j = i + 1;
        while j < t.len() {
            if t[i].0 == t[j].0 && t[i].1 == t[j].1 {
                return false;
            }
            j += 1;
        }
        i += 1;
    }
    true
}

const _: () = assert!(table_is_valid(&LANDMARKS, 20, (0, 0)));
const _: () = assert!(table_is_valid(&POSITIONS, 10, (1, 1)));
const _: () = assert!(
    GridTask::MAX_AGENTS <= 64,
    "agent and target sets are u64 bitmasks"
);

/// Which of the three grid tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum GridTaskKind {
    /// Occupy every landmark (20 x 20 grid, 5 actions).
    Navigation,
    /// Each agent opens its own lock (20 x 20 grid, 5 actions).
    Unlock,
    /// Occupy every position and fire more than 50 shots (10 x 10 grid, 6 actions).
    Shooting,
}

impl GridTaskKind {
    /// The three tasks, in the order of the paper's table.
    pub const ALL: [GridTaskKind; 3] = [
        GridTaskKind::Navigation,
        GridTaskKind::Unlock,
        GridTaskKind::Shooting,
    ];

    /// The lower-case name: `"navigation"`, `"unlock"` or `"shooting"`.
    pub const fn name(self) -> &'static str {
        match self {
            GridTaskKind::Navigation => "navigation",
            GridTaskKind::Unlock => "unlock",
            GridTaskKind::Shooting => "shooting",
        }
    }

    /// The task called `s` (as [`name`](Self::name) spells it, ASCII case ignored).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
    }

    /// The largest number of agents: the length of the target table (50, 50, 5).
    pub const fn max_agents(self) -> usize {
        self.targets().len()
    }

    /// The number of agents of the paper's runs (7, 7, 3).
    pub const fn default_agents(self) -> usize {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => 7,
            GridTaskKind::Shooting => 3,
        }
    }

    /// The number of actions of each agent (5, 5, 6): 0 = stay, 1 = y-1, 2 = y+1, 3 = x-1,
    /// 4 = x+1, and for Shooting 5 = shoot.
    pub const fn n_actions(self) -> usize {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => 5,
            GridTaskKind::Shooting => 6,
        }
    }

    /// The side of the square grid (20, 20, 10): coordinates are `0..side`.
    pub const fn grid_size(self) -> u8 {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => 20,
            GridTaskKind::Shooting => 10,
        }
    }

    /// The cell every agent starts in: (0, 0), (0, 0), (1, 1).
    pub const fn start(self) -> (u8, u8) {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => (0, 0),
            GridTaskKind::Shooting => (1, 1),
        }
    }

    /// The full target table: [`LANDMARKS`] or [`POSITIONS`].
    pub const fn targets(self) -> &'static [(u8, u8)] {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => &LANDMARKS,
            GridTaskKind::Shooting => &POSITIONS,
        }
    }

    /// The observation length with `n` agents: 2(n+1), 4, 3.
    pub const fn obs_dim(self, n: usize) -> usize {
        match self {
            GridTaskKind::Navigation => 2 * (n + 1),
            GridTaskKind::Unlock => 4,
            GridTaskKind::Shooting => 3,
        }
    }

    /// The state length with `n` agents: 4n, 4n, 2n+1.
    pub const fn state_dim(self, n: usize) -> usize {
        match self {
            GridTaskKind::Navigation | GridTaskKind::Unlock => 4 * n,
            GridTaskKind::Shooting => 2 * n + 1,
        }
    }
}

impl fmt::Display for GridTaskKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// When Shooting pays its team reward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ShootingReward {
    /// +1 on the step that reaches success, else 0: the paper's text.
    #[default]
    OnSuccess,
    /// Always 0: the reference code, where the success reward is commented out.
    Never,
}

/// Options of a grid task. The default reproduces the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GridOptions {
    /// When Shooting pays its reward (ignored by the other tasks).
    pub shooting_reward: ShootingReward,
}

/// Why a grid task could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum GridError {
    /// The task was asked for 0 agents.
    NoAgents,
    /// The task was asked for more agents than its target table has entries.
    TooManyAgents {
        /// The task.
        kind: GridTaskKind,
        /// The number of agents asked for.
        n: usize,
        /// The task's maximum, [`GridTaskKind::max_agents`].
        max: usize,
    },
}

impl fmt::Display for GridError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GridError::NoAgents => f.write_str("a grid task needs at least one agent"),
            GridError::TooManyAgents { kind, n, max } => {
                write!(f, "the {kind} task takes at most {max} agents, got {n}")
            }
        }
    }
}

impl core::error::Error for GridError {}

/// One of the grid tasks with a fixed number of agents, and its current episode.
///
/// Built by [`GridTask::new`] or [`GridTask::with_options`] (the only fallible calls), it
/// starts in the initial state; afterwards no method panics or allocates. The struct has a
/// fixed size (about 0.5 KiB) whatever the number of agents, and can be built in a `const`.
///
/// Two tasks compare equal when they are the same task, with the same options, in the same
/// state.
///
/// Layouts (raw integers as `f32`):
/// - observation of agent `i`: Navigation `[x_i, y_i, x_0*, y_0*, .., x_{n-1}*, y_{n-1}*]`
///   (its position, then every landmark); Unlock `[x_i, y_i, x, y of lock i]`; Shooting
///   `[x_i, y_i, shots]`;
/// - state: Navigation and Unlock `[x_0, y_0, .., x_{n-1}, y_{n-1}]` then the `n` targets'
///   `(x, y)` (dims `2n..4n` never change); Shooting `[x_0, y_0, .., x_{n-1}, y_{n-1}, shots]`.
#[derive(Clone, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GridTask {
    kind: GridTaskKind,
    options: GridOptions,
    n: usize,
    /// Largest coordinate, `grid_size - 1`.
    max_coord: u8,
    x: [u8; GridTask::MAX_AGENTS],
    y: [u8; GridTask::MAX_AGENTS],
    /// Bit `i`: agent `i` is frozen.
    frozen: u64,
    /// Bit `k`: target `k` is occupied (Navigation, Shooting) or unlocked (Unlock).
    taken: u64,
    /// The value of `taken` once every target is taken.
    all_taken: u64,
    shots: u32,
    steps: u32,
    done: bool,
    success: bool,
    /// Cell `y * STRIDE + x` to the index of the target there, or `NO_TARGET`.
    target_at: [u8; STRIDE * STRIDE],
}

impl GridTask {
    /// The largest number of agents of any grid task (the length of [`LANDMARKS`]).
    pub const MAX_AGENTS: usize = 50;

    /// Task `kind` with `n_agents` agents and the default options, in its initial state.
    ///
    /// Fails if `n_agents` is 0 or above [`GridTaskKind::max_agents`]. Constant time (one
    /// pass over a 400-cell table), no allocation.
    pub const fn new(kind: GridTaskKind, n_agents: usize) -> Result<Self, GridError> {
        Self::with_options(
            kind,
            n_agents,
            GridOptions {
                shooting_reward: ShootingReward::OnSuccess,
            },
        )
    }

    /// Task `kind` with `n_agents` agents and `options`, in its initial state.
    ///
    /// Fails if `n_agents` is 0 or above [`GridTaskKind::max_agents`].
    pub const fn with_options(
        kind: GridTaskKind,
        n_agents: usize,
        options: GridOptions,
    ) -> Result<Self, GridError> {
        if n_agents == 0 {
            return Err(GridError::NoAgents);
        }
        let max = kind.max_agents();
        if n_agents > max {
            return Err(GridError::TooManyAgents {
                kind,
                n: n_agents,
                max,
            });
        }
        let targets = kind.targets();
        let mut target_at = [NO_TARGET; STRIDE * STRIDE];
        let mut k = 0;
        while k < n_agents {
            let (x, y) = targets[k];
            target_at[y as usize * STRIDE + x as usize] = k as u8;
            k += 1;
        }
        let (sx, sy) = kind.start();
        Ok(GridTask {
            kind,
            options,
            n: n_agents,
            max_coord: kind.grid_size() - 1,
            x: [sx; GridTask::MAX_AGENTS],
            y: [sy; GridTask::MAX_AGENTS],
            frozen: 0,
            taken: 0,
            // n_agents <= 50, so the shift is in range.
            all_taken: (1u64 << n_agents) - 1,
            shots: 0,
            steps: 0,
            done: false,
            success: false,
            target_at,
        })
    }

    /// Which task this is.
    pub const fn kind(&self) -> GridTaskKind {
        self.kind
    }

    /// The options the task was built with.
    pub const fn options(&self) -> GridOptions {
        self.options
    }

    /// The targets of this task: the first `n` landmarks, locks or positions.
    pub const fn targets(&self) -> &'static [(u8, u8)] {
        let t = self.kind.targets();
        match t.split_at_checked(self.n) {
            Some((first, _)) => first,
            None => t, // unreachable: n <= the table length
        }
    }

    /// Agent `agent`'s cell `(x, y)`, or `None` for an unknown agent.
    pub fn position(&self, agent: usize) -> Option<(u8, u8)> {
        if agent < self.n {
            Some((self.x[agent], self.y[agent]))
        } else {
            None
        }
    }

    /// Whether agent `agent` is frozen (has reached its target); `false` for an unknown agent.
    pub const fn is_frozen(&self, agent: usize) -> bool {
        agent < self.n && (self.frozen >> agent) & 1 == 1
    }

    /// Whether target `k` is occupied (Navigation, Shooting) or unlocked (Unlock); `false`
    /// for an unknown target.
    pub const fn is_taken(&self, k: usize) -> bool {
        k < self.n && (self.taken >> k) & 1 == 1
    }

    /// The number of targets taken so far in this episode.
    pub const fn taken_count(&self) -> u32 {
        self.taken.count_ones()
    }

    /// Shots fired so far in this episode (always 0 outside Shooting).
    pub const fn shots(&self) -> u32 {
        self.shots
    }

    /// The action bits of agent `i` (`i < n`): stay always, a move if it stays on the grid
    /// and the agent is not frozen, shoot (Shooting only) iff y > 5.
    #[inline(always)]
    fn mask_bits(&self, i: usize) -> u32 {
        let (x, y) = (self.x[i], self.y[i]);
        let moves = ((y > 0) as u32) << 1
            | ((y < self.max_coord) as u32) << 2
            | ((x > 0) as u32) << 3
            | ((x < self.max_coord) as u32) << 4;
        let movable = ((self.frozen >> i) & 1 == 0) as u32;
        let shoot = (matches!(self.kind, GridTaskKind::Shooting) & (y >= SHOOT_MIN_Y)) as u32;
        1 | (moves * movable) | (shoot << 5)
    }
}

impl fmt::Debug for GridTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        struct Cells<'a>(&'a [u8], &'a [u8]);
        impl fmt::Debug for Cells<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.debug_list()
                    .entries(self.0.iter().zip(self.1.iter()))
                    .finish()
            }
        }
        let n = self.n;
        f.debug_struct("GridTask")
            .field("kind", &self.kind)
            .field("options", &self.options)
            .field("n_agents", &n)
            .field("steps", &self.steps)
            .field("done", &self.done)
            .field("success", &self.success)
            .field("positions", &Cells(&self.x[..n], &self.y[..n]))
            .field("frozen", &format_args!("{:#x}", self.frozen))
            .field("taken", &format_args!("{:#x}", self.taken))
            .field("shots", &self.shots)
            .finish_non_exhaustive()
    }
}

impl MultiAgentEnv for GridTask {
    fn n_agents(&self) -> usize {
        self.n
    }

    fn n_actions(&self) -> usize {
        self.kind.n_actions()
    }

    fn obs_dim(&self) -> usize {
        self.kind.obs_dim(self.n)
    }

    fn state_dim(&self) -> usize {
        self.kind.state_dim(self.n)
    }

    fn episode_limit(&self) -> usize {
        EPISODE_LIMIT
    }

    /// Restores the initial state (all agents on the start cell, no target taken, no shot,
    /// step 0). The task is deterministic: `seed` is ignored. *O*(n).
    #[inline]
    fn reset(&mut self, _seed: u64) {
        let (sx, sy) = self.kind.start();
        let n = self.n;
        self.x[..n].fill(sx);
        self.y[..n].fill(sy);
        self.frozen = 0;
        self.taken = 0;
        self.shots = 0;
        self.steps = 0;
        self.done = false;
        self.success = false;
    }

    /// Applies one joint action, the agents acting in index order (see the module docs).
    ///
    /// Every action is validated before any is applied, so on error the state is unchanged.
    /// The checks, in this order: [`StepError::EpisodeOver`] once the episode has ended,
    /// [`StepError::WrongActionCount`] unless `actions.len() == n_agents`, and
    /// [`StepError::ActionOutOfRange`] for the first action `>= n_actions`. An action that
    /// exists but is unavailable (a move into a wall, a frozen agent's move, a shot from
    /// y <= 5) is not an error: it becomes 0, stay.
    ///
    /// *O*(n): per agent a few compares and one table look-up, no data-dependent branch on
    /// the action.
    #[inline]
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError> {
        if self.done {
            return Err(StepError::EpisodeOver);
        }
        check_len("action slice", self.n, actions.len()).map_err(StepError::WrongActionCount)?;
        let n_actions = self.kind.n_actions();
        if let Some((agent, &action)) = actions
            .iter()
            .enumerate()
            .find(|(_, &a)| a as usize >= n_actions)
        {
            return Err(StepError::ActionOutOfRange {
                agent,
                action,
                n_actions,
            });
        }

        let unlock = matches!(self.kind, GridTaskKind::Unlock);
        let mut newly_taken = 0u32;
        for (i, &a) in actions.iter().enumerate() {
            // An unavailable action becomes "stay"; availability is from the current cell.
            // Branch-free: random actions would defeat a branch predictor. The mask keeps
            // every move on the grid.
            let a = (a as u32 * ((self.mask_bits(i) >> a) & 1)) as usize & 7;
            self.x[i] = self.x[i].wrapping_add(DX[a]);
            self.y[i] = self.y[i].wrapping_add(DY[a]);
            self.shots += (a == 5) as u32;
            let cell = self.y[i] as usize * STRIDE + self.x[i] as usize;
            let k = self.target_at.get(cell).copied().unwrap_or(NO_TARGET);
            if k != NO_TARGET {
                let bit = 1u64 << k;
                // Unlock: only the agent's own lock; the others: any free target.
                if self.taken & bit == 0 && (!unlock || k as usize == i) {
                    self.taken |= bit;
                    self.frozen |= 1u64 << i;
                    newly_taken += 1;
                }
            }
        }

        self.steps += 1;
        let success = self.taken == self.all_taken
            && (self.kind != GridTaskKind::Shooting || self.shots >= SUCCESS_SHOTS);
        self.success = success;
        self.done = success || self.steps as usize >= EPISODE_LIMIT;
        let reward = match self.kind {
            GridTaskKind::Navigation | GridTaskKind::Unlock => newly_taken as f32,
            GridTaskKind::Shooting => match self.options.shooting_reward {
                ShootingReward::OnSuccess if success => 1.0,
                _ => 0.0,
            },
        };
        Ok(StepOutcome {
            reward,
            done: self.done,
            success,
            terminal: success,
        })
    }

    /// Constant time. Empty for an agent `>= n_agents`.
    #[inline]
    fn avail_actions(&self, agent: usize) -> ActionMask {
        if agent < self.n {
            ActionMask(self.mask_bits(agent))
        } else {
            ActionMask(0)
        }
    }

    /// Writes agent `agent`'s observation (layout in [`GridTask`]'s docs).
    ///
    /// An agent `>= n_agents` is reported as a [`LenMismatch`] with `what = "agent index"`,
    /// `expected` the number of agents and `got` the index; a buffer of the wrong length as
    /// one with `what = "observation buffer"`. *O*(obs_dim).
    fn write_obs(&self, agent: usize, out: &mut [f32]) -> Result<(), LenMismatch> {
        if agent >= self.n {
            return Err(LenMismatch {
                what: "agent index",
                expected: self.n,
                got: agent,
            });
        }
        check_len("observation buffer", self.obs_dim(), out.len())?;
        out[0] = self.x[agent] as f32;
        out[1] = self.y[agent] as f32;
        match self.kind {
            GridTaskKind::Navigation => {
                for (o, &(x, y)) in out[2..].chunks_exact_mut(2).zip(self.targets()) {
                    o[0] = x as f32;
                    o[1] = y as f32;
                }
            }
            GridTaskKind::Unlock => {
                let (x, y) = LANDMARKS[agent];
                out[2] = x as f32;
                out[3] = y as f32;
            }
            GridTaskKind::Shooting => out[2] = self.shots as f32,
        }
        Ok(())
    }

    /// Writes the global state (layout in [`GridTask`]'s docs). *O*(state_dim).
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch> {
        check_len("state buffer", self.state_dim(), out.len())?;
        let n = self.n;
        let (agents, rest) = out.split_at_mut(2 * n);
        for ((o, &x), &y) in agents
            .chunks_exact_mut(2)
            .zip(&self.x[..n])
            .zip(&self.y[..n])
        {
            o[0] = x as f32;
            o[1] = y as f32;
        }
        match self.kind {
            GridTaskKind::Navigation | GridTaskKind::Unlock => {
                for (o, &(x, y)) in rest.chunks_exact_mut(2).zip(self.targets()) {
                    o[0] = x as f32;
                    o[1] = y as f32;
                }
            }
            GridTaskKind::Shooting => rest[0] = self.shots as f32,
        }
        Ok(())
    }

    fn steps(&self) -> usize {
        self.steps as usize
    }

    fn is_done(&self) -> bool {
        self.done
    }

    fn is_success(&self) -> bool {
        self.success
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_table_holds_exactly_the_first_n_targets() {
        for kind in GridTaskKind::ALL {
            for n in 1..=kind.max_agents() {
                let env = GridTask::new(kind, n).unwrap();
                let mut marked = 0;
                for (cell, &k) in env.target_at.iter().enumerate() {
                    if k != NO_TARGET {
                        marked += 1;
                        let t = kind.targets()[k as usize];
                        assert!((k as usize) < n);
                        assert_eq!(cell, t.1 as usize * STRIDE + t.0 as usize);
                    }
                }
                assert_eq!(marked, n);
                assert_eq!(env.all_taken.count_ones() as usize, n);
            }
        }
    }

    #[test]
    fn tables_are_valid() {
        assert!(table_is_valid(&LANDMARKS, 20, (0, 0)));
        assert!(table_is_valid(&POSITIONS, 10, (1, 1)));
        assert!(!table_is_valid(&[(1, 2), (3, 4), (1, 2)], 20, (0, 0)));
        assert!(!table_is_valid(&[(1, 20)], 20, (0, 0)));
        assert!(!table_is_valid(&[(0, 0)], 20, (0, 0)));
    }

    #[test]
    fn mask_bits_of_start_cells() {
        let nav = GridTask::new(GridTaskKind::Navigation, 7).unwrap();
        assert_eq!(nav.mask_bits(0), 0b10101);
        let sh = GridTask::new(GridTaskKind::Shooting, 3).unwrap();
        assert_eq!(sh.mask_bits(2), 0b11111);
    }

    #[test]
    fn size_is_about_half_a_kib() {
        let size = core::mem::size_of::<GridTask>();
        assert!((500..600).contains(&size), "{size}");
    }

    #[test]
    fn const_construction() {
        const ENV: Result<GridTask, GridError> = GridTask::new(GridTaskKind::Unlock, 7);
        assert!(ENV.is_ok());
        const BAD: Result<GridTask, GridError> = GridTask::new(GridTaskKind::Shooting, 6);
        assert!(BAD.is_err());
    }
}
