//! A simulated message link between the world and one agent's node, with seeded faults.
//!
//! Time is counted in environment steps. A message sent at step `t` is delivered at the
//! start of step `t + d`, where the delay `d` is 0 unless the link delays it (then uniform in
//! `1..=max_delay`); it may instead be dropped, or delivered twice (the copy with its own
//! delay). Messages due at the same step arrive in a random order, so delays also reorder.
//! Every decision is drawn from the link's own seeded generator: a run is reproducible.

use isa_core::rng::Rng;

/// What can go wrong on a link, per message (probabilities in `[0, 1]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Chance that a message is lost.
    pub drop: f32,
    /// Chance that a message is delayed by 1 to `max_delay` steps.
    pub delay: f32,
    /// Longest delay, in steps.
    pub max_delay: u32,
    /// Chance that a message is delivered twice.
    pub duplicate: f32,
    /// Chance, per node and step, that the node restarts and loses its recurrent state.
    pub restart: f32,
}

impl Faults {
    /// No faults at all.
    pub const NONE: Faults = Faults {
        drop: 0.0,
        delay: 0.0,
        max_delay: 0,
        duplicate: 0.0,
        restart: 0.0,
    };

    /// Checks every probability is in `[0, 1]` and a delay has somewhere to go.
    pub fn validate(&self) -> Result<(), FaultError> {
        for (name, p) in [
            ("drop", self.drop),
            ("delay", self.delay),
            ("duplicate", self.duplicate),
            ("restart", self.restart),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(FaultError::NotAProbability { name, value: p });
            }
        }
        if self.delay > 0.0 && self.max_delay == 0 {
            return Err(FaultError::DelayWithoutMaxDelay);
        }
        Ok(())
    }
}

/// Why [`Faults::validate`] refused a set of faults.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum FaultError {
    /// A fault's probability is outside `[0, 1]` (or not a number).
    NotAProbability {
        /// The fault: `drop`, `delay`, `duplicate` or `restart`.
        name: &'static str,
        /// Its probability as given.
        value: f32,
    },
    /// Messages may be delayed, but by at most 0 steps.
    DelayWithoutMaxDelay,
}

impl core::fmt::Display for FaultError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FaultError::NotAProbability { name, value } => {
                write!(f, "fault probability {name} = {value} is not in [0, 1]")
            }
            FaultError::DelayWithoutMaxDelay => {
                f.write_str("a delay probability needs --max-delay of at least 1")
            }
        }
    }
}

impl std::error::Error for FaultError {}

/// The faults in force, as a reader wants them: `none`, or the non-zero ones
/// (`drop 0.1, delay 0.05 (1 to 3 steps)`), each rate as given.
impl core::fmt::Display for Faults {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut parts = Vec::new();
        if self.drop > 0.0 {
            parts.push(format!("drop {}", self.drop));
        }
        if self.delay > 0.0 {
            parts.push(format!(
                "delay {} (1 to {} steps)",
                self.delay, self.max_delay
            ));
        }
        if self.duplicate > 0.0 {
            parts.push(format!("duplicate {}", self.duplicate));
        }
        if self.restart > 0.0 {
            parts.push(format!("restart {}", self.restart));
        }
        if parts.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&parts.join(", "))
        }
    }
}

/// What a link did to the messages sent over it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Messages sent.
    pub sent: u64,
    /// Messages lost.
    pub dropped: u64,
    /// Messages delayed.
    pub delayed: u64,
    /// Extra copies delivered.
    pub duplicated: u64,
    /// Messages delivered (copies included).
    pub delivered: u64,
}

/// One direction of one link.
#[derive(Debug)]
pub struct Link<M> {
    faults: Faults,
    rng: Rng,
    /// In flight: (delivery step, random tie-break, message).
    in_flight: Vec<(u64, u32, M)>,
    /// What happened so far.
    pub stats: LinkStats,
}

impl<M: Clone> Link<M> {
    /// A link with `faults`, its randomness from stream `stream` of `seed` (one stream per
    /// link, so that no two links of any two seeds share their draws).
    pub fn new(faults: Faults, seed: u64, stream: u64) -> Self {
        Link {
            faults,
            rng: Rng::with_stream(seed, stream),
            in_flight: Vec::new(),
            stats: LinkStats::default(),
        }
    }

    fn delay(&mut self) -> u64 {
        if self.faults.delay > 0.0 && self.rng.next_f32() < self.faults.delay {
            self.stats.delayed += 1;
            1 + self.rng.below(self.faults.max_delay) as u64
        } else {
            0
        }
    }

    /// Sends `msg` at step `now`.
    pub fn send(&mut self, now: u64, msg: M) {
        self.stats.sent += 1;
        if self.faults.drop > 0.0 && self.rng.next_f32() < self.faults.drop {
            self.stats.dropped += 1;
            return;
        }
        let copies = if self.faults.duplicate > 0.0 && self.rng.next_f32() < self.faults.duplicate {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            let at = now + self.delay();
            let key = self.rng.next_u32();
            self.in_flight.push((at, key, msg.clone()));
        }
    }

    /// The messages due at step `now` (or earlier), in arrival order.
    pub fn deliver(&mut self, now: u64) -> Vec<M> {
        let mut due: Vec<(u64, u32, M)> = Vec::new();
        let mut k = 0;
        while k < self.in_flight.len() {
            if self.in_flight[k].0 <= now {
                due.push(self.in_flight.swap_remove(k));
            } else {
                k += 1;
            }
        }
        due.sort_by_key(|&(at, key, _)| (at, key));
        self.stats.delivered += due.len() as u64;
        due.into_iter().map(|(_, _, m)| m).collect()
    }
}
