//! The int8 policy (format version 3): its integer maths against hand-worked values (checked
//! with the Python snippet below) and against a plain reference of the same formulas in
//! `i64`, the quantiser's file against the parser, and every refusal between the formats.
//!
//! The worked values came from this Python 3 snippet (plain integers, the module docs'
//! formulas):
//!
//! ```python
//! import math
//! T = [round(32768 / (1 + math.exp(-(i - 128) / 16))) for i in range(257)]
//! def rshr(v, s): return v if s == 0 else (v + (1 << (s - 1))) >> s
//! def sat16(v): return max(-32767, min(32767, v))
//! def sig(x):
//!     u = x + 32768; k = (u >> 8) & 255; f = u & 255
//!     return T[k] + (((T[k + 1] - T[k]) * f + 128) >> 8)
//! def tanh(x): return 2 * sig(max(-32768, min(32767, 2 * x))) - 32768
//! def req(acc, m, s): return rshr(acc * m, s)
//! z = sat16(req(max(0, 2 * 10), 16384, 14))                      # 20
//! r = sig(sat16(req(100 * z, 16384, 14) + req(48, 16384, 14)))   # sig(2048) = 20397
//! u = sig(sat16(req(-4096, 16384, 14) + req(0, 16384, 14)))      # sig(-4096) = 8813
//! x = req(4096, 16384, 14); y = sat16(req(2048, 16384, 14))      # 4096, 2048
//! npre = sat16(x + rshr(r * y, 15))                              # 5371
//! n = tanh(npre)                                                 # 28332 (exact: 28331.2)
//! h = sat16(n + rshr(u * (0 - n), 15))                           # 20712 (exact: 20712.1)
//! logit = req(-3000, 20000, 13)                                  # -7324
//! ```

use isa_core::env::ActionMask;
use isa_core::policy::quant::{
    file_len, isqrt, normalise, quantize, row_count, rshr, sigmoid_q12, tanh_q12, weight_count,
    Calibration, QAgentState, QRow, QuantFile, QuantPolicy, QuantRef, QUANT_VERSION, SIGMOID_Q15,
};
use isa_core::policy::{crc32, PolicyError, PolicyFile, PolicyHeader, PolicyKind};
use isa_core::task::TaskId;
use proptest::prelude::*;

const NAV: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal.isa");

#[test]
fn rounding_shift_rounds_halves_up() {
    assert_eq!(rshr(5, 1), 3); // 2.5
    assert_eq!(rshr(-5, 1), -2); // -2.5
    assert_eq!(rshr(-6, 2), -1); // -1.5
    assert_eq!(rshr(7, 0), 7);
    assert_eq!(rshr(1 << 40, 28), 4096);
}

#[test]
fn gates_at_worked_points() {
    assert_eq!(sigmoid_q12(0), 16384);
    assert_eq!(sigmoid_q12(4096), SIGMOID_Q15[144] as i32);
    assert_eq!(SIGMOID_Q15[144], 23955); // 32768 sigma(1) = 23955.4
                                         // Halfway between the entries 16384 and 16896: 16384 + (512 * 128 + 128) >> 8.
    assert_eq!(sigmoid_q12(128), 16640);
    assert_eq!(tanh_q12(0), 0);
    assert_eq!(tanh_q12(2048), 15142); // 32768 tanh(0.5) = 15142.7
                                       // Saturation: the ends of the table.
    assert_eq!(sigmoid_q12(i16::MIN), 11);
    // 32756 + ((32757 - 32756) * 255 + 128) >> 8 at the top.
    assert_eq!(sigmoid_q12(i16::MAX), 32757);
    assert_eq!(tanh_q12(i16::MAX), 2 * 32757 - 32768);
}

#[test]
fn gates_are_close_to_the_functions() {
    for x in (-32768..=32767).step_by(7) {
        let v = x as f64 / 4096.0;
        let s = sigmoid_q12(x as i16) as f64 / 32768.0;
        // Measured maxima over every input: 6.7e-5, 1.35e-4 (|x| < 3.9) and 6.7e-4.
        assert!(
            (s - 1.0 / (1.0 + (-v).exp())).abs() < 7e-5,
            "sigmoid at {v}"
        );
        let t = tanh_q12(x as i16) as f64 / 32768.0;
        let bound = if v.abs() < 3.9 { 1.4e-4 } else { 7e-4 };
        assert!((t - v.tanh()).abs() < bound, "tanh at {v}: {t}");
    }
}

