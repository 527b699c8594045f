//! Influence scopes: sets of state dimensions as bitmasks, and the sets ISA derives from the
//! scores of [`crate::mi`].
//!
//! A [`DimSet`] holds any subset of the dimensions `0..64 * W` (256 by default) in `W` words;
//! every operation is constant time in the number of dimensions (a few word operations) and
//! iteration is in ascending order, which is the order of a projection `Proj_D(s)`.
//!
//! [`Scopes`] holds, for up to `MAX_AGENTS` agents with up to `MAX_ACTIONS` actions each,
//! the sets of Algorithm 1:
//! - `D(a) = { k : score(a, k) > delta }` (strict),
//! - `D_i` = the union of `D(a)` over the agent's actions,
//! - `D^c` = the intersection of all `D_i`,
//! - `D^(i-c) = D_i \ D^c`.
//!
//! ```
//! use isa_core::scope::DimSet;
//! let mut d = DimSet::<4>::new();
//! d.insert(7).unwrap();
//! d.insert(2).unwrap();
//! let state = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
//! let mut out = [0.0; 2];
//! assert_eq!(d.project(&state, &mut out), Ok(2));
//! assert_eq!(out, [2.0, 7.0]);
//! ```

use core::fmt;

/// A dimension index is not below the set's capacity, or not below the state length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DimOutOfRange {
    /// The rejected dimension.
    pub dim: usize,
    /// The bound it had to be below.
    pub bound: usize,
}

impl fmt::Display for DimOutOfRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "dimension {} is out of range 0..{}",
            self.dim, self.bound
        )
    }
}

impl core::error::Error for DimOutOfRange {}

/// Why a projection failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ProjectError {
    /// The set holds a dimension the state does not have.
    Dim(DimOutOfRange),
    /// The output slice is shorter than the set.
    OutputTooShort {
        /// Values the projection writes (the set's size).
        needed: usize,
        /// Length of the output slice.
        got: usize,
    },
}

impl fmt::Display for ProjectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProjectError::Dim(e) => write!(f, "cannot project: {e}"),
            ProjectError::OutputTooShort { needed, got } => write!(
                f,
                "projection writes {needed} values but the output holds {got}"
            ),
        }
    }
}

impl core::error::Error for ProjectError {}

/// A set of state dimensions `0..64 * W`, as a bitmask. `W = 4` (256 dimensions) by default.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DimSet<const W: usize = 4> {
    words: [u64; W],
}

impl<const W: usize> Default for DimSet<W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const W: usize> fmt::Debug for DimSet<W> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_set().entries(self.iter()).finish()
    }
}

impl<const W: usize> DimSet<W> {
    /// The number of dimensions the set can hold.
    pub const CAPACITY: usize = 64 * W;

    /// The empty set.
    pub const fn new() -> Self {
        const { assert!(W > 0, "a DimSet needs at least one word") };
        DimSet { words: [0; W] }
    }

    /// The set `0..n`; an error if `n` exceeds the capacity.
    pub fn full(n: usize) -> Result<Self, DimOutOfRange> {
        if n > Self::CAPACITY {
            return Err(DimOutOfRange {
                dim: n - 1,
                bound: Self::CAPACITY,
            });
        }
        let mut s = Self::new();
        for (w, word) in s.words.iter_mut().enumerate() {
            let lo = w * 64;
            if n >= lo + 64 {
                *word = u64::MAX;
            } else if n > lo {
                *word = (1u64 << (n - lo)) - 1;
            }
        }
        Ok(s)
    }

    /// The set of the given dimensions (duplicates are fine).
    pub fn from_dims(dims: &[usize]) -> Result<Self, DimOutOfRange> {
        let mut s = Self::new();
        for &d in dims {
            s.insert(d)?;
        }
        Ok(s)
    }

