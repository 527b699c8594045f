//! The multi-agent task interface.
//!
//! A task is a deterministic, fixed-size simulation of `n` agents that act simultaneously once
//! per step. It exposes each agent's observation, the global state, which actions each agent
//! may take ([`ActionMask`]), a team reward, a success flag and a step limit. The interface is
//! object-safe and allocation-free: observations and states are written into caller slices.
//!
//! ```
//! use isa_core::env::MultiAgentEnv;
//! use isa_core::grid::{GridTask, GridTaskKind};
//! use isa_core::rng::Rng;
//!
//! let mut env = GridTask::new(GridTaskKind::Navigation, 3).unwrap();
//! let mut rng = Rng::new(0);
//! env.reset(0);
//! let mut actions = [0u8; 3];
//! loop {
//!     for (i, a) in actions.iter_mut().enumerate() {
//!         *a = env.avail_actions(i).sample(&mut rng);
//!     }
//!     let out = env.step(&actions).unwrap();
//!     if out.done {
//!         break;
//!     }
//! }
//! assert!(env.is_done());
//! ```

use core::fmt;

use crate::rng::Rng;
use crate::LenMismatch;

/// The set of actions an agent may take now: bit `a` set means action `a` is available.
///
/// Holds up to 32 actions. All queries are constant time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ActionMask(pub u32);

impl ActionMask {
    /// The largest number of actions a mask can describe.
    pub const CAPACITY: usize = 32;

    /// The mask with actions `0..n` available (`n` is capped at 32).
    pub const fn all(n: usize) -> Self {
        if n >= 32 {
            ActionMask(u32::MAX)
        } else {
            ActionMask((1u32 << n) - 1)
        }
    }

    /// Whether action `a` is available.
    #[inline]
    pub const fn contains(self, a: u8) -> bool {
        a < 32 && (self.0 >> a) & 1 == 1
    }

    /// The number of available actions.
    #[inline]
    pub const fn count(self) -> u32 {
        self.0.count_ones()
    }

    /// Whether no action is available.
    #[inline]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The `k`-th available action in ascending order, if there are more than `k`.
    #[inline]
    pub fn nth(self, k: u32) -> Option<u8> {
        if k >= self.count() {
            return None;
        }
        // Branch-free select: binary search on popcounts of halves.
        let (mut bits, mut k, mut pos) = (self.0, k, 0u32);
        let mut shift = 16;
        while shift > 0 {
            let low = bits & ((1u32 << shift) - 1);
            let c = low.count_ones();
            let go = (k >= c) as u32;
            pos += go * shift;
            k -= go * c;
            bits = if go == 1 { bits >> shift } else { low };
            shift /= 2;
        }
        Some(pos as u8)
    }

    /// The lowest available action, if any.
    #[inline]
    pub const fn first(self) -> Option<u8> {
        if self.0 == 0 {
            None
        } else {
            Some(self.0.trailing_zeros() as u8)
        }
    }

    /// An available action drawn uniformly with `rng`; action 0 if none is available.
    /// Uses exactly one [`Rng::below`] draw.
    #[inline]
    pub fn sample(self, rng: &mut Rng) -> u8 {
        let k = rng.below(self.count());
        self.nth(k).unwrap_or(0)
    }

    /// The available actions in ascending order.
    pub fn iter(self) -> impl Iterator<Item = u8> {
        let mut bits = self.0;
        core::iter::from_fn(move || {
            if bits == 0 {
                None
            } else {
                let a = bits.trailing_zeros() as u8;
                bits &= bits - 1;
                Some(a)
            }
        })
    }
}

/// What one step returned.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StepOutcome {
    /// The team reward of this step, the same for every agent.
    pub reward: f32,
    /// Whether the episode has ended (success, defeat or the step limit).
    pub done: bool,
    /// Whether the episode ended in success (the "battle won" flag).
    pub success: bool,
    /// Whether the episode ended on a true terminal state (success or defeat) rather than a
    /// time-out: learners must not bootstrap from a terminal state.
    pub terminal: bool,
}

