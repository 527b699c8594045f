//! `isa_core::mi` against scikit-learn.
//!
//! Every expected value below was printed by `tests/fixtures/mi_sklearn.py` (scikit-learn
//! 1.9.1, float64), reproduced in the comment above each test. Labels are digit strings.

use isa_core::mi::{mutual_info, normalized_mutual_info, JointHistogram};

const TOL: f64 = 1e-5;

/// `got` (our f32) is within [`TOL`] of `want` (sklearn's float64).
fn close(got: f32, want: f64) -> bool {
    (f64::from(got) - want).abs() < TOL
}

fn labels(s: &str) -> Vec<usize> {
    s.bytes().map(|b| usize::from(b - b'0')).collect()
}

/// The row-major contingency table of two label strings: (counts, rows, cols).
fn contingency(x: &str, y: &str) -> (Vec<u32>, usize, usize) {
    let (x, y) = (labels(x), labels(y));
    assert_eq!(x.len(), y.len());
    let rows = x.iter().max().map_or(0, |m| m + 1);
    let cols = y.iter().max().map_or(0, |m| m + 1);
    let mut t = vec![0u32; rows * cols];
    for (&a, &b) in x.iter().zip(&y) {
        t[a * cols + b] += 1;
    }
    (t, rows, cols)
}

fn check(x: &str, y: &str, mi: f64, nmi: f64) {
    let (t, rows, cols) = contingency(x, y);
    let got_mi = mutual_info(&t, rows, cols).unwrap();
    let got_nmi = normalized_mutual_info(&t, rows, cols).unwrap();
    assert!(close(got_mi, mi), "mi {got_mi} != {mi} for {x} / {y}");
    assert!(close(got_nmi, nmi), "nmi {got_nmi} != {nmi} for {x} / {y}");
    // Symmetric in X and Y.
    let (t, rows, cols) = contingency(y, x);
    assert!(close(mutual_info(&t, rows, cols).unwrap(), mi));
    assert!(close(normalized_mutual_info(&t, rows, cols).unwrap(), nmi));
}

// ```python
// from sklearn.metrics import mutual_info_score, normalized_mutual_info_score
// x = [0, 0, 0, 0, 0, 1, 1, 2, 2, 2, 2, 2, 2, 1, 0, 0]
// y = [0, 0, 0, 1, 2, 1, 1, 2, 2, 2, 0, 2, 2, 1, 0, 0]
// mutual_info_score(x, y)                                        # 0.564848734
// normalized_mutual_info_score(x, y, average_method="arithmetic")  # 0.531485038
// ```
#[test]
fn unbalanced_three_by_three() {
    check(
        "0000011222222100",
        "0001211222022100",
        0.564_848_734,
        0.531_485_038,
    );
}

// ```python
// x = [-1, -1, 0, 0, 0, 0, 1, 1, 1, 2, 2, -1, 0, 1, 0, 0, 0, 2]   # printed shifted by +1
// y = [1, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 0, 0, 0, 0, 0, 1]
// mutual_info_score(x, y)                                        # 0.500795073
// normalized_mutual_info_score(x, y, average_method="arithmetic")  # 0.510975106
// ```
#[test]
fn four_bins_against_a_binary_label() {
    let (x, y) = ("001111222330121113", "110001000111000001");
    check(x, y, 0.500_795_073, 0.510_975_106);
    // The same data through the histogram (one context, Y = 1[action == 1]): the pooled
    // and the conditioned scores are both sklearn's NMI, the conditional MI is its MI.
    let mut h = JointHistogram::<1, 8, 2>::new();
    for (&b, &a) in labels(x).iter().zip(&labels(y)) {
        h.add(0, b as i32 - 1, a as u8).unwrap();
    }
    let s = h.score(1);
    assert!(close(s.pooled, 0.510_975_106), "{s:?}");
    assert!(close(s.conditioned, 0.510_975_106), "{s:?}");
    assert!(close(s.conditional_mi, 0.500_795_073), "{s:?}");
}

