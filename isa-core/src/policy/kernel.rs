//! The arithmetic of the forward pass: dot products over rows of weights, and the gates'
//! logistic function and tanh.
//!
//! The dot products have two implementations that compute the same numbers, bit for bit:
//! plain loops, and on Arm cores with a hardware FPU (`target_abi = "eabihf"`, e.g.
//! `thumbv7em-none-eabihf`) a few lines of assembly. The assembly exists because of what a
//! decision costs on a Cortex-M4: the weights are streamed from flash once per decision, and
//! LLVM loads them one `vldr` per value (it allocates single-precision registers in an
//! order, s0, s2, s4, ..., that never lets its load/store optimiser merge them), so a row of
//! 12 weights takes 12 loads for 12 multiply-accumulates. One `vldmia` loads the whole row
//! into consecutive registers, halving the instructions of every dot product. Both versions
//! accumulate column by column with a rounded product then a rounded sum (`vmla.f32` is not
//! fused), which is exactly what `acc += w * v` computes on every target. The general path
//! (any hidden size) has two more kernels, [`mat_vec`] and [`fc_cols`], which keep 16 rows'
//! sums in s16-s31 while the weights stream past them.
//!
//! The activations trade the crate's general [`exp`](super::exp) (range reduction by ln 2
//! and a degree-6 polynomial) for one cheaper in instructions and as accurate for a gate:
//! the argument in fixed point (one saturating conversion, so no clamp), 2^(n/32) from a
//! 32-entry table and the exponent bits, times a degree-2 polynomial in the remainder. The
//! logistic function is within 1e-7 of the exact value, tanh within 2e-7 (the rounding of
//! 1 - 2 / (e^2x + 1) near 0 dominates), on every input; the general versions are within 6e-8
//! and 2e-7. Measured instruction counts are in `tests/firmware/README.md`.
//!
//! The int8 policy's dot products ([`qrows`]) have the same two forms: plain loops, and on
//! Arm cores with the DSP extension (`thumbv7em`: Cortex-M4, M7) a loop of `smlad` in
//! assembly. Their sums are of integers, wrapping, so any order gives the same bits.

use super::quant::QRow;

/// 2^((j + 1/2)/32), j = 0..32, as f32 bits (correctly rounded): the middle of each of the 32
/// steps of an octave.
const POW2_32THS: [u32; 32] = [
    0x3f81_64d2,
    0x3f84_3a29,
    0x3f87_1f62,
    0x3f8a_14d5,
    0x3f8d_1adf,
    0x3f90_31dc,
    0x3f93_5a2b,
    0x3f96_942d,
    0x3f99_e046,
    0x3f9d_3eda,
    0x3fa0_b051,
    0x3fa4_3516,
    0x3fa7_cd94,
    0x3fab_7a3a,
    0x3faf_3b79,
    0x3fb3_11c4,
    0x3fb6_fd92,
    0x3fba_ff5b,
    0x3fbf_179a,
    0x3fc3_46cd,
    0x3fc7_8d75,
    0x3fcb_ec15,
    0x3fd0_6334,
    0x3fd4_f35b,
    0x3fd9_9d16,
    0x3fde_60f5,
    0x3fe3_3f89,
    0x3fe8_396a,
    0x3fed_4f30,
    0x3ff2_8177,
    0x3ff7_d0df,
    0x3ffd_3e0c,
];

/// 2^20: [`exp2_32ths`] takes its argument in fixed point with 20 fraction bits.
const FIXED: f32 = 1_048_576.0;

/// 2^(y/32) for `y_fixed` = y * 2^20, y saturated to [-2048, 2048) (so the result is between
/// 2^-64 and 2^64; NaN counts as 0). Relative error below 1e-7, plus what the caller's
/// rounding of `y_fixed` contributes. Constant time: no branch, no call, and no clamp: the
/// conversion to a 32-bit integer saturates by itself (one `vcvt` on Arm).
#[inline(always)]
fn exp2_32ths(y_fixed: f32) -> f32 {
    // e^w - 1 ~ w + w^2 / 2 with w = t ln 2 / 32 in [-0.0109, 0.0109]; the linear coefficient is
    // raised by a^2 / 8 (a = the interval's end) so the dropped cubic's error is equioscillating
    // (5e-8 instead of 2e-7).
    const C1: f32 = 0.021_661_166;
    const C2: f32 = 0.000_234_596_2;
    let m = y_fixed as i32; // y in 1/32 octaves, 20 fraction bits
                            // 2^y = 2^((j + 1/2)/32) * 2^octave * 2^(t/32): the table entry with the octave added to
                            // its exponent field (between 63 and 190: always a normal float), times the polynomial.
    let j = (m >> 20) & 31;
    let octave = m >> 25;
    let scale =
        f32::from_bits(POW2_32THS[j as usize].wrapping_add((octave as u32).wrapping_shl(23)));
    // The fraction bits as the mantissa of 1 + frac, exactly; t = frac - 1/2 in [-0.5, 0.5).
    let t = f32::from_bits(0x3f80_0000 | ((m as u32 & 0xf_ffff) << 3)) - 1.5;
    scale + scale * (t * (C1 + t * C2))
}

