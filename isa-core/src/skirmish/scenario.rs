//! Scenarios as data: a small line-based text format, parsed and validated without
//! allocation.
//!
//! # Format
//!
//! One `key = value` per line; `#` starts a comment that runs to the end of the line; blank
//! lines are ignored; keys are lower case. The keys:
//!
//! | key | value | how often |
//! | --- | --- | --- |
//! | `name` | 1 to 32 characters of `A-Z a-z 0-9 _ - .` | once |
//! | `limit` | the episode limit in agent steps, an integer >= 1 | once |
//! | `attack` | `<x> <y>`: the point the enemies attack-move to, on the map | once |
//! | `ally` | `<count> <kind> at <x> <y>`: a group of `count` units of `kind` | at least once |
//! | `enemy` | the same, for the enemy side | at least once |
//! | `auto_acquire` | `on` or `off` (the default): whether an ally on stop fires by itself at an enemy in its reach (see below) | at most once |
//!
//! Kinds are `marine`, `stalker`, `spine_crawler` ([`UnitKind::name`]). Numbers are decimal
//! (`16`, `11.12`, `-0.5`); counts and limits are integers.
//!
//! A group's units are laid out, in order, on a square grid centred on `(x, y)`: `s =
//! ceil(sqrt(count))` columns, as many rows as needed, a pitch of the kind's size plus
//! [`GROUP_GAP`], filled row by row (ally groups left to right and bottom to top; enemy
//! groups mirrored, right to left and top to bottom, so that equal groups placed
//! symmetrically about the map centre are point-symmetric unit by unit). Units are numbered
//! on each side in the order of the lines, then of the grid. Every unit must lie wholly on
//! the 32 x 32 map: its centre within `[radius, 32 - radius]` on both axes.
//!
//! `auto_acquire = on` gives the allies StarCraft's idle behaviour: an ally whose order is stop
//! (action 1, or its attack target just died) picks the closest living enemy within its attack
//! reach (range + both radii; the lowest index on ties), keeps it while it lives and stays in
//! reach, and fires at it whenever its cooldown is 0, without walking (a move order never
//! fires). `off`, the default and every built-in scenario's setting, is SMAClite's stop: the
//! ally stands and never fires.
//!
//! Limits: at most [`MAX_ALLIES`] allies and [`MAX_ENEMIES`] enemies, and a state of at most
//! [`MAX_STATE_DIM`] dimensions (the trainer's scope bitmask); a file beyond them is refused
//! on the `ally` or `enemy` line that goes over.
//!
//! # A scenario a user writes
//!
//! The built-in maps are [`BUILTIN`]'s texts; any other is a file the command lines take as
//! `--scenario FILE` (`isa scope`, `train`, `bench`, `render`, `replay`, `scripted`,
//! `firmware-sim`'s). `scenarios/examples/5m_vs_6m.scn` is the worked example, SMAC's
//! 5m_vs_6m (5 marines against 6, its episode limit of 70), laid out as the built-in marine
//! maps (our own choice, not SMAC's coordinates):
//!
//! ```text
//! name = 5m_vs_6m
//! limit = 70
//! attack = 9 16          # the enemies attack-move to the allies' spawn
//! ally = 5 marine at 9 16
//! enemy = 6 marine at 23 16
//! ```
//!
//! Its state has 5 x 4 + 5 x 12 + 6 x 3 = 98 dimensions, each agent 12 actions. A run and a
//! policy file record a scenario file by its name and the [`fnv1a64`] hash of its bytes
//! ([`ScenarioTag`]; the `.isa` format's versions 4 and 5, [`crate::policy`]).
//!
//! ```
//! use isa_core::skirmish::{Scenario, ScenarioErrorKind};
//!
//! let s = Scenario::parse("
//!     name = duel          # one marine each
//!     limit = 20
//!     attack = 10 16
//!     ally = 1 marine at 10 16
//!     enemy = 1 marine at 16 16
//! ").unwrap();
//! assert_eq!((s.name(), s.episode_limit(), s.n_actions(), s.state_dim()), ("duel", 20, 7, 14));
//!
//! let e = Scenario::parse("name = x\nlimit = 5\nally = 2 zergling at 3 3\n").unwrap_err();
//! assert_eq!(e.line, Some(3));
//! assert!(matches!(e.kind, ScenarioErrorKind::UnknownUnitKind(_)));
//! assert_eq!(e.to_string(), "line 3: unknown unit kind `zergling` (known: marine, stalker, spine_crawler)");
//! ```