// ```python
// x = [0] * 6 + [1] * 12 + [2] * 6
// y = [0, 0, 1, 1, 1, 1] * 4
// mutual_info_score(x, y)                                        # 0.0 (to 9 decimals)
// normalized_mutual_info_score(x, y, average_method="arithmetic")  # 0.0
// ```
#[test]
fn independent_pair_gives_zero() {
    check(
        "000000111111111111222222",
        "001111001111001111001111",
        0.0,
        0.0,
    );
    let (t, rows, cols) = contingency("000000111111111111222222", "001111001111001111001111");
    // Rounding may leave a tiny residue, but never a negative one.
    assert!(mutual_info(&t, rows, cols).unwrap() >= 0.0);
}

// ```python
// rng = np.random.default_rng(7)
// x, y = rng.integers(0, 5, 60), rng.integers(0, 3, 60)
// mutual_info_score(x, y)                                        # 0.060267899
// normalized_mutual_info_score(x, y, average_method="arithmetic")  # 0.045400442
// ```
#[test]
fn random_five_by_three() {
    check(
        "433423410114402403024111314222222443331421404300200242444322",
        "011020002220211012101022012221021001211221110011100012111211",
        0.060_267_899,
        0.045_400_442,
    );
}

// ```python
// x, y = [3] * 5, [0] * 5
// mutual_info_score(x, y)                                        # 0.0
// normalized_mutual_info_score(x, y, average_method="arithmetic")  # 1.0 (!)
// x, y = [0, 1, 2, 0, 1], [4] * 5
// mutual_info_score(x, y), normalized_mutual_info_score(x, y)      # 0.0, 0.0
// ```
/// Documented difference: sklearn's NMI of two constants is 1.0; ours is 0, so that a
/// dimension that never moves cannot enter a scope.
#[test]
fn constants_score_zero_unlike_sklearn() {
    check("00000", "00000", 0.0, 0.0); // sklearn: nmi = 1.0
    check("01201", "00000", 0.0, 0.0);
    let mut h = JointHistogram::<1, 2, 2>::new();
    for _ in 0..5 {
        h.add(0, 3, 0).unwrap();
    }
    assert_eq!(h.score(0).pooled, 0.0);
    assert_eq!(h.score(0).conditioned, 0.0);
}

// ```python
// rng = np.random.default_rng(7)          # after the draws of random_five_by_three
// x, a, c = rng.integers(0, 4, 90), rng.integers(0, 3, 90), rng.integers(0, 3, 90)
// x = np.where((c == 1) & (a == 2), 3, x)  # action 2 pins the bin in context 1
// for act in range(3):
//     y = (a == act).astype(int)
//     p = [np.mean(c == k) for k in range(3)]
//     i = sum(p[k] * mutual_info_score(x[c == k], y[c == k]) for k in range(3))
//     hx = sum(p[k] * mutual_info_score(x[c == k], x[c == k]) for k in range(3))
//     hy = sum(p[k] * mutual_info_score(y[c == k], y[c == k]) for k in range(3))
//     pooled = normalized_mutual_info_score(x, y, average_method="arithmetic")
//     conditioned = i / ((hx + hy) / 2)
// # action 0: pooled=0.018517037 conditioned=0.052951885 conditional_mi=0.050062404
// # action 1: pooled=0.060169703 conditioned=0.093810652 conditional_mi=0.090251219
// # action 2: pooled=0.039216524 conditioned=0.093673881 conditional_mi=0.092623003
// ```
#[test]
fn histogram_scores_with_three_contexts() {
    let x = labels("121222302110013013300201133223331323321020333200133322013100203321321113003130301302210213");
    let a = labels("210102212112222012001222102122202112210200002100110221210002010201212222112122112200010112");
    let c = labels("202222020122001120001002221021210111100221011100202102222220222222212200001000202021000100");
    let mut h = JointHistogram::<3, 4, 3>::new();
    for ((&x, &a), &c) in x.iter().zip(&a).zip(&c) {
        h.add(c, x as i32, a as u8).unwrap();
    }
    let expected: [(f64, f64, f64); 3] = [
        (0.018_517_037, 0.052_951_885, 0.050_062_404),
        (0.060_169_703, 0.093_810_652, 0.090_251_219),
        (0.039_216_524, 0.093_673_881, 0.092_623_003),
    ];
    for (act, &(pooled, conditioned, cmi)) in expected.iter().enumerate() {
        let s = h.score(act as u8);
        assert!(close(s.pooled, pooled), "action {act}: {s:?}");
        assert!(close(s.conditioned, conditioned), "action {act}: {s:?}");
        assert!(close(s.conditional_mi, cmi), "action {act}: {s:?}");
    }
}