/// The logistic function 1 / (1 + e^-x), for any `x` (NaN gives 1/2); within 1e-7 of the
/// exact value.
#[inline(always)]
pub(super) fn sigmoid(x: f32) -> f32 {
    const MINUS_32_OVER_LN2: f32 = -46.166_24;
    1.0 / (1.0 + exp2_32ths(x * (MINUS_32_OVER_LN2 * FIXED)))
}

/// tanh x = 1 - 2 / (e^2x + 1), for any `x` (NaN gives 0); within 2e-7 of the exact value.
#[inline(always)]
pub(super) fn tanh(x: f32) -> f32 {
    const SIXTY_FOUR_OVER_LN2: f32 = 92.332_48;
    1.0 - 2.0 / (exp2_32ths(x * (SIXTY_FOUR_OVER_LN2 * FIXED)) + 1.0)
}

/// The square root, correctly rounded (as `libm::sqrtf`; on Arm the FPU's `vsqrt`).
#[inline(always)]
pub(super) fn sqrt(x: f32) -> f32 {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    return arm::sqrt(x);
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    libm::sqrtf(x)
}

/// `out[r] = b[r] + w[r] · v` for each row `r` of 12 weights (over the shortest of `w`, `b`
/// and `out`), the columns summed in order. 12 multiply-accumulates per row; no allocation, no
/// panic.
#[inline]
pub(super) fn rows12(w: &[[f32; 12]], b: &[f32], v: &[f32; 12], out: &mut [f32]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    arm::rows12(w, b, v, out);
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    for ((row, b), o) in w.iter().zip(b).zip(out) {
        let mut s = *b;
        for c in 0..12 {
            s += row[c] * v[c];
        }
        *o = s;
    }
}

/// What GRU unit `k` (of 12) needs of the projections, into `out`, from the GRU's weights as
/// the file stacks them (`w`: the 36 rows of `weight_ih` then the 36 of `weight_hh`; `b`:
/// `bias_ih` then `bias_hh`). With `dot(r, v) = w[r] · v` summed column by column, and the
/// sums taken left to right:
/// - `out[g] = b[12g + k] + dot(12g + k, z) + b[36 + 12g + k] + dot(36 + 12g + k, h)` for the
///   reset and update gates, g = 0, 1;
/// - `out[2] = b[24 + k] + dot(24 + k, z)` and `out[3] = b[60 + k] + dot(60 + k, h)`, the new
///   gate's two projections.
///
/// 72 multiply-accumulates; no allocation, no panic (`k` is taken modulo 12).
#[inline(always)]
pub(super) fn gru12_unit(
    w: &[[f32; 12]; 72],
    b: &[f32; 72],
    z: &[f32; 12],
    h: &[f32; 12],
    k: usize,
    out: &mut [f32; 4],
) {
    let k = k % 12;
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    arm::gru12_unit(&w[k..], &b[k..], z, h, out);
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    {
        let dot = |mut s: f32, r: usize, v: &[f32; 12]| {
            for c in 0..12 {
                s += w[r][c] * v[c];
            }
            s
        };
        for g in 0..2 {
            let x = dot(b[12 * g + k], 12 * g + k, z);
            out[g] = dot(x + b[36 + 12 * g + k], 36 + 12 * g + k, h);
        }
        out[2] = dot(b[24 + k], 24 + k, z);
        out[3] = dot(b[60 + k], 60 + k, h);
    }
}

/// `out[r] = b[r] + w[r] · v` for each row `r` of `cols` weights (`w` row-major; over the
/// shortest of `b`, `out` and `w`'s whole rows), the columns summed in order. On Arm cores with
/// an FPU, when `cols` is a multiple of 8, the rows go 16 at a time through the assembly of
/// `arm::rows16` (the 16 sums in registers, the weights loaded eight at a time), the rows
/// left over through [`mat_vec_plain`]; elsewhere everything through it: the same numbers.
#[inline]
pub(super) fn mat_vec(w: &[f32], b: &[f32], v: &[f32], cols: usize, out: &mut [f32]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    let done = arm::rows16(w, b, v, cols, out);
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    let done = 0;
    let w = w.get(done * cols..).unwrap_or(&[]);
    let b = b.get(done..).unwrap_or(&[]);
    let out = out.get_mut(done..).unwrap_or(&mut []);
    mat_vec_plain(w, b, v, cols, out);
}

/// [`mat_vec`] in plain loops: each row's sum seeded with its bias, then `+= w[c] * v[c]` for
/// `c` in order (a rounded product, then a rounded sum).
pub(super) fn mat_vec_plain(w: &[f32], b: &[f32], v: &[f32], cols: usize, out: &mut [f32]) {
    if cols == 0 {
        for (o, b) in out.iter_mut().zip(b) {
            *o = *b;
        }
        return;
    }
    for ((row, b), o) in w.chunks_exact(cols).zip(b).zip(out) {
        let mut s = *b;
        for (a, x) in row.iter().zip(v) {
            s += a * x;
        }
        *o = s;
    }
}