#[test]
fn integer_square_root() {
    assert_eq!(isqrt(0), 0);
    assert_eq!(isqrt(15), 3);
    assert_eq!(isqrt(16), 4);
    assert_eq!(isqrt(1_073_784_772), 32768);
    assert_eq!(isqrt(u64::MAX), 4_294_967_295);
    for v in [2u64, 99, 1 << 33, 123_456_789_012, (1 << 50) + 7] {
        let r = isqrt(v);
        assert!(r * r <= v && (r + 1) * (r + 1) > v, "{v}");
    }
}

#[test]
fn layer_norm_worked_values() {
    // h = (0.5, -0.5): d = (32768, -32768), D = 2^31 + 10737 * 8, isqrt(D / 2) = 32768,
    // inv = 2^40 / 32768 = 2^25, so the normalised values are exactly 1 and -1 in Q12.
    let mut out = [0i16; 2];
    normalise(&[16384, -16384], &mut out);
    assert_eq!(out, [4096, -4096]);
    // A constant vector normalises to zero (the epsilon keeps the root above zero).
    let mut out = [7i16; 3];
    normalise(&[1000, 1000, 1000], &mut out);
    assert_eq!(out, [0, 0, 0]);
    // Against the f64 LayerNorm (PyTorch's formula), within a Q12 step.
    let h = [12000i16, -3000, 500, 30000, -32000, 7];
    let mut out = [0i16; 6];
    normalise(&h, &mut out);
    let v: Vec<f64> = h.iter().map(|&x| x as f64 / 32768.0).collect();
    let mean = v.iter().sum::<f64>() / 6.0;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 6.0;
    for (o, x) in out.iter().zip(&v) {
        let exact = (x - mean) / (var + 1e-5).sqrt() * 4096.0;
        assert!((*o as f64 - exact).abs() <= 1.0, "{o} vs {exact}");
    }
}

fn tiny_header() -> PolicyHeader {
    PolicyHeader {
        task: TaskId::Navigation.into(),
        kind: PolicyKind::Exploration,
        n_agents: 1,
        n_actions: 1,
        obs_dim: 1,
        input: 3,
        hidden: 1,
        goal_len: 0,
        state_dim: 1,
        n_goals: 0,
    }
}

fn row(bias: i32, mult: u16, shift: u8) -> QRow {
    QRow { bias, mult, shift }
}

#[test]
fn one_unit_forward_worked_by_hand() {
    let one = |bias| row(bias, 16384, 14); // a multiplier of exactly 1
    let rows = [
        one(0),                // fc
        one(0),                // ih: reset
        one(-4096),            // ih: update
        one(4096),             // ih: candidate
        one(48),               // hh: reset
        one(0),                // hh: update
        one(2048),             // hh: candidate
        row(-3000, 20000, 13), // head
    ];
    let weights = [2i8, 0, 0, 100, 0, 0, 0, 0, 0, 5];
    let p = QuantRef::<4>::new(tiny_header(), &rows, &weights).unwrap();
    let mut state = QAgentState::<4>::default();
    let mut input = [0i8; 3];
    p.write_input(0, &state, &[10], &[], &mut input).unwrap();
    assert_eq!(input, [10, 0, 127]);
    let mut logits = [0i32; 1];
    p.forward(&mut state, &input, &mut logits).unwrap();
    assert_eq!(state.hidden[0], 20712);
    // One unit normalises to 0, so the logit is the head's bias alone.
    assert_eq!(logits, [-7324]);
    assert_eq!(p.act(&mut state, &input, ActionMask(1)).unwrap(), 0);
    assert_eq!(state.prev_action, Some(0));
}

