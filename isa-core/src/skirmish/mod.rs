//! Skirmish: a light StarCraft-style combat simulator for the paper's SMAC tasks.
//!
//! Our own approximation of StarCraft II micro-management in the spirit of SMAClite and
//! JaxMARL's SMAX (`shared/spec/skirmish.md`): its numbers are *not* SMAC's. Allies are the
//! agents; enemies follow a built-in AI. [`Skirmish`] implements [`MultiAgentEnv`]; a
//! [`Scenario`] (parsed from a small text format, see [`scenario`]) says which units fight
//! where. The five built-in scenarios are `3m`, `8m`, `8m_vs_9m`, `10m_vs_11m` and
//! `2s_vs_1sc` ([`scenario::BUILTIN`]).
//!
//! ```
//! use isa_core::env::MultiAgentEnv;
//! use isa_core::rng::Rng;
//! use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
//!
//! let scenario = Scenario::builtin("3m").unwrap();
//! let mut env = Skirmish::new(&scenario, SkirmishOptions::default());
//! assert_eq!((env.n_agents(), env.n_actions(), env.obs_dim(), env.state_dim()), (3, 9, 30, 48));
//! assert_eq!(scenario.state_dim_label(39).unwrap().to_string(), "e0.health");
//!
//! env.reset(7);
//! let mut rng = Rng::new(7);
//! let mut actions = [0u8; 3];
//! let mut total = 0.0;
//! while !env.is_done() {
//!     for (i, a) in actions.iter_mut().enumerate() {
//!         *a = env.avail_actions(i).sample(&mut rng);
//!     }
//!     total += env.step(&actions).unwrap().reward;
//! }
//! let info = env.info();
//! // Super-sparse: +1 on a win, -1 on a defeat, 0 on a time-out.
//! assert_eq!(total, if info.battle_won { 1.0 } else if info.allies_alive == 0 { -1.0 } else { 0.0 });
//! ```
//!
//! # Mechanics (the spec's)
//!
//! - A 32 x 32 map with continuous positions; one agent step is [`TICKS_PER_STEP`] = 8 ticks
//!   of [`TICK_SECONDS`] = 1/16 s.
//! - Units ([`UnitKind`]): marine, stalker and spine crawler with the spec's statistics
//!   ([`UnitStats`]); radius = size / 2.
//! - A hit carries damage + bonus; shields absorb first; armor is subtracted from the part
//!   that reaches hit points, never below 0. A hit on a shielded unit stops its shield
//!   regeneration for 10 s ([`SHIELD_REGEN_DELAY_TICKS`]), after which shields regenerate
//!   2 per second. The spine crawler regenerates 0.38 hp per second.
//! - A unit whose target is in range (centre distance <= range + both radii) and whose
//!   cooldown is 0 fires, and its cooldown restarts; a unit whose target is out of range
//!   walks toward it.
//! - Agent actions: 0 no-op (available only when dead, and then the only one), 1 stop, 2..5
//!   move north (+y), south (-y), east (+x), west (-x) to the step's start position +-2
//!   ([`MOVE_AMOUNT`]) along that axis, 6 + j attack enemy j (available iff enemy j is alive
//!   and its centre within [`SHOOT_RANGE`] = 6). Sight range [`SIGHT_RANGE`] = 9.
//! - Enemies attack-move toward the scenario's attack point (the allies' spawn in the
//!   built-in scenarios). A unit without a target scans for allies within its scan range
//!   (5; the crawler 10) plus the ally's radius, and for allies attacking it, and takes the
//!   closest; it keeps the target while it lives and stays in range, then scans again.
//! - Reward ([`RewardMode`]): super sparse by default, +1 on the step all enemies are dead,
//!   -1 on the step all allies are dead, 0 otherwise; a time-out gives 0, or -1 with
//!   [`TimeoutReward::MinusOne`] (the paper's text). Or SMAC's dense reward, as a sanity
//!   check. With a time-out worth 0, allies that wander off and outlive the episode limit
//!   score better than a lost fight: uniformly random actions do so in 11% to 18% of the
//!   marine maps' episodes (the crate README's scripted table).
//!
//! # Choices where the spec is open
//!
//! 1. **Tick order.** Each tick: (a) timers of every living unit: cooldown -1/16 s (floored
//!    at 0); shield delay -1 tick, then, if it is 0, shields +2/16 (capped); crawler
//!    regeneration +0.38/16 hp (capped); (b) a fresh uniformly shuffled order of all units
//!    (Fisher-Yates with the env's [`Rng`], `n - 1` draws of [`Rng::below`] per tick, dead
//!    units included so the stream does not depend on deaths); (c) each unit, in that order,
//!    if still alive, acts once: it picks its target, then fires or walks; a hit lands at
//!    once, so a unit killed earlier in the tick does not act; (d) separation; (e) clamping.
//!    So a shield hit at tick T regenerates first at tick T + 160 (10 s later), and a marine
//!    fires every 10 ticks (0.625 s: the first tick whose timer brings 0.61 s to 0).
//! 2. **Fire or walk.** Target in range and cooldown 0: fire (the unit does not move). In
//!    range but cooling down: stand still. Out of range: walk straight toward the target's
//!    current centre, `speed / 16` per tick, never past it. No pathing, no turning.
//! 3. **Stop** (action 1): the unit stands still and does not attack, not even an enemy in
//!    range (SMAClite's stop command): the default, and every built-in scenario's. With the
//!    scenario key `auto_acquire = on` ([`Scenario::auto_acquire`]) it behaves as an idle
//!    StarCraft unit instead: it keeps firing, standing, at the closest living enemy within
//!    its reach (taken on its first tick in range, kept while alive and in reach), so does an
//!    ally whose attack target died (its order becomes stop). StarCraft's units do
//!    auto-acquire, so `on` is the closer match; `off` stays the default so that the recorded
//!    results and trained runs of the built-in scenarios keep their meaning (the scripted
//!    yardstick in the crate README measures both).
//! 4. **Move** (actions 2..5): the destination is the unit's centre at the step's start +-2
//!    along the axis, not clamped; the unit walks to it and stands there (a marine covers
//!    1.575 per step, a stalker 2.065, so a stalker arrives within the step). At the map's
//!    edge the clamp stops it.
//! 5. **Attack** (action 6 + j): the unit chases enemy j and fires whenever it can, for the
//!    whole step. If j dies during the step, every order to attack it becomes stop at once.
//! 6. **Unavailable actions** are not errors: a living agent's becomes 1 (stop), a dead
//!    agent's 0 (no-op). The state's last-action one-hot records the action as replaced.
//! 7. **Move availability** (the 4 observation bits and actions 2..5): the agent is alive and
//!    the point half a move (1) away along the axis lies on the map, `0 <= c +- 1 < 32`
//!    (SMAClite's check; the map has no obstacles).
//! 8. **Enemy AI.** The candidates of a scan are the living allies whose centre is within
//!    scan range + their radius, plus the living allies whose order this step is to attack
//!    this enemy (at any distance); the closest by centre distance wins, the lowest index on
//!    ties. A target is kept while alive and within attack range (range + both radii);
//!    otherwise it is dropped and the unit scans again in the same turn. With no target the
//!    unit walks to the attack point and stands there.
//! 9. **Separation.** After every unit has acted, one pass over the pairs `i < j` of living
//!    units in index order, positions updated in place: a pair closer than the sum of its
//!    radii is pushed apart along the line of centres by the overlap, shared equally by two
//!    mobile units; a static unit (speed 0) is never pushed, the other takes the whole
//!    overlap; coincident centres separate along x (the lower index toward -x). One pass
//!    per tick does not resolve every overlap of a crowd; the next ticks continue.
//! 10. **Clamping.** After separation every living unit's centre is clamped to
//!     `[radius, 32 - radius]` on both axes: a unit lies wholly on the map. Scenarios must
//!     spawn units there.
//! 11. **Dead units** (hit points 0) leave play: they do not act, collide, regenerate, or
//!     get seen or targeted; their features in observations and state are 0; a dead
//!     agent's whole observation is 0. A dead unit keeps its last position (for renderers).
//! 12. **End of a step.** The step stops ticking as soon as one side has no living unit.
//!     Only allies deal damage to enemies and vice versa, and the last unit of a side dies
//!     while the other side still has a living attacker, so both sides are never wiped out
//!     together. A win on the step that reaches the limit is a win.
//! 13. **Dense reward** ([`RewardMode::Dense`]): each step pays (the drop of the enemies'
//!     total hit points + shields over the step, + 10 per enemy killed, + 200 on a win)
//!     times 20 / (the enemies' total maximum hit points + shields + 10 per enemy + 200).
//!     The drops telescope, so an episode's return is in [0, 20], exactly 20 (up to
//!     rounding) on a win; a step can pay slightly less than 0 while a regenerating enemy
//!     heals unhurt (SMAC takes the absolute value there, which breaks the bound; we do
//!     not). Time-outs pay 0 in dense mode.
//! 14. **Observation** ([`Scenario::obs_dim`]): another unit is visible iff alive and its
//!     centre distance is < 9 (strict); `dx`, `dy` are the other's centre minus the
//!     agent's; an enemy's first feature is the availability of attacking it; "other allies"
//!     are in index order with the agent itself skipped. A side has a shield slot in every
//!     block iff some unit of that side has shields (a shieldless unit then shows 0).
//! 15. **State** ([`Scenario::state_dim`], labels from [`Scenario::state_dim_label`]): per
//!     ally health fraction, cooldown / the kind's cooldown, (x - 16) / 16, (y - 16) / 16
//!     (+ shield fraction); then each agent's last action one-hot (all zero before the first
//!     step; a dead agent's is its no-op); then per enemy health fraction, relative x,
//!     relative y (+ shield fraction).
//! 16. **Seeds.** `reset(seed)` seeds the shuffle's PCG32 with `seed`; spawns are fixed. The
//!     same seed and actions give the same trajectory bit for bit on every target (only
//!     IEEE `+ - * /`, `sqrtf` and comparisons are used).
//!
//! # Cost
//!
//! [`Skirmish`] has a fixed size (about 1.6 KiB) for up to [`MAX_ALLIES`] allies and
//! [`MAX_ENEMIES`] enemies, and never allocates or panics. A step costs 8 ticks of
//! *O*(n_allies x n_enemies) targeting and *O*(n^2) separation with squared distances (a
//! square root only to walk or to push an overlapping pair apart). A random-action 8m step
//! takes about 3.8 us of one core (`cargo bench -p isa-core --bench core --
//! skirmish_step_cpu`), writing every observation and the state another 0.3 us.
//!
//! # For a trainer or a renderer
//!
//! - build: [`Scenario::builtin`]`("3m")` or [`Scenario::parse`]`(text)`, then
//!   [`Skirmish::new`]`(&scenario, options)`;
//! - report: [`Scenario::state_dim_label`] (`"e0.health"`, ...), its inverse
//!   [`Scenario::state_index`], and [`Scenario::action_label`] (`"attack2"`, ...);
//! - draw: [`Skirmish::allies`] and [`Skirmish::enemies`] give each [`Unit`]'s kind,
//!   position, hit points, shields, cooldown, order and target, read-only;
//!   [`Skirmish::info`] the episode's counts.