use core::fmt;

use super::unit::UnitKind;
use super::{MAP_SIZE, MAX_ALLIES, MAX_ENEMIES, MAX_STATE_DIM, N_BASE_ACTIONS};

/// Space between two neighbouring units of a group, edge to edge, in map units.
pub const GROUP_GAP: f32 = 0.05;

/// The longest scenario name, in bytes.
pub const MAX_NAME_LEN: usize = 32;

/// The built-in scenarios, `(name, text)`: the five SMAC tasks of the paper, in the format
/// above (files `isa-core/scenarios/*.scn`).
pub const BUILTIN: [(&str, &str); 5] = [
    ("3m", include_str!("../../scenarios/3m.scn")),
    ("8m", include_str!("../../scenarios/8m.scn")),
    ("8m_vs_9m", include_str!("../../scenarios/8m_vs_9m.scn")),
    ("10m_vs_11m", include_str!("../../scenarios/10m_vs_11m.scn")),
    ("2s_vs_1sc", include_str!("../../scenarios/2s_vs_1sc.scn")),
];

/// FNV-1a, 64 bits (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`), of `bytes`:
/// the hash a run and a policy file record of a scenario file's bytes, exactly as read (a
/// copy saved with other line endings is another file). Not cryptographic: it tells two
/// different scenario files apart, it does not defend against a forged one.
///
/// ```
/// use isa_core::skirmish::scenario::fnv1a64;
///
/// // The FNV reference's test vectors.
/// assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
/// assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
/// assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
/// ```
pub const fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut k = 0;
    while k < bytes.len() {
        h ^= bytes[k] as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        k += 1;
    }
    h
}

/// A scenario file's identity as a policy file records it: the scenario's `name` and the
/// [`fnv1a64`] hash of the file's bytes. `Copy`, 41 bytes of content.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ScenarioTag {
    name: [u8; MAX_NAME_LEN],
    name_len: u8,
    hash: u64,
}

impl ScenarioTag {
    /// The tag of the scenario file whose bytes are `text` (parsed as `scenario`).
    pub fn of(scenario: &Scenario, text: &[u8]) -> ScenarioTag {
        ScenarioTag {
            name: scenario.name,
            name_len: scenario.name_len,
            hash: fnv1a64(text),
        }
    }

    /// The tag of `name` and `hash` as stored; `None` for a name the format refuses (empty,
    /// longer than [`MAX_NAME_LEN`] or outside `A-Z a-z 0-9 _ - .`).
    pub fn new(name: &[u8], hash: u64) -> Option<ScenarioTag> {
        if !valid_name(name) {
            return None;
        }
        let mut n = [0; MAX_NAME_LEN];
        n[..name.len()].copy_from_slice(name);
        Some(ScenarioTag {
            name: n,
            name_len: name.len() as u8,
            hash,
        })
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        core::str::from_utf8(&self.name[..self.name_len as usize]).unwrap_or("")
    }

    /// The name's bytes, NUL-padded to [`MAX_NAME_LEN`] (as a policy file stores them).
    pub const fn name_bytes(&self) -> &[u8; MAX_NAME_LEN] {
        &self.name
    }

    /// The [`fnv1a64`] hash of the file's bytes.
    pub const fn hash(&self) -> u64 {
        self.hash
    }
}

impl fmt::Debug for ScenarioTag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ScenarioTag({self})")
    }
}

impl fmt::Display for ScenarioTag {
    /// `5m_vs_6m (fnv1a64 0123456789abcdef)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (fnv1a64 {:016x})", self.name(), self.hash)
    }
}

/// Whether `name` is a scenario name the format takes (1 to [`MAX_NAME_LEN`] bytes of
/// `A-Z a-z 0-9 _ - .`).
fn valid_name(name: &[u8]) -> bool {
    !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .iter()
            .all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(b))
}

/// Which side of the battle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Side {
    /// The agents.
    Ally,
    /// The built-in AI.
    Enemy,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Ally => "ally",
            Side::Enemy => "enemy",
        })
    }
}

/// One unit's kind and initial centre position.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Spawn {
    /// The unit's kind.
    pub kind: UnitKind,
    /// Initial centre x.
    pub x: f32,
    /// Initial centre y.
    pub y: f32,
}

const NO_SPAWN: Spawn = Spawn {
    kind: UnitKind::Marine,
    x: 0.0,
    y: 0.0,
};

