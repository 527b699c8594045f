//! isa-core's two fixed-capacity collections against their nearest `heapless` equivalents:
//! `VisitCounter` (an open-addressing table of 64-bit hashes and counts) against heapless's
//! `FnvIndexMap<u64, u32, N>`, and `GoalBuffer` (a ring of states, the oldest evicted) against
//! the same semantics over a heapless `Deque`; their sizes, and the wall time of the same work
//! (medians of 11 runs). Why isa-core keeps its own: `tests/firmware/README.md`.
//!
//! ```sh
//! cargo run --release -p isa-core --example heapless_compare
//! ```
use std::hint::black_box;
use std::time::Instant;

use heapless::index_map::FnvIndexMap;
use heapless::Deque;
use isa_core::counter::{hash_key, VisitCounter};
use isa_core::goal_buffer::GoalBuffer;

const N: usize = 1 << 14;

/// GoalBuffer's semantics over a heapless Deque.
struct HGoal<const CAP: usize, const DIM: usize> {
    q: Deque<[f32; DIM], CAP>,
    dims: usize,
}

impl<const CAP: usize, const DIM: usize> HGoal<CAP, DIM> {
    fn new(dims: usize) -> Self {
        HGoal {
            q: Deque::new(),
            dims,
        }
    }
    fn contains(&self, s: &[f32]) -> bool {
        self.q.iter().any(|e| {
            e[..self.dims]
                .iter()
                .zip(s)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        })
    }
    fn insert(&mut self, s: &[f32]) -> bool {
        if self.contains(s) {
            return false;
        }
        if self.q.is_full() {
            self.q.pop_front();
        }
        let mut e = [0.0; DIM];
        e[..self.dims].copy_from_slice(s);
        let _ = self.q.push_back(e);
        true
    }
    fn get(&self, i: usize) -> Option<&[f32]> {
        let (a, b) = self.q.as_slices();
        if i < a.len() {
            Some(&a[i][..self.dims])
        } else {
            b.get(i - a.len()).map(|e| &e[..self.dims])
        }
    }
}

fn median(mut f: impl FnMut() -> u64) -> f64 {
    let mut t: Vec<f64> = (0..11)
        .map(|_| {
            let s = Instant::now();
            black_box(f());
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[5]
}

fn main() {
    println!(
        "sizes: VisitCounter<{N}> {} bytes, FnvIndexMap<u64, u32, {N}> {} bytes; \
         GoalBuffer<64, 48> {} bytes, Deque<[f32; 48], 64> + dims {} bytes",
        size_of::<VisitCounter<N>>(),
        size_of::<FnvIndexMap<u64, u32, N>>(),
        size_of::<GoalBuffer<64, 48>>(),
        size_of::<HGoal<64, 48>>()
    );
    // 200k increments over 10k distinct keys (a table 61% full).
    let keys: Vec<u64> = (0..10_000i32).map(|k| hash_key(&[k, k * 7, -k])).collect();
    let ours = median(|| {
        let mut c = Box::new(VisitCounter::<N>::new());
        let mut s = 0u64;
        for r in 0..200_000usize {
            s += c.increment_hash(keys[(r * 7919) % keys.len()]).unwrap() as u64;
        }
        s
    });
    let theirs = median(|| {
        let mut c = Box::new(FnvIndexMap::<u64, u32, N>::new());
        let mut s = 0u64;
        for r in 0..200_000usize {
            let k = keys[(r * 7919) % keys.len()];
            let v = match c.get_mut(&k) {
                Some(v) => {
                    *v = v.saturating_add(1);
                    *v
                }
                None => {
                    c.insert(k, 1).unwrap();
                    1
                }
            };
            s += v as u64;
        }
        s
    });
    println!(
        "200k counter increments, 10k keys: VisitCounter {ours:.2} ms, FnvIndexMap {theirs:.2} ms"
    );
    // 20k goal insertions (a quarter duplicates) into 64 slots, then 20k samples by index.
    let states: Vec<[f32; 48]> = (0..15_000)
        .map(|k| core::array::from_fn(|j| (k * 48 + j) as f32))
        .collect();
    let ours = median(|| {
        let mut b = GoalBuffer::<64, 48>::new(48).unwrap();
        let mut s = 0u64;
        for r in 0..20_000usize {
            s += (b.insert(&states[(r * 3) % states.len() % (r / 4 + 1)])
                == Ok(isa_core::goal_buffer::Inserted::New)) as u64;
            s += b.get(r % b.len()).map_or(0, |g| g[0] as u64);
        }
        s
    });
    let theirs = median(|| {
        let mut b = HGoal::<64, 48>::new(48);
        let mut s = 0u64;
        for r in 0..20_000usize {
            s += b.insert(&states[(r * 3) % states.len() % (r / 4 + 1)]) as u64;
            s += b.get(r % b.q.len()).map_or(0, |g| g[0] as u64);
        }
        s
    });
    println!("20k goal inserts and reads: GoalBuffer {ours:.2} ms, heapless Deque {theirs:.2} ms");
}