mod engine;
pub mod scenario;
mod unit;

use core::fmt;

use crate::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use crate::error::check_len;
use crate::rng::Rng;
use crate::LenMismatch;

pub use scenario::{Scenario, ScenarioError, ScenarioErrorKind, ScenarioTag, Side, Spawn, Token};
pub use unit::{Attributes, Order, Unit, UnitKind, UnitStats};

/// The side of the square map, in map units.
pub const MAP_SIZE: f32 = 32.0;
/// Engine ticks per agent step.
pub const TICKS_PER_STEP: usize = 8;
/// Length of one tick, in seconds.
pub const TICK_SECONDS: f32 = 1.0 / 16.0;
/// An agent's sight range (centre distance, strict).
pub const SIGHT_RANGE: f32 = 9.0;
/// An agent's shoot range: attacking enemy j is available iff its centre is this close.
pub const SHOOT_RANGE: f32 = 6.0;
/// How far a move order's destination lies from the start position.
pub const MOVE_AMOUNT: f32 = 2.0;
/// Ticks without shield regeneration after a hit (10 s).
pub const SHIELD_REGEN_DELAY_TICKS: u16 = 160;
/// Shields regenerated per second once the delay is over.
pub const SHIELD_REGEN_PER_SECOND: f32 = 2.0;
/// Actions that are not attacks: no-op, stop and the four moves.
pub const N_BASE_ACTIONS: usize = 6;
/// The most allies (agents) of a scenario.
pub const MAX_ALLIES: usize = 16;
/// The most enemies of a scenario.
pub const MAX_ENEMIES: usize = 16;
/// The most units of both sides.
pub const MAX_UNITS: usize = MAX_ALLIES + MAX_ENEMIES;
/// The largest state of a scenario: the trainer's scope bitmask, `DimSet<4>`, holds 256.
pub const MAX_STATE_DIM: usize = 256;

