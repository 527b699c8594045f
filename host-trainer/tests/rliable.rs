//! `host_trainer::rliable` against the `rliable` Python package.
//!
//! Every expected value below was printed by `tests/fixtures/rliable_reference.py` (rliable
//! 1.2.0 on numpy 2.4.6, scipy 1.17.1, arch 7.2.0), which holds the snippet and the score
//! matrices. Point estimates are compared to 1e-12. The intervals are compared to 1e-9:
//! the Rust bootstrap draws rliable's own resamples (numpy's legacy MT19937 seeded as
//! `np.random.seed(7)`), so they agree to the rounding of sums; a different resampling
//! scheme (another generator, resampling whole runs across tasks, another percentile
//! rule) moves the bounds by 1e-3 or more.

use host_trainer::rliable::{self, Estimate, Scores, AGGREGATES};

const A: [[f64; 4]; 5] = [
    [1.0, 0.9375, 0.0, 0.5],
    [1.0, 0.875, 0.03125, 0.59375],
    [0.9375, 1.0, 0.0, 0.9375],
    [1.0, 0.875, 0.125, 0.46875],
    [0.5625, 0.9375, 0.0, 1.0],
];
const B: [[f64; 4]; 3] = [
    [0.0, 1.0, 0.0, 0.25],
    [0.0, 0.0, 0.0625, 0.40625],
    [1.0, 0.0, 0.0, 0.3125],
];
const SEED: u32 = 7;
const REPS: usize = 2000;

fn scores<const N: usize>(rows: &[[f64; 4]; N]) -> Scores {
    Scores::new(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, rliable {want}"
    );
}

fn check(got: &[Estimate], point: [f64; 4], lower: [f64; 4], upper: [f64; 4]) {
    for (k, (name, _)) in AGGREGATES.iter().enumerate() {
        close(got[k].point, point[k], 1e-12, name);
        close(got[k].lo, lower[k], 1e-9, &format!("{name} lower"));
        close(got[k].hi, upper[k], 1e-9, &format!("{name} upper"));
    }
}

fn aggregates(s: &Scores) -> Vec<Estimate> {
    let stats: Vec<fn(&Scores) -> f64> = AGGREGATES.iter().map(|a| a.1).collect();
    rliable::bootstrap(s, &stats, REPS, SEED).unwrap()
}

// A median iqm mean og: [0.8, 0.7625, 0.6390625000000001, 0.3609375]
// A lower: [0.675, 0.646875, 0.5750000000000001, 0.29996093750000014]
// A upper: [0.8999999999999999, 0.8875, 0.7000390624999998, 0.42500000000000004]
#[test]
fn aggregate_metrics_and_their_intervals_match_rliable_on_five_runs_of_four_tasks() {
    check(
        &aggregates(&scores(&A)),
        [0.8, 0.7625, 0.6390625000000001, 0.3609375],
        [0.675, 0.646875, 0.5750000000000001, 0.29996093750000014],
        [
            0.8999999999999999,
            0.8875,
            0.7000390624999998,
            0.42500000000000004,
        ],
    );
}

// B median iqm mean og: [0.328125, 0.10416666666666667, 0.2526041666666667, 0.7473958333333333]
// B lower: [0.010416666666666666, 0.010416666666666666, 0.08072916666666666, 0.5546875]
// B upper: [0.5052083333333333, 0.390625, 0.4453125, 0.9192708333333334]
#[test]
fn aggregate_metrics_match_rliable_on_three_runs_where_the_iqm_cuts_a_fraction() {
    // 12 scores: trim_mean cuts 3 from each end.
    check(
        &aggregates(&scores(&B)),
        [
            0.328125,
            0.10416666666666667,
            0.2526041666666667,
            0.7473958333333333,
        ],
        [
            0.010416666666666666,
            0.010416666666666666,
            0.08072916666666666,
            0.5546875,
        ],
        [0.5052083333333333, 0.390625, 0.4453125, 0.9192708333333334],
    );
}

// P(A > B): 0.75 [0.5581250000000004, 0.9168749999999988]
// P(B > A): 0.25
#[test]
fn probability_of_improvement_matches_rliable_with_its_independent_bootstrap() {
    let (a, b) = (scores(&A), scores(&B));
    let e = rliable::bootstrap_poi(&a, &b, REPS, SEED).unwrap();
    close(e.point, 0.75, 1e-12, "P(A > B)");
    close(e.lo, 0.5581250000000004, 1e-9, "P(A > B) lower");
    close(e.hi, 0.9168749999999988, 1e-9, "P(A > B) upper");
    let back = rliable::probability_of_improvement(&b, &a).unwrap();
    close(back, 0.25, 1e-12, "P(B > A)");
    // Methods on different tasks are not compared.
    let other = Scores::new(&[vec![1.0, 0.0]]).unwrap();
    let err = rliable::probability_of_improvement(&a, &other).unwrap_err();
    assert!(err.to_string().contains("same tasks"), "{err}");
}

// A task 0 mean: 0.9 [0.725, 1.0]
#[test]
fn one_tasks_mean_over_seeds_has_rliables_interval() {
    let col: Vec<f64> = A.iter().map(|r| r[0]).collect();
    let s = Scores::one_task(&col).unwrap();
    let e = rliable::bootstrap(&s, &[rliable::mean], REPS, SEED).unwrap();
    close(e[0].point, 0.9, 1e-12, "mean");
    close(e[0].lo, 0.725, 1e-9, "lower");
    close(e[0].hi, 1.0, 1e-9, "upper");
}

#[test]
fn another_seed_gives_another_interval() {
    // The test above is not passing by a seed-free accident: seed 8 moves the bounds.
    let stats: Vec<fn(&Scores) -> f64> = AGGREGATES.iter().map(|a| a.1).collect();
    let e = rliable::bootstrap(&scores(&A), &stats, REPS, 8).unwrap();
    assert!(
        (e[2].lo - 0.5750000000000001).abs() > 1e-6 || (e[2].hi - 0.7000390624999998).abs() > 1e-6
    );
}