/// A validated scenario: a name, an episode limit, the enemies' attack point and the units
/// of both sides with their spawn positions.
///
/// Only [`Scenario::parse`] (and [`Scenario::builtin`], which parses a built-in text) make
/// one, so every scenario satisfies the limits of the module docs; the accessors cannot
/// fail. About 0.4 KiB, `Copy`.
#[derive(Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Scenario {
    name: [u8; MAX_NAME_LEN],
    name_len: u8,
    limit: u32,
    attack: (f32, f32),
    allies: [Spawn; MAX_ALLIES],
    n_allies: u8,
    enemies: [Spawn; MAX_ENEMIES],
    n_enemies: u8,
    auto_acquire: bool,
}

impl fmt::Debug for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Scenario")
            .field("name", &self.name())
            .field("limit", &self.limit)
            .field("attack", &self.attack)
            .field("allies", &self.allies())
            .field("enemies", &self.enemies())
            .field("auto_acquire", &self.auto_acquire)
            .finish()
    }
}

impl Scenario {
    /// The built-in scenario called `name` (`3m`, `8m`, `8m_vs_9m`, `10m_vs_11m`,
    /// `2s_vs_1sc`), parsed from its text in [`BUILTIN`]; `None` for another name.
    pub fn builtin(name: &str) -> Option<Scenario> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, text)| Scenario::parse(text).ok())
    }

    /// Parses and validates a scenario text (format in the module docs).
    ///
    /// Fails on the first problem, with its 1-based line number (none for a problem of the
    /// whole text: a missing key; a state too large is the group line that makes it so).
    /// *O*(text length), no allocation.
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        let mut s = Scenario {
            name: [0; MAX_NAME_LEN],
            name_len: 0,
            limit: 0,
            attack: (0.0, 0.0),
            allies: [NO_SPAWN; MAX_ALLIES],
            n_allies: 0,
            enemies: [NO_SPAWN; MAX_ENEMIES],
            n_enemies: 0,
            auto_acquire: false,
        };
        let (mut has_name, mut has_limit, mut has_attack) = (false, false, false);
        let mut has_auto_acquire = false;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let err = |kind| ScenarioError {
                line: Some(line),
                kind,
            };
            let content = match raw.split_once('#') {
                Some((before, _)) => before,
                None => raw,
            }
            .trim();
            if content.is_empty() {
                continue;
            }
            let Some((key, value)) = content.split_once('=') else {
                return Err(err(ScenarioErrorKind::Syntax {
                    expected: "`key = value`",
                }));
            };
            let (key, value) = (key.trim(), value.trim());
            match key {
                "name" => {
                    once(&mut has_name, "name").map_err(err)?;
                    if !valid_name(value.as_bytes()) {
                        return Err(err(ScenarioErrorKind::BadName(Token::new(value))));
                    }
                    s.name[..value.len()].copy_from_slice(value.as_bytes());
                    s.name_len = value.len() as u8;
                }
                "limit" => {
                    once(&mut has_limit, "limit").map_err(err)?;
                    let limit = parse_int(value).map_err(err)?;
                    if limit == 0 {
                        return Err(err(ScenarioErrorKind::ZeroLimit));
                    }
                    s.limit = limit;
                }
                "attack" => {
                    once(&mut has_attack, "attack").map_err(err)?;
                    let mut it = value.split_ascii_whitespace();
                    let (Some(x), Some(y), None) = (it.next(), it.next(), it.next()) else {
                        return Err(err(ScenarioErrorKind::Syntax {
                            expected: "`attack = <x> <y>`",
                        }));
                    };
                    let (x, y) = (parse_f32(x).map_err(err)?, parse_f32(y).map_err(err)?);
                    if !(0.0..=MAP_SIZE).contains(&x) || !(0.0..=MAP_SIZE).contains(&y) {
                        return Err(err(ScenarioErrorKind::OffMap { x, y }));
                    }
                    s.attack = (x, y);
                }
                "auto_acquire" => {
                    once(&mut has_auto_acquire, "auto_acquire").map_err(err)?;
                    s.auto_acquire = match value {
                        "on" => true,
                        "off" => false,
                        _ => {
                            return Err(err(ScenarioErrorKind::Syntax {
                                expected: "`auto_acquire = on` or `auto_acquire = off`",
                            }))
                        }
                    };
                }
                "ally" | "enemy" => {
                    let side = if key == "ally" {
                        Side::Ally
                    } else {
                        Side::Enemy
                    };
                    s.add_group(side, value).map_err(err)?;
                    // The state only grows with the units: the line that takes it over the
                    // capacity is the one to blame.
                    let dims = s.state_dim();
                    if dims > MAX_STATE_DIM {
                        return Err(err(ScenarioErrorKind::StateTooLarge { dims }));
                    }
                }
                _ => return Err(err(ScenarioErrorKind::UnknownKey(Token::new(key)))),
            }
        }
        let missing = |field| ScenarioError {
            line: None,
            kind: ScenarioErrorKind::MissingKey(field),
        };
        if !has_name {
            return Err(missing("name"));
        }
        if !has_limit {
            return Err(missing("limit"));
        }
        if !has_attack {
            return Err(missing("attack"));
        }
        if s.n_allies == 0 {
            return Err(missing("ally"));
        }
        if s.n_enemies == 0 {
            return Err(missing("enemy"));
        }
        // Every group line checked the state's length (it only grows), so the whole is within.
        Ok(s)
    }

    /// Parses `<count> <kind> at <x> <y>` and lays the group out.
    fn add_group(&mut self, side: Side, value: &str) -> Result<(), ScenarioErrorKind> {
        let mut it = value.split_ascii_whitespace();
        let (Some(count), Some(kind), Some("at"), Some(x), Some(y), None) = (
            it.next(),
            it.next(),
            it.next(),
            it.next(),
            it.next(),
            it.next(),
        ) else {
            return Err(ScenarioErrorKind::Syntax {
                expected: "`<count> <kind> at <x> <y>`",
            });
        };
        let count = parse_int(count)?;
        let Some(kind) = UnitKind::from_name(kind) else {
            return Err(ScenarioErrorKind::UnknownUnitKind(Token::new(kind)));
        };
        let (cx, cy) = (parse_f32(x)?, parse_f32(y)?);
        if count == 0 {
            return Err(ScenarioErrorKind::ZeroCount);
        }
        let (list, n, max): (&mut [Spawn], &mut u8, usize) = match side {
            Side::Ally => (&mut self.allies, &mut self.n_allies, MAX_ALLIES),
            Side::Enemy => (&mut self.enemies, &mut self.n_enemies, MAX_ENEMIES),
        };
        if count as usize > max - *n as usize {
            return Err(ScenarioErrorKind::TooManyUnits { side, max });
        }
        let count = count as usize;
        let mut cols = 1;
        while cols * cols < count {
            cols += 1;
        }
        let rows = count.div_ceil(cols);
        let stats = kind.stats();
        let pitch = stats.size + GROUP_GAP;
        let mirror = match side {
            Side::Ally => 1.0,
            Side::Enemy => -1.0,
        };
        let (lo, hi) = (stats.radius(), MAP_SIZE - stats.radius());
        for k in 0..count {
            let (c, r) = ((k % cols) as f32, (k / cols) as f32);
            let x = cx + mirror * (c - (cols - 1) as f32 * 0.5) * pitch;
            let y = cy + mirror * (r - (rows - 1) as f32 * 0.5) * pitch;
            if !(lo..=hi).contains(&x) || !(lo..=hi).contains(&y) {
                return Err(ScenarioErrorKind::OffMap { x, y });
            }
            list[*n as usize] = Spawn { kind, x, y };
            *n += 1;
        }
        Ok(())
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        core::str::from_utf8(&self.name[..self.name_len as usize]).unwrap_or("")
    }

    /// The episode limit, in agent steps.
    pub const fn episode_limit(&self) -> usize {
        self.limit as usize
    }

    /// Whether an ally on stop fires by itself at an enemy in its reach (the `auto_acquire`
    /// key; off unless the text turns it on; see the module docs).
    pub const fn auto_acquire(&self) -> bool {
        self.auto_acquire
    }

    /// The same scenario with `auto_acquire` set to `on` (a scenario stays valid whatever
    /// the setting).
    pub const fn with_auto_acquire(mut self, on: bool) -> Scenario {
        self.auto_acquire = on;
        self
    }

    /// The point the enemies attack-move to.
    pub const fn attack_point(&self) -> (f32, f32) {
        self.attack
    }

    /// The allies (the agents), in agent order.
    pub fn allies(&self) -> &[Spawn] {
        &self.allies[..self.n_allies as usize]
    }

    /// The enemies, in order (enemy `j` is attacked by action `6 + j`).
    pub fn enemies(&self) -> &[Spawn] {
        &self.enemies[..self.n_enemies as usize]
    }

    /// The number of agents (allies).
    pub const fn n_agents(&self) -> usize {
        self.n_allies as usize
    }

    /// The number of enemies.
    pub const fn n_enemies(&self) -> usize {
        self.n_enemies as usize
    }

    /// Whether some ally kind has shields (then every ally feature block has a shield slot).
    pub fn ally_has_shields(&self) -> bool {
        self.allies().iter().any(|s| s.kind.stats().has_shield())
    }

    /// Whether some enemy kind has shields.
    pub fn enemy_has_shields(&self) -> bool {
        self.enemies().iter().any(|s| s.kind.stats().has_shield())
    }

    /// Actions per agent: 6 + the number of enemies.
    pub const fn n_actions(&self) -> usize {
        N_BASE_ACTIONS + self.n_enemies as usize
    }

    /// Length of one ally's block of the state: health, cooldown, x, y (+ shield).
    pub fn ally_state_len(&self) -> usize {
        4 + self.ally_has_shields() as usize
    }

    /// Length of one enemy's block of the state: health, x, y (+ shield).
    pub fn enemy_state_len(&self) -> usize {
        3 + self.enemy_has_shields() as usize
    }

    /// Length of the state: allies, then last actions (one-hot), then enemies.
    pub fn state_dim(&self) -> usize {
        let (a, e) = (self.n_agents(), self.n_enemies());
        a * self.ally_state_len() + a * self.n_actions() + e * self.enemy_state_len()
    }

    /// Length of one agent's observation: 4 move bits, a block per enemy (5, + shield), a
    /// block per other ally (5, + shield), own health (+ shield).
    pub fn obs_dim(&self) -> usize {
        let (a, e) = (self.n_agents(), self.n_enemies());
        let (sa, se) = (
            self.ally_has_shields() as usize,
            self.enemy_has_shields() as usize,
        );
        4 + e * (5 + se) + (a - 1) * (5 + sa) + 1 + sa
    }
}

