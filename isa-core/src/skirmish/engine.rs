//! One engine tick: timers, a shuffled acting order, targeting, fire or walk, separation and
//! clamping (the order and rules are in the module docs of [`super`]).

use super::unit::{Order, UnitKind, NO_TARGET};
use super::TICK_SECONDS;
use super::{Skirmish, MAP_SIZE, MAX_UNITS, SHIELD_REGEN_DELAY_TICKS, SHIELD_REGEN_PER_SECOND};

/// Identity permutation, the start of each tick's shuffle.
const IDENTITY: [u8; MAX_UNITS] = {
    let mut p = [0u8; MAX_UNITS];
    let mut i = 0;
    while i < MAX_UNITS {
        p[i] = i as u8;
        i += 1;
    }
    p
};

impl Skirmish {
    /// Advances the battle by one tick of 1/16 s.
    pub(super) fn tick(&mut self) {
        let n = self.n_units();
        let na = self.n_allies as usize;

        // (a) Timers and regeneration.
        for u in &mut self.units[..n] {
            if !u.is_alive() {
                continue;
            }
            let s = u.kind.stats();
            u.cooldown = (u.cooldown - TICK_SECONDS).max(0.0);
            if s.has_shield() {
                u.shield_delay = u.shield_delay.saturating_sub(1);
                if u.shield_delay == 0 && u.shield < s.shield {
                    u.shield = (u.shield + SHIELD_REGEN_PER_SECOND * TICK_SECONDS).min(s.shield);
                }
            }
            if s.regen > 0.0 && u.hp < s.hp {
                u.hp = (u.hp + s.regen * TICK_SECONDS).min(s.hp);
            }
        }

        // (b) A fresh uniformly random acting order (Fisher-Yates).
        let mut order = IDENTITY;
        for k in (1..n).rev() {
            let j = self.rng.below(k as u32 + 1) as usize;
            order.swap(k, j);
        }

        // (c) Each living unit acts once.
        for &i in &order[..n] {
            let i = i as usize;
            if !self.units[i].is_alive() {
                continue;
            }
            if i < na {
                self.act_ally(i);
            } else {
                self.act_enemy(i);
            }
        }

        // (d) Separation and (e) clamping.
        self.separate_and_clamp();
    }

    /// Ally `i` carries out its order.
    fn act_ally(&mut self, i: usize) {
        match self.units[i].order {
            Order::Stop if self.scenario.auto_acquire() => self.auto_acquire(i),
            Order::Stop | Order::AttackMove { .. } => {}
            Order::Move { x, y } => self.walk(i, x, y),
            Order::Attack(j) => {
                let t = self.n_allies as usize + j as usize;
                if self.units[t].is_alive() {
                    self.engage(i, t);
                } else {
                    self.units[i].order = Order::Stop;
                }
            }
        }
    }

    /// Ally `i`, on stop in a scenario with `auto_acquire = on`, keeps its target while it
    /// lives and stays in reach, else takes the closest living enemy in reach (the lowest
    /// index on ties), and fires at it when its cooldown is 0. It never walks.
    fn auto_acquire(&mut self, i: usize) {
        let na = self.n_allies as usize;
        let mut t = self.units[i].target;
        if t != NO_TARGET {
            let g = na + t as usize;
            if !(self.units[g].is_alive() && self.in_reach(i, g)) {
                t = NO_TARGET;
            }
        }
        if t == NO_TARGET {
            let mut best_d2 = f32::INFINITY;
            let me = &self.units[i];
            for (j, e) in self.units[na..self.n_units()].iter().enumerate() {
                let (dx, dy) = (e.x - me.x, e.y - me.y);
                let d2 = dx * dx + dy * dy;
                if e.is_alive() && d2 < best_d2 && self.in_reach(i, na + j) {
                    t = j as u8;
                    best_d2 = d2;
                }
            }
        }
        self.units[i].target = t;
        if t != NO_TARGET && self.units[i].cooldown <= 0.0 {
            self.fire(i, na + t as usize);
        }
    }

    /// Enemy `i` (global index) runs the AI: keep or drop its target, scan, engage or walk.
    fn act_enemy(&mut self, i: usize) {
        let mut t = self.units[i].target;
        if t != NO_TARGET && !(self.units[t as usize].is_alive() && self.in_reach(i, t as usize)) {
            t = NO_TARGET;
        }
        if t == NO_TARGET {
            t = self.scan(i);
        }
        self.units[i].target = t;
        if t != NO_TARGET {
            self.engage(i, t as usize);
        } else if let Order::AttackMove { x, y } = self.units[i].order {
            self.walk(i, x, y);
        }
    }