/// The input layer's columns: `z[j] += w[j * cols + at[k]] * val[k]` for each row `j` (of
/// `z`, `w` row-major with `cols` columns) and `k` in order, the rounded product then the
/// rounded sum: the layer's non-zero inputs `val` at their columns `at` (each below `cols`). On
/// Arm cores with an FPU the rows go 16 at a time through `arm::cols16` (the 16 sums in
/// registers, each weight one `vldr`), the rows left over through [`fc_cols_plain`]: the same
/// numbers.
#[inline]
pub(super) fn fc_cols(w: &[f32], cols: usize, at: &[usize], val: &[f32], z: &mut [f32]) {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    let done = arm::cols16(w, cols, at, val, z);
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    let done = 0;
    let w = w.get(done * cols..).unwrap_or(&[]);
    let z = z.get_mut(done..).unwrap_or(&mut []);
    fc_cols_plain(w, cols, at, val, z);
}

/// [`fc_cols`] in plain loops.
pub(super) fn fc_cols_plain(w: &[f32], cols: usize, at: &[usize], val: &[f32], z: &mut [f32]) {
    for (zj, row) in z.iter_mut().zip(w.chunks_exact(cols.max(1))) {
        let mut s = *zj;
        for (&i, &x) in at.iter().zip(val) {
            s += row.get(i).copied().unwrap_or(0.0) * x;
        }
        *zj = s;
    }
}

/// The int8 rows of a layer: `out[r] = rows[r].requant(rows[r].bias + w[r] · v)` for each row
/// `r` of `cols` weights (`w` row-major; over the shortest of `rows`, `out` and `w`'s whole
/// rows), the sums wrapping (so their order does not matter). On Arm cores with the DSP
/// extension (`thumbv7em`), when `cols` is a multiple of 8 and at most 128, the dot
/// products go two rows at a time through the assembly of `dsp::dot2` (`smlad`, two
/// multiply-accumulates of 16-bit pairs an instruction), the row left over through the plain
/// loop; elsewhere everything through [`qrows_plain`]: the same integers.
#[inline]
pub(super) fn qrows(rows: &[QRow], w: &[i8], v: &[i16], cols: usize, out: &mut [i32]) {
    #[cfg(isa_arm_dsp)]
    let done = dsp::qrows(rows, w, v, cols, out);
    #[cfg(not(isa_arm_dsp))]
    let done = 0;
    let rows = rows.get(done..).unwrap_or(&[]);
    let w = w.get(done * cols..).unwrap_or(&[]);
    let out = out.get_mut(done..).unwrap_or(&mut []);
    qrows_plain(rows, w, v, cols, out);
}

/// [`qrows`] in plain loops.
pub(super) fn qrows_plain(rows: &[QRow], w: &[i8], v: &[i16], cols: usize, out: &mut [i32]) {
    for (k, (r, o)) in rows.iter().zip(out).enumerate() {
        let row = w.get(k * cols..(k + 1) * cols).unwrap_or(&[]);
        *o = r.requant(r.bias.wrapping_add(dot_i8(row, v)));
    }
}

/// `sum w_c · x_c` in order, wrapping.
#[inline(always)]
pub(super) fn dot_i8(w: &[i8], x: &[i16]) -> i32 {
    let mut s = 0i32;
    for (&a, &b) in w.iter().zip(x) {
        s = s.wrapping_add(a as i32 * b as i32);
    }
    s
}

/// The ReLU, `max(v, 0)` (NaN gives 0): a compare, not a call to `fmaxf`.
#[inline(always)]
pub(super) fn relu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        0.0
    }
}

/// `out[j] = relu(b[j] + w[j] · x)` for the 12 rows of `w` (row-major, `x.len()` columns
/// each), the columns summed in order. A `w` of fewer than `12 * x.len()` values gives
/// `relu(b)`. 12 multiply-accumulates per column; no allocation, no panic.
#[inline]
pub(super) fn fc12_relu(w: &[f32], b: &[f32; 12], x: &[f32], out: &mut [f32; 12]) {
    let ni = x.len();
    if w.len() < 12 * ni {
        *out = b.map(relu);
        return;
    }
    // On Arm the assembly takes the columns in blocks of ten, after the first `ni % 10` here.
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    let head = ni % 10;
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    let head = ni;
    let mut partial;
    let seed = if head == 0 {
        b
    } else {
        partial = *b;
        for (row, s) in w.chunks_exact(ni).zip(partial.iter_mut()) {
            for (wc, xc) in row[..head].iter().zip(x) {
                *s += wc * xc;
            }
        }
        &partial
    };
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    if ni > head {
        arm::fc12_blocks_relu(&w[head..], seed, &x[head..], ni, out);
        return;
    }
    *out = seed.map(relu);
}

/// The kernels in Arm assembly (VFPv2 and later: single-precision registers s0-s31). Every
/// block is checked against its plain-Rust twin by the cross-target case
/// `policy_numbers_match_the_host`, which runs on QEMU.
#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[allow(unsafe_code)]
mod arm {
    #![deny(clippy::undocumented_unsafe_blocks)]

    use core::arch::asm;

