//! `isa_core::mi` against straightforward `f64` reference models (proptest).
//!
//! The references count with `HashMap`s and compute every quantity from its definition in
//! two passes (marginals first, then `sum p ln(p / (p p))`), in `f64`: a different formula,
//! precision and data structure from the crate's single-pass `f32` `n ln n` sums.

use std::collections::HashMap;
use std::hash::Hash;

use isa_core::mi::{
    bin, mutual_info, normalized_mutual_info, score_rollout, ActionScore, HistogramError,
    JointHistogram, MiError, Rollout, ScoreConfig, NO_ACTION,
};
use proptest::prelude::*;

const TOL: f32 = 1e-4;

fn count<K: Hash + Eq>(keys: impl Iterator<Item = K>) -> HashMap<K, f64> {
    let mut m = HashMap::new();
    for k in keys {
        *m.entry(k).or_insert(0.0) += 1.0;
    }
    m
}

/// `(I(X;Y), H(X), H(Y))` in nats from (x, y) pairs, by definition.
fn mi_f64<X: Hash + Eq + Copy, Y: Hash + Eq + Copy>(pairs: &[(X, Y)]) -> (f64, f64, f64) {
    let n = pairs.len() as f64;
    if pairs.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    let px = count(pairs.iter().map(|p| p.0));
    let py = count(pairs.iter().map(|p| p.1));
    let pxy = count(pairs.iter().copied());
    let i = pxy
        .iter()
        .map(|(&(x, y), &c)| (c / n) * ((c / n) / ((px[&x] / n) * (py[&y] / n))).ln())
        .sum();
    (i, entropy_f64(&px, n), entropy_f64(&py, n))
}

fn entropy_f64<K>(m: &HashMap<K, f64>, n: f64) -> f64 {
    m.values().map(|&c| -(c / n) * (c / n).ln()).sum()
}

fn nmi_f64(i: f64, hx: f64, hy: f64) -> f64 {
    if hx <= 1e-12 || hy <= 1e-12 {
        0.0
    } else {
        i / ((hx + hy) / 2.0)
    }
}

/// (conditioned, pooled, conditional MI) of Y = 1[action == a] from (context, bin, action)
/// samples: conditional sums weighted by p(c), then the ratio.
fn reference_score(samples: &[(usize, i32, u8)], a: u8) -> (f64, f64, f64) {
    let n = samples.len() as f64;
    let mut by_context: HashMap<usize, Vec<(i32, bool)>> = HashMap::new();
    for &(c, x, act) in samples {
        by_context.entry(c).or_default().push((x, act == a));
    }
    let (mut i, mut hx, mut hy) = (0.0, 0.0, 0.0);
    for pairs in by_context.values() {
        let p = pairs.len() as f64 / n;
        let (ic, hxc, hyc) = mi_f64(pairs);
        i += p * ic;
        hx += p * hxc;
        hy += p * hyc;
    }
    let pooled: Vec<(i32, bool)> = samples.iter().map(|&(_, x, act)| (x, act == a)).collect();
    let (ip, hxp, hyp) = mi_f64(&pooled);
    (nmi_f64(i, hx, hy), nmi_f64(ip, hxp, hyp), i.max(0.0))
}

fn assert_score(got: ActionScore, want: (f64, f64, f64), what: &str) {
    let (c, p, m) = want;
    assert!(
        (got.conditioned - c as f32).abs() < TOL
            && (got.pooled - p as f32).abs() < TOL
            && (got.conditional_mi - m as f32).abs() < TOL,
        "{what}: got {got:?}, want conditioned {c}, pooled {p}, conditional_mi {m}"
    );
}

const C: usize = 4;
const B: usize = 8;
const A: usize = 5;

fn samples() -> impl Strategy<Value = Vec<(usize, i32, u8)>> {
    // Skewed generators, so that degenerate cases (one bin, an action never taken, a
    // context with one sample) turn up often.
    prop_oneof![
        prop::collection::vec((0..C, -1i32..=1, 0u8..A as u8), 0..300),
        prop::collection::vec((0..C, -3i32..=4, 0u8..3), 0..60),
        prop::collection::vec((0..2usize, 0i32..=1, 0u8..2), 0..12),
    ]
}

