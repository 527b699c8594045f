//! Hashed visit counters: the `phi` and the counts `N` of ISA's Equation (5).
//!
//! A visit is a vector of `f32` values (a projection `Proj_D(s')` of a state). [`quantize`]
//! turns it into an integer tuple (multiply by a scale, truncate toward zero), [`hash_key`]
//! hashes the tuple with a fixed hasher (64-bit FNV-1a over the little-endian bytes of each
//! `i32`, so host and target produce bit-identical hashes), and [`VisitCounter`] counts the
//! hashes in a fixed-size open-addressing table. [`VisitCounter::observe`] does all three.
//!
//! ```
//! use isa_core::counter::VisitCounter;
//!
//! static EMPTY: VisitCounter<64> = VisitCounter::new();
//! let mut counts = EMPTY.clone();
//! let mut scratch = [0i32; 4];
//! // Scale 1 (the grid tasks): 2.7 and 2.2 both truncate to 2.
//! assert_eq!(counts.observe(&[2.7, -1.0], 1.0, &mut scratch), Ok(1));
//! assert_eq!(counts.observe(&[2.2, -1.9], 1.0, &mut scratch), Ok(2));
//! assert_eq!(counts.get(&[2, -1]), 2);
//! assert_eq!(counts.get(&[3, -1]), 0);
//! // The exploration bonus of a visit is read after its increment, so a count is >= 1.
//! let bonus = 1.0 / libm::sqrtf(counts.get(&[2, -1]) as f32);
//! assert_eq!(bonus, 1.0 / libm::sqrtf(2.0));
//! ```

use core::fmt;

use crate::LenMismatch;

// ---------------------------------------------------------------------------------------------
// Quantisation
// ---------------------------------------------------------------------------------------------

/// Why [`quantize`] refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum QuantizeError {
    /// The output slice does not have the input's length.
    Len(LenMismatch),
    /// The scale is NaN or infinite.
    ScaleNotFinite,
    /// Input value `index` is NaN or infinite.
    NotFinite {
        /// Position of the value in the input.
        index: usize,
    },
    /// `trunc(values[index] * scale)` does not fit in an `i32`.
    OutOfRange {
        /// Position of the value in the input.
        index: usize,
    },
}

impl fmt::Display for QuantizeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QuantizeError::Len(e) => write!(f, "cannot quantize: {e}"),
            QuantizeError::ScaleNotFinite => write!(f, "quantization scale is not finite"),
            QuantizeError::NotFinite { index } => {
                write!(f, "value {index} to quantize is not finite")
            }
            QuantizeError::OutOfRange { index } => {
                write!(f, "value {index} times the scale does not fit in an i32")
            }
        }
    }
}

impl core::error::Error for QuantizeError {}

/// Quantises one value: `trunc(value * scale)` as an `i32`, with the checks of [`quantize`].
#[inline]
fn quantize_one(value: f32, scale: f32, index: usize) -> Result<i32, QuantizeError> {
    if !value.is_finite() {
        return Err(QuantizeError::NotFinite { index });
    }
    // `value` and `scale` are finite, so the product is finite or overflows to an infinity,
    // and an infinity fails the range check below.
    let t = libm::truncf(value * scale);
    // Every integer-valued f32 in [-2^31, 2^31) is an i32, exactly.
    if (-2_147_483_648.0..2_147_483_648.0).contains(&t) {
        Ok(t as i32)
    } else {
        Err(QuantizeError::OutOfRange { index })
    }
}