    /// Twelve multiply-accumulates into `s$acc`: the weights in s12-s23 times the vector in
    /// s0-s11.
    macro_rules! dot12 {
        ($acc:literal) => {
            concat!(
                "vmla.f32 s",
                $acc,
                ", s12, s0\n",
                "vmla.f32 s",
                $acc,
                ", s13, s1\n",
                "vmla.f32 s",
                $acc,
                ", s14, s2\n",
                "vmla.f32 s",
                $acc,
                ", s15, s3\n",
                "vmla.f32 s",
                $acc,
                ", s16, s4\n",
                "vmla.f32 s",
                $acc,
                ", s17, s5\n",
                "vmla.f32 s",
                $acc,
                ", s18, s6\n",
                "vmla.f32 s",
                $acc,
                ", s19, s7\n",
                "vmla.f32 s",
                $acc,
                ", s20, s8\n",
                "vmla.f32 s",
                $acc,
                ", s21, s9\n",
                "vmla.f32 s",
                $acc,
                ", s22, s10\n",
                "vmla.f32 s",
                $acc,
                ", s23, s11\n",
            )
        };
    }

    /// One row of a block of [`fc12_blocks`]: its ten weights into s10-s19, and ten
    /// multiply-accumulates into the sum in register `s$acc`. (Written out rather than with
    /// `.irp`, so that LLVM sizes the assembly right when it places its constant pools.)
    macro_rules! fc_row {
        ($acc:literal) => {
            concat!(
                "vldmia {w}!, {{s10-s19}}\n",
                "vmla.f32 s",
                $acc,
                ", s10, s0\n",
                "vmla.f32 s",
                $acc,
                ", s11, s1\n",
                "vmla.f32 s",
                $acc,
                ", s12, s2\n",
                "vmla.f32 s",
                $acc,
                ", s13, s3\n",
                "vmla.f32 s",
                $acc,
                ", s14, s4\n",
                "vmla.f32 s",
                $acc,
                ", s15, s5\n",
                "vmla.f32 s",
                $acc,
                ", s16, s6\n",
                "vmla.f32 s",
                $acc,
                ", s17, s7\n",
                "vmla.f32 s",
                $acc,
                ", s18, s8\n",
                "vmla.f32 s",
                $acc,
                ", s19, s9\n",
                "add {w}, {w}, {skip}",
            )
        };
    }

    /// See [`super::rows12`]. 17 instructions a row: the row's and the bias's loads, 12
    /// multiply-accumulates, the store and the loop.
    #[inline]
    pub(super) fn rows12(w: &[[f32; 12]], b: &[f32], v: &[f32; 12], out: &mut [f32]) {
        let rows = w.len().min(b.len()).min(out.len());
        if rows == 0 {
            return;
        }
        // SAFETY: the block reads 12 floats at `v` (a `[f32; 12]`), `12 * rows` floats from
        // `w` (`rows <= w.len()` rows of 12) and `rows <= b.len()` floats from `b`, and writes
        // `rows <= out.len()` floats at `out`, all within the borrowed slices (`out` is
        // borrowed mutably, so it overlaps none of the others). It touches no other memory and
        // no stack, and declares every register it writes (the pointers and the counter,
        // s0-s24; s16-s24 are callee-saved, so the compiler saves them).
        unsafe {
            asm!(
                "vldmia {v}, {{s0-s11}}",
                "2:",
                "vldmia {b}!, {{s24}}",
                "vldmia {w}!, {{s12-s23}}",
                dot12!(24),
                "vstmia {o}!, {{s24}}",
                "subs {n}, {n}, #1",
                "bne 2b",
                v = in(reg) v.as_ptr(),
                w = inout(reg) w.as_ptr() => _,
                b = inout(reg) b.as_ptr() => _,
                o = inout(reg) out.as_mut_ptr() => _,
                n = inout(reg) rows => _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _,
                options(nostack),
            );
        }
    }

    /// One row of a block of [`rows16`]: its eight weights into s8-s15, eight
    /// multiply-accumulates into the sum in `s$acc`, and on to the next row's block.
    macro_rules! row8 {
        ($acc:literal) => {
            concat!(
                "vldmia {w}!, {{s8-s15}}\n",
                "vmla.f32 s",
                $acc,
                ", s8, s0\n",
                "vmla.f32 s",
                $acc,
                ", s9, s1\n",
                "vmla.f32 s",
                $acc,
                ", s10, s2\n",
                "vmla.f32 s",
                $acc,
                ", s11, s3\n",
                "vmla.f32 s",
                $acc,
                ", s12, s4\n",
                "vmla.f32 s",
                $acc,
                ", s13, s5\n",
                "vmla.f32 s",
                $acc,
                ", s14, s6\n",
                "vmla.f32 s",
                $acc,
                ", s15, s7\n",
                "add {w}, {w}, {skip}\n",
            )
        };
    }