proptest! {
    /// The three scores of every action match the f64 reference.
    #[test]
    fn scores_match_reference(samples in samples()) {
        let mut h = JointHistogram::<C, B, A>::new();
        for &(c, x, a) in &samples {
            h.add(c, x, a).unwrap();
        }
        let mut all = [ActionScore::default(); A];
        h.score_actions(&mut all).unwrap();
        for a in 0..A as u8 {
            let want = reference_score(&samples, a);
            assert_score(h.score(a), want, &format!("action {a}"));
            prop_assert_eq!(all[usize::from(a)], h.score(a));
        }
    }

    /// Counts match a HashMap model, through clears, refused samples and too many bins.
    #[test]
    fn counts_match_model(
        ops in prop::collection::vec(
            prop_oneof![
                20 => (0..C + 1, -6i32..6, 0u8..A as u8 + 1).prop_map(Some),
                1 => Just(None), // clear
            ],
            0..200,
        )
    ) {
        let mut h = JointHistogram::<C, B, A>::new();
        let mut model: HashMap<(usize, i32, u8), u32> = HashMap::new();
        let mut bins: Vec<i32> = Vec::new();
        for op in ops {
            match op {
                None => {
                    h.clear();
                    model.clear();
                    bins.clear();
                }
                Some((c, x, a)) => {
                    let got = h.add(c, x, a);
                    let want = if c >= C {
                        Err(HistogramError::ContextOutOfRange { context: c, capacity: C })
                    } else if usize::from(a) >= A {
                        Err(HistogramError::ActionOutOfRange { action: a, capacity: A })
                    } else if !bins.contains(&x) && bins.len() == B {
                        Err(HistogramError::TooManyBins { capacity: B, bin: x })
                    } else {
                        if !bins.contains(&x) {
                            bins.push(x);
                        }
                        *model.entry((c, x, a)).or_insert(0) += 1;
                        Ok(())
                    };
                    prop_assert_eq!(got, want);
                }
            }
            prop_assert_eq!(h.bins(), &bins[..]);
            prop_assert_eq!(h.n_bins(), bins.len());
            prop_assert_eq!(h.total(), model.values().sum::<u32>());
        }
        for c in 0..C + 1 {
            for x in -6..6 {
                for a in 0..A as u8 + 1 {
                    prop_assert_eq!(h.count(c, x, a), model.get(&(c, x, a)).copied().unwrap_or(0));
                }
            }
        }
    }

    /// A (B+1)-th distinct bin is always refused, never merged.
    #[test]
    fn too_many_bins_is_an_error(extra in 0i32..1000, order in Just(()).prop_perturb(|_, mut rng| {
        let mut v: Vec<i32> = (0..B as i32).map(|b| b * 7 - 20).collect();
        for i in (1..v.len()).rev() {
            v.swap(i, rng.random_range(0..=i));
        }
        v
    })) {
        let mut h = JointHistogram::<1, B, 1>::new();
        for &b in &order {
            h.add(0, b, 0).unwrap();
            h.add(0, b, 0).unwrap();
        }
        let new = order.iter().max().unwrap() + 1 + extra;
        prop_assert_eq!(h.add(0, new, 0), Err(HistogramError::TooManyBins { capacity: B, bin: new }));
        prop_assert_eq!(h.total(), 2 * B as u32);
        prop_assert_eq!(h.n_bins(), B);
        // Known bins are still accepted.
        prop_assert_eq!(h.add(0, order[0], 0), Ok(()));
    }

    /// Count-slice MI and NMI match the f64 reference.
    #[test]
    fn count_tables_match_reference(
        (rows, cols, joint) in (1usize..5, 1usize..5).prop_flat_map(|(r, c)| {
            (Just(r), Just(c), prop::collection::vec(prop_oneof![2 => Just(0u32), 3 => 0u32..40], r * c))
        })
    ) {
        let mut pairs = Vec::new();
        for (k, &n) in joint.iter().enumerate() {
            for _ in 0..n {
                pairs.push((k / cols, k % cols));
            }
        }
        let (i, hx, hy) = mi_f64(&pairs);
        let got = mutual_info(&joint, rows, cols).unwrap();
        prop_assert!((got - i as f32).abs() < TOL && got >= 0.0, "{} vs {}", got, i);
        let got = normalized_mutual_info(&joint, rows, cols).unwrap();
        prop_assert!((got - nmi_f64(i, hx, hy) as f32).abs() < TOL, "{} vs {}", got, nmi_f64(i, hx, hy));
        prop_assert!((isa_core::mi::entropy(&joint) as f64 - mi_f64(&pairs.iter().map(|&p| (p, ())).collect::<Vec<_>>()).1).abs() < 1e-4);
    }
}

// ---------------------------------------------------------------------------------------------
// score_rollout against a reference over explicitly enumerated pairs
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Data {
    dims: usize,
    n_actions: usize,
    windows: usize,
    w_bin: f32,
    states: Vec<f32>,
    actions: Vec<u8>,
    contexts: Vec<u16>,
    episodes: Vec<u32>,
}