/// Writes `out[k] = trunc(values[k] * scale)`, truncating toward zero: `phi`'s quantisation.
///
/// - Lengths: `out.len()` must equal `values.len()`; empty slices are fine (nothing to do).
/// - Units: `scale` is "integer steps per unit of the state": 1 for the grid tasks, 100 for
///   the combat tasks. The product is computed in `f32` before truncation, so, e.g.,
///   `0.53 * 100.0` is `52.999996` and quantises to 52.
/// - Edge cases: `-0.4` quantises to 0, like `0.4`; a negative or zero scale is allowed.
/// - Errors: a length mismatch, a non-finite scale or value, or a product whose truncation
///   is outside the `i32` range. `out` is unchanged on error (the input is checked first).
///
/// *O*(n) for n values, two passes, no allocation.
pub fn quantize(values: &[f32], scale: f32, out: &mut [i32]) -> Result<(), QuantizeError> {
    crate::error::check_len("quantized output", values.len(), out.len())
        .map_err(QuantizeError::Len)?;
    if !scale.is_finite() {
        return Err(QuantizeError::ScaleNotFinite);
    }
    for (index, &v) in values.iter().enumerate() {
        quantize_one(v, scale, index)?;
    }
    for (index, (slot, &v)) in out.iter_mut().zip(values).enumerate() {
        // Cannot fail: checked in the first pass.
        *slot = quantize_one(v, scale, index).unwrap_or(0);
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Hashing
// ---------------------------------------------------------------------------------------------

/// The 64-bit FNV-1a offset basis.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// The 64-bit FNV prime.
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// A streaming 64-bit FNV-1a hasher: the fixed hasher of the visit counters.
///
/// Feeding it the `i32`s of a tuple one by one with [`write_i32`](Self::write_i32) gives
/// [`hash_key`] of the tuple. The hash depends only on the bytes fed in, never on the target
/// (no seeds, no pointer width, no endianness: integers are fed little-endian).
///
/// ```
/// use isa_core::counter::{hash_key, Fnv1a};
/// let mut h = Fnv1a::new();
/// h.write_i32(1);
/// h.write_i32(-2);
/// assert_eq!(h.finish(), hash_key(&[1, -2]));
/// assert_eq!(Fnv1a::new().finish(), 0xcbf2_9ce4_8422_2325); // the offset basis
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv1a {
    /// A hasher at the FNV-1a offset basis (the hash of no bytes).
    pub const fn new() -> Self {
        Fnv1a(FNV_OFFSET)
    }

    /// Feeds `bytes`, in order. *O*(n) for n bytes.
    #[inline]
    pub const fn write_bytes(&mut self, bytes: &[u8]) {
        let mut i = 0;
        while i < bytes.len() {
            self.0 = (self.0 ^ bytes[i] as u64).wrapping_mul(FNV_PRIME);
            i += 1;
        }
    }

    /// Feeds the four little-endian bytes of `v`.
    #[inline]
    pub const fn write_i32(&mut self, v: i32) {
        self.write_bytes(&v.to_le_bytes());
    }

    /// The hash of everything fed so far.
    #[inline]
    pub const fn finish(&self) -> u64 {
        self.0
    }
}

/// The 64-bit FNV-1a hash of the little-endian bytes of `key` (4 bytes per value, in order).
///
/// The empty tuple hashes to the offset basis `0xcbf29ce484222325`. Identical on every
/// target. *O*(n) for n values, no allocation.
#[inline]
pub const fn hash_key(key: &[i32]) -> u64 {
    let mut h = Fnv1a::new();
    let mut i = 0;
    while i < key.len() {
        h.write_i32(key[i]);
        i += 1;
    }
    h.finish()
}

// ---------------------------------------------------------------------------------------------
// The counter
// ---------------------------------------------------------------------------------------------

/// A [`VisitCounter`] has no free slot for a new key. Nothing was changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CounterFull {
    /// The hash of the rejected key (e.g. to count it in a larger table).
    pub hash: u64,
}

impl fmt::Display for CounterFull {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "visit counter is full (rejected hash {:#018x})",
            self.hash
        )
    }
}

impl core::error::Error for CounterFull {}

/// Why [`VisitCounter::observe`] failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CounterError {
    /// The visit could not be quantised (or the scratch buffer is too short).
    Quantize(QuantizeError),
    /// The visit is new and the table is full.
    Full(CounterFull),
}