    /// The rows of [`super::mat_vec`] in groups of 16, when `cols` is a multiple of 8: the 16
    /// sums seeded from `b` in s16-s31, each block of eight values of `v` in s0-s7, each
    /// row's eight weights of the block in s8-s15. Returns the number of rows done (a multiple
    /// of 16; 0 when `cols` is not a multiple of 8), the caller does the rest. 10 instructions
    /// per 8 multiply-accumulates, and 3 per block of 16 rows. Never inlined: the caller
    /// would save s16-s31 on every call, the fixed-size path's too.
    #[inline(never)]
    pub(super) fn rows16(w: &[f32], b: &[f32], v: &[f32], cols: usize, out: &mut [f32]) -> usize {
        if cols == 0 || !cols.is_multiple_of(8) || v.len() < cols {
            return 0;
        }
        let groups = (w.len() / cols).min(b.len()).min(out.len()) / 16;
        if groups == 0 {
            return 0;
        }
        // From a row's block to the next row's (the row's other columns).
        let skip = 4 * (cols - 8);
        // SAFETY: for each of the `groups` groups of 16 rows, the block reads the group's 16
        // floats of `b` and writes its 16 floats of `out` (`16 * groups <= b.len()`, and
        // `<= out.len()`; `out` is borrowed mutably, so it overlaps none of the others), and
        // reads the `cols` floats of `v` (`cols <= v.len()`) and the group's 16 rows of `cols`
        // floats of `w`, eight at a time: row j's block k at `(16 g + j) cols + 8 k`, whose end
        // is within `16 * groups * cols <= w.len()` (after a group's last block `{w}` is at the
        // start of the group's row 1, and 15 rows on at the next group's). No other memory, no stack; every register written is
        // declared (s16-s31 are callee-saved, so the compiler saves them).
        unsafe {
            asm!(
                "3:",
                "vldmia {b}!, {{s16-s31}}",
                "mov {vp}, {v}",
                "mov {n}, {blocks}",
                "2:",
                "vldmia {vp}!, {{s0-s7}}",
                row8!(16),
                row8!(17),
                row8!(18),
                row8!(19),
                row8!(20),
                row8!(21),
                row8!(22),
                row8!(23),
                row8!(24),
                row8!(25),
                row8!(26),
                row8!(27),
                row8!(28),
                row8!(29),
                row8!(30),
                row8!(31),
                // Back to row 0 of the group, at the next block: 16 rows less 8 columns.
                "sub {w}, {w}, {skip}, lsl #4",
                "sub {w}, {w}, #480",
                "subs {n}, {n}, #1",
                "bne.w 2b",
                "vstmia {o}!, {{s16-s31}}",
                // From row 1's start to row 16's: 15 rows of `skip + 32` bytes.
                "add {w}, {w}, {skip}, lsl #4",
                "sub {w}, {w}, {skip}",
                "add {w}, {w}, #480",
                "subs {g}, {g}, #1",
                "bne.w 3b",
                v = in(reg) v.as_ptr(),
                blocks = in(reg) cols / 8,
                skip = in(reg) skip,
                w = inout(reg) w.as_ptr() => _,
                b = inout(reg) b.as_ptr() => _,
                o = inout(reg) out.as_mut_ptr() => _,
                g = inout(reg) groups => _,
                vp = out(reg) _,
                n = out(reg) _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _, out("s25") _, out("s26") _, out("s27") _,
                out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                options(nostack),
            );
        }
        16 * groups
    }

    /// One row of [`cols16`]'s block: the weight at `{p}` into s1, its product with the input
    /// in s0 added to the row's sum in `s$acc`, and `{p}` on to the next row.
    macro_rules! col_row {
        ($acc:literal) => {
            concat!(
                "vldr s1, [{p}]\n",
                "vmla.f32 s",
                $acc,
                ", s1, s0\n",
                "add {p}, {p}, {stride}\n",
            )
        };
    }

    /// The rows of [`super::fc_cols`] in groups of 16: each group's sums loaded into s16-s31,
    /// then for each non-zero input its value into s0 and the group's 16 weights of its column,
    /// one `vldr` and one `vmla` each. Returns the number of rows done (a multiple of 16), the
    /// caller does the rest; 0 if an entry of `at` is not below `cols`. 3 instructions per
    /// multiply-accumulate, 5 per input and group.
    #[inline(never)]
    pub(super) fn cols16(
        w: &[f32],
        cols: usize,
        at: &[usize],
        val: &[f32],
        z: &mut [f32],
    ) -> usize {
        let n = at.len().min(val.len());
        if cols == 0 || n == 0 || at[..n].iter().any(|&i| i >= cols) {
            return 0;
        }
        let groups = (w.len() / cols).min(z.len()) / 16;
        for g in 0..groups {
            let wg = &w[16 * g * cols..16 * (g + 1) * cols];
            let zg = &mut z[16 * g..16 * (g + 1)];
            // SAFETY: the block reads the `n <= at.len()` indices of `at` and the `n <=
            // val.len()` floats of `val`, and for each entry `i` (below `cols`, checked above)
            // the floats at `j * cols + i` of `wg` for the rows j < 16, all within its `16 *
            // cols`; it reads and writes the 16 floats of `zg` (borrowed mutably, so not
            // overlapping the others). No other memory, no stack; every register written is
            // declared (s16-s31 are callee-saved, so the compiler saves them).
            unsafe {
                asm!(
                    "vldmia {z}, {{s16-s31}}",
                    "2:",
                    "ldr {p}, [{at}], #4",
                    "vldmia {val}!, {{s0}}",
                    "add {p}, {w}, {p}, lsl #2",
                    col_row!(16),
                    col_row!(17),
                    col_row!(18),
                    col_row!(19),
                    col_row!(20),
                    col_row!(21),
                    col_row!(22),
                    col_row!(23),
                    col_row!(24),
                    col_row!(25),
                    col_row!(26),
                    col_row!(27),
                    col_row!(28),
                    col_row!(29),
                    col_row!(30),
                    col_row!(31),
                    "subs {n}, {n}, #1",
                    "bne.w 2b",
                    "vstmia {z}, {{s16-s31}}",
                    z = in(reg) zg.as_mut_ptr(),
                    w = in(reg) wg.as_ptr(),
                    stride = in(reg) 4 * cols,
                    at = inout(reg) at.as_ptr() => _,
                    val = inout(reg) val.as_ptr() => _,
                    n = inout(reg) n => _,
                    p = out(reg) _,
                    out("s0") _, out("s1") _,
                    out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                    out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                    out("s24") _, out("s25") _, out("s26") _, out("s27") _,
                    out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                    options(nostack),
                );
            }
        }
        16 * groups
    }