fn rollouts() -> impl Strategy<Value = Data> {
    (
        1usize..4,
        1usize..=A,
        1usize..=3,
        prop_oneof![Just(1.0f32), Just(0.5)],
    )
        .prop_flat_map(|(dims, n_actions, windows, w_bin)| {
            // Episodes: (length in rows, context), ids alternating 0, 1 so that an id
            // comes back after one other episode (a pair may span a one-row episode).
            let episode = (1usize..7, 0u16..C as u16);
            let row = (
                prop::collection::vec(-2i8..=2, dims),
                prop_oneof![12 => 0..n_actions as u8, 1 => Just(NO_ACTION)],
            );
            (
                Just((dims, n_actions, windows, w_bin)),
                prop::collection::vec(episode, 0..12),
                prop::collection::vec(row, 60),
            )
        })
        .prop_map(|((dims, n_actions, windows, w_bin), episodes, rows)| {
            let mut d = Data {
                dims,
                n_actions,
                windows,
                w_bin,
                states: vec![],
                actions: vec![],
                contexts: vec![],
                episodes: vec![],
            };
            let mut rows = rows.into_iter().cycle();
            for (e, &(len, context)) in episodes.iter().enumerate() {
                for t in 0..len {
                    let (s, a) = rows.next().unwrap();
                    // Values such as 0.75 put deltas on rounding boundaries for w_bin = 0.5.
                    d.states.extend(s.iter().map(|&v| f32::from(v) * 0.75));
                    d.actions.push(if t + 1 == len { NO_ACTION } else { a });
                    d.contexts.push(context);
                    d.episodes.push(e as u32 % 2);
                }
            }
            d
        })
}

proptest! {
    #[test]
    fn rollout_scores_match_reference(d in rollouts()) {
        let r = Rollout::new_checked(d.dims, &d.states, &d.actions, &d.contexts, &d.episodes).unwrap();
        let cfg = ScoreConfig { w_bin: d.w_bin, windows: d.windows, n_actions: d.n_actions };
        let mut hist = JointHistogram::<C, 16, A>::new();
        let mut out = vec![ActionScore::default(); d.n_actions * d.dims];
        score_rollout(&r, &cfg, &mut hist, &mut out).unwrap();

        let rows = d.actions.len();
        for k in 0..d.dims {
            let mut best = vec![(0.0f64, 0.0f64, 0.0f64); d.n_actions];
            for w in 1..=d.windows {
                // Pairs (r, r + w) with every row in between in the same episode.
                let samples: Vec<(usize, i32, u8)> = (0..rows.saturating_sub(w))
                    .filter(|&r| d.actions[r] != NO_ACTION)
                    .filter(|&r| d.episodes[r..=r + w].iter().all(|&e| e == d.episodes[r]))
                    .map(|r| {
                        let delta = d.states[(r + w) * d.dims + k] - d.states[r * d.dims + k];
                        (usize::from(d.contexts[r]), bin(delta, d.w_bin).unwrap(), d.actions[r])
                    })
                    .collect();
                for (a, b) in best.iter_mut().enumerate() {
                    let s = reference_score(&samples, a as u8);
                    *b = (b.0.max(s.0), b.1.max(s.1), b.2.max(s.2));
                }
            }
            for (a, &want) in best.iter().enumerate() {
                assert_score(out[a * d.dims + k], want, &format!("action {a}, dim {k}"));
            }
        }
    }

    /// Too many distinct bins in a rollout is an error naming the dimension.
    #[test]
    fn rollout_bin_overflow_names_dimension(dim in 0usize..3, n in 3usize..20) {
        // Dimension `dim` moves by 0, 1, ..., n - 1: n distinct bins; the others stay put.
        let rows = n + 1;
        let mut states = vec![0.0f32; rows * 3];
        let mut acc = 0.0;
        for r in 0..rows {
            states[r * 3 + dim] = acc;
            acc += r as f32;
        }
        let mut actions = vec![0u8; rows];
        actions[rows - 1] = NO_ACTION;
        let (contexts, episodes) = (vec![0u16; rows], vec![0u32; rows]);
        let r = Rollout::new_checked(3, &states, &actions, &contexts, &episodes).unwrap();
        let cfg = ScoreConfig { w_bin: 1.0, windows: 1, n_actions: 1 };
        let mut hist = JointHistogram::<1, 2, 1>::new();
        let e = score_rollout(&r, &cfg, &mut hist, &mut [ActionScore::default(); 3]);
        prop_assert_eq!(e, Err(MiError::Histogram {
            dim, window: 1, row: 2,
            error: HistogramError::TooManyBins { capacity: 2, bin: 2 },
        }));
    }
}

#[test]
fn reference_model_sanity() {
    // The reference itself against the hand-computed 2x2 fixture of the unit tests.
    let mut s = Vec::new();
    for &(x, a, n) in &[(0, 0, 3), (0, 1, 1), (1, 0, 1), (1, 1, 3)] {
        for _ in 0..n {
            s.push((0usize, x, a));
        }
    }
    let (c, p, m) = reference_score(&s, 1);
    assert!((m - 0.130_812).abs() < 1e-6 && (c - 0.188_722).abs() < 1e-6 && (p - c).abs() < 1e-12);
}