impl fmt::Display for CounterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CounterError::Quantize(e) => write!(f, "{e}"),
            CounterError::Full(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for CounterError {}

impl From<QuantizeError> for CounterError {
    fn from(e: QuantizeError) -> Self {
        CounterError::Quantize(e)
    }
}

impl From<CounterFull> for CounterError {
    fn from(e: CounterFull) -> Self {
        CounterError::Full(e)
    }
}

/// Visit counts of integer tuples, in a fixed table of `N` slots (`N` a power of two).
///
/// Open addressing with linear probing; a slot stores the full 64-bit [`hash_key`] of its
/// tuple and a `u32` count (12 bytes per slot, so `N = 4096` takes 48 KiB). Keys are never
/// removed except by [`clear`](Self::clear).
///
/// - **Collisions.** Two distinct tuples share a count only if their 64-bit FNV-1a hashes
///   are equal, which for n distinct tuples happens with probability about n² / 2⁶⁵
///   (about 5e-13 for n = 1,000,000). Otherwise counts are exact while the table has room:
///   slot collisions of the low bits are resolved by probing, never merged.
/// - **Full table.** When a key is new and no slot is free, [`increment`](Self::increment)
///   returns [`CounterFull`] and changes nothing: no count is overwritten or merged.
///   Already-seen keys keep counting.
/// - **Saturation.** A count stops at `u32::MAX` (increments beyond it are no-ops).
/// - **Cost.** *O*(1) average per operation while the table is at most about 70 % full;
///   *O*(N) worst case (a nearly full table, or a lookup of an absent key in a full one).
///   Size `N` at about twice the number of distinct visits you expect.
///
/// `const fn new()`, so a counter can sit in a `static`.
#[derive(Clone)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct VisitCounter<const N: usize> {
    /// The hash of the key in each slot (meaningless where the count is 0).
    hashes: [u64; N],
    /// The count in each slot; 0 marks a free slot (an occupied slot counts at least 1).
    counts: [u32; N],
    /// Number of occupied slots.
    len: usize,
}

impl<const N: usize> Default for VisitCounter<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> fmt::Debug for VisitCounter<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VisitCounter")
            .field("len", &self.len)
            .field("capacity", &N)
            .finish()
    }
}

/// Where a hash is, or would go.
enum Probe {
    /// The hash's slot.
    Found(usize),
    /// The hash is absent; this free slot ends its probe sequence.
    Vacant(usize),
    /// The hash is absent and the table has no free slot.
    Full,
}

impl<const N: usize> VisitCounter<N> {
    /// An empty counter. Fails to compile unless `N` is a power of two (hence non-zero).
    pub const fn new() -> Self {
        const {
            assert!(
                N.is_power_of_two(),
                "VisitCounter capacity must be a power of two"
            )
        };
        VisitCounter {
            hashes: [0; N],
            counts: [0; N],
            len: 0,
        }
    }

    /// Forgets every key. *O*(N).
    pub fn clear(&mut self) {
        self.counts = [0; N];
        self.len = 0;
    }

    /// The number of distinct keys (hashes) counted.
    #[inline]
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Whether no key has been counted.
    #[inline]
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The number of slots, `N`: the most distinct keys the counter can hold.
    #[inline]
    pub const fn capacity(&self) -> usize {
        N
    }

    /// Whether every slot is taken (a new key would be refused).
    #[inline]
    pub const fn is_full(&self) -> bool {
        self.len == N
    }

    /// The sum of all counts (saturating): the number of visits recorded.
    /// *O*(N).
    pub fn total(&self) -> u64 {
        self.counts.iter().map(|&c| c as u64).sum()
    }

    fn probe(&self, hash: u64) -> Probe {
        let mask = N - 1;
        // Fold the high half in so that every hash bit picks the home slot.
        let home = ((hash ^ (hash >> 32)) as usize) & mask;
        for i in 0..N {
            let slot = (home + i) & mask;
            if self.counts[slot] == 0 {
                return Probe::Vacant(slot);
            }
            if self.hashes[slot] == hash {
                return Probe::Found(slot);
            }
        }
        Probe::Full
    }

    /// Adds one visit of the tuple `key`; returns its new count (1 for a new key).
    ///
    /// Errors with [`CounterFull`] (changing nothing) if the key is new and the table is
    /// full. See the type's docs for collisions and saturation. *O*(n + probe) for n values.
    #[inline]
    pub fn increment(&mut self, key: &[i32]) -> Result<u32, CounterFull> {
        self.increment_hash(hash_key(key))
    }

    /// [`increment`](Self::increment) for a precomputed [`hash_key`].
    pub fn increment_hash(&mut self, hash: u64) -> Result<u32, CounterFull> {
        match self.probe(hash) {
            Probe::Found(slot) => {
                let c = self.counts[slot].saturating_add(1);
                self.counts[slot] = c;
                Ok(c)
            }
            Probe::Vacant(slot) => {
                self.hashes[slot] = hash;
                self.counts[slot] = 1;
                self.len += 1;
                Ok(1)
            }
            Probe::Full => Err(CounterFull { hash }),
        }
    }