const _: () = assert!(
    N_BASE_ACTIONS + MAX_ENEMIES <= ActionMask::CAPACITY,
    "every action must fit in an ActionMask"
);
const _: () = assert!(MAX_UNITS < u8::MAX as usize, "unit indices are u8");
const _: () = assert!(MAX_STATE_DIM <= crate::scope::DimSet::<4>::CAPACITY);

/// Action 0, the dead agent's no-op.
const NO_OP: u8 = 0;
/// Action 1, stop.
const STOP: u8 = 1;

/// Which team reward the task pays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RewardMode {
    /// +1 on a win, -1 on a defeat, 0 otherwise (SMAC's "super sparse" setting).
    #[default]
    Sparse,
    /// SMAC's dense reward scaled to an episode return in [0, 20] (see the module docs).
    Dense,
}

/// What a time-out pays in [`RewardMode::Sparse`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TimeoutReward {
    /// 0, SMAC's rule.
    #[default]
    Zero,
    /// -1, as the paper's text says.
    MinusOne,
}

/// Options of a skirmish. The default is super sparse with a time-out worth 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SkirmishOptions {
    /// The team reward.
    pub reward: RewardMode,
    /// What a time-out pays (sparse mode only; dense time-outs pay 0).
    pub timeout: TimeoutReward,
}