    /// Adds `dim`; returns whether it was new.
    #[inline]
    pub fn insert(&mut self, dim: usize) -> Result<bool, DimOutOfRange> {
        if dim >= Self::CAPACITY {
            return Err(DimOutOfRange {
                dim,
                bound: Self::CAPACITY,
            });
        }
        let (w, b) = (dim / 64, dim % 64);
        let was = (self.words[w] >> b) & 1 == 1;
        self.words[w] |= 1 << b;
        Ok(!was)
    }

    /// Removes `dim`; returns whether it was present.
    #[inline]
    pub fn remove(&mut self, dim: usize) -> bool {
        if dim >= Self::CAPACITY {
            return false;
        }
        let (w, b) = (dim / 64, dim % 64);
        let was = (self.words[w] >> b) & 1 == 1;
        self.words[w] &= !(1 << b);
        was
    }

    /// Whether `dim` is in the set (false for any dimension beyond the capacity).
    #[inline]
    pub fn contains(&self, dim: usize) -> bool {
        dim < Self::CAPACITY && (self.words[dim / 64] >> (dim % 64)) & 1 == 1
    }

    /// The number of dimensions in the set.
    #[inline]
    pub fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Whether the set is empty.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|&w| w == 0)
    }

    /// The largest dimension in the set plus one (0 for the empty set).
    pub fn end(&self) -> usize {
        for w in (0..W).rev() {
            if self.words[w] != 0 {
                return w * 64 + 64 - self.words[w].leading_zeros() as usize;
            }
        }
        0
    }

    fn zip_with(&self, other: &Self, f: impl Fn(u64, u64) -> u64) -> Self {
        let mut out = Self::new();
        for w in 0..W {
            out.words[w] = f(self.words[w], other.words[w]);
        }
        out
    }

    /// `self ∪ other`.
    #[inline]
    pub fn union(&self, other: &Self) -> Self {
        self.zip_with(other, |a, b| a | b)
    }

    /// `self ∩ other`.
    #[inline]
    pub fn intersection(&self, other: &Self) -> Self {
        self.zip_with(other, |a, b| a & b)
    }

    /// `self \ other`.
    #[inline]
    pub fn difference(&self, other: &Self) -> Self {
        self.zip_with(other, |a, b| a & !b)
    }

    /// Whether the two sets share a dimension.
    #[inline]
    pub fn intersects(&self, other: &Self) -> bool {
        (0..W).any(|w| self.words[w] & other.words[w] != 0)
    }

    /// The dimensions in ascending order.
    pub fn iter(&self) -> DimIter<'_, W> {
        DimIter {
            set: self,
            word: 0,
            bits: self.words[0],
        }
    }

    /// Writes `Proj_D(state)`, the state's values at the set's dimensions in ascending order,
    /// into the front of `out`, and returns how many it wrote (the set's size).
    ///
    /// Errors if a dimension is not below `state.len()` or `out` is shorter than the set;
    /// `out` is unchanged then. *O*(K) for K = capacity.
    pub fn project(&self, state: &[f32], out: &mut [f32]) -> Result<usize, ProjectError> {
        let end = self.end();
        if end > state.len() {
            return Err(ProjectError::Dim(DimOutOfRange {
                dim: end - 1,
                bound: state.len(),
            }));
        }
        let n = self.len();
        if out.len() < n {
            return Err(ProjectError::OutputTooShort {
                needed: n,
                got: out.len(),
            });
        }
        for (slot, d) in out.iter_mut().zip(self.iter()) {
            *slot = state[d];
        }
        Ok(n)
    }
}

/// Ascending iterator over a [`DimSet`].
#[derive(Debug, Clone)]
pub struct DimIter<'a, const W: usize> {
    set: &'a DimSet<W>,
    word: usize,
    bits: u64,
}

impl<const W: usize> Iterator for DimIter<'_, W> {
    type Item = usize;

    #[inline]
    fn next(&mut self) -> Option<usize> {
        loop {
            if self.bits != 0 {
                let b = self.bits.trailing_zeros() as usize;
                self.bits &= self.bits - 1;
                return Some(self.word * 64 + b);
            }
            self.word += 1;
            if self.word >= W {
                return None;
            }
            self.bits = self.set.words[self.word];
        }
    }
}

