//! The goal buffer B: the distinct terminal states of successful episodes (spec section 2).
//!
//! [`GoalBuffer<CAP, DIM>`] is a set of at most `CAP` states, each `dims <= DIM` values long
//! (`dims` is fixed at construction). Inserting an exact duplicate (same bit pattern) stores
//! nothing; inserting a new state into a full buffer evicts the oldest one. Entries are kept
//! in insertion order, oldest first, and [`GoalBuffer::sample`] draws one uniformly: the
//! global goal g of an episode.
//!
//! ```
//! use isa_core::goal_buffer::{GoalBuffer, Inserted};
//! use isa_core::rng::Rng;
//!
//! let mut b = GoalBuffer::<2, 4>::new(3).unwrap();
//! assert_eq!(b.insert(&[1.0, 2.0, 3.0]), Ok(Inserted::New));
//! assert_eq!(b.insert(&[1.0, 2.0, 3.0]), Ok(Inserted::Duplicate));
//! assert_eq!(b.insert(&[4.0, 5.0, 6.0]), Ok(Inserted::New));
//! assert_eq!(b.insert(&[7.0, 8.0, 9.0]), Ok(Inserted::NewEvicted));
//! assert_eq!(b.get(0), Some(&[4.0, 5.0, 6.0][..])); // the oldest
//! assert_eq!(b.len(), 2);
//!
//! let mut rng = Rng::new(0);
//! let g = b.sample(&mut rng).unwrap();
//! assert!(b.iter().any(|s| s == g));
//! ```

use core::fmt;

use crate::rng::Rng;
use crate::LenMismatch;

/// [`GoalBuffer::new`] was asked for longer states than the buffer's `DIM`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DimsTooLarge {
    /// The state length asked for.
    pub dims: usize,
    /// The buffer's `DIM`.
    pub capacity: usize,
}

impl fmt::Display for DimsTooLarge {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "states of {} dimensions exceed the goal buffer's {}",
            self.dims, self.capacity
        )
    }
}

impl core::error::Error for DimsTooLarge {}

/// Why [`GoalBuffer::insert`] refused a state. The buffer is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum GoalBufferError {
    /// The state's length is not the buffer's `dims`.
    Len(LenMismatch),
    /// Value `index` of the state is NaN or infinite.
    NotFinite {
        /// Position of the value in the state.
        index: usize,
    },
}

impl fmt::Display for GoalBufferError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GoalBufferError::Len(e) => write!(f, "cannot store goal: {e}"),
            GoalBufferError::NotFinite { index } => {
                write!(f, "cannot store goal: value {index} is not finite")
            }
        }
    }
}

impl core::error::Error for GoalBufferError {}

/// What [`GoalBuffer::insert`] did with a state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Inserted {
    /// The state was new and is now the newest entry.
    New,
    /// An identical state is already stored; nothing changed (not even its age).
    Duplicate,
    /// The state was new, the buffer was full, and the oldest entry was evicted for it.
    NewEvicted,
}

/// A set of at most `CAP` states of `dims <= DIM` values, oldest evicted first.
///
/// - **Equality** is by bit pattern ([`f32::to_bits`]): `-0.0` and `0.0` are different
///   states, and so are any two states that differ in one bit. NaN and infinities are refused
///   with an error (a goal must be a point a distance can be measured to).
/// - **Order** is insertion order, oldest first ([`get`](Self::get)`(0)`); a duplicate does
///   not refresh its entry's age.
/// - **Cost.** [`insert`](Self::insert) is *O*(len * dims) (the duplicate scan); every other
///   operation is *O*(1) or *O*(dims). Storage is `CAP * DIM * 4` bytes, inline; no
///   allocation.
///
/// After construction, every accessor is infallible; only `insert` checks its argument.
#[derive(Clone)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GoalBuffer<const CAP: usize, const DIM: usize> {
    /// Ring of states; entry `i` (oldest first) is in slot `(head + i) % CAP`.
    states: [[f32; DIM]; CAP],
    /// Slot of the oldest entry.
    head: usize,
    /// Number of entries.
    len: usize,
    /// Length of every state.
    dims: usize,
}

impl<const CAP: usize, const DIM: usize> fmt::Debug for GoalBuffer<CAP, DIM> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<const CAP: usize, const DIM: usize> GoalBuffer<CAP, DIM> {
    /// An empty buffer for states of `dims` values; an error if `dims > DIM`.
    ///
    /// A `const fn`, so a buffer can be built in a `static`. Fails to compile unless
    /// `0 < CAP <= u32::MAX` (the range [`Rng::below`] samples from).
    pub const fn new(dims: usize) -> Result<Self, DimsTooLarge> {
        const {
            assert!(CAP > 0, "a GoalBuffer needs room for at least one state");
            assert!(
                CAP <= u32::MAX as usize,
                "GoalBuffer capacity must fit in a u32"
            );
        };
        if dims > DIM {
            return Err(DimsTooLarge {
                dims,
                capacity: DIM,
            });
        }
        Ok(GoalBuffer {
            states: [[0.0; DIM]; CAP],
            head: 0,
            len: 0,
            dims,
        })
    }