/// The episode's info: SMAC's `battle_won`, the living units of each side and the step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SkirmishInfo {
    /// Whether every enemy is dead.
    pub battle_won: bool,
    /// Living allies.
    pub allies_alive: usize,
    /// Living enemies.
    pub enemies_alive: usize,
    /// Steps taken in the episode.
    pub step: usize,
}

/// A move direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Direction {
    /// +y (action 2).
    North,
    /// -y (action 3).
    South,
    /// +x (action 4).
    East,
    /// -x (action 5).
    West,
}

/// An agent action, for reports: action `a` is [`Action::from_index`]`(a)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Action {
    /// 0: nothing (a dead agent's only action).
    NoOp,
    /// 1: stand still, do not attack.
    Stop,
    /// 2..5: move 2 along an axis.
    Move(Direction),
    /// 6 + j: attack enemy j.
    Attack(usize),
}

impl Action {
    /// The action with index `a` (any `a >= 6` is an attack; whether enemy `a - 6` exists is
    /// the scenario's business: see [`Scenario::action_label`]).
    pub const fn from_index(a: usize) -> Action {
        match a {
            0 => Action::NoOp,
            1 => Action::Stop,
            2 => Action::Move(Direction::North),
            3 => Action::Move(Direction::South),
            4 => Action::Move(Direction::East),
            5 => Action::Move(Direction::West),
            _ => Action::Attack(a - N_BASE_ACTIONS),
        }
    }

    /// The action's index.
    pub const fn index(self) -> usize {
        match self {
            Action::NoOp => 0,
            Action::Stop => 1,
            Action::Move(Direction::North) => 2,
            Action::Move(Direction::South) => 3,
            Action::Move(Direction::East) => 4,
            Action::Move(Direction::West) => 5,
            Action::Attack(j) => N_BASE_ACTIONS + j,
        }
    }
}

/// Short names: `noop`, `stop`, `north`, `south`, `east`, `west`, `attack<j>`.
impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Action::NoOp => f.write_str("noop"),
            Action::Stop => f.write_str("stop"),
            Action::Move(Direction::North) => f.write_str("north"),
            Action::Move(Direction::South) => f.write_str("south"),
            Action::Move(Direction::East) => f.write_str("east"),
            Action::Move(Direction::West) => f.write_str("west"),
            Action::Attack(j) => write!(f, "attack{j}"),
        }
    }
}

/// A per-unit feature of the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Feature {
    /// Hit points / maximum.
    Health,
    /// Cooldown / the kind's cooldown (allies only).
    Cooldown,
    /// (x - 16) / 16.
    X,
    /// (y - 16) / 16.
    Y,
    /// Shields / maximum (only when the side has shields).
    Shield,
}

/// What one state dimension holds, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum StateDim {
    /// A feature of ally `ally`.
    Ally {
        /// The ally.
        ally: usize,
        /// The feature.
        feature: Feature,
    },
    /// Whether agent `agent`'s last action was `action`.
    LastAction {
        /// The agent.
        agent: usize,
        /// The action.
        action: Action,
    },
    /// A feature of enemy `enemy`.
    Enemy {
        /// The enemy.
        enemy: usize,
        /// The feature.
        feature: Feature,
    },
}

/// Short names: `a0.health`, `a0.cooldown`, `a0.x`, `a0.y`, `a0.shield`, `a0.last.attack2`,
/// `e1.health`, ...
impl fmt::Display for StateDim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = |feature: &Feature| match feature {
            Feature::Health => "health",
            Feature::Cooldown => "cooldown",
            Feature::X => "x",
            Feature::Y => "y",
            Feature::Shield => "shield",
        };
        match self {
            StateDim::Ally { ally, feature } => write!(f, "a{ally}.{}", name(feature)),
            StateDim::LastAction { agent, action } => write!(f, "a{agent}.last.{action}"),
            StateDim::Enemy { enemy, feature } => write!(f, "e{enemy}.{}", name(feature)),
        }
    }
}

