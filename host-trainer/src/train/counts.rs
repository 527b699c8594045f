//! Exact visit counts of any number of keys, in isa-core's fixed-size hashed counters.

use isa_core::counter::{
    hash_key, quantize, CounterError, CounterFull, QuantizeError, VisitCounter,
};
use isa_core::LenMismatch;

use super::checkpoint::{Reader, Tensors};
use crate::error::{bail, Context, Result};

/// Slots of one shard of a visit counter (`Counts`).
pub const COUNTER_SLOTS: usize = 1 << 14;
/// Shards a visit counter may grow to: 67,108,864 slots of 12 bytes (768 MiB; each shard
/// 192 KiB). At the limit shards fill up to all their slots, lookups slowing past 5/8.
pub const MAX_COUNTER_SHARDS: usize = 1 << 12;

type Counter = VisitCounter<COUNTER_SLOTS>;

/// Visit counts in isa-core [`VisitCounter`]s ("shards") of [`COUNTER_SLOTS`] each, a key's
/// shard picked by bits 48.. of its hash (the slot within a shard by its low bits, so the two
/// are independent). It starts with one shard and doubles them whenever a shard reaches 5/8
/// of its slots, moving each key to its shard among the new count: the counts are exact
/// whatever the number of shards, as the reference's Python dictionaries are (a 3m agent's
/// position, cooldown and last action take 10,000s of keys in a long exploration, and the
/// "w/o influence scope" ablation's whole states can be new at every env step). Beyond
/// [`MAX_COUNTER_SHARDS`] a new key is refused with [`CounterFull`].
pub(super) struct Counts {
    pub(super) shards: Vec<Box<Counter>>,
    max_shards: usize,
}

impl Counts {
    /// Keys a shard takes before the shards double.
    const GROW_AT: usize = COUNTER_SLOTS * 5 / 8;

    /// One empty shard, growing to at most `max_shards` (a power of two).
    pub(super) fn new(max_shards: usize) -> Self {
        Counts {
            shards: vec![Box::new(Counter::new())],
            max_shards: max_shards.next_power_of_two(),
        }
    }

    /// [`VisitCounter::observe`] across the shards.
    pub(super) fn observe(
        &mut self,
        values: &[f32],
        scale: f32,
        scratch: &mut [i32],
    ) -> Result<u32, CounterError> {
        let got = scratch.len();
        let Some(key) = scratch.get_mut(..values.len()) else {
            return Err(CounterError::Quantize(QuantizeError::Len(LenMismatch {
                what: "quantize scratch",
                expected: values.len(),
                got,
            })));
        };
        quantize(values, scale, key)?;
        Ok(self.add_hash(hash_key(key), 1)?)
    }

    /// Every counted key as `(hash, count)`, shard by shard (what a checkpoint stores).
    pub(super) fn entries(&self) -> impl Iterator<Item = (u64, u32)> + '_ {
        self.shards.iter().flat_map(|s| s.entries())
    }

    /// Forgets every key (the shards stay).
    pub(super) fn clear(&mut self) {
        for s in &mut self.shards {
            s.clear();
        }
    }

    /// [`VisitCounter::add_hash`] in the hash's shard, the shards doubled first if that one
    /// is 5/8 full (a checkpoint's restore, and every count).
    pub(super) fn add_hash(&mut self, hash: u64, visits: u32) -> Result<u32, CounterFull> {
        let mut shard = hash_shard(hash, self.shards.len());
        if self.shards[shard].len() >= Self::GROW_AT && self.shards.len() < self.max_shards {
            self.grow()?;
            shard = hash_shard(hash, self.shards.len());
        }
        self.shards[shard].add_hash(hash, visits)
    }

    /// Doubles the shards: shard `s`'s keys stay or move to `s + n` by their next hash bit.
    fn grow(&mut self) -> Result<(), CounterFull> {
        let n = self.shards.len();
        self.shards.extend((0..n).map(|_| Box::new(Counter::new())));
        for s in 0..n {
            let keys: Vec<(u64, u32)> = self.shards[s].entries().collect();
            self.shards[s].clear();
            for (hash, visits) in keys {
                let to = hash_shard(hash, 2 * n);
                self.shards[to].add_hash(hash, visits)?;
            }
        }
        Ok(())
    }
}