    /// The length of every stored state.
    #[inline]
    pub const fn dims(&self) -> usize {
        self.dims
    }

    /// The number of stored states.
    #[inline]
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Whether no state is stored.
    #[inline]
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether the buffer holds `CAP` states (the next new one evicts the oldest).
    #[inline]
    pub const fn is_full(&self) -> bool {
        self.len == CAP
    }

    /// The most states the buffer holds, `CAP`.
    #[inline]
    pub const fn capacity(&self) -> usize {
        CAP
    }

    /// Forgets every state (the `dims` stay). *O*(1).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    #[inline]
    fn slot(&self, i: usize) -> &[f32] {
        // `head < CAP` and `i < len <= CAP`, so the sum cannot overflow.
        &self.states[(self.head + i) % CAP][..self.dims]
    }

    /// The `i`-th state in insertion order (0 is the oldest), or `None` if `i >= len`.
    /// *O*(1).
    #[inline]
    pub fn get(&self, i: usize) -> Option<&[f32]> {
        (i < self.len).then(|| self.slot(i))
    }

    /// The states in insertion order, oldest first.
    pub fn iter(&self) -> Iter<'_, CAP, DIM> {
        Iter {
            buf: self,
            front: 0,
            back: self.len,
        }
    }

    /// Where `state` is stored (its index in insertion order), comparing bit patterns.
    /// `None` if it is absent or has the wrong length. *O*(len * dims).
    pub fn position(&self, state: &[f32]) -> Option<usize> {
        if state.len() != self.dims {
            return None;
        }
        self.iter()
            .position(|s| s.iter().zip(state).all(|(a, b)| a.to_bits() == b.to_bits()))
    }

    /// Whether `state` is stored (bit-pattern equality). *O*(len * dims).
    pub fn contains(&self, state: &[f32]) -> bool {
        self.position(state).is_some()
    }

    /// Adds `state` (length `dims`) to the set; see [`Inserted`] for the outcomes.
    ///
    /// Errors, leaving the buffer unchanged, if the length is not `dims` or a value is NaN
    /// or infinite. *O*(len * dims).
    pub fn insert(&mut self, state: &[f32]) -> Result<Inserted, GoalBufferError> {
        crate::error::check_len("goal state", self.dims, state.len())
            .map_err(GoalBufferError::Len)?;
        if let Some(index) = state.iter().position(|v| !v.is_finite()) {
            return Err(GoalBufferError::NotFinite { index });
        }
        if self.contains(state) {
            return Ok(Inserted::Duplicate);
        }
        let dims = self.dims;
        if self.len < CAP {
            let slot = (self.head + self.len) % CAP;
            self.states[slot][..dims].copy_from_slice(state);
            self.len += 1;
            Ok(Inserted::New)
        } else {
            self.states[self.head][..dims].copy_from_slice(state);
            self.head = (self.head + 1) % CAP;
            Ok(Inserted::NewEvicted)
        }
    }

    /// A stored state drawn uniformly, with exactly one `rng.below(len)` draw; `None` (and no
    /// draw) if the buffer is empty. *O*(1).
    pub fn sample(&self, rng: &mut Rng) -> Option<&[f32]> {
        if self.is_empty() {
            return None;
        }
        // `len <= CAP <= u32::MAX`, checked at compile time in `new`.
        let i = rng.below(self.len as u32) as usize;
        self.get(i)
    }
}

impl<'a, const CAP: usize, const DIM: usize> IntoIterator for &'a GoalBuffer<CAP, DIM> {
    type Item = &'a [f32];
    type IntoIter = Iter<'a, CAP, DIM>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Iterator over the states of a [`GoalBuffer`], oldest first.
#[derive(Debug, Clone)]
pub struct Iter<'a, const CAP: usize, const DIM: usize> {
    buf: &'a GoalBuffer<CAP, DIM>,
    front: usize,
    back: usize,
}

impl<'a, const CAP: usize, const DIM: usize> Iterator for Iter<'a, CAP, DIM> {
    type Item = &'a [f32];

    #[inline]
    fn next(&mut self) -> Option<&'a [f32]> {
        if self.front < self.back {
            let s = self.buf.slot(self.front);
            self.front += 1;
            Some(s)
        } else {
            None
        }
    }

    #[inline]
    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.back - self.front;
        (n, Some(n))
    }
}