const ALLY_FEATURES: [Feature; 5] = [
    Feature::Health,
    Feature::Cooldown,
    Feature::X,
    Feature::Y,
    Feature::Shield,
];
const ENEMY_FEATURES: [Feature; 4] = [Feature::Health, Feature::X, Feature::Y, Feature::Shield];

impl Scenario {
    /// What state dimension `k` holds; `None` for `k >= state_dim()`. Constant time.
    pub fn state_dim_label(&self, k: usize) -> Option<StateDim> {
        let (a, e, na) = (self.n_agents(), self.n_enemies(), self.n_actions());
        let (la, le) = (self.ally_state_len(), self.enemy_state_len());
        if k < a * la {
            return Some(StateDim::Ally {
                ally: k / la,
                feature: ALLY_FEATURES[k % la],
            });
        }
        let k = k - a * la;
        if k < a * na {
            return Some(StateDim::LastAction {
                agent: k / na,
                action: Action::from_index(k % na),
            });
        }
        let k = k - a * na;
        if k < e * le {
            return Some(StateDim::Enemy {
                enemy: k / le,
                feature: ENEMY_FEATURES[k % le],
            });
        }
        None
    }

    /// The index of state dimension `dim`; `None` if the scenario's state has no such
    /// dimension (an unknown unit or action, a shield of a side without shields, an enemy's
    /// cooldown). The inverse of [`state_dim_label`](Self::state_dim_label).
    pub fn state_index(&self, dim: StateDim) -> Option<usize> {
        let (a, e, na) = (self.n_agents(), self.n_enemies(), self.n_actions());
        let (la, le) = (self.ally_state_len(), self.enemy_state_len());
        match dim {
            StateDim::Ally { ally, feature } if ally < a => ALLY_FEATURES[..la]
                .iter()
                .position(|&f| f == feature)
                .map(|p| ally * la + p),
            StateDim::LastAction { agent, action } if agent < a && action.index() < na => {
                Some(a * la + agent * na + action.index())
            }
            StateDim::Enemy { enemy, feature } if enemy < e => ENEMY_FEATURES[..le]
                .iter()
                .position(|&f| f == feature)
                .map(|p| a * la + a * na + enemy * le + p),
            _ => None,
        }
    }

    /// What action `a` is; `None` for `a >= n_actions()`.
    pub fn action_label(&self, a: usize) -> Option<Action> {
        (a < self.n_actions()).then(|| Action::from_index(a))
    }
}

/// A skirmish between the allies (the agents) and the enemies (the built-in AI) of a
/// [`Scenario`], and its current episode.
///
/// Built by [`Skirmish::new`] (infallible: the scenario is already validated), it starts in
/// the initial state of seed 0; afterwards no method panics or allocates. The mechanics and
/// every choice the spec leaves open are in the [module docs](self).
#[derive(Clone, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Skirmish {
    scenario: Scenario,
    options: SkirmishOptions,
    /// Allies at `0..n_allies`, then enemies.
    units: [Unit; MAX_UNITS],
    n_allies: u8,
    n_enemies: u8,
    allies_alive: u8,
    enemies_alive: u8,
    /// Each agent's last action as applied; `u8::MAX` before the first step.
    last_actions: [u8; MAX_ALLIES],
    steps: u32,
    done: bool,
    won: bool,
    rng: Rng,
    ally_shields: bool,
    enemy_shields: bool,
    /// 20 / (the enemies' maximum hp + shields + 10 per enemy + 200).
    dense_scale: f32,
}

const NO_ACTION: u8 = u8::MAX;

impl fmt::Debug for Skirmish {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Skirmish")
            .field("scenario", &self.scenario.name())
            .field("options", &self.options)
            .field("steps", &self.steps)
            .field("done", &self.done)
            .field("won", &self.won)
            .field("allies", &self.allies())
            .field("enemies", &self.enemies())
            .finish_non_exhaustive()
    }
}

impl Skirmish {
    /// The skirmish of `scenario` with `options`, in the initial state of seed 0.
    /// *O*(units), no allocation.
    pub fn new(scenario: &Scenario, options: SkirmishOptions) -> Skirmish {
        let max_total: f32 = scenario
            .enemies()
            .iter()
            .map(|s| s.kind.stats().hp + s.kind.stats().shield + 10.0)
            .sum::<f32>()
            + 200.0;
        let mut env = Skirmish {
            scenario: *scenario,
            options,
            units: [Unit::new(UnitKind::Marine, 0.0, 0.0); MAX_UNITS],
            n_allies: scenario.n_agents() as u8,
            n_enemies: scenario.n_enemies() as u8,
            allies_alive: 0,
            enemies_alive: 0,
            last_actions: [NO_ACTION; MAX_ALLIES],
            steps: 0,
            done: false,
            won: false,
            rng: Rng::new(0),
            ally_shields: scenario.ally_has_shields(),
            enemy_shields: scenario.enemy_has_shields(),
            dense_scale: 20.0 / max_total,
        };
        env.reset(0);
        env
    }