    /// The closest living ally that enemy `i` sees within its scan range (+ the ally's
    /// radius) or that is ordered to attack it; `NO_TARGET` if none. Ties: lowest index.
    fn scan(&self, i: usize) -> u8 {
        let e = &self.units[i];
        let me = (i - self.n_allies as usize) as u8;
        let scan = e.kind.stats().scan_range;
        let (mut best, mut best_d2) = (NO_TARGET, f32::INFINITY);
        for (a, u) in self.allies().iter().enumerate() {
            if !u.is_alive() {
                continue;
            }
            let (dx, dy) = (u.x - e.x, u.y - e.y);
            let d2 = dx * dx + dy * dy;
            let r = scan + u.kind.stats().radius();
            let attacking = matches!(u.order, Order::Attack(j) if j == me);
            if (d2 <= r * r || attacking) && d2 < best_d2 {
                best = a as u8;
                best_d2 = d2;
            }
        }
        best
    }

    /// Whether unit `t` is within unit `i`'s attack range (centre distance <= range + both
    /// radii).
    #[inline]
    fn in_reach(&self, i: usize, t: usize) -> bool {
        let (a, b) = (&self.units[i], &self.units[t]);
        let reach = a.kind.stats().range + a.kind.stats().radius() + b.kind.stats().radius();
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        dx * dx + dy * dy <= reach * reach
    }

    /// Unit `i` fights living unit `t`: fires if in range and ready, stands if in range and
    /// cooling down, walks toward it otherwise.
    fn engage(&mut self, i: usize, t: usize) {
        if self.in_reach(i, t) {
            if self.units[i].cooldown <= 0.0 {
                self.fire(i, t);
            }
        } else {
            let (x, y) = (self.units[t].x, self.units[t].y);
            self.walk(i, x, y);
        }
    }

    /// Unit `i` hits unit `t` once.
    fn fire(&mut self, i: usize, t: usize) {
        let kind: UnitKind = self.units[i].kind;
        self.units[i].cooldown = kind.stats().cooldown;
        let target = &mut self.units[t];
        target.take_hit(
            UnitKind::hit_amount(kind, target.kind),
            SHIELD_REGEN_DELAY_TICKS,
        );
        if !target.is_alive() {
            target.shield = 0.0;
            target.target = NO_TARGET;
            if !matches!(target.order, Order::AttackMove { .. }) {
                target.order = Order::Stop;
            }
            let na = self.n_allies as usize;
            if t < na {
                self.allies_alive -= 1;
            } else {
                self.enemies_alive -= 1;
                // Attack orders on the dead enemy become stop at once (so a renderer never
                // sees an ally aiming at a corpse).
                let j = (t - na) as u8;
                let dead = Order::Attack(j);
                for a in &mut self.units[..na] {
                    if a.order == dead {
                        a.order = Order::Stop;
                    }
                    // An auto-acquired target (`auto_acquire = on`) is dropped too.
                    if a.target == j {
                        a.target = NO_TARGET;
                    }
                }
            }
        }
    }

    /// Unit `i` walks toward `(x, y)` for one tick, never past it.
    #[inline]
    fn walk(&mut self, i: usize, x: f32, y: f32) {
        let u = &mut self.units[i];
        let step = u.kind.stats().speed * TICK_SECONDS;
        if step <= 0.0 {
            return;
        }
        let (dx, dy) = (x - u.x, y - u.y);
        let d2 = dx * dx + dy * dy;
        if d2 <= step * step {
            u.x = x;
            u.y = y;
        } else {
            let k = step / libm::sqrtf(d2);
            u.x += dx * k;
            u.y += dy * k;
        }
    }

