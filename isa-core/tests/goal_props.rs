//! Properties of individual goals and distances against std references.

use std::collections::BTreeSet;

use isa_core::goal::{individual_goal, scoped_distance, segment_distance, GoalError};
use isa_core::scope::DimSet;
use proptest::prelude::*;

/// A disjoint pair of dimension sets over `0..70` (two words, to cross a word boundary).
fn scopes() -> impl Strategy<Value = (BTreeSet<usize>, BTreeSet<usize>)> {
    prop::collection::btree_set(0usize..70, 0..12).prop_flat_map(|all| {
        let v: Vec<usize> = all.into_iter().collect();
        let n = v.len();
        (Just(v), prop::collection::vec(any::<bool>(), n)).prop_map(|(v, side)| {
            let mut c = BTreeSet::new();
            let mut s = BTreeSet::new();
            for (d, common) in v.into_iter().zip(side) {
                if common {
                    c.insert(d);
                } else {
                    s.insert(d);
                }
            }
            (c, s)
        })
    })
}

fn set(b: &BTreeSet<usize>) -> DimSet<2> {
    DimSet::from_dims(&b.iter().copied().collect::<Vec<_>>()).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// individual_goal equals the BTreeSet projection: common part, special part, zeros.
    #[test]
    fn individual_goal_matches_reference(
        (c, s) in scopes(),
        state_len in 0usize..75,
        goal_len in 0usize..16,
    ) {
        let state: Vec<f32> = (0..state_len).map(|k| k as f32 + 0.5).collect();
        let mut out = vec![f32::NAN; goal_len];
        let got = individual_goal(&state, &set(&c), &set(&s), &mut out);
        let max_dim = c.iter().chain(&s).max().copied();
        let needed = c.len() + s.len();
        match max_dim {
            Some(m) if m >= state_len => {
                prop_assert!(matches!(got, Err(GoalError::Dim(_))));
                prop_assert!(out.iter().all(|v| v.is_nan()));
            }
            _ if needed > goal_len => {
                prop_assert_eq!(got, Err(GoalError::GoalTooLong { needed, got: goal_len }));
                prop_assert!(out.iter().all(|v| v.is_nan()));
            }
            _ => {
                let mut want: Vec<f32> = c.iter().chain(&s).map(|&d| state[d]).collect();
                want.resize(goal_len, 0.0);
                prop_assert_eq!(got, Ok(needed));
                prop_assert_eq!(out, want);
            }
        }
    }

    /// scoped_distance is bit-identical to segment_distance on the projection, and both
    /// match an f64 reference.
    #[test]
    fn scoped_matches_segment(
        (c, _) in scopes(),
        vals in prop::collection::vec(prop_oneof![Just(0.0f32), Just(1.0f32), -10.0f32..10.0], 70),
        goal in prop::collection::vec(prop_oneof![Just(0.0f32), Just(1.0f32), -10.0f32..10.0], 12),
        lambda in prop_oneof![Just(0.0f32), Just(50.0f32), 0.0f32..5.0],
    ) {
        let dims = set(&c);
        let proj: Vec<f32> = c.iter().map(|&d| vals[d]).collect();
        let g = &goal[..proj.len()];
        let a = scoped_distance(&vals, &dims, g, lambda).unwrap();
        let b = segment_distance(&proj, g, lambda).unwrap();
        prop_assert_eq!(a.to_bits(), b.to_bits());
        let sq: f64 = proj.iter().zip(g).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum();
        let ham = proj.iter().zip(g).filter(|(x, y)| x != y).count() as f64;
        let want = sq.sqrt() + lambda as f64 * ham;
        prop_assert!((a as f64 - want).abs() <= 1e-5 * want.max(1.0), "{a} vs {want}");
    }
}