    /// Adds `visits` visits of the key whose [`hash_key`] is `hash` (saturating at
    /// `u32::MAX`); returns its new count. `visits == 0` changes nothing and returns the
    /// current count (0 for an absent key, which is not inserted).
    ///
    /// With [`entries`](Self::entries), this rebuilds a counter (a checkpoint's restore):
    /// adding every entry of one counter to an empty one gives a counter that answers every
    /// query the same. Errors with [`CounterFull`] (changing nothing) as
    /// [`increment_hash`](Self::increment_hash) does. *O*(probe).
    pub fn add_hash(&mut self, hash: u64, visits: u32) -> Result<u32, CounterFull> {
        if visits == 0 {
            return Ok(self.get_hash(hash));
        }
        match self.probe(hash) {
            Probe::Found(slot) => {
                let c = self.counts[slot].saturating_add(visits);
                self.counts[slot] = c;
                Ok(c)
            }
            Probe::Vacant(slot) => {
                self.hashes[slot] = hash;
                self.counts[slot] = visits;
                self.len += 1;
                Ok(visits)
            }
            Probe::Full => Err(CounterFull { hash }),
        }
    }

    /// Every counted key as `(hash, count)`, in slot order (`len` items, each count at least
    /// 1): what a checkpoint stores. Adding them with [`add_hash`](Self::add_hash) to an
    /// empty counter rebuilds one whose counts, `len` and fullness are equal; slots may sit
    /// elsewhere in the table, which no query can observe. *O*(N).
    pub fn entries(&self) -> impl Iterator<Item = (u64, u32)> + '_ {
        self.hashes
            .iter()
            .zip(&self.counts)
            .filter(|(_, &c)| c > 0)
            .map(|(&h, &c)| (h, c))
    }

    /// The count of the tuple `key`: 0 if it was never counted (or was refused).
    #[inline]
    pub fn get(&self, key: &[i32]) -> u32 {
        self.get_hash(hash_key(key))
    }

    /// [`get`](Self::get) for a precomputed [`hash_key`].
    pub fn get_hash(&self, hash: u64) -> u32 {
        match self.probe(hash) {
            Probe::Found(slot) => self.counts[slot],
            Probe::Vacant(_) | Probe::Full => 0,
        }
    }

    /// `phi` and the count of Equation (5) in one call: quantises `values` with `scale` into
    /// the front of `scratch` (see [`quantize`]), increments that tuple and returns its new
    /// count (at least 1).
    ///
    /// `scratch` must hold at least `values.len()` values; a longer one is fine (only its
    /// first `values.len()` entries are written). Errors from [`quantize`] leave the counter
    /// unchanged, and so does [`CounterFull`]. *O*(n + probe) for n values.
    pub fn observe(
        &mut self,
        values: &[f32],
        scale: f32,
        scratch: &mut [i32],
    ) -> Result<u32, CounterError> {
        let n = values.len();
        let Some(key) = scratch.get_mut(..n) else {
            return Err(CounterError::Quantize(QuantizeError::Len(LenMismatch {
                what: "quantize scratch",
                expected: n,
                got: scratch.len(),
            })));
        };
        quantize(values, scale, key)?;
        Ok(self.increment(key)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_rebuild_an_equal_counter() {
        // A small table, filled until it is full, so that probes wrap around its end.
        let mut a = VisitCounter::<8>::new();
        for k in 0..40i32 {
            let _ = a.increment(&[k % 11, 3]);
        }
        assert!(a.is_full());
        let mut b = VisitCounter::<8>::new();
        for (h, c) in a.entries() {
            b.add_hash(h, c).unwrap();
        }
        assert_eq!(
            (a.len(), a.total(), a.is_full()),
            (b.len(), b.total(), b.is_full())
        );
        for k in 0..11i32 {
            assert_eq!(a.get(&[k, 3]), b.get(&[k, 3]), "key {k}");
            assert_eq!(a.increment(&[k, 3]), b.increment(&[k, 3]), "key {k}");
        }
        assert_eq!(b.add_hash(hash_key(&[0, 3]), 0), Ok(a.get(&[0, 3])));
        assert_eq!(b.add_hash(hash_key(&[99]), 0), Ok(0));
        assert_eq!(b.add_hash(hash_key(&[0, 3]), u32::MAX), Ok(u32::MAX));
    }

    /// FNV-1a over bytes, written independently of `Fnv1a`, for the published test vectors.
    fn fnv1a_bytes(bytes: &[u8]) -> u64 {
        let mut h: u64 = 0xcbf29ce484222325;
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x100000001b3);
        }
        h
    }

    #[test]
    fn fnv_matches_published_vectors() {
        // From the FNV reference test suite (Landon Curt Noll's test_fnv.c, FNV-1a 64).
        assert_eq!(fnv1a_bytes(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a_bytes(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a_bytes(b"foobar"), 0x85944171f73967e8);
        let mut h = Fnv1a::new();
        h.write_bytes(b"foobar");
        assert_eq!(h.finish(), 0x85944171f73967e8);
    }

    #[test]
    fn hash_key_is_little_endian_fnv() {
        assert_eq!(hash_key(&[]), 0xcbf29ce484222325);
        // "abcd" little-endian is 0x64636261.
        assert_eq!(
            hash_key(&[i32::from_le_bytes(*b"abcd")]),
            fnv1a_bytes(b"abcd")
        );
        // Golden value, computed with Python:
        // struct.pack('<3i', 1, -2, 3) through FNV-1a 64.
        assert_eq!(hash_key(&[1, -2, 3]), 0xfac75d3b44ed1fb2);
        // Order matters.
        assert_ne!(hash_key(&[1, 2]), hash_key(&[2, 1]));
        // Usable in const context.
        const H: u64 = hash_key(&[1, -2, 3]);
        assert_eq!(H, 0xfac75d3b44ed1fb2);
    }

    #[test]
    fn quantize_truncates_toward_zero() {
        let mut out = [9; 7];
        quantize(&[2.7, -2.7, -0.4, 0.0, 0.53, 1.0, -1.0], 100.0, &mut out).unwrap();
        // 0.53 * 100 in f32 is 52.999996.
        assert_eq!(out, [270, -270, -40, 0, 52, 100, -100]);
        quantize(&[2.7, -2.7, -0.4, 0.0, 0.99, 1.5, -1.5], 1.0, &mut out).unwrap();
        assert_eq!(out, [2, -2, 0, 0, 0, 1, -1]);
        quantize(&[], 1.0, &mut []).unwrap();
    }

    #[test]
    fn quantize_range_edges() {
        let mut out = [0; 1];
        assert_eq!(quantize(&[-2_147_483_648.0], 1.0, &mut out), Ok(()));
        assert_eq!(out, [i32::MIN]);
        // The largest f32 below 2^31.
        assert_eq!(quantize(&[2_147_483_520.0], 1.0, &mut out), Ok(()));
        assert_eq!(out, [2_147_483_520]);
        assert_eq!(
            quantize(&[2_147_483_648.0], 1.0, &mut out),
            Err(QuantizeError::OutOfRange { index: 0 })
        );
        assert_eq!(
            quantize(&[3.0e38], 100.0, &mut out), // overflows to +inf
            Err(QuantizeError::OutOfRange { index: 0 })
        );
        assert_eq!(out, [2_147_483_520]);
    }

    #[test]
    fn quantize_errors_leave_output() {
        let mut out = [7; 3];
        assert_eq!(
            quantize(&[1.0, f32::NAN, 2.0], 1.0, &mut out),
            Err(QuantizeError::NotFinite { index: 1 })
        );
        assert_eq!(
            quantize(&[1.0, 2.0, f32::NEG_INFINITY], 1.0, &mut out),
            Err(QuantizeError::NotFinite { index: 2 })
        );
        assert_eq!(
            quantize(&[1.0; 3], f32::INFINITY, &mut out),
            Err(QuantizeError::ScaleNotFinite)
        );
        assert_eq!(
            quantize(&[1.0; 2], 1.0, &mut out),
            Err(QuantizeError::Len(LenMismatch {
                what: "quantized output",
                expected: 2,
                got: 3
            }))
        );
        assert_eq!(out, [7; 3]);
    }

    #[test]
    fn counts_and_full_table() {
        let mut c = VisitCounter::<8>::new();
        assert!(c.is_empty() && c.capacity() == 8);
        for k in 0..8 {
            assert_eq!(c.increment(&[k]), Ok(1));
        }
        assert!(c.is_full());
        let h = hash_key(&[8]);
        assert_eq!(c.increment(&[8]), Err(CounterFull { hash: h }));
        assert_eq!(c.get(&[8]), 0);
        assert_eq!(c.len(), 8);
        for k in 0..8 {
            assert_eq!(c.get(&[k]), 1);
            assert_eq!(c.increment(&[k]), Ok(2));
        }
        assert_eq!(c.total(), 16);
        c.clear();
        assert!(c.is_empty());
        assert_eq!(c.get(&[0]), 0);
        assert_eq!(c.increment(&[8]), Ok(1));
    }

    #[test]
    fn probing_resolves_home_slot_collisions() {
        // Two hashes with the same home slot (same folded low bits) keep separate counts.
        let mut c = VisitCounter::<4>::new();
        let a = 0x0000_0001_0000_0001u64; // fold: 1 ^ 1 = 0
        let b = 0u64; // fold: 0
        assert_eq!(c.increment_hash(a), Ok(1));
        assert_eq!(c.increment_hash(b), Ok(1));
        assert_eq!(c.increment_hash(a), Ok(2));
        assert_eq!((c.get_hash(a), c.get_hash(b)), (2, 1));
        // Home slot 3: `d` takes it, `e` probes 3, wraps to 0 and 1 (taken) and lands in 2.
        let d = 3u64;
        let e = 0x0000_0003_0000_0000u64; // fold: 3
        assert_eq!(c.increment_hash(d), Ok(1));
        assert_eq!(c.increment_hash(e), Ok(1));
        assert!(c.is_full());
        assert_eq!(c.get_hash(e), 1);
        assert_eq!(c.get_hash(7), 0);
    }

    #[test]
    fn counts_saturate() {
        let mut c = VisitCounter::<2>::new();
        c.increment_hash(5).unwrap();
        // Reach into the slot to avoid 4 billion increments.
        let slot = c.counts.iter().position(|&n| n == 1).unwrap();
        c.counts[slot] = u32::MAX - 1;
        assert_eq!(c.increment_hash(5), Ok(u32::MAX));
        assert_eq!(c.increment_hash(5), Ok(u32::MAX));
    }

    #[test]
    fn observe_quantizes_then_counts() {
        let mut c = VisitCounter::<16>::new();
        let mut scratch = [0i32; 8];
        assert_eq!(c.observe(&[0.31, 0.319], 100.0, &mut scratch), Ok(1));
        assert_eq!(&scratch[..2], &[31, 31]);
        assert_eq!(c.observe(&[0.315, 0.3101], 100.0, &mut scratch), Ok(2));
        assert_eq!(c.get(&[31, 31]), 2);
        // An empty projection is one key: the empty tuple.
        assert_eq!(c.observe(&[], 100.0, &mut []), Ok(1));
        assert_eq!(c.get(&[]), 1);
        assert_eq!(
            c.observe(&[1.0; 3], 1.0, &mut [0; 2]),
            Err(CounterError::Quantize(QuantizeError::Len(LenMismatch {
                what: "quantize scratch",
                expected: 3,
                got: 2
            })))
        );
        assert!(matches!(
            c.observe(&[f32::NAN], 1.0, &mut scratch),
            Err(CounterError::Quantize(QuantizeError::NotFinite {
                index: 0
            }))
        ));
        assert_eq!(c.len(), 2);
    }

    #[test]
    fn errors_display() {
        assert_eq!(
            CounterFull { hash: 0xab }.to_string(),
            "visit counter is full (rejected hash 0x00000000000000ab)"
        );
        assert_eq!(
            CounterError::Quantize(QuantizeError::OutOfRange { index: 2 }).to_string(),
            "value 2 times the scale does not fit in an i32"
        );
        assert_eq!(
            format!("{:?}", VisitCounter::<4>::new()),
            "VisitCounter { len: 0, capacity: 4 }"
        );
    }
}