/// The shard of `hash` among `shards` (a power of two): bits 48.. of the hash.
pub(super) fn hash_shard(hash: u64, shards: usize) -> usize {
    (hash >> 48) as usize & (shards - 1)
}

impl Counts {
    /// Puts every counted key into `t` as `NAME.hashes` (U64) and `NAME.counts` (U32), shard by
    /// shard.
    pub(super) fn save(&self, t: &mut Tensors, name: &str) {
        let (hashes, counts): (Vec<u64>, Vec<u32>) = self.entries().unzip();
        t.u64_flat(format!("{name}.hashes"), &hashes);
        t.u32_flat(format!("{name}.counts"), &counts);
    }

    /// Replaces the counts by the ones [`Counts::save`] put under `name`.
    pub(super) fn restore(&mut self, r: &Reader<'_>, name: &str) -> Result<()> {
        let hashes = r.u64_flat(&format!("{name}.hashes"))?;
        let counts = r.u32_flat(&format!("{name}.counts"))?;
        if hashes.len() != counts.len() || counts.contains(&0) {
            bail!("the checkpoint's `{name}` entries are inconsistent");
        }
        self.clear();
        for (h, c) in hashes.into_iter().zip(counts) {
            self.add_hash(h, c)
                .with_context(|| format!("restoring `{name}`"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use isa_core::rng::Rng;

    #[test]
    fn growing_counts_stay_exact() {
        let mut one = Counts::new(1);
        let mut many = Counts::new(MAX_COUNTER_SHARDS);
        let mut scratch = [0i32; 2];
        let mut rng = Rng::new(5);
        // More distinct keys than one table holds: the shards double (1 to 8) and every
        // count stays exact; a counter kept to one shard counts the same while it has room.
        let mut exact = std::collections::HashMap::new();
        for t in 0..4 * COUNTER_SLOTS {
            let v = [rng.below(1000) as f32, (t % 150) as f32];
            let c = many.observe(&v, 1.0, &mut scratch).unwrap();
            let e = exact.entry((v[0] as i32, v[1] as i32)).or_insert(0);
            *e += 1;
            assert_eq!(c, *e);
            if t < COUNTER_SLOTS / 2 {
                assert_eq!(one.observe(&v, 1.0, &mut scratch).unwrap(), c);
            }
        }
        assert!(exact.len() > 3 * COUNTER_SLOTS, "{} keys", exact.len());
        assert_eq!(many.shards.len(), 8);
        assert_eq!(many.entries().count(), exact.len());
        for (&(a, b), &n) in &exact {
            let hash = hash_key(&[a, b]);
            let s = hash_shard(hash, many.shards.len());
            assert_eq!(many.shards[s].get_hash(hash), n);
        }
        // Rebuilt from its entries (a checkpoint), it answers the same.
        let mut back = Counts::new(MAX_COUNTER_SHARDS);
        for (h, c) in many.entries() {
            back.add_hash(h, c).unwrap();
        }
        let sorted = |c: &Counts| {
            let mut e: Vec<(u64, u32)> = c.entries().collect();
            e.sort_unstable();
            e
        };
        assert_eq!(back.shards.len(), many.shards.len());
        assert_eq!(sorted(&back), sorted(&many));
        let v = [3.0, 4.0];
        assert_eq!(
            back.observe(&v, 1.0, &mut scratch).unwrap(),
            many.observe(&v, 1.0, &mut scratch).unwrap()
        );
        // At its shard limit, a full counter refuses a new key and keeps the old ones.
        for t in 0.. {
            let v = [t as f32, -1.0];
            match one.observe(&v, 1.0, &mut scratch) {
                Ok(_) => {}
                Err(CounterError::Full(_)) => break,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(one.shards.len(), 1);
        assert_eq!(one.entries().count(), COUNTER_SLOTS);
        let err = many
            .observe(&[1.0, 2.0, 3.0], 1.0, &mut scratch)
            .unwrap_err();
        assert!(err.to_string().contains("quantize scratch"), "{err}");
    }
}