/// Marks a once-only key as seen, or reports it as a duplicate.
fn once(seen: &mut bool, key: &'static str) -> Result<(), ScenarioErrorKind> {
    if core::mem::replace(seen, true) {
        Err(ScenarioErrorKind::DuplicateKey(key))
    } else {
        Ok(())
    }
}

fn parse_int(s: &str) -> Result<u32, ScenarioErrorKind> {
    s.parse::<u32>()
        .map_err(|_| ScenarioErrorKind::BadNumber(Token::new(s)))
}

fn parse_f32(s: &str) -> Result<f32, ScenarioErrorKind> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(ScenarioErrorKind::BadNumber(Token::new(s))),
    }
}

/// A piece of the scenario text quoted in an error: its first [`Token::CAPACITY`] bytes
/// (cut at a character boundary).
#[derive(Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Token {
    bytes: [u8; Token::CAPACITY],
    len: u8,
    truncated: bool,
}

impl Token {
    /// The most bytes a token keeps.
    pub const CAPACITY: usize = 24;

    fn new(s: &str) -> Token {
        let mut len = s.len().min(Self::CAPACITY);
        while !s.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0; Self::CAPACITY];
        bytes[..len].copy_from_slice(&s.as_bytes()[..len]);
        Token {
            bytes,
            len: len as u8,
            truncated: len < s.len(),
        }
    }

    /// The text kept (possibly the start of a longer token).
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or("")
    }
}

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())?;
        if self.truncated {
            f.write_str("...")?;
        }
        Ok(())
    }
}