/// Why [`Scopes::from_scores`] refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ScopeError {
    /// More agents than the `MAX_AGENTS` capacity.
    TooManyAgents {
        /// Agents asked for.
        n: usize,
        /// The capacity.
        capacity: usize,
    },
    /// More actions than the `MAX_ACTIONS` capacity.
    TooManyActions {
        /// Actions asked for.
        n: usize,
        /// The capacity.
        capacity: usize,
    },
    /// More state dimensions than a [`DimSet`] holds.
    TooManyDims(DimOutOfRange),
    /// The score slice is not `agents * actions * dims` long.
    Scores(crate::LenMismatch),
    /// The threshold is NaN or infinite.
    InvalidThreshold,
    /// A score is NaN or infinite.
    NotFinite {
        /// Agent of the bad score.
        agent: usize,
        /// Action of the bad score.
        action: usize,
        /// Dimension of the bad score.
        dim: usize,
    },
}

impl fmt::Display for ScopeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScopeError::TooManyAgents { n, capacity } => {
                write!(f, "{n} agents exceed the scope capacity of {capacity}")
            }
            ScopeError::TooManyActions { n, capacity } => {
                write!(f, "{n} actions exceed the scope capacity of {capacity}")
            }
            ScopeError::TooManyDims(e) => write!(f, "too many state dimensions: {e}"),
            ScopeError::Scores(e) => write!(f, "{e}"),
            ScopeError::InvalidThreshold => f.write_str("the threshold must be a finite number"),
            ScopeError::NotFinite { agent, action, dim } => write!(
                f,
                "score of agent {agent}, action {action}, dimension {dim} is not finite"
            ),
        }
    }
}

impl core::error::Error for ScopeError {}

/// The influence scopes of a team: D(a) per agent and action, D_i, D^c and D^(i-c).
///
/// Built once by [`Scopes::from_scores`]. The set accessors return `None` for an agent at or
/// beyond [`n_agents`](Self::n_agents) or an action at or beyond
/// [`n_actions`](Self::n_actions); nothing panics.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Scopes<const MAX_AGENTS: usize, const MAX_ACTIONS: usize, const W: usize = 4> {
    n_agents: usize,
    n_actions: usize,
    dims: usize,
    d_action: [[DimSet<W>; MAX_ACTIONS]; MAX_AGENTS],
    d_i: [DimSet<W>; MAX_AGENTS],
    d_c: DimSet<W>,
    d_special: [DimSet<W>; MAX_AGENTS],
}