    /// The scenario.
    pub const fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The options.
    pub const fn options(&self) -> SkirmishOptions {
        self.options
    }

    /// The allies (agent `i` is `allies()[i]`), read-only.
    pub fn allies(&self) -> &[Unit] {
        &self.units[..self.n_allies as usize]
    }

    /// The enemies (enemy `j` is `enemies()[j]`), read-only.
    pub fn enemies(&self) -> &[Unit] {
        &self.units[self.n_allies as usize..self.n_units()]
    }

    /// The episode's info.
    pub const fn info(&self) -> SkirmishInfo {
        SkirmishInfo {
            battle_won: self.won,
            allies_alive: self.allies_alive as usize,
            enemies_alive: self.enemies_alive as usize,
            step: self.steps as usize,
        }
    }

    /// Agent `agent`'s last action as applied (after replacing an unavailable one); `None`
    /// before the first step or for an unknown agent.
    pub fn last_action(&self, agent: usize) -> Option<u8> {
        self.last_actions[..self.n_allies as usize]
            .get(agent)
            .copied()
            .filter(|&a| a != NO_ACTION)
    }

    #[inline]
    pub(crate) const fn n_units(&self) -> usize {
        self.n_allies as usize + self.n_enemies as usize
    }

    /// The action bits of agent `i < n_allies` (see the module docs).
    #[inline]
    fn mask_bits(&self, i: usize) -> u32 {
        let u = &self.units[i];
        if !u.is_alive() {
            return 1 << NO_OP;
        }
        let mut m = (1 << STOP)
            | ((u.y + 1.0 < MAP_SIZE) as u32) << 2
            | ((u.y - 1.0 >= 0.0) as u32) << 3
            | ((u.x + 1.0 < MAP_SIZE) as u32) << 4
            | ((u.x - 1.0 >= 0.0) as u32) << 5;
        let na = self.n_allies as usize;
        for (j, e) in self.units[na..self.n_units()].iter().enumerate() {
            let (dx, dy) = (e.x - u.x, e.y - u.y);
            let ok = e.is_alive() & (dx * dx + dy * dy <= SHOOT_RANGE * SHOOT_RANGE);
            m |= (ok as u32) << (N_BASE_ACTIONS + j);
        }
        m
    }

    /// Whether action `a < n_actions` is available to agent `i < n_allies`: bit `a` of
    /// [`mask_bits`](Self::mask_bits), in constant time.
    #[inline]
    fn is_available(&self, i: usize, a: u8) -> bool {
        let u = &self.units[i];
        if !u.is_alive() {
            return a == NO_OP;
        }
        match a {
            NO_OP => false,
            STOP => true,
            2 => u.y + 1.0 < MAP_SIZE,
            3 => u.y - 1.0 >= 0.0,
            4 => u.x + 1.0 < MAP_SIZE,
            5 => u.x - 1.0 >= 0.0,
            _ => {
                let e = &self.units[self.n_allies as usize + (a as usize - N_BASE_ACTIONS)];
                let (dx, dy) = (e.x - u.x, e.y - u.y);
                e.is_alive() && dx * dx + dy * dy <= SHOOT_RANGE * SHOOT_RANGE
            }
        }
    }

    /// The enemies' total hit points and shields.
    fn enemy_health(&self) -> f32 {
        self.enemies().iter().map(|u| u.hp + u.shield).sum()
    }
}

impl MultiAgentEnv for Skirmish {
    fn n_agents(&self) -> usize {
        self.n_allies as usize
    }

    fn n_actions(&self) -> usize {
        self.scenario.n_actions()
    }

    fn obs_dim(&self) -> usize {
        self.scenario.obs_dim()
    }

    fn state_dim(&self) -> usize {
        self.scenario.state_dim()
    }

    fn episode_limit(&self) -> usize {
        self.scenario.episode_limit()
    }