    /// See [`super::sqrt`]: one `vsqrt.f32` (libm's `sqrtf` is a software routine of some 45
    /// instructions here). The value travels in a core register: an `sreg` operand would need
    /// the double-precision `vfp2` feature, which a Cortex-M4 lacks.
    #[inline(always)]
    pub(super) fn sqrt(x: f32) -> f32 {
        let mut bits = x.to_bits();
        // SAFETY: register arithmetic only: no memory, no stack; s0 is declared clobbered.
        unsafe {
            asm!(
                "vmov s0, {b}",
                "vsqrt.f32 s0, s0",
                "vmov {b}, s0",
                b = inout(reg) bits,
                out("s0") _,
                options(pure, nomem, nostack),
            );
        }
        f32::from_bits(bits)
    }

    /// Row `$r` of the GRU's weights (counted from `{w}`, the unit's first row) times the
    /// vector in s0-s11, into `s$acc` (which holds the bias).
    macro_rules! gate_row {
        ($r:literal, $acc:literal) => {
            concat!(
                "add {t}, {w}, #",
                $r,
                " * 48\n",
                "vldmia {t}, {{s12-s23}}\n",
                dot12!($acc),
            )
        };
    }

    /// See [`super::gru12_unit`]; `w` and `b` start at unit k's first row and bias. 86
    /// instructions: the two vectors' and six rows' loads, six bias loads, two additions, five
    /// address computations, 72 multiply-accumulates and the store.
    #[inline(always)]
    pub(super) fn gru12_unit(
        w: &[[f32; 12]],
        b: &[f32],
        z: &[f32; 12],
        h: &[f32; 12],
        out: &mut [f32; 4],
    ) {
        if w.len() < 61 || b.len() < 61 {
            return;
        }
        // SAFETY: the block reads 12 floats at `z` and at `h` (each a `[f32; 12]`), rows 0, 12,
        // 24, 36, 48 and 60 of `w` (12 floats each; `w` has at least 61 rows) and floats 0, 12,
        // 24, 36, 48 and 60 of `b` (at least 61), all borrowed; it writes the 4 floats of `out`
        // (a `[f32; 4]`, borrowed mutably, so not overlapping the others). No other memory, no
        // stack; every register it writes is declared (s16-s27 are callee-saved, so the
        // compiler saves them).
        unsafe {
            asm!(
                // The input projections: rows 0, 12 and 24 times z, seeded with their biases.
                "vldr s24, [{b}]",
                "vldr s25, [{b}, #12 * 4]",
                "vldr s26, [{b}, #24 * 4]",
                "vldmia {z}, {{s0-s11}}",
                "vldmia {w}, {{s12-s23}}",
                dot12!(24),
                gate_row!(12, 25),
                gate_row!(24, 26),
                // The hidden projections, rows 36, 48 and 60 times h: the first two continue
                // the reset and update sums, plus their hidden biases; the third is separate.
                "vldr s27, [{b}, #36 * 4]",
                "vadd.f32 s24, s24, s27",
                "vldr s27, [{b}, #48 * 4]",
                "vadd.f32 s25, s25, s27",
                "vldr s27, [{b}, #60 * 4]",
                "vldmia {h}, {{s0-s11}}",
                gate_row!(36, 24),
                gate_row!(48, 25),
                gate_row!(60, 27),
                "vstmia {o}, {{s24-s27}}",
                z = in(reg) z.as_ptr(),
                h = in(reg) h.as_ptr(),
                w = in(reg) w.as_ptr(),
                b = in(reg) b.as_ptr(),
                o = in(reg) out.as_mut_ptr(),
                t = out(reg) _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _, out("s25") _, out("s26") _, out("s27") _,
                options(nostack),
            );
        }
    }

    /// The ReLU of the sum in `s$acc`, as [`super::relu`] (s0 holds 0; `le` holds for NaN).
    macro_rules! relu {
        ($acc:literal) => {
            concat!(
                "vcmp.f32 s",
                $acc,
                ", #0\n",
                "vmrs APSR_nzcv, fpscr\n",
                "it le\n",
                "vmovle.f32 s",
                $acc,
                ", s0\n",
            )
        };
    }