/// The module docs' formulas, written out plainly in `i64` over the file-order rows and
/// weights, as a reference for the forward pass.
fn reference(
    h: &PolicyHeader,
    rows: &[QRow],
    w: &[i8],
    hidden: &mut [i64],
    input: &[i8],
) -> Vec<i64> {
    let (ni, nh, na) = (h.input, h.hidden, h.n_actions);
    let r64 = |v: i64, s: u8| {
        if s == 0 {
            v
        } else {
            (v + (1i64 << (s - 1))) >> s
        }
    };
    let req = |r: &QRow, acc: i64| {
        r64(acc * r.mult as i64, r.shift).clamp(i32::MIN as i64, i32::MAX as i64)
    };
    let sat = |v: i64| v.clamp(-32767, 32767);
    let table = |k: i64| SIGMOID_Q15[k as usize] as i64;
    let sig = |x: i64| {
        let u = x + 32768;
        let (k, f) = (u / 256, u % 256);
        table(k) + ((table(k + 1) - table(k)) * f + 128).div_euclid(256)
    };
    let tanh = |x: i64| 2 * sig((2 * x).clamp(-32768, 32767)) - 32768;
    let mut z = vec![0i64; nh];
    for j in 0..nh {
        let mut acc = rows[j].bias as i64;
        for c in 0..ni {
            acc += w[c * nh + j] as i64 * input[c] as i64;
        }
        z[j] = sat(req(&rows[j], acc.max(0))).max(0);
    }
    let ih = |r: usize, v: &[i64]| {
        let row = &rows[nh + r];
        let at = nh * ni + r * nh;
        req(
            row,
            row.bias as i64 + (0..nh).map(|c| w[at + c] as i64 * v[c]).sum::<i64>(),
        )
    };
    let hh = |r: usize, v: &[i64]| {
        let row = &rows[4 * nh + r];
        let at = nh * ni + 3 * nh * nh + r * nh;
        req(
            row,
            row.bias as i64 + (0..nh).map(|c| w[at + c] as i64 * v[c]).sum::<i64>(),
        )
    };
    let old = hidden.to_vec();
    for k in 0..nh {
        let r = sig(sat(ih(k, &z) + hh(k, &old)));
        let u = sig(sat(ih(nh + k, &z) + hh(nh + k, &old)));
        let n = tanh(sat(
            ih(2 * nh + k, &z) + r64(r * sat(hh(2 * nh + k, &old)), 15)
        ));
        hidden[k] = sat(n + r64(u * (old[k] - n), 15));
    }
    let n = nh as i64;
    let s: i64 = hidden.iter().sum();
    let d: Vec<i64> = hidden.iter().map(|&v| n * v - s).collect();
    let big = d.iter().map(|v| v * v).sum::<i64>() as u64 + 10737 * (n * n * n) as u64;
    let root = isqrt(big / n as u64).max(1);
    let inv = ((1u64 << 40) / root) as i64;
    let y: Vec<i64> = d.iter().map(|&v| sat(r64(v * inv, 28))).collect();
    (0..na)
        .map(|a| {
            let row = &rows[7 * nh + a];
            let at = nh * ni + 6 * nh * nh + a * nh;
            let acc = row.bias as i64 + (0..nh).map(|c| w[at + c] as i64 * y[c]).sum::<i64>();
            req(row, acc).clamp(i32::MIN as i64, i32::MAX as i64)
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn forward_equals_the_plain_reference(
        hidden in prop_oneof![1usize..6, Just(12usize)],
        actions in 1usize..5,
        obs in 1usize..5,
        seed in any::<u64>(),
        steps in 1usize..4,
    ) {
        let h = PolicyHeader {
            task: TaskId::Navigation.into(),
            kind: PolicyKind::Exploration,
            n_agents: 1,
            n_actions: actions,
            obs_dim: obs,
            input: obs + actions + 1,
            hidden,
            goal_len: 0,
            state_dim: 1,
            n_goals: 0,
        };
        let mut rng = isa_core::rng::Rng::new(seed);
        let mut next = |m: u32| rng.below(m) as i64;
        // Biases below 2^20; multipliers and shifts both inside the 32-bit path's range
        // (m < 2^15, s >= 16) and outside it.
        let rows: Vec<QRow> = (0..row_count(hidden, actions))
            .map(|_| row((next(1 << 21) - (1 << 20)) as i32, 16384 + next(32768) as u16, 10 + next(14) as u8))
            .collect();
        let w: Vec<i8> = (0..weight_count(h.input, hidden, actions))
            .map(|_| (next(255) - 127) as i8)
            .collect();
        let p = QuantRef::<16>::new(h, &rows, &w).unwrap();
        let mut state = QAgentState::<16>::default();
        let mut ref_h = vec![0i64; hidden];
        for _ in 0..steps {
            let input: Vec<i8> = (0..h.input).map(|_| (next(255) - 127) as i8).collect();
            let mut logits = vec![0i32; actions];
            p.forward(&mut state, &input, &mut logits).unwrap();
            let expected = reference(&h, &rows, &w, &mut ref_h, &input);
            let got: Vec<i64> = logits.iter().map(|&l| l as i64).collect();
            prop_assert_eq!(got, expected);
            let hs: Vec<i64> = state.hidden[..hidden].iter().map(|&v| v as i64).collect();
            prop_assert_eq!(&hs, &ref_h);
        }
    }
}

/// The committed navigation policy, quantised with plain scales (the calibrated ones come
/// from firmware-sim's episodes; here any valid scales do).
fn quantised_nav() -> Vec<u8> {
    let f = PolicyFile::parse(NAV).unwrap();
    let h = *f.header();
    let scales = vec![1.0 / 9.0; h.input];
    let zeros_i = vec![0.0; h.input];
    let zeros_h = vec![0.0; h.hidden];
    let cal = Calibration {
        input_scales: &scales,
        z_scale: 10.0 / 32767.0,
        input_mean: &zeros_i,
        z_mean: &zeros_h,
        h_mean: &zeros_h,
        y_mean: &zeros_h,
    };
    let mut out = vec![0u8; file_len(&h)];
    quantize(&f, &cal, &mut out).unwrap();
    out
}

#[test]
fn quantised_file_parses_and_keeps_the_f32_sections() {
    let q = quantised_nav();
    let f = PolicyFile::parse(NAV).unwrap();
    let qf = QuantFile::parse(&q).unwrap();
    assert_eq!(qf.header(), f.header());
    assert_eq!(u16::from_le_bytes([q[8], q[9]]), QUANT_VERSION);
    let h = *f.header();
    let (mut a, mut b) = (vec![0.0; h.state_dim], vec![0.0; h.state_dim]);
    f.goal(1, &mut a).unwrap();
    qf.goal(1, &mut b).unwrap();
    assert_eq!(a, b);
    assert_eq!(qf.input_scale(0), 1.0 / 9.0);
    assert_eq!(qf.input_scale(h.obs_dim), 1.0 / 127.0); // a one-hot column
    let mut xq = [0i8; 3];
    qf.quantize_input(0, &[2.0, -100.0, 0.04], &mut xq).unwrap();
    assert_eq!(xq, [18, -127, 0]);
    let p = Box::new(QuantPolicy::<2000, 100, 12, 40>::load(&qf).unwrap());
    assert_eq!(p.header(), f.header());
    assert_eq!(
        QuantPolicy::<100, 100, 12, 40>::load(&qf).unwrap_err(),
        PolicyError::Capacity {
            what: "weight count",
            got: weight_count(h.input, h.hidden, h.n_actions),
            max: 100
        }
    );
}

#[test]
fn each_format_refuses_the_other_by_name() {
    let q = quantised_nav();
    assert_eq!(PolicyFile::parse(&q).unwrap_err(), PolicyError::Quantized);
    assert_eq!(
        QuantFile::parse(NAV).unwrap_err(),
        PolicyError::NotQuantized(1)
    );
    let msg = PolicyError::NotQuantized(2).to_string();
    assert!(
        msg.contains("version 2") && msg.contains("--quantize int8"),
        "{msg}"
    );
    let mut v9 = q.clone();
    v9[8] = 9;
    assert_eq!(
        QuantFile::parse(&v9).unwrap_err(),
        PolicyError::UnsupportedVersion(9)
    );
}

#[test]
fn quantised_file_refusals() {
    let q = quantised_nav();
    let n = q.len();
    assert!(matches!(
        QuantFile::parse(&q[..n - 1]),
        Err(PolicyError::Truncated { .. })
    ));
    let mut long = q.clone();
    long.push(0);
    assert!(matches!(
        QuantFile::parse(&long),
        Err(PolicyError::TrailingBytes { .. })
    ));
    let mut damaged = q.clone();
    damaged[n - 10] ^= 1;
    assert!(matches!(
        QuantFile::parse(&damaged),
        Err(PolicyError::Checksum { .. })
    ));
    // A shift above 62, with the checksum made right.
    let f = QuantFile::parse(&q).unwrap();
    let h = *f.header();
    let rows_at = file_len(&h)
        - 4
        - weight_count(h.input, h.hidden, h.n_actions)
        - 8 * row_count(h.hidden, h.n_actions);
    let mut bad = q.clone();
    bad[rows_at + 6] = 63;
    let crc = crc32(&bad[..n - 4]);
    bad[n - 4..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(
        QuantFile::parse(&bad).unwrap_err(),
        PolicyError::Inconsistent("a row's shift is above 62")
    );
}

proptest! {
    /// The 32-bit requantisation equals the `i64` formula, saturated, for any accumulator.
    #[test]
    fn requant_equals_the_i64_formula(acc in any::<i32>(), mult in any::<u16>(), shift in 0u8..=62) {
        let r = row(0, mult, shift);
        let exact = rshr(acc as i64 * mult as i64, shift as u32)
            .clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        prop_assert_eq!(r.requant(acc), exact);
    }
}
