//! `DimSet` against a `BTreeSet<usize>` model.

use std::collections::BTreeSet;

use isa_core::scope::{DimSet, ProjectError};
use proptest::prelude::*;

type Set = DimSet<4>;

fn build(dims: &[usize]) -> (Set, BTreeSet<usize>) {
    let mut set = Set::new();
    let mut model = BTreeSet::new();
    for &d in dims {
        assert_eq!(set.insert(d), Ok(model.insert(d)));
    }
    (set, model)
}

fn same(set: &Set, model: &BTreeSet<usize>) {
    assert!(set.iter().eq(model.iter().copied()), "{set:?} vs {model:?}");
    assert_eq!(set.len(), model.len());
    assert_eq!(set.is_empty(), model.is_empty());
    assert_eq!(set.end(), model.last().map_or(0, |&d| d + 1));
    for d in 0..300 {
        assert_eq!(set.contains(d), model.contains(&d));
    }
}

proptest! {
    #[test]
    fn algebra_matches_btreeset(
        a in prop::collection::vec(0usize..256, 0..40),
        b in prop::collection::vec(0usize..256, 0..40),
        removed in prop::collection::vec(0usize..300, 0..10),
    ) {
        let (mut sa, mut ma) = build(&a);
        let (sb, mb) = build(&b);
        same(&sa, &ma);
        same(&sa.union(&sb), &ma.union(&mb).copied().collect());
        same(&sa.intersection(&sb), &ma.intersection(&mb).copied().collect());
        same(&sa.difference(&sb), &ma.difference(&mb).copied().collect());
        prop_assert_eq!(sa.intersects(&sb), !ma.is_disjoint(&mb));
        for d in removed {
            prop_assert_eq!(sa.remove(d), ma.remove(&d));
        }
        same(&sa, &ma);
    }

    #[test]
    fn full_and_insert_bounds(n in 0usize..=256, beyond in 256usize..1000) {
        same(&Set::full(n).unwrap(), &(0..n).collect());
        prop_assert!(Set::new().insert(beyond).is_err());
        prop_assert!(Set::full(beyond + 1).is_err());
    }

    #[test]
    fn projection_matches_model(
        dims in prop::collection::vec(0usize..256, 0..30),
        state_len in 0usize..260,
        spare in 0usize..3,
    ) {
        let (set, model) = build(&dims);
        let state: Vec<f32> = (0..state_len).map(|k| k as f32 * 0.5).collect();
        let mut out = vec![-1.0f32; model.len() + spare];
        let result = set.project(&state, &mut out);
        if model.last().is_some_and(|&d| d >= state_len) {
            prop_assert!(matches!(result, Err(ProjectError::Dim(_))));
            prop_assert!(out.iter().all(|&v| v == -1.0), "output untouched on error");
        } else {
            prop_assert_eq!(result, Ok(model.len()));
            let expected: Vec<f32> = model.iter().map(|&d| state[d]).collect();
            prop_assert_eq!(&out[..model.len()], &expected[..]);
            prop_assert!(out[model.len()..].iter().all(|&v| v == -1.0));
        }
    }
}