    /// The blocks of ten columns of [`super::fc12_relu`], then the ReLU: the 12 sums seeded
    /// from `seed` in s20-s31 throughout, each block of `x` in s0-s9, each row's ten weights in
    /// s10-s19. `x` has a multiple of ten values; `w` starts at row 0's first of them, its rows
    /// `stride` floats apart. 148 instructions a block, 51 for the rest.
    #[inline]
    pub(super) fn fc12_blocks_relu(
        w: &[f32],
        seed: &[f32; 12],
        x: &[f32],
        stride: usize,
        out: &mut [f32; 12],
    ) {
        let blocks = x.len() / 10;
        if blocks == 0
            || !x.len().is_multiple_of(10)
            || stride < x.len()
            || w.len() < 11 * stride + x.len()
        {
            return;
        }
        // From a row's block to the next row's, and from row 12's back to row 0's next block.
        let (skip, back) = (4 * (stride - 10), 4 * 12 * stride - 40);
        // SAFETY: the block reads the 12 floats of `seed` and the `10 * blocks = x.len()` floats
        // of `x`; from `w` it reads, for each block b and row j, the ten floats at
        // `j * stride + 10 * b`, whose end is at most `11 * stride + x.len() <= w.len()`; it
        // writes the 12 floats of `out` (a `[f32; 12]`, borrowed mutably, so not overlapping
        // the others). No other memory, no stack; every register written is declared (s16-s31
        // are callee-saved, so the compiler saves them).
        unsafe {
            asm!(
                "vldmia {seed}, {{s20-s31}}",
                "2:",
                "vldmia {x}!, {{s0-s9}}",
                fc_row!(20),
                fc_row!(21),
                fc_row!(22),
                fc_row!(23),
                fc_row!(24),
                fc_row!(25),
                fc_row!(26),
                fc_row!(27),
                fc_row!(28),
                fc_row!(29),
                fc_row!(30),
                fc_row!(31),
                "sub {w}, {w}, {back}",
                "subs {n}, {n}, #1",
                "bne.w 2b",
                "vmov s0, {zero}",
                relu!(20),
                relu!(21),
                relu!(22),
                relu!(23),
                relu!(24),
                relu!(25),
                relu!(26),
                relu!(27),
                relu!(28),
                relu!(29),
                relu!(30),
                relu!(31),
                "vstmia {o}, {{s20-s31}}",
                seed = in(reg) seed.as_ptr(),
                o = in(reg) out.as_mut_ptr(),
                x = inout(reg) x.as_ptr() => _,
                w = inout(reg) w.as_ptr() => _,
                n = inout(reg) blocks => _,
                skip = in(reg) skip,
                back = in(reg) back,
                zero = in(reg) 0u32,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                out("s4") _, out("s5") _, out("s6") _, out("s7") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                out("s24") _, out("s25") _, out("s26") _, out("s27") _,
                out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                options(nostack),
            );
        }
    }
}

/// The int8 kernels in Arm assembly for the DSP extension (`sxtb16`, `smlad`). Every block is
/// checked against its plain-Rust twin by the cross-target cases `int8_numbers_match_the_host`
/// and `int8_numbers_3m_match_the_host`, which run on QEMU's Cortex-M4.
#[cfg(isa_arm_dsp)]
#[allow(unsafe_code)]
mod dsp {
    #![deny(clippy::undocumented_unsafe_blocks)]

    use core::arch::asm;

    use super::QRow;

    /// The most columns [`qrows`] takes (its packed copy of `v` is on the stack).
    const DSP_COLS: usize = 128;

    /// Four columns of the two rows' sums: row 1's four weights (at `{w} + {s}`) and row 0's
    /// (at `{w}`, which moves on by 4), each split by `sxtb16` into the pairs of bytes 0, 2
    /// and 1, 3, times the packed pairs `(x0, x2)` and `(x1, x3)`.
    macro_rules! four {
        () => {
            concat!(
                "ldrd {xa}, {xb}, [{x}], #8\n",
                "ldr {t}, [{w}, {s}]\n",
                "sxtb16 {a}, {t}\n",
                "sxtb16 {t}, {t}, ror #8\n",
                "smlad {acc1}, {a}, {xa}, {acc1}\n",
                "smlad {acc1}, {t}, {xb}, {acc1}\n",
                "ldr {t}, [{w}], #4\n",
                "sxtb16 {a}, {t}\n",
                "sxtb16 {t}, {t}, ror #8\n",
                "smlad {acc0}, {a}, {xa}, {acc0}\n",
                "smlad {acc0}, {t}, {xb}, {acc0}\n",
            )
        };
    }