/// What is wrong in a scenario text.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ScenarioErrorKind {
    /// The line does not have the expected shape.
    Syntax {
        /// The shape the line should have.
        expected: &'static str,
    },
    /// A key the format does not have.
    UnknownKey(Token),
    /// A once-only key (`name`, `limit`, `attack`, `auto_acquire`) given again.
    DuplicateKey(&'static str),
    /// A required key never given (`name`, `limit`, `attack`, `ally`, `enemy`).
    MissingKey(&'static str),
    /// A unit kind that does not exist.
    UnknownUnitKind(Token),
    /// Not a number (or not an integer where one is needed, or not finite).
    BadNumber(Token),
    /// An empty, too long or oddly spelled name.
    BadName(Token),
    /// An episode limit of 0.
    ZeroLimit,
    /// A group of 0 units.
    ZeroCount,
    /// The group would take the side beyond its maximum.
    TooManyUnits {
        /// The side.
        side: Side,
        /// Its maximum, [`MAX_ALLIES`] or [`MAX_ENEMIES`].
        max: usize,
    },
    /// The attack point, or a unit of the group as laid out, is not on the map.
    OffMap {
        /// The point's x.
        x: f32,
        /// The point's y.
        y: f32,
    },
    /// The state would have more dimensions than [`MAX_STATE_DIM`] (on the `ally` or `enemy`
    /// line that takes it over).
    StateTooLarge {
        /// The scenario's state length.
        dims: usize,
    },
}

impl fmt::Display for ScenarioErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ScenarioErrorKind::*;
        match self {
            Syntax { expected } => write!(f, "expected {expected}"),
            UnknownKey(k) => write!(
                f,
                "unknown key `{k}` (known: name, limit, attack, ally, enemy, auto_acquire)"
            ),
            DuplicateKey(k) => write!(f, "`{k}` given twice"),
            MissingKey(k) => write!(f, "missing key `{k}`"),
            UnknownUnitKind(k) => write!(
                f,
                "unknown unit kind `{k}` (known: marine, stalker, spine_crawler)"
            ),
            BadNumber(t) => write!(f, "`{t}` is not a valid number here"),
            BadName(t) => write!(
                f,
                "bad name `{t}` (1 to {MAX_NAME_LEN} characters of A-Z a-z 0-9 _ - .)"
            ),
            ZeroLimit => f.write_str("the episode limit must be at least 1"),
            ZeroCount => f.write_str("a group needs at least one unit"),
            TooManyUnits { side, max } => write!(f, "more than {max} units on the {side} side"),
            OffMap { x, y } => write!(
                f,
                "({x}, {y}) is off the {MAP_SIZE} x {MAP_SIZE} map (a unit must lie wholly on it)"
            ),
            StateTooLarge { dims } => write!(
                f,
                "the state would have {dims} dimensions, more than {MAX_STATE_DIM}"
            ),
        }
    }
}

