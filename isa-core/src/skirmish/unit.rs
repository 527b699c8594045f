//! Unit kinds, their statistics, and one unit's mutable combat state.
//!
//! The statistics are StarCraft II's Legacy of the Void values as SMAClite uses them
//! (`shared/spec/skirmish.md`). A hit of attacker kind `a` on a target of kind `t` carries
//! [`UnitKind::hit_amount`]`(a, t)` = damage + bonus (the bonus only against the attribute it
//! names); the target's shields absorb first, and armor is subtracted from the part that
//! reaches hit points, never below 0.
//!
//! ```
//! use isa_core::skirmish::UnitKind;
//! assert_eq!(UnitKind::Stalker.stats().radius(), 0.625);
//! assert_eq!(UnitKind::hit_amount(UnitKind::Stalker, UnitKind::SpineCrawler), 18.0);
//! assert_eq!(UnitKind::hit_amount(UnitKind::Stalker, UnitKind::Marine), 13.0);
//! assert_eq!(UnitKind::from_name("spine_crawler"), Some(UnitKind::SpineCrawler));
//! ```

use core::fmt;

/// Unit attributes, as a bit set (bonuses name the attribute they apply against).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Attributes(pub u8);

impl Attributes {
    /// No attribute.
    pub const NONE: Attributes = Attributes(0);
    /// Light (marine).
    pub const LIGHT: Attributes = Attributes(1);
    /// Armored (stalker, spine crawler).
    pub const ARMORED: Attributes = Attributes(2);
    /// Biological (marine, spine crawler).
    pub const BIOLOGICAL: Attributes = Attributes(4);
    /// Mechanical (stalker).
    pub const MECHANICAL: Attributes = Attributes(8);
    /// Structure (spine crawler).
    pub const STRUCTURE: Attributes = Attributes(16);

    /// The union of two sets.
    pub const fn with(self, other: Attributes) -> Attributes {
        Attributes(self.0 | other.0)
    }

    /// Whether every attribute of `other` is in `self` (and `other` is not empty).
    pub const fn contains(self, other: Attributes) -> bool {
        other.0 != 0 && self.0 & other.0 == other.0
    }
}

/// The fixed statistics of a unit kind. Times in seconds, distances in map units, speeds in
/// map units per second.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct UnitStats {
    /// Maximum (and initial) hit points.
    pub hp: f32,
    /// Maximum (and initial) shields; 0 for units without shields.
    pub shield: f32,
    /// Armor, subtracted from the part of a hit that reaches hit points.
    pub armor: f32,
    /// Damage of one attack.
    pub damage: f32,
    /// Extra damage against targets that have [`bonus_vs`](Self::bonus_vs).
    pub bonus: f32,
    /// The attribute the bonus applies against ([`Attributes::NONE`]: no bonus).
    pub bonus_vs: Attributes,
    /// Time between two attacks.
    pub cooldown: f32,
    /// Attack range, between the two units' edges (centre distance minus both radii).
    pub range: f32,
    /// Walking speed; 0 for static units.
    pub speed: f32,
    /// Diameter; the radius is half of it.
    pub size: f32,
    /// The kind's attributes.
    pub attributes: Attributes,
    /// Hit points regenerated per second, always (0 for none).
    pub regen: f32,
    /// The enemy AI's target scan range (plus the candidate target's radius).
    pub scan_range: f32,
}

impl UnitStats {
    /// Half the size.
    #[inline]
    pub const fn radius(&self) -> f32 {
        self.size * 0.5
    }

    /// Whether the kind has shields (and so a shield feature in observations and state).
    #[inline]
    pub const fn has_shield(&self) -> bool {
        self.shield > 0.0
    }

    /// Whether the kind cannot move (speed 0): separation never pushes it.
    #[inline]
    pub const fn is_static(&self) -> bool {
        self.speed <= 0.0
    }
}

const MARINE: UnitStats = UnitStats {
    hp: 45.0,
    shield: 0.0,
    armor: 0.0,
    damage: 6.0,
    bonus: 0.0,
    bonus_vs: Attributes::NONE,
    cooldown: 0.61,
    range: 5.0,
    speed: 3.15,
    size: 0.75,
    attributes: Attributes::LIGHT.with(Attributes::BIOLOGICAL),
    regen: 0.0,
    scan_range: 5.0,
};

const STALKER: UnitStats = UnitStats {
    hp: 80.0,
    shield: 80.0,
    armor: 1.0,
    damage: 13.0,
    bonus: 5.0,
    bonus_vs: Attributes::ARMORED,
    cooldown: 1.34,
    range: 6.0,
    speed: 4.13,
    size: 1.25,
    attributes: Attributes::ARMORED.with(Attributes::MECHANICAL),
    regen: 0.0,
    scan_range: 5.0,
};