impl<const MAX_AGENTS: usize, const MAX_ACTIONS: usize, const W: usize>
    Scopes<MAX_AGENTS, MAX_ACTIONS, W>
{
    /// Thresholds `scores` (laid out `[agent][action][dim]`, `n_agents * n_actions * dims`
    /// values) at `delta`: dimension k is in D(a) iff `score > delta` (strict).
    ///
    /// D^c is the intersection of all D_i (empty when there are no agents). *O*(n_agents *
    /// n_actions * dims), no allocation.
    pub fn from_scores(
        n_agents: usize,
        n_actions: usize,
        dims: usize,
        scores: &[f32],
        delta: f32,
    ) -> Result<Self, ScopeError> {
        if n_agents > MAX_AGENTS {
            return Err(ScopeError::TooManyAgents {
                n: n_agents,
                capacity: MAX_AGENTS,
            });
        }
        if n_actions > MAX_ACTIONS {
            return Err(ScopeError::TooManyActions {
                n: n_actions,
                capacity: MAX_ACTIONS,
            });
        }
        if dims > DimSet::<W>::CAPACITY {
            return Err(ScopeError::TooManyDims(DimOutOfRange {
                dim: dims - 1,
                bound: DimSet::<W>::CAPACITY,
            }));
        }
        crate::error::check_len("score table", n_agents * n_actions * dims, scores.len())
            .map_err(ScopeError::Scores)?;
        if !delta.is_finite() {
            return Err(ScopeError::InvalidThreshold);
        }
        let mut s = Scopes {
            n_agents,
            n_actions,
            dims,
            d_action: [[DimSet::new(); MAX_ACTIONS]; MAX_AGENTS],
            d_i: [DimSet::new(); MAX_AGENTS],
            d_c: DimSet::new(),
            d_special: [DimSet::new(); MAX_AGENTS],
        };
        for agent in 0..n_agents {
            for action in 0..n_actions {
                let row = &scores[(agent * n_actions + action) * dims..][..dims];
                for (dim, &v) in row.iter().enumerate() {
                    if !v.is_finite() {
                        return Err(ScopeError::NotFinite { agent, action, dim });
                    }
                    if v > delta {
                        // `dim < dims <= CAPACITY`, checked above.
                        s.d_action[agent][action].insert(dim).ok();
                    }
                }
                s.d_i[agent] = s.d_i[agent].union(&s.d_action[agent][action]);
            }
        }
        if n_agents > 0 {
            s.d_c = s.d_i[..n_agents]
                .iter()
                .fold(DimSet::full(dims).unwrap_or_default(), |acc, d| {
                    acc.intersection(d)
                });
        }
        for agent in 0..n_agents {
            s.d_special[agent] = s.d_i[agent].difference(&s.d_c);
        }
        Ok(s)
    }

    /// The number of agents.
    pub fn n_agents(&self) -> usize {
        self.n_agents
    }

    /// The number of actions per agent.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The number of state dimensions.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// D(a) of `agent`: the dimensions its action `action` influences.
    pub fn d_action(&self, agent: usize, action: usize) -> Option<&DimSet<W>> {
        if agent < self.n_agents && action < self.n_actions {
            Some(&self.d_action[agent][action])
        } else {
            None
        }
    }

    /// D_i, the influence scope of `agent`.
    pub fn d_i(&self, agent: usize) -> Option<&DimSet<W>> {
        self.d_i[..self.n_agents].get(agent)
    }

    /// D^c, the team's common scope.
    pub fn d_c(&self) -> &DimSet<W> {
        &self.d_c
    }

    /// D^(i-c), the special part of `agent`'s scope.
    pub fn d_special(&self, agent: usize) -> Option<&DimSet<W>> {
        self.d_special[..self.n_agents].get(agent)
    }

    /// Whether `action` of `agent` can move the common scope (D(a) ∩ D^c ≠ ∅): the gate of
    /// Equations (4) and (5). False for an agent or action the team does not have.
    pub fn touches_common(&self, agent: usize, action: usize) -> bool {
        self.d_action(agent, action)
            .is_some_and(|d| d.intersects(&self.d_c))
    }

    /// Whether `agent` is a "dummy agent" (empty D_i): it gets no goal reward. False for an
    /// agent the team does not have.
    pub fn is_dummy(&self, agent: usize) -> bool {
        self.d_i(agent).is_some_and(|d| d.is_empty())
    }

    /// G = max_i |D_i|, the padded length of every individual goal.
    pub fn goal_len(&self) -> usize {
        self.d_i[..self.n_agents]
            .iter()
            .map(|d| d.len())
            .max()
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_algebra() {
        let a = DimSet::<4>::from_dims(&[1, 3, 70, 255]).unwrap();
        let b = DimSet::<4>::from_dims(&[3, 4, 255]).unwrap();
        let u: [usize; 5] = [1, 3, 4, 70, 255];
        assert!(a.union(&b).iter().eq(u.iter().copied()));
        assert!(a.intersection(&b).iter().eq([3, 255].into_iter()));
        assert!(a.difference(&b).iter().eq([1, 70].into_iter()));
        assert!(a.intersects(&b));
        assert_eq!(a.len(), 4);
        assert_eq!(a.end(), 256);
        assert_eq!(DimSet::<4>::new().end(), 0);
        assert_eq!(
            DimSet::<4>::new().insert(256),
            Err(DimOutOfRange {
                dim: 256,
                bound: 256
            })
        );
        assert_eq!(DimSet::<4>::full(65).unwrap().len(), 65);
        assert!(DimSet::<4>::full(257).is_err());
        assert_eq!(format!("{:?}", b), "{3, 4, 255}");
    }

    #[test]
    fn projection_checks_bounds() {
        let d = DimSet::<1>::from_dims(&[0, 5]).unwrap();
        let mut out = [9.0; 1];
        assert_eq!(
            d.project(&[0.0; 6], &mut out),
            Err(ProjectError::OutputTooShort { needed: 2, got: 1 })
        );
        let mut out = [9.0; 3];
        assert_eq!(
            d.project(&[0.0; 5], &mut out),
            Err(ProjectError::Dim(DimOutOfRange { dim: 5, bound: 5 }))
        );
        assert_eq!(out, [9.0; 3]);
        assert_eq!(d.project(&[1., 2., 3., 4., 5., 6.], &mut out), Ok(2));
        assert_eq!(out, [1.0, 6.0, 9.0]);
    }

    /// Shooting-like scores for 2 agents, 3 actions (stay, move, shoot), 5 dims
    /// (x0, y0, x1, y1, shots): the sets of the table in grid-tasks.md.
    #[test]
    fn sets_from_scores() {
        #[rustfmt::skip]
        let scores = [
            // agent 0: stay, move, shoot
            0.0, 0.0, 0.0, 0.0, 0.0,
            0.9, 0.1, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.8,
            // agent 1
            0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.7, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.3001,
        ];
        let s = Scopes::<4, 4>::from_scores(2, 3, 5, &scores, 0.3).unwrap();
        assert!(s.d_action(0, 0).unwrap().is_empty());
        assert_eq!(s.d_action(0, 3), None);
        assert_eq!(s.d_i(2), None);
        assert!(!s.is_dummy(2) && !s.touches_common(2, 0));
        assert!(s.d_i(0).unwrap().iter().eq([0, 4].into_iter()));
        assert!(s.d_i(1).unwrap().iter().eq([3, 4].into_iter()));
        assert!(s.d_c().iter().eq([4].into_iter()));
        assert!(s.d_special(0).unwrap().iter().eq([0].into_iter()));
        assert!(s.touches_common(0, 2) && !s.touches_common(0, 1) && !s.touches_common(0, 9));
        assert_eq!(s.goal_len(), 2);
        // Exactly at the threshold is excluded.
        let mut at = scores;
        at[29] = 0.3;
        let s = Scopes::<4, 4>::from_scores(2, 3, 5, &at, 0.3).unwrap();
        assert!(s.d_c().is_empty());
        assert!(s.d_i(1).unwrap().iter().eq([3].into_iter()));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let z = [0.0f32; 30];
        assert_eq!(
            Scopes::<1, 4>::from_scores(2, 3, 5, &z, 0.3),
            Err(ScopeError::TooManyAgents { n: 2, capacity: 1 })
        );
        assert!(matches!(
            Scopes::<2, 4>::from_scores(2, 3, 4, &z, 0.3),
            Err(ScopeError::Scores(_))
        ));
        let mut nan = z;
        nan[7] = f32::NAN;
        assert_eq!(
            Scopes::<2, 4>::from_scores(2, 3, 5, &nan, 0.3),
            Err(ScopeError::NotFinite {
                agent: 0,
                action: 1,
                dim: 2
            })
        );
        assert_eq!(
            Scopes::<2, 4>::from_scores(2, 3, 5, &z, f32::NAN),
            Err(ScopeError::InvalidThreshold)
        );
        let s = Scopes::<2, 4>::from_scores(2, 3, 5, &z, 0.3).unwrap();
        assert!(s.is_dummy(0) && s.is_dummy(1));
    }
}