/// Why a step was refused. The task's state is unchanged when a step fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum StepError {
    /// The episode has ended; call [`MultiAgentEnv::reset`] first.
    EpisodeOver,
    /// The action slice does not hold one action per agent.
    WrongActionCount(LenMismatch),
    /// An action index is not an action of this task at all (an action that exists but is
    /// merely unavailable is replaced as the task's rules say, and is not an error).
    ActionOutOfRange {
        /// The agent whose action is out of range.
        agent: usize,
        /// The action it was given.
        action: u8,
        /// The task's number of actions.
        n_actions: usize,
    },
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::EpisodeOver => f.write_str("the episode has ended; reset the task first"),
            StepError::WrongActionCount(e) => write!(f, "{e}"),
            StepError::ActionOutOfRange {
                agent,
                action,
                n_actions,
            } => write!(
                f,
                "agent {agent} got action {action}, but the task has actions 0..{n_actions}"
            ),
        }
    }
}

impl core::error::Error for StepError {}

/// A cooperative multi-agent task with fixed-size observations and state.
///
/// Contract:
/// - deterministic: the same `reset(seed)` and the same actions give the same trajectory;
/// - `step` takes one action per agent; an unavailable action is replaced by the task's rule
///   (usually "stay"), an out-of-range one is an error, and a step after the episode has
///   ended is [`StepError::EpisodeOver`];
/// - `write_obs` and `write_state` fill slices of exactly [`obs_dim`](Self::obs_dim) and
///   [`state_dim`](Self::state_dim) values, and report any other length as an error.
pub trait MultiAgentEnv {
    /// The number of agents.
    fn n_agents(&self) -> usize;
    /// The number of actions of each agent (actions are `0..n_actions`).
    fn n_actions(&self) -> usize;
    /// The length of one agent's observation.
    fn obs_dim(&self) -> usize;
    /// The length of the global state.
    fn state_dim(&self) -> usize;
    /// The step limit of an episode.
    fn episode_limit(&self) -> usize;
    /// Starts a new episode. Deterministic tasks ignore `seed`.
    fn reset(&mut self, seed: u64);
    /// Applies one joint action, `actions[i]` being agent `i`'s.
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError>;
    /// The actions agent `agent` may take in the current state (empty for an unknown agent).
    fn avail_actions(&self, agent: usize) -> ActionMask;
    /// Writes agent `agent`'s observation into `out` (length [`obs_dim`](Self::obs_dim)).
    fn write_obs(&self, agent: usize, out: &mut [f32]) -> Result<(), LenMismatch>;
    /// Writes the global state into `out` (length [`state_dim`](Self::state_dim)).
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch>;
    /// Steps taken in the current episode.
    fn steps(&self) -> usize;
    /// Whether the current episode has ended.
    fn is_done(&self) -> bool;
    /// Whether the current episode has ended in success.
    fn is_success(&self) -> bool;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_queries() {
        let m = ActionMask(0b10110);
        assert_eq!(m.count(), 3);
        assert!(m.contains(1) && m.contains(2) && m.contains(4));
        assert!(!m.contains(0) && !m.contains(3) && !m.contains(40));
        assert_eq!(m.nth(0), Some(1));
        assert_eq!(m.nth(2), Some(4));
        assert_eq!(m.nth(3), None);
        assert_eq!(m.first(), Some(1));
        let mut v = [0u8; 3];
        for (slot, a) in v.iter_mut().zip(m.iter()) {
            *slot = a;
        }
        assert_eq!(v, [1, 2, 4]);
        assert_eq!(ActionMask::all(5), ActionMask(0b11111));
        assert_eq!(ActionMask::all(32), ActionMask(u32::MAX));
        assert!(ActionMask(0).is_empty());
    }

    #[test]
    fn sample_only_available() {
        let mut rng = Rng::new(3);
        let m = ActionMask(0b101001);
        let mut seen = [0u32; 6];
        for _ in 0..3_000 {
            seen[m.sample(&mut rng) as usize] += 1;
        }
        assert_eq!(seen[1] + seen[2] + seen[4], 0);
        for a in [0, 3, 5] {
            assert!(seen[a] > 800, "{seen:?}");
        }
        assert_eq!(ActionMask(0).sample(&mut rng), 0);
    }
}