const SPINE_CRAWLER: UnitStats = UnitStats {
    hp: 300.0,
    shield: 0.0,
    armor: 2.0,
    damage: 25.0,
    bonus: 5.0,
    bonus_vs: Attributes::ARMORED,
    cooldown: 1.32,
    range: 7.0,
    speed: 0.0,
    size: 1.0,
    attributes: Attributes::ARMORED
        .with(Attributes::BIOLOGICAL)
        .with(Attributes::STRUCTURE),
    regen: 0.38,
    scan_range: 10.0,
};

/// A kind of unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum UnitKind {
    /// Terran marine: light, biological, ranged, fast firing.
    Marine,
    /// Protoss stalker: armored, mechanical, shielded.
    Stalker,
    /// Zerg spine crawler: a static, regenerating armored structure.
    SpineCrawler,
}

impl UnitKind {
    /// Every kind, in declaration order.
    pub const ALL: [UnitKind; 3] = [UnitKind::Marine, UnitKind::Stalker, UnitKind::SpineCrawler];

    /// The name scenario files use: `marine`, `stalker`, `spine_crawler`.
    pub const fn name(self) -> &'static str {
        match self {
            UnitKind::Marine => "marine",
            UnitKind::Stalker => "stalker",
            UnitKind::SpineCrawler => "spine_crawler",
        }
    }

    /// The kind called `s` (exactly as [`name`](Self::name) spells it).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }

    /// The kind's statistics.
    #[inline]
    pub const fn stats(self) -> &'static UnitStats {
        match self {
            UnitKind::Marine => &MARINE,
            UnitKind::Stalker => &STALKER,
            UnitKind::SpineCrawler => &SPINE_CRAWLER,
        }
    }

    /// The amount one attack of `attacker` carries against `target`: damage, plus the bonus
    /// if the target has the attribute the bonus names. Shields and armor are not applied.
    #[inline]
    pub const fn hit_amount(attacker: UnitKind, target: UnitKind) -> f32 {
        let a = attacker.stats();
        if target.stats().attributes.contains(a.bonus_vs) {
            a.damage + a.bonus
        } else {
            a.damage
        }
    }
}

impl fmt::Display for UnitKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a unit is doing this agent step.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Order {
    /// Stand still and do not attack (an ally's "stop", or a dead unit).
    Stop,
    /// Walk to the point `(x, y)` and stand there (an ally's move action).
    Move {
        /// Target x.
        x: f32,
        /// Target y.
        y: f32,
    },
    /// Attack enemy `j` (an ally's attack action): walk toward it until in range, then
    /// fire whenever the cooldown is 0.
    Attack(u8),
    /// The enemy AI: walk toward `(x, y)`, engaging targets it finds on the way.
    AttackMove {
        /// Attack point x.
        x: f32,
        /// Attack point y.
        y: f32,
    },
}

/// Marker of "no target" in [`Unit`]'s target field.
pub(crate) const NO_TARGET: u8 = u8::MAX;

/// One unit on the map: its kind, position and combat state. Read-only outside the crate
/// (for renderers and reports); [`Skirmish`](super::Skirmish) steps it.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Unit {
    pub(crate) kind: UnitKind,
    pub(crate) x: f32,
    pub(crate) y: f32,
    pub(crate) hp: f32,
    pub(crate) shield: f32,
    /// Seconds until the next attack is possible.
    pub(crate) cooldown: f32,
    /// Ticks until shields regenerate again.
    pub(crate) shield_delay: u16,
    pub(crate) order: Order,
    /// The enemy AI's current target (an ally index), an ally's auto-acquired one on stop (an
    /// enemy index, `auto_acquire = on`), or `NO_TARGET`.
    pub(crate) target: u8,
}

impl Unit {
    /// A unit of `kind` at `(x, y)` with full hit points and shields, ready to fire.
    pub(crate) const fn new(kind: UnitKind, x: f32, y: f32) -> Self {
        let s = kind.stats();
        Unit {
            kind,
            x,
            y,
            hp: s.hp,
            shield: s.shield,
            cooldown: 0.0,
            shield_delay: 0,
            order: Order::Stop,
            target: NO_TARGET,
        }
    }

    /// The unit's kind.
    pub const fn kind(&self) -> UnitKind {
        self.kind
    }

    /// Centre position `(x, y)` in map units. A dead unit keeps the position it died at.
    pub const fn position(&self) -> (f32, f32) {
        (self.x, self.y)
    }

    /// Current hit points (0 once dead).
    pub const fn hp(&self) -> f32 {
        self.hp
    }

    /// Current shields.
    pub const fn shield(&self) -> f32 {
        self.shield
    }

    /// Seconds until the unit may attack again (0: ready).
    pub const fn cooldown(&self) -> f32 {
        self.cooldown
    }