    /// One in-place pass over the pairs of living units in index order, pushing overlapping
    /// ones apart, then every living unit clamped to the map.
    ///
    /// The hot loop of a step: it works on compact copies of the living units' positions,
    /// radii and shares of a push (1 for a mobile unit, 0 for a static one), so the pair
    /// loop reads three small arrays; an overlapping pair costs one square root and one
    /// division.
    fn separate_and_clamp(&mut self) {
        let n = self.n_units();
        let mut idx = [0u8; MAX_UNITS];
        let (mut xs, mut ys) = ([0f32; MAX_UNITS], [0f32; MAX_UNITS]);
        let (mut rs, mut mobile) = ([0f32; MAX_UNITS], [false; MAX_UNITS]);
        let mut m = 0;
        for (i, u) in self.units[..n].iter().enumerate() {
            if u.is_alive() {
                let s = u.kind.stats();
                idx[m] = i as u8;
                xs[m] = u.x;
                ys[m] = u.y;
                rs[m] = s.radius();
                mobile[m] = !s.is_static();
                m += 1;
            }
        }
        for i in 0..m {
            for j in i + 1..m {
                let min = rs[i] + rs[j];
                let (dx, dy) = (xs[j] - xs[i], ys[j] - ys[i]);
                let d2 = dx * dx + dy * dy;
                if d2 >= min * min {
                    continue;
                }
                // Shares of the overlap: equal for two mobile units, all for the mobile
                // one against a static one, none for two static ones.
                let (si, sj) = match (mobile[i], mobile[j]) {
                    (true, true) => (0.5, 0.5),
                    (true, false) => (1.0, 0.0),
                    (false, true) => (0.0, 1.0),
                    (false, false) => continue,
                };
                let d = libm::sqrtf(d2);
                // Unit vector times the overlap: (dx, dy) * (min - d) / d; coincident
                // centres separate along x.
                let (px, py) = if d > 0.0 {
                    let k = (min - d) / d;
                    (dx * k, dy * k)
                } else {
                    (min, 0.0)
                };
                xs[i] -= px * si;
                ys[i] -= py * si;
                xs[j] += px * sj;
                ys[j] += py * sj;
            }
        }
        for k in 0..m {
            let u = &mut self.units[idx[k] as usize];
            let r = rs[k];
            u.x = xs[k].clamp(r, MAP_SIZE - r);
            u.y = ys[k].clamp(r, MAP_SIZE - r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Scenario, SkirmishOptions};
    use super::*;

    fn env(text: &str) -> Skirmish {
        Skirmish::new(&Scenario::parse(text).unwrap(), SkirmishOptions::default())
    }

    #[test]
    fn marine_fires_every_ten_ticks() {
        // A marine attacking a crawler 5 away (reach 5.875); the crawler answers every 22
        // ticks and kills it at tick 22, so look at ticks 0..22.
        let mut e = env("name = t\nlimit = 9\nattack = 20 16\n\
                         ally = 1 marine at 15 16\nenemy = 1 spine_crawler at 20 16");
        e.units[0].order = Order::Attack(0);
        let mut hits = Vec::new();
        let mut last = 300.0;
        for t in 0..22 {
            e.tick();
            if e.units[1].hp < last - 1.0 {
                hits.push(t);
            }
            last = e.units[1].hp;
        }
        assert_eq!(hits, [0, 10, 20]);
        assert_eq!(e.units[0].hp, 20.0);
        e.tick();
        assert!(!e.units[0].is_alive());
    }

    #[test]
    fn shield_regeneration_starts_160_ticks_after_a_hit() {
        let mut e = env("name = t\nlimit = 9\nattack = 3 3\n\
                         ally = 1 stalker at 5 5\nenemy = 1 marine at 30 30");
        e.units[0].shield = 50.0;
        e.units[0].take_hit(0.0, SHIELD_REGEN_DELAY_TICKS);
        e.units[0].order = Order::Stop;
        e.units[1].order = Order::Stop;
        for _ in 0..159 {
            e.tick();
        }
        assert_eq!(e.units[0].shield, 50.0);
        e.tick();
        assert_eq!(e.units[0].shield, 50.125);
        for _ in 0..16 {
            e.tick();
        }
        assert_eq!(e.units[0].shield, 52.125);
    }

    #[test]
    fn coincident_units_separate_along_x() {
        let mut e = env("name = t\nlimit = 9\nattack = 10 10\n\
                         ally = 1 marine at 10 10\nally = 1 marine at 10 10\n\
                         enemy = 1 marine at 30 30");
        e.units[2].order = Order::Stop;
        e.tick();
        assert_eq!(e.units[0].position(), (9.625, 10.0));
        assert_eq!(e.units[1].position(), (10.375, 10.0));
    }

    #[test]
    fn sizes_match_the_docs() {
        let (env, scenario) = (
            core::mem::size_of::<Skirmish>(),
            core::mem::size_of::<Scenario>(),
        );
        assert!((1_500..1_800).contains(&env), "{env}");
        assert!((400..500).contains(&scenario), "{scenario}");
    }
}
