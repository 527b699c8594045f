//! `GoalBuffer` against a `Vec<Vec<f32>>` set with oldest-first eviction.

use isa_core::goal_buffer::{GoalBuffer, Inserted};
use isa_core::rng::Rng;
use proptest::prelude::*;

/// A small alphabet, with both zeros, so that duplicates (and near-duplicates) occur.
fn value() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), Just(-0.0f32), Just(1.0f32), Just(2.5f32)]
}

fn bits(s: &[f32]) -> Vec<u32> {
    s.iter().map(|v| v.to_bits()).collect()
}

fn check<const CAP: usize>(states: &[Vec<f32>]) -> Result<(), TestCaseError> {
    let mut b = GoalBuffer::<CAP, 4>::new(2).unwrap();
    let mut model: Vec<Vec<f32>> = Vec::new();
    for s in states {
        let expected = if model.iter().any(|m| bits(m) == bits(s)) {
            Inserted::Duplicate
        } else if model.len() == CAP {
            model.remove(0);
            model.push(s.clone());
            Inserted::NewEvicted
        } else {
            model.push(s.clone());
            Inserted::New
        };
        prop_assert_eq!(b.insert(s), Ok(expected));
        prop_assert_eq!(b.len(), model.len());
        let got: Vec<Vec<u32>> = b.iter().map(bits).collect();
        let want: Vec<Vec<u32>> = model.iter().map(|m| bits(m)).collect();
        prop_assert_eq!(&got, &want);
        for (i, m) in model.iter().enumerate() {
            prop_assert_eq!(b.get(i).map(bits), Some(bits(m)));
        }
        prop_assert_eq!(b.get(model.len()), None);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// 16 possible states in a buffer of 3: frequent duplicates and evictions.
    #[test]
    fn matches_model_small(states in prop::collection::vec(prop::collection::vec(value(), 2), 0..60)) {
        check::<3>(&states)?;
    }

    /// A buffer that holds every possible state: duplicates, never an eviction.
    #[test]
    fn matches_model_roomy(states in prop::collection::vec(prop::collection::vec(value(), 2), 0..60)) {
        check::<16>(&states)?;
    }

    /// `sample` returns entry `below(len)` of the same generator.
    #[test]
    fn sample_is_entry_below_len(seed in any::<u64>(), n in 1usize..=8) {
        let mut b = GoalBuffer::<8, 1>::new(1).unwrap();
        for k in 0..n {
            b.insert(&[k as f32]).unwrap();
        }
        let mut rng = Rng::new(seed);
        let mut twin = Rng::new(seed);
        for _ in 0..20 {
            let i = twin.below(n as u32) as usize;
            prop_assert_eq!(b.sample(&mut rng), b.get(i));
        }
    }
}