    /// See [`super::qrows`]. Returns the number of rows done (even; 0 when `cols` is not a
    /// multiple of 8 or above [`DSP_COLS`]), the caller does the rest. `v` is first packed
    /// into pairs in the order `smlad` meets them (for each four columns, `(x0, x2)` then
    /// `(x1, x3)`); then 12 instructions per 4 columns of two rows.
    #[inline(never)]
    pub(super) fn qrows(rows: &[QRow], w: &[i8], v: &[i16], cols: usize, out: &mut [i32]) -> usize {
        if cols == 0 || !cols.is_multiple_of(8) || cols > DSP_COLS || v.len() < cols {
            return 0;
        }
        let n = rows.len().min(out.len()).min(w.len() / cols) & !1;
        let mut packed = [0u32; DSP_COLS / 2];
        for (p, x) in packed.chunks_exact_mut(2).zip(v[..cols].chunks_exact(4)) {
            let pair = |lo: i16, hi: i16| lo as u16 as u32 | (hi as u16 as u32) << 16;
            p[0] = pair(x[0], x[2]);
            p[1] = pair(x[1], x[3]);
        }
        for k in (0..n).step_by(2) {
            let (s0, s1) = dot2(&w[k * cols..(k + 2) * cols], &packed[..cols / 2], cols);
            out[k] = rows[k].requant(rows[k].bias.wrapping_add(s0));
            out[k + 1] = rows[k + 1].requant(rows[k + 1].bias.wrapping_add(s1));
        }
        n
    }

    /// The dot products of the two rows of `cols` weights in `w` (row 0, then row 1) with the
    /// packed vector `x` (`cols / 2` words), wrapping. `cols` is a multiple of 8.
    #[inline(always)]
    fn dot2(w: &[i8], x: &[u32], cols: usize) -> (i32, i32) {
        let (mut acc0, mut acc1) = (0i32, 0i32);
        if cols == 0 || w.len() < 2 * cols || x.len() < cols / 2 {
            return (0, 0);
        }
        // SAFETY: the block reads, for each of the `cols / 8` iterations, 8 weights of row 0
        // (at `{w}`, advancing) and the 8 at `{w} + cols` of row 1, so bytes `0..cols` and
        // `cols..2 cols` of `w` (`2 cols <= w.len()`), with word loads that need no alignment
        // on a Cortex-M4 (`ldr` may be unaligned unless the trap is enabled, which nothing
        // here does), and 4 words of `x` an iteration, `cols / 2 <= x.len()` in all, with
        // `ldrd` from a `[u32]` (word-aligned). No writes to memory, no stack; every register
        // written is declared.
        unsafe {
            asm!(
                "2:",
                four!(),
                four!(),
                "subs {n}, {n}, #1",
                "bne 2b",
                w = inout(reg) w.as_ptr() => _,
                x = inout(reg) x.as_ptr() => _,
                n = inout(reg) cols / 8 => _,
                s = in(reg) cols,
                acc0 = inout(reg) acc0,
                acc1 = inout(reg) acc1,
                t = out(reg) _,
                a = out(reg) _,
                xa = out(reg) _,
                xb = out(reg) _,
                options(nostack, readonly),
            );
        }
        (acc0, acc1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_are_within_their_bounds() {
        let mut worst = (0.0f64, 0.0f64);
        for k in -200_000..=200_000 {
            let x = k as f32 * 1e-4;
            let s = 1.0 / (1.0 + (-(x as f64)).exp());
            worst.0 = worst.0.max((sigmoid(x) as f64 - s).abs());
            worst.1 = worst.1.max((tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(worst.0 < 1e-7 && worst.1 < 2e-7, "{worst:?}");
        for x in [
            -1e30f32,
            -1e6,
            -90.0,
            -50.0,
            50.0,
            90.0,
            1e6,
            1e30,
            f32::INFINITY,
        ] {
            let (s, t) = (sigmoid(x), tanh(x));
            assert_eq!(s, if x > 0.0 { 1.0 } else { s }, "sigmoid({x})");
            assert!((0.0..1e-19).contains(&s) || s == 1.0, "sigmoid({x}) = {s}");
            assert_eq!(t, x.signum(), "tanh({x})");
        }
        assert_eq!((sigmoid(f32::NAN), tanh(f32::NAN)), (0.5, 0.0));
    }

    #[test]
    fn sqrt_is_libms() {
        for x in [0.0f32, 1e-5, 0.25, 2.0, 1e30] {
            assert_eq!(sqrt(x).to_bits(), libm::sqrtf(x).to_bits());
        }
    }

    #[test]
    fn kernels_are_the_plain_sums() {
        let w: [f32; 12 * 23] = core::array::from_fn(|k| ((k * 37 % 101) as f32 - 50.0) / 64.0);
        let x: [f32; 23] = core::array::from_fn(|k| (k as f32 * 0.7).sin());
        let b: [f32; 12] = core::array::from_fn(|j| j as f32 * 0.1 - 0.5);
        for n in [0, 3, 10, 20, 23] {
            let mut want = b;
            for (j, a) in want.iter_mut().enumerate() {
                for c in 0..n {
                    *a += w[j * n + c] * x[c];
                }
            }
            let mut out = [1.0f32; 12];
            fc12_relu(&w[..12 * n], &b, &x[..n], &mut out);
            assert_eq!(out, want.map(relu), "{n} columns");
        }
        let rows = w[..60].as_chunks::<12>().0;
        let b = [1.0f32, -2.0, 0.5, 0.0, 3.0];
        let mut want = b;
        for (r, a) in want.iter_mut().enumerate() {
            for c in 0..12 {
                *a += rows[r][c] * x[c];
            }
        }
        let mut out = [0.0f32; 5];
        rows12(rows, &b, x[..12].try_into().unwrap(), &mut out);
        assert_eq!(out, want);
    }
}
