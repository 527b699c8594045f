//! `VisitCounter` against a `HashMap<Vec<i32>, u32>` model.

use std::collections::HashMap;

use isa_core::counter::{hash_key, quantize, CounterFull, VisitCounter};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Op {
    Increment(Vec<i32>),
    Get(Vec<i32>),
}

/// Keys from a small space (lengths 0..=3, values -2..=2), so that keys repeat.
fn key() -> impl Strategy<Value = Vec<i32>> {
    prop::collection::vec(-2i32..=2, 0..=3)
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => key().prop_map(Op::Increment),
        1 => key().prop_map(Op::Get),
    ]
}

/// Runs `ops` on a counter of `N` slots and on the model; the model refuses a new key once
/// it holds `N` keys, exactly like the counter.
fn check<const N: usize>(ops: &[Op]) -> Result<(), TestCaseError> {
    let mut c = VisitCounter::<N>::new();
    let mut model: HashMap<Vec<i32>, u32> = HashMap::new();
    for op in ops {
        match op {
            Op::Increment(k) => {
                let full = model.len() == N;
                let expected = match model.get_mut(k) {
                    Some(n) => {
                        *n += 1;
                        Ok(*n)
                    }
                    None if full => Err(CounterFull { hash: hash_key(k) }),
                    None => {
                        model.insert(k.clone(), 1);
                        Ok(1)
                    }
                };
                prop_assert_eq!(c.increment(k), expected);
            }
            Op::Get(k) => prop_assert_eq!(c.get(k), model.get(k).copied().unwrap_or(0)),
        }
        prop_assert_eq!(c.len(), model.len());
        prop_assert_eq!(c.is_full(), model.len() == N);
    }
    for (k, &n) in &model {
        prop_assert_eq!(c.get(k), n);
    }
    prop_assert_eq!(
        c.total(),
        model.values().map(|&n| u64::from(n)).sum::<u64>()
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// 156 possible keys in 256 slots: never full, counts exact.
    #[test]
    fn counts_match_model_roomy(ops in prop::collection::vec(op(), 0..400)) {
        check::<256>(&ops)?;
    }

    /// A small table that fills up: refusals and counts match the model.
    #[test]
    fn counts_match_model_full(ops in prop::collection::vec(op(), 0..200)) {
        check::<8>(&ops)?;
    }

    /// `observe` is `quantize` then `increment`.
    #[test]
    fn observe_is_quantize_then_increment(
        visits in prop::collection::vec(prop::collection::vec(-3.0f32..3.0, 2), 1..50),
        scale in prop_oneof![Just(1.0f32), Just(100.0f32)],
    ) {
        let mut a = VisitCounter::<128>::new();
        let mut b = VisitCounter::<128>::new();
        let mut scratch = [0i32; 4];
        let mut key = [0i32; 2];
        for v in &visits {
            quantize(v, scale, &mut key).unwrap();
            let expected = b.increment(&key).unwrap();
            prop_assert_eq!(a.observe(v, scale, &mut scratch), Ok(expected));
            prop_assert_eq!(&scratch[..2], &key[..]);
            // Truncation toward zero, checked against f64 of the f32 product.
            for (q, x) in key.iter().zip(v) {
                prop_assert_eq!(*q, ((x * scale) as f64).trunc() as i32);
            }
        }
    }
}

/// The brief's scenario: fill a table of 8 with 8 keys; the 9th distinct key errs and the
/// existing keys still increment.
#[test]
fn ninth_key_is_refused() {
    let mut c = VisitCounter::<8>::new();
    for k in 0..8 {
        assert_eq!(c.increment(&[k, -k]), Ok(1));
    }
    assert!(c.is_full());
    assert_eq!(
        c.increment(&[8, -8]),
        Err(CounterFull {
            hash: hash_key(&[8, -8])
        })
    );
    assert_eq!(c.get(&[8, -8]), 0);
    for k in 0..8 {
        assert_eq!(c.increment(&[k, -k]), Ok(2));
    }
    assert_eq!(c.len(), 8);
}