/// Why a scenario text was refused: the problem and its 1-based line, if it has one.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ScenarioError {
    /// The line of the problem; `None` for the text as a whole (a missing key).
    pub line: Option<usize>,
    /// The problem.
    pub kind: ScenarioErrorKind,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.kind),
            None => write!(f, "{}", self.kind),
        }
    }
}

impl core::error::Error for ScenarioError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses_under_its_own_name() {
        for (name, text) in BUILTIN {
            let s = Scenario::parse(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name(), name);
            assert_eq!(Scenario::builtin(name), Some(s));
        }
        assert_eq!(Scenario::builtin("27m_vs_30m"), None);
    }

    #[test]
    fn the_shipped_example_parses() {
        let text = include_str!("../../scenarios/examples/5m_vs_6m.scn");
        let s = Scenario::parse(text).unwrap();
        assert_eq!(
            (s.name(), s.episode_limit(), s.n_agents(), s.n_enemies()),
            ("5m_vs_6m", 70, 5, 6)
        );
        assert_eq!((s.state_dim(), s.n_actions(), s.obs_dim()), (98, 12, 55));
        assert!(s
            .allies()
            .iter()
            .chain(s.enemies())
            .all(|u| u.kind == UnitKind::Marine));
        assert_eq!(s.attack_point(), (9.0, 16.0));
    }

    #[test]
    fn token_cuts_at_a_char_boundary() {
        let t = Token::new("ééééééééééééééééééé"); // 38 bytes
        assert_eq!(t.as_str().len(), 24);
        assert_eq!(format!("{t}"), format!("{}...", "é".repeat(12)));
    }

    #[test]
    fn grid_layout_of_three() {
        let s = Scenario::parse(
            "name = t\nlimit = 1\nattack = 0 0\nally = 3 marine at 9 16\nenemy = 3 marine at 23 16",
        )
        .unwrap();
        let p = 0.8;
        let a: Vec<_> = s.allies().iter().map(|u| (u.x, u.y)).collect();
        assert_eq!(
            a,
            [
                (9.0 - p / 2.0, 16.0 - p / 2.0),
                (9.0 + p / 2.0, 16.0 - p / 2.0),
                (9.0 - p / 2.0, 16.0 + p / 2.0)
            ]
        );
        // Point-symmetric about (16, 16), unit by unit.
        for (a, e) in s.allies().iter().zip(s.enemies()) {
            assert!((a.x + e.x - 32.0).abs() < 1e-5 && (a.y + e.y - 32.0).abs() < 1e-5);
        }
    }
}