    /// Restores the spawn state (full hit points and shields, no cooldown, no target, allies
    /// on stop, enemies attack-moving, no last action, step 0) and seeds the shuffle with
    /// `seed`. *O*(units).
    fn reset(&mut self, seed: u64) {
        let na = self.n_allies as usize;
        let attack = self.scenario.attack_point();
        let spawns = self.scenario.allies().iter().chain(self.scenario.enemies());
        for (k, (u, s)) in self.units.iter_mut().zip(spawns).enumerate() {
            *u = Unit::new(s.kind, s.x, s.y);
            if k >= na {
                u.order = Order::AttackMove {
                    x: attack.0,
                    y: attack.1,
                };
            }
        }
        self.allies_alive = self.n_allies;
        self.enemies_alive = self.n_enemies;
        self.last_actions = [NO_ACTION; MAX_ALLIES];
        self.steps = 0;
        self.done = false;
        self.won = false;
        self.rng = Rng::new(seed);
    }

    /// Applies one joint action: orders from the state at the step's start, then 8 ticks
    /// (fewer if a side is wiped out), then the reward.
    ///
    /// Every action is validated before any is applied, so on error the state is unchanged:
    /// [`StepError::EpisodeOver`] once the episode has ended,
    /// [`StepError::WrongActionCount`] unless `actions.len() == n_agents`,
    /// [`StepError::ActionOutOfRange`] for the first action `>= n_actions`. An unavailable
    /// action becomes stop (alive) or no-op (dead).
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError> {
        if self.done {
            return Err(StepError::EpisodeOver);
        }
        let na = self.n_allies as usize;
        check_len("action slice", na, actions.len()).map_err(StepError::WrongActionCount)?;
        let n_actions = self.scenario.n_actions();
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

        // Orders, all from the state at the step's start (setting an order changes no mask).
        for (i, &a) in actions.iter().enumerate() {
            let alive = self.units[i].is_alive();
            let a = if self.is_available(i, a) {
                a
            } else if alive {
                STOP
            } else {
                NO_OP
            };
            self.last_actions[i] = a;
            let u = &mut self.units[i];
            u.order = match a {
                NO_OP | STOP => Order::Stop,
                2 => Order::Move {
                    x: u.x,
                    y: u.y + MOVE_AMOUNT,
                },
                3 => Order::Move {
                    x: u.x,
                    y: u.y - MOVE_AMOUNT,
                },
                4 => Order::Move {
                    x: u.x + MOVE_AMOUNT,
                    y: u.y,
                },
                5 => Order::Move {
                    x: u.x - MOVE_AMOUNT,
                    y: u.y,
                },
                _ => Order::Attack(a - N_BASE_ACTIONS as u8),
            };
            // An ally's auto-acquired target lasts only while it stays on stop.
            if u.order != Order::Stop {
                u.target = unit::NO_TARGET;
            }
        }

        let dense = self.options.reward == RewardMode::Dense;
        let (health_before, enemies_before) = (
            if dense { self.enemy_health() } else { 0.0 },
            self.enemies_alive,
        );
        for _ in 0..TICKS_PER_STEP {
            self.tick();
            if self.allies_alive == 0 || self.enemies_alive == 0 {
                break;
            }
        }
        self.steps += 1;

        let won = self.enemies_alive == 0;
        let lost = !won && self.allies_alive == 0;
        let timed_out = !won && !lost && self.steps as usize >= self.scenario.episode_limit();
        self.won = won;
        self.done = won || lost || timed_out;
        let reward = match self.options.reward {
            RewardMode::Sparse if won => 1.0,
            RewardMode::Sparse if lost => -1.0,
            RewardMode::Sparse if timed_out => match self.options.timeout {
                TimeoutReward::Zero => 0.0,
                TimeoutReward::MinusOne => -1.0,
            },
            RewardMode::Sparse => 0.0,
            RewardMode::Dense => {
                let kills = (enemies_before - self.enemies_alive) as f32;
                let raw = (health_before - self.enemy_health())
                    + 10.0 * kills
                    + if won { 200.0 } else { 0.0 };
                raw * self.dense_scale
            }
        };
        Ok(StepOutcome {
            reward,
            done: self.done,
            success: won,
            terminal: won || lost,
        })
    }

    /// *O*(n_enemies). Empty for an agent `>= n_agents`.
    fn avail_actions(&self, agent: usize) -> ActionMask {
        if agent < self.n_allies as usize {
            ActionMask(self.mask_bits(agent))
        } else {
            ActionMask(0)
        }
    }

