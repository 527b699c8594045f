//! A small seeded random number generator: PCG32 (XSH-RR, 64-bit state).
//!
//! The generator is the one of O'Neill's reference `pcg32` (`pcg32_srandom_r` seeding), so its
//! streams are bit-identical on every target and match the published reference values. It is
//! not cryptographic; it is fast (one 64-bit multiply per `u32`) and small (16 bytes).
//!
//! ```
//! use isa_core::rng::Rng;
//! let mut a = Rng::new(42);
//! let mut b = Rng::new(42);
//! assert_eq!(a.next_u32(), b.next_u32());
//! let die = a.below(6);
//! assert!(die < 6);
//! ```

const MULTIPLIER: u64 = 6_364_136_223_846_793_005;
/// The stream used by [`Rng::new`] (the reference's default `initseq`, 54).
pub const DEFAULT_STREAM: u64 = 54;

/// PCG32 generator state. Copying it forks the stream (both copies produce the same values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Rng {
    state: u64,
    inc: u64,
}

impl Rng {
    /// A generator seeded with `seed` on the default stream. Constant time, no allocation.
    pub const fn new(seed: u64) -> Self {
        Self::with_stream(seed, DEFAULT_STREAM)
    }

    /// A generator seeded with `seed` on stream `stream` (as `pcg32_srandom_r(seed, stream)`).
    /// Different streams with the same seed are independent sequences.
    pub const fn with_stream(seed: u64, stream: u64) -> Self {
        let mut rng = Rng {
            state: 0,
            inc: (stream << 1) | 1,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(seed);
        rng.step();
        rng
    }

    /// Raw state and increment, e.g. for a checkpoint. [`Rng::from_parts`] restores them.
    pub const fn to_parts(&self) -> (u64, u64) {
        (self.state, self.inc)
    }

    /// Restores a generator saved with [`Rng::to_parts`]. The increment is forced odd.
    pub const fn from_parts(state: u64, inc: u64) -> Self {
        Rng {
            state,
            inc: inc | 1,
        }
    }

    #[inline(always)]
    const fn step(&mut self) {
        self.state = self.state.wrapping_mul(MULTIPLIER).wrapping_add(self.inc);
    }

    /// The next 32 uniformly distributed bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.step();
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// The next 64 uniformly distributed bits (two `u32` draws, high word first).
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let hi = self.next_u32() as u64;
        let lo = self.next_u32() as u64;
        (hi << 32) | lo
    }

    /// A uniform integer in `0..n`, without modulo bias (Lemire's multiply-and-reject).
    ///
    /// Returns 0 when `n == 0` (there is nothing to choose from). Constant expected time.
    #[inline]
    pub fn below(&mut self, n: u32) -> u32 {
        if n == 0 {
            return 0;
        }
        let mut m = self.next_u32() as u64 * n as u64;
        let mut low = m as u32;
        if low < n {
            let threshold = n.wrapping_neg() % n;
            while low < threshold {
                m = self.next_u32() as u64 * n as u64;
                low = m as u32;
            }
        }
        (m >> 32) as u32
    }

    /// A uniform `f32` in `[0, 1)`, with 24 random bits.
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs of O'Neill's `pcg32-demo` with `pcg32_srandom_r(&rng, 42, 54)`, as
    /// printed by the reference C implementation (pcg-c-basic, `pcg32-demo.c`).
    #[test]
    fn matches_reference_stream() {
        let mut rng = Rng::with_stream(42, 54);
        let expected = [
            0xa15c02b7u32,
            0x7b47f409,
            0xba1d3330,
            0x83d2f293,
            0xbfa4784b,
            0xcbed606e,
        ];
        for e in expected {
            assert_eq!(rng.next_u32(), e);
        }
    }

    #[test]
    fn below_is_in_range_and_covers_all_values() {
        let mut rng = Rng::new(7);
        let mut seen = [0u32; 5];
        for _ in 0..10_000 {
            let v = rng.below(5);
            assert!(v < 5);
            seen[v as usize] += 1;
        }
        // Each value is expected 2,000 times; 5 sigma is about 200.
        for s in seen {
            assert!((1_800..2_200).contains(&s), "{seen:?}");
        }
        assert_eq!(rng.below(0), 0);
        assert_eq!(rng.below(1), 0);
    }

    #[test]
    fn f32_in_unit_interval() {
        let mut rng = Rng::new(1);
        for _ in 0..10_000 {
            let x = rng.next_f32();
            assert!((0.0..1.0).contains(&x));
        }
    }

    #[test]
    fn parts_round_trip() {
        let mut a = Rng::new(9);
        a.next_u32();
        let mut b = Rng::from_parts(a.to_parts().0, a.to_parts().1);
        assert_eq!(a.next_u64(), b.next_u64());
    }
}