    /// Whether the unit is alive (hit points above 0).
    pub const fn is_alive(&self) -> bool {
        self.hp > 0.0
    }

    /// The unit's current order.
    pub const fn order(&self) -> Order {
        self.order
    }

    /// The index of the unit it is attacking on the other side, if any: for an ally, the
    /// enemy of its attack order, or on stop the enemy it auto-acquired (`auto_acquire =
    /// on`); for an enemy, the ally the AI has locked on.
    pub const fn target(&self) -> Option<usize> {
        match self.order {
            Order::Attack(j) => Some(j as usize),
            Order::Stop if self.target != NO_TARGET => Some(self.target as usize),
            Order::AttackMove { .. } if self.target != NO_TARGET => Some(self.target as usize),
            _ => None,
        }
    }

    /// Applies one hit carrying `amount`: shields absorb first, armor is subtracted from the
    /// rest (never below 0), hit points never go below 0. A hit on a shielded kind restarts
    /// the shield regeneration delay. Returns the hit points and shields removed.
    #[inline]
    pub(crate) fn take_hit(&mut self, amount: f32, delay_ticks: u16) -> f32 {
        let s = self.kind.stats();
        if s.has_shield() {
            self.shield_delay = delay_ticks;
        }
        let absorbed = if amount < self.shield {
            amount
        } else {
            self.shield
        };
        self.shield -= absorbed;
        let through = amount - absorbed - s.armor;
        let through = if through > 0.0 { through } else { 0.0 };
        let dealt = if through < self.hp { through } else { self.hp };
        self.hp -= dealt;
        absorbed + dealt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_table() {
        let m = UnitKind::Marine.stats();
        assert_eq!((m.hp, m.shield, m.armor, m.damage), (45.0, 0.0, 0.0, 6.0));
        assert_eq!(
            (m.cooldown, m.range, m.speed, m.radius()),
            (0.61, 5.0, 3.15, 0.375)
        );
        let s = UnitKind::Stalker.stats();
        assert_eq!((s.hp, s.shield, s.armor, s.damage), (80.0, 80.0, 1.0, 13.0));
        assert_eq!(
            (s.cooldown, s.range, s.speed, s.radius()),
            (1.34, 6.0, 4.13, 0.625)
        );
        let c = UnitKind::SpineCrawler.stats();
        assert_eq!((c.hp, c.shield, c.armor, c.damage), (300.0, 0.0, 2.0, 25.0));
        assert_eq!(
            (c.cooldown, c.range, c.speed, c.radius()),
            (1.32, 7.0, 0.0, 0.5)
        );
        assert_eq!((c.regen, c.scan_range), (0.38, 10.0));
        assert!(c.is_static() && !m.is_static());
        assert!(c.attributes.contains(Attributes::STRUCTURE));
        assert!(!Attributes::LIGHT.contains(Attributes::NONE));
    }

    #[test]
    fn bonus_only_against_armored() {
        use UnitKind::*;
        assert_eq!(UnitKind::hit_amount(Marine, Stalker), 6.0);
        assert_eq!(UnitKind::hit_amount(Stalker, Stalker), 18.0);
        assert_eq!(UnitKind::hit_amount(Stalker, Marine), 13.0);
        assert_eq!(UnitKind::hit_amount(SpineCrawler, Stalker), 30.0);
        assert_eq!(UnitKind::hit_amount(SpineCrawler, Marine), 25.0);
    }

    #[test]
    fn shields_absorb_first_then_armor_on_the_rest() {
        let mut s = Unit::new(UnitKind::Stalker, 0.0, 0.0);
        // 18 on 80 shields: all absorbed, armor does not apply.
        assert_eq!(s.take_hit(18.0, 160), 18.0);
        assert_eq!((s.shield, s.hp, s.shield_delay), (62.0, 80.0, 160));
        s.shield = 10.0;
        // 10 absorbed, 8 - 1 armor = 7 reach hp.
        assert_eq!(s.take_hit(18.0, 160), 17.0);
        assert_eq!((s.shield, s.hp), (0.0, 73.0));
        // 6 - 1 = 5 on hp once shields are gone.
        s.take_hit(6.0, 160);
        assert_eq!(s.hp, 68.0);
    }

    #[test]
    fn armor_never_heals_and_hp_never_negative() {
        let mut c = Unit::new(UnitKind::SpineCrawler, 0.0, 0.0);
        assert_eq!(c.take_hit(1.0, 160), 0.0);
        assert_eq!((c.hp, c.shield_delay), (300.0, 0));
        let mut m = Unit::new(UnitKind::Marine, 0.0, 0.0);
        m.hp = 4.0;
        assert_eq!(m.take_hit(25.0, 160), 4.0);
        assert_eq!(m.hp, 0.0);
        assert!(!m.is_alive());
    }
}