    /// Writes agent `agent`'s observation (layout in the module docs and
    /// [`Scenario::obs_dim`]); all zeros for a dead agent.
    ///
    /// An agent `>= n_agents` is a [`LenMismatch`] with `what = "agent index"`; a buffer of
    /// the wrong length one with `what = "observation buffer"`. *O*(obs_dim).
    fn write_obs(&self, agent: usize, out: &mut [f32]) -> Result<(), LenMismatch> {
        let na = self.n_allies as usize;
        if agent >= na {
            return Err(LenMismatch {
                what: "agent index",
                expected: na,
                got: agent,
            });
        }
        check_len("observation buffer", self.scenario.obs_dim(), out.len())?;
        out.fill(0.0);
        let me = &self.units[agent];
        if !me.is_alive() {
            return Ok(());
        }
        let mask = self.mask_bits(agent);
        for (d, o) in out[..4].iter_mut().enumerate() {
            *o = ((mask >> (2 + d)) & 1) as f32;
        }
        let (se, sa) = (self.enemy_shields as usize, self.ally_shields as usize);
        let (ef, af) = (5 + se, 5 + sa);
        let mut base = 4;
        for (j, e) in self.enemies().iter().enumerate() {
            let o = &mut out[base + j * ef..base + (j + 1) * ef];
            if let Some(d) = visible(me, e) {
                o[0] = ((mask >> (N_BASE_ACTIONS + j)) & 1) as f32;
                write_relative(o, me, e, d);
                if se == 1 {
                    o[5] = shield_fraction(e);
                }
            }
        }
        base += self.n_enemies as usize * ef;
        for (k, a) in self
            .allies()
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != agent)
            .map(|(_, a)| a)
            .enumerate()
        {
            let o = &mut out[base + k * af..base + (k + 1) * af];
            if let Some(d) = visible(me, a) {
                o[0] = 1.0;
                write_relative(o, me, a, d);
                if sa == 1 {
                    o[5] = shield_fraction(a);
                }
            }
        }
        base += (na - 1) * af;
        out[base] = health_fraction(me);
        if sa == 1 {
            out[base + 1] = shield_fraction(me);
        }
        Ok(())
    }

    /// Writes the global state (layout in the module docs; labels from
    /// [`Scenario::state_dim_label`]). *O*(state_dim).
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch> {
        check_len("state buffer", self.scenario.state_dim(), out.len())?;
        out.fill(0.0);
        let half = MAP_SIZE * 0.5;
        let (la, le) = (
            self.scenario.ally_state_len(),
            self.scenario.enemy_state_len(),
        );
        let (na, n_actions) = (self.n_allies as usize, self.scenario.n_actions());
        let (allies, rest) = out.split_at_mut(na * la);
        let (last, enemies) = rest.split_at_mut(na * n_actions);
        for (o, u) in allies.chunks_exact_mut(la).zip(self.allies()) {
            if u.is_alive() {
                o[0] = health_fraction(u);
                o[1] = u.cooldown / u.kind.stats().cooldown;
                o[2] = (u.x - half) / half;
                o[3] = (u.y - half) / half;
                if la == 5 {
                    o[4] = shield_fraction(u);
                }
            }
        }
        for (o, &a) in last.chunks_exact_mut(n_actions).zip(&self.last_actions) {
            if let Some(slot) = o.get_mut(a as usize) {
                *slot = 1.0;
            }
        }
        for (o, u) in enemies.chunks_exact_mut(le).zip(self.enemies()) {
            if u.is_alive() {
                o[0] = health_fraction(u);
                o[1] = (u.x - half) / half;
                o[2] = (u.y - half) / half;
                if le == 4 {
                    o[3] = shield_fraction(u);
                }
            }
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
        self.won
    }
}

/// The centre distance from `me` to `other` if `other` is alive and within sight.
#[inline]
fn visible(me: &Unit, other: &Unit) -> Option<f32> {
    let (dx, dy) = (other.x - me.x, other.y - me.y);
    let d2 = dx * dx + dy * dy;
    (other.is_alive() && d2 < SIGHT_RANGE * SIGHT_RANGE).then(|| libm::sqrtf(d2))
}

/// Distance, dx, dy (over the sight range) and health fraction into `o[1..5]`.
#[inline]
fn write_relative(o: &mut [f32], me: &Unit, other: &Unit, d: f32) {
    o[1] = d / SIGHT_RANGE;
    o[2] = (other.x - me.x) / SIGHT_RANGE;
    o[3] = (other.y - me.y) / SIGHT_RANGE;
    o[4] = health_fraction(other);
}

#[inline]
fn health_fraction(u: &Unit) -> f32 {
    u.hp / u.kind.stats().hp
}

/// Shields / maximum; 0 for a kind without shields.
#[inline]
fn shield_fraction(u: &Unit) -> f32 {
    let max = u.kind.stats().shield;
    if max > 0.0 {
        u.shield / max
    } else {
        0.0
    }
}