impl<const CAP: usize, const DIM: usize> DoubleEndedIterator for Iter<'_, CAP, DIM> {
    #[inline]
    fn next_back(&mut self) -> Option<Self::Item> {
        if self.front < self.back {
            self.back -= 1;
            Some(self.buf.slot(self.back))
        } else {
            None
        }
    }
}

impl<const CAP: usize, const DIM: usize> ExactSizeIterator for Iter<'_, CAP, DIM> {}

impl<const CAP: usize, const DIM: usize> core::iter::FusedIterator for Iter<'_, CAP, DIM> {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_semantics_and_eviction() {
        let mut b = GoalBuffer::<3, 2>::new(2).unwrap();
        assert!(b.is_empty() && b.capacity() == 3 && b.dims() == 2);
        assert_eq!(b.insert(&[0.0, 1.0]), Ok(Inserted::New));
        assert_eq!(b.insert(&[-0.0, 1.0]), Ok(Inserted::New)); // -0.0 is not 0.0
        assert_eq!(b.insert(&[2.0, 3.0]), Ok(Inserted::New));
        assert!(b.is_full());
        assert_eq!(b.insert(&[-0.0, 1.0]), Ok(Inserted::Duplicate));
        assert_eq!(b.insert(&[4.0, 5.0]), Ok(Inserted::NewEvicted));
        assert_eq!(b.insert(&[6.0, 7.0]), Ok(Inserted::NewEvicted));
        let got: Vec<&[f32]> = b.iter().collect();
        assert_eq!(got, [&[2.0, 3.0][..], &[4.0, 5.0], &[6.0, 7.0]]);
        let rev: Vec<&[f32]> = b.iter().rev().collect();
        assert_eq!(rev[0], &[6.0, 7.0]);
        assert_eq!(b.iter().len(), 3);
        assert_eq!(b.get(3), None);
        assert_eq!(b.position(&[4.0, 5.0]), Some(1));
        assert_eq!(b.position(&[4.0]), None);
        // The first stored 0.0 state was evicted, so it is new again.
        assert_eq!(b.insert(&[0.0, 1.0]), Ok(Inserted::NewEvicted));
        b.clear();
        assert!(b.is_empty() && b.iter().next().is_none());
    }

    #[test]
    fn refused_states_change_nothing() {
        let mut b = GoalBuffer::<4, 3>::new(3).unwrap();
        b.insert(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(
            b.insert(&[1.0, 2.0]),
            Err(GoalBufferError::Len(LenMismatch {
                what: "goal state",
                expected: 3,
                got: 2
            }))
        );
        assert_eq!(
            b.insert(&[1.0, f32::NAN, 3.0]),
            Err(GoalBufferError::NotFinite { index: 1 })
        );
        assert_eq!(
            b.insert(&[1.0, 2.0, f32::INFINITY]),
            Err(GoalBufferError::NotFinite { index: 2 })
        );
        assert_eq!(b.len(), 1);
        assert_eq!(
            GoalBuffer::<4, 3>::new(4).err(),
            Some(DimsTooLarge {
                dims: 4,
                capacity: 3
            })
        );
        assert_eq!(
            GoalBufferError::NotFinite { index: 1 }.to_string(),
            "cannot store goal: value 1 is not finite"
        );
        assert_eq!(format!("{b:?}"), "[[1.0, 2.0, 3.0]]");
    }

    #[test]
    fn const_construction() {
        static EMPTY: GoalBuffer<100, 8> = match GoalBuffer::new(5) {
            Ok(b) => b,
            Err(_) => panic!("5 <= 8"),
        };
        assert_eq!(EMPTY.dims(), 5);
        assert!(EMPTY.is_empty());
    }

    #[test]
    fn sample_is_one_draw_and_uniform() {
        let mut b = GoalBuffer::<8, 1>::new(1).unwrap();
        let mut rng = Rng::new(3);
        assert_eq!(b.sample(&mut rng), None);
        // No draw was consumed by the empty sample.
        assert_eq!(rng, Rng::new(3));
        for k in 0..5 {
            b.insert(&[k as f32]).unwrap();
        }
        let mut twin = rng;
        let mut seen = [0u32; 5];
        for _ in 0..10_000 {
            let g = b.sample(&mut rng).unwrap();
            let i = twin.below(5) as usize;
            assert_eq!(g, b.get(i).unwrap());
            seen[g[0] as usize] += 1;
        }
        // Expected 2,000 each; 5 sigma is about 200.
        for s in seen {
            assert!((1_800..2_200).contains(&s), "{seen:?}");
        }
    }

    #[test]
    fn zero_dims_holds_one_state() {
        let mut b = GoalBuffer::<4, 0>::new(0).unwrap();
        assert_eq!(b.insert(&[]), Ok(Inserted::New));
        assert_eq!(b.insert(&[]), Ok(Inserted::Duplicate));
        assert_eq!(b.len(), 1);
    }
}
