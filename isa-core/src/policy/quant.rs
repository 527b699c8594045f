//! The int8 quantised policy (file format version 3) and its forward pass in integers only:
//! no `f32` on the decision's path, so that it runs on a core without an FPU (Cortex-M0).
//!
//! # The network in integers
//!
//! The same network as the f32 file's (`Linear + ReLU -> GRUCell -> LayerNorm -> Linear`),
//! every weight an `i8` of its output row, every sum an `i32` accumulator, every
//! activation an `i8` (the input) or an `i16` in a fixed-point format:
//!
//! | quantity | type | format (real value) |
//! | --- | --- | --- |
//! | input column `j` | `i8` | `q · s_j`, `s_j` the file's input scale of the column (one-hots: 1/127, so a one is 127) |
//! | fc output z (after the ReLU) | `i16` | `q · s_z`, `s_z` calibrated at export (folded into the rows' multipliers) |
//! | gate pre-activations | `i16` | Q12 (`q / 4096`, so within [-8, 8)) |
//! | gates r, u and the candidate n | `i32` | Q15 (`q / 32768`) |
//! | hidden state h | `i16` | Q15 |
//! | normalised hidden state (LayerNorm without its affine part) | `i16` | Q12 |
//! | logits | `i32` | Q12 |
//!
//! A **row** (one output) holds `i8` weights, an `i32` bias in the accumulator's units and
//! a fixed-point multiplier `m` (`u16`, 2^14 <= m < 2^15 from the exporter) with a shift
//! `s` (0 to 62): its output is `round(acc · m / 2^s)` (`acc` the bias plus the sum of
//! weight times input, the rounding half up: [`rshr`]), saturated to `i32` ([`QRow::requant`],
//! which computes it in 32-bit arithmetic for the exporter's rows), then to its type. The
//! multiplier carries the row's weight scale, its inputs' scale and its output's format.
//!
//! The rows, in the order the pass uses them, 7H + A in all:
//! - **fc**, H rows over the I input columns, then the ReLU: `z = sat(requant(max(acc, 0)))`
//!   in [0, 32767]. Its weights are stored **by input column** (column j's H weights
//!   adjacent), so that the pass skips the zero inputs (most of the one-hot part).
//! - **ih**, 3H rows over z (`b_ih + W_ih z`: reset, update and candidate gates, PyTorch's
//!   order), and **hh**, 3H rows over h (`b_hh + W_hh h`), all to Q12 (each its own row
//!   scale: one accumulator over `[z; h]` would give the recurrent weights, whose inputs
//!   are an order of magnitude smaller, only a few of the 255 levels).
//! - **head**, A rows over the normalised hidden state, to Q12 logits: the LayerNorm's weight
//!   and bias are folded into it at export (`W_head · diag(w_ln)` and
//!   `b_head + W_head · b_ln`), exact in real arithmetic.
//!
//! Unit k of the GRU, with `xi_g`, `xh_g` the ih and hh rows `gH + k` (not saturated),
//! `r = sigmoid(sat16(xi_0 + xh_0))`, `u = sigmoid(sat16(xi_1 + xh_1))` (Q12 in, Q15 out):
//! `n = tanh(sat16(xi_2 + rshr(r · sat16(xh_2), 15)))`,
//! `h'_k = sat16(n + rshr(u · (h_k - n), 15))`.
//! The logistic function is a 257-entry table of Q15 values at steps of 1/16 over [-8, 8],
//! linearly interpolated ([`sigmoid_q12`]: within 6.7e-5 of the exact value on every input);
//! `tanh(x) = 2 sigmoid(2x) - 1` ([`tanh_q12`]: within 1.4e-4 below |x| = 3.9; it saturates
//! at |x| = 4, where tanh is within 6.7e-4 of 1).
//!
//! The LayerNorm in integers ([`normalise`]): with `S = sum h` and `d_j = H h_j - S` (exact),
//! `D = sum d_j^2 + E · H^3` (`E = 10737`, PyTorch's epsilon 1e-5 in Q30), `R = isqrt(D / H)`
//! and `inv = 2^40 / R` (integer divisions), the normalised value is
//! `sat16(rshr(d_j · inv, 28))` in Q12: `(h_j - mean) / sqrt(var + eps)`.
//!
//! The greedy action is the highest logit among the available actions, the lowest index on
//! ties. Every sum is taken in wrapping two's-complement arithmetic (a file from the exporter
//! never wraps), in which order changes nothing: every target computes the same integers bit
//! for bit (on cores with the DSP extension the dot products of the general path take their
//! products two at a time, `smlad`: the private `kernel` module), and nothing panics on any
//! file the parser accepts.
//!
//! # The file (version 3, every number little-endian)
//!
//! The header, the goal indices and the stored goals are those of versions 1 and 2 (see the
//! [parent module](super)), with version 3 at offset 8. Then:
//!
//! | size | field |
//! | --- | --- |
//! | 4·I | the input scales `s_j`, f32 (for the host's quantisation of observations and goals: [`QuantFile::quantize_input`]; the forward pass never reads them) |
//! | 8·(7H + A) | the rows, in the order above: bias `i32`, multiplier `u16`, shift `u8`, a zero byte |
//! | H·I + 6H² + A·H | the weights, `i8`: fc by column (I columns of H), then ih (3H rows of H), hh (3H rows of H), head (A rows of H) |
//! | 4 | CRC-32 of every byte before it |
//!
//! [`PolicyFile::parse`](super::PolicyFile::parse) refuses a version-3 file
//! ([`PolicyError::Quantized`]), and [`QuantFile::parse`] an f32 one
//! ([`PolicyError::NotQuantized`]), each saying which agent the file needs.

use super::kernel;
use super::{
    check_frame, check_header, check_len, crc32, read_header, read_version, write_input_of,
    PolicyError, PolicyFile, PolicyHeader,
};
use crate::env::ActionMask;

/// The format version of an int8 quantised file.
pub const QUANT_VERSION: u16 = 3;
/// The format version of an int8 file of a scenario file's policy (version 3 with the
/// scenario record of version 4, see the [parent module](super)).
pub const QUANT_SCENARIO_VERSION: u16 = 5;
/// Bytes of one row record in the file.
pub const ROW_LEN: usize = 8;
/// The largest shift a row may have.
pub const MAX_SHIFT: u8 = 62;
/// The code of a one in a one-hot input column (whose scale is 1/127).
pub const ONE: i8 = 127;
/// PyTorch's LayerNorm epsilon, 1e-5, in Q30 (rounded down from 10737.4).
pub const EPS_Q30: u64 = 10_737;

/// One output row's integers: its bias, in the accumulator's units, and the fixed-point
/// multiplier and shift that take the accumulator to the row's output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct QRow {
    /// Added to the sum of weight times input.
    pub bias: i32,
    /// The multiplier m of `round(acc · m / 2^shift)`.
    pub mult: u16,
    /// The shift (at most [`MAX_SHIFT`]).
    pub shift: u8,
}

impl QRow {
    /// `round(acc · mult / 2^shift)`, rounding half up ([`rshr`]), saturated to the `i32`
    /// range. For the exporter's rows (a multiplier below 2^15, a shift of 2 to 46) in 32-bit
    /// arithmetic only, exactly (a core without a 64-bit multiply pays dearly for `i64`):
    /// with `acc = hi · 2^16 + lo` (`0 <= lo < 2^16`), `t = hi · m` and `b = lo · m`, the
    /// result is `(t + floor((b + 2^(s-1)) / 2^16)) >> (s - 16)` for `s >= 16`, and
    /// `t · 2^(16-s) + floor((b + 2^(s-1)) / 2^s)` below when that stays within 32 bits;
    /// anything else takes `i64`.
    #[inline(always)]
    pub fn requant(&self, acc: i32) -> i32 {
        let (m, s) = (self.mult as u32, self.shift as u32);
        if m < 1 << 15 && (2..=46).contains(&s) {
            let t = (acc >> 16) * m as i32; // |t| < 2^30
            let b = (acc as u32 & 0xffff) * m; // < 2^31
            if s >= 16 {
                let c_hi = if s >= 17 {
                    (b >> 16) + (1 << (s - 17))
                } else {
                    (b + (1 << 15)) >> 16
                };
                return (t + c_hi as i32) >> (s - 16);
            }
            // s < 16: t · 2^(16-s) + round(b / 2^s), when that cannot leave 32 bits.
            if t.unsigned_abs() < 1 << (14 + s) {
                return (t << (16 - s)) + ((b + (1 << (s - 1))) >> s) as i32;
            }
        }
        {
            rshr(acc as i64 * m as i64, s).clamp(i32::MIN as i64, i32::MAX as i64) as i32
        }
    }
}

/// `v / 2^s` rounded to the nearest integer, halves up (`floor((v + 2^(s-1)) / 2^s)`);
/// `v` itself for `s = 0`. For `s` up to 62 and `|v| < 2^62`.
#[inline(always)]
pub fn rshr(v: i64, s: u32) -> i64 {
    if s == 0 {
        v
    } else {
        (v + (1i64 << (s - 1))) >> s
    }
}

/// `v` saturated to [-32767, 32767].
#[inline(always)]
pub fn sat16(v: i32) -> i16 {
    v.clamp(-32767, 32767) as i16
}

/// The logistic function in Q15 at the step `k - 128` sixteenths, k = 0..=256:
/// `round(32768 / (1 + e^-((k - 128) / 16)))` (checked against that formula by a test).
pub const SIGMOID_Q15: [i16; 257] = [
    11, 12, 12, 13, 14, 15, 16, 17, 18, 19, 21, 22, 23, 25, 26, 28, 30, 32, 34, 36, 38, 41, 43, 46,
    49, 52, 56, 59, 63, 67, 72, 76, 81, 86, 92, 98, 104, 111, 118, 125, 133, 142, 151, 161, 171,
    182, 194, 206, 219, 233, 248, 264, 281, 299, 318, 338, 360, 383, 407, 433, 461, 490, 521, 554,
    589, 627, 666, 708, 753, 800, 851, 904, 961, 1021, 1084, 1152, 1223, 1299, 1379, 1464, 1554,
    1649, 1750, 1856, 1969, 2088, 2213, 2346, 2486, 2633, 2789, 2952, 3124, 3306, 3496, 3696, 3906,
    4126, 4357, 4599, 4851, 5115, 5391, 5678, 5978, 6289, 6613, 6949, 7297, 7658, 8031, 8416, 8813,
    9221, 9641, 10072, 10513, 10964, 11424, 11894, 12371, 12856, 13348, 13845, 14347, 14852, 15361,
    15872, 16384, 16896, 17407, 17916, 18421, 18923, 19420, 19912, 20397, 20874, 21344, 21804,
    22255, 22696, 23127, 23547, 23955, 24352, 24737, 25110, 25471, 25819, 26155, 26479, 26790,
    27090, 27377, 27653, 27917, 28169, 28411, 28642, 28862, 29072, 29272, 29462, 29644, 29816,
    29979, 30135, 30282, 30422, 30555, 30680, 30799, 30912, 31018, 31119, 31214, 31304, 31389,
    31469, 31545, 31616, 31684, 31747, 31807, 31864, 31917, 31968, 32015, 32060, 32102, 32141,
    32179, 32214, 32247, 32278, 32307, 32335, 32361, 32385, 32408, 32430, 32450, 32469, 32487,
    32504, 32520, 32535, 32549, 32562, 32574, 32586, 32597, 32607, 32617, 32626, 32635, 32643,
    32650, 32657, 32664, 32670, 32676, 32682, 32687, 32692, 32696, 32701, 32705, 32709, 32712,
    32716, 32719, 32722, 32725, 32727, 32730, 32732, 32734, 32736, 32738, 32740, 32742, 32743,
    32745, 32746, 32747, 32749, 32750, 32751, 32752, 32753, 32754, 32755, 32756, 32756, 32757,
];

/// The logistic function of `x` in Q12 (`x / 4096`, so within [-8, 8)), in Q15: the table
/// [`SIGMOID_Q15`] at `x`'s sixteenth, linearly interpolated by its remaining 8 bits.
#[inline(always)]
pub fn sigmoid_q12(x: i16) -> i32 {
    let u = x as i32 + 32768; // 0..65535
    let k = (u >> 8) as usize & 255;
    let frac = u & 255;
    let (a, b) = (SIGMOID_Q15[k] as i32, SIGMOID_Q15[k + 1] as i32);
    a + (((b - a) * frac + 128) >> 8)
}

/// tanh of `x` in Q12, in Q15: `2 sigmoid(2x) - 1`, `2x` saturated to the Q12 range.
#[inline(always)]
pub fn tanh_q12(x: i16) -> i32 {
    let x2 = (2 * x as i32).clamp(-32768, 32767) as i16;
    2 * sigmoid_q12(x2) - 32768
}

/// The integer square root, `floor(sqrt(v))`, bit by bit (no division).
pub fn isqrt(v: u64) -> u64 {
    let (mut rem, mut root) = (v, 0u64);
    let mut bit = 1u64 << 62;
    while bit > rem {
        bit >>= 2;
    }
    while bit != 0 {
        if rem >= root + bit {
            rem -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    root
}

/// The LayerNorm without its affine part, in integers: `h` in Q15 to `out` (same length)
/// in Q12, as the module docs write it. `out` is all zero when `h` is empty.
pub fn normalise(h: &[i16], out: &mut [i16]) {
    let n = h.len() as i64;
    let s: i64 = h.iter().map(|&v| v as i64).sum();
    let mut d2 = 0u64;
    for &v in h {
        let d = n * v as i64 - s;
        d2 = d2.wrapping_add((d * d) as u64);
    }
    let big = d2.wrapping_add(EPS_Q30 * (n * n * n) as u64);
    let r = isqrt(big / n.max(1) as u64).max(1);
    let inv = ((1u64 << 40) / r) as i64;
    for (o, &v) in out.iter_mut().zip(h) {
        let d = n * v as i64 - s;
        *o = rshr(d.wrapping_mul(inv), 28).clamp(-32767, 32767) as i16;
    }
}

/// The hidden size of the forward pass's fixed-size path (the grid tasks'): its rows have a
/// constant length, so their dot products unroll. The same integers as the general path.
const FIXED_HIDDEN: usize = 12;

/// The first [`FIXED_HIDDEN`] values of `v`, as an array.
fn fixed<const H: usize>(v: &[i16; H]) -> Result<&[i16; FIXED_HIDDEN], PolicyError> {
    v.get(..FIXED_HIDDEN)
        .and_then(|s| s.try_into().ok())
        .ok_or(PolicyError::Inconsistent("hidden state"))
}

/// `round(v / 2^15)`, halves up, in 32 bits (for `|v| < 2^31 - 2^14`).
#[inline(always)]
fn rshr15(v: i32) -> i32 {
    (v + (1 << 14)) >> 15
}

/// One GRU unit from `p`: the reset and update gates' pre-activations (the ih and hh rows'
/// sums, Q12, not saturated), the candidate's ih and hh rows (Q12), and the unit's previous
/// output `h` (Q15). Returns its new output (Q15).
#[inline(always)]
fn gru_unit(p: [i32; 4], h: i16) -> i16 {
    let r = sigmoid_q12(sat16(p[0]));
    let u = sigmoid_q12(sat16(p[1]));
    let y = sat16(p[3]) as i32;
    let n = tanh_q12(sat16(p[2].saturating_add(rshr15(r * y))));
    sat16(n + rshr15(u * (h as i32 - n)))
}

/// The GRU step of the fixed-size path: the layers' rows as arrays of [`FIXED_HIDDEN`].
#[inline(always)]
fn gru_fixed(
    ih: &[QRow],
    hh: &[QRow],
    ih_w: &[[i8; FIXED_HIDDEN]],
    hh_w: &[[i8; FIXED_HIDDEN]],
    z: &[i16; FIXED_HIDDEN],
    h: &[i16; FIXED_HIDDEN],
    out: &mut [i16; FIXED_HIDDEN],
) {
    const K: usize = FIXED_HIDDEN;
    let proj = |rows: &[QRow], w: &[[i8; K]], row: usize, v: &[i16; K]| match (
        rows.get(row),
        w.get(row),
    ) {
        (Some(r), Some(w)) => {
            let mut s = r.bias;
            for c in 0..K {
                s = s.wrapping_add(w[c] as i32 * v[c] as i32);
            }
            r.requant(s)
        }
        _ => 0,
    };
    for (k, o) in out.iter_mut().enumerate() {
        let p = [
            proj(ih, ih_w, k, z).saturating_add(proj(hh, hh_w, k, h)),
            proj(ih, ih_w, K + k, z).saturating_add(proj(hh, hh_w, K + k, h)),
            proj(ih, ih_w, 2 * K + k, z),
            proj(hh, hh_w, 2 * K + k, h),
        ];
        *o = gru_unit(p, h[k]);
    }
}

/// The GRU step of the general path (any hidden size up to `H`): the ih rows over `z`, the hh
/// rows over the previous output `h` (each `h.len()` columns), then the units; `h` becomes the
/// new output. Not inlined, so that its buffers and kernels weigh nothing on the fixed-size
/// path.
#[inline(never)]
fn gru_general<const H: usize>(
    ih: &[QRow],
    hh: &[QRow],
    ih_w: &[i8],
    hh_w: &[i8],
    z: &[i16],
    h: &mut [i16],
) {
    let nh = h.len().min(H);
    let mut h_old = [0i16; H];
    h_old[..nh].copy_from_slice(&h[..nh]);
    // The gates' projections, to Q12 (not saturated to 16 bits): ih over z, hh over h.
    let (mut xi, mut xh) = ([[0i32; H]; 3], [[0i32; H]; 3]);
    let (xi, xh) = (xi.as_flattened_mut(), xh.as_flattened_mut());
    kernel::qrows(ih, ih_w, z, nh, &mut xi[..3 * nh]);
    kernel::qrows(hh, hh_w, &h_old[..nh], nh, &mut xh[..3 * nh]);
    for k in 0..nh {
        let p = [
            xi[k].saturating_add(xh[k]),
            xi[nh + k].saturating_add(xh[nh + k]),
            xi[2 * nh + k],
            xh[2 * nh + k],
        ];
        h[k] = gru_unit(p, h_old[k]);
    }
}

/// Number of rows of a network of hidden size `hidden` and `actions` actions: 7H + A.
pub const fn row_count(hidden: usize, actions: usize) -> usize {
    7 * hidden + actions
}

/// Number of `i8` weights of a network: H·I + 6H² + A·H.
pub const fn weight_count(input: usize, hidden: usize, actions: usize) -> usize {
    hidden * input + 6 * hidden * hidden + actions * hidden
}

/// Total length of a version-3 file with this header, in 64 bits (no overflow on a 32-bit
/// target; every field is a `u16`).
pub fn file_len_u64(h: &PolicyHeader) -> u64 {
    let (n, a, i, hd, g, s, k) = (
        h.n_agents as u64,
        h.n_actions as u64,
        h.input as u64,
        h.hidden as u64,
        h.goal_len as u64,
        h.state_dim as u64,
        h.n_goals as u64,
    );
    let rows = 7 * hd + a;
    let weights = hd * i + 6 * hd * hd + a * hd;
    h.indices_at() as u64 + 2 * n * g + 4 * k * s + 4 * i + ROW_LEN as u64 * rows + weights + 4
}

/// Total length of a version-3 file with this header (one that fits in memory).
pub fn file_len(h: &PolicyHeader) -> usize {
    file_len_u64(h) as usize
}

fn rows_at(h: &PolicyHeader) -> usize {
    h.weights_at() + 4 * h.input
}

fn qweights_at(h: &PolicyHeader) -> usize {
    rows_at(h) + ROW_LEN * row_count(h.hidden, h.n_actions)
}

/// A validated version-3 file, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct QuantFile<'a> {
    /// The header and the sections every version shares (goal indices, stored goals).
    common: PolicyFile<'a>,
}

impl<'a> QuantFile<'a> {
    /// Validates `bytes`: length, magic, version (an f32 file is
    /// [`PolicyError::NotQuantized`]), checksum, codes, the input's make-up, every goal index
    /// and every row's shift, in that order, each failure its own error.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, PolicyError> {
        let version = read_version(bytes)?;
        if super::is_f32_version(version) {
            return Err(PolicyError::NotQuantized(version));
        }
        if !super::is_quant_version(version) {
            return Err(PolicyError::UnsupportedVersion(version));
        }
        let header = read_header(bytes, version)?;
        let common = check_frame(bytes, header, file_len_u64(&header))?;
        let file = QuantFile { common };
        if file.rows().any(|r| r.shift > MAX_SHIFT) {
            return Err(PolicyError::Inconsistent("a row's shift is above 62"));
        }
        Ok(file)
    }

    /// The header.
    pub fn header(&self) -> &PolicyHeader {
        &self.common.header
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &'a [u8] {
        self.common.bytes
    }

    /// See [`PolicyFile::individual_goal`].
    pub fn individual_goal(
        &self,
        agent: usize,
        state: &[f32],
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.common.individual_goal(agent, state, out)
    }

    /// See [`PolicyFile::goal`].
    pub fn goal(&self, k: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        self.common.goal(k, out)
    }

    /// The scale of input column `j` (0 beyond the input).
    pub fn input_scale(&self, j: usize) -> f32 {
        let h = self.header();
        if j >= h.input {
            return 0.0;
        }
        let at = h.weights_at() + 4 * j;
        let b = self.common.bytes;
        f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
    }

    /// The rows, in file order.
    pub fn rows(&self) -> impl Iterator<Item = QRow> + 'a {
        let h = *self.header();
        let (at, b) = (rows_at(&h), self.common.bytes);
        (0..row_count(h.hidden, h.n_actions)).map(move |k| {
            let r = at + ROW_LEN * k;
            QRow {
                bias: i32::from_le_bytes([b[r], b[r + 1], b[r + 2], b[r + 3]]),
                mult: u16::from_le_bytes([b[r + 4], b[r + 5]]),
                shift: b[r + 6],
            }
        })
    }

    /// The weights, in file order.
    pub fn weights(&self) -> impl Iterator<Item = i8> + 'a {
        let h = *self.header();
        let at = qweights_at(&h);
        let n = weight_count(h.input, h.hidden, h.n_actions);
        self.common.bytes[at..at + n].iter().map(|&b| b as i8)
    }

    /// Quantises `x`, the values of input columns `first..first + x.len()`, into `out`
    /// (same length): `clamp(round(x / s_j), -127, 127)` (0 for a zero scale). For the
    /// host side of an integer agent (its sensors' values, its goal): it uses `f32`, the
    /// forward pass does not. Observations start at column 0, the goal at O + A + N.
    pub fn quantize_input(
        &self,
        first: usize,
        x: &[f32],
        out: &mut [i8],
    ) -> Result<(), PolicyError> {
        check_len("quantised input", x.len(), out.len())?;
        let h = self.header();
        if first + x.len() > h.input {
            return Err(PolicyError::Len {
                what: "input columns",
                expected: h.input,
                got: first + x.len(),
            });
        }
        for (j, (&v, o)) in x.iter().zip(out.iter_mut()).enumerate() {
            *o = quantize_value(v, self.input_scale(first + j));
        }
        Ok(())
    }
}

/// `x` in an input column of scale `scale`: `clamp(round(x / scale), -127, 127)`, rounding
/// halves away from zero (0 for a scale that is not positive, and for NaN).
pub fn quantize_value(x: f32, scale: f32) -> i8 {
    if scale > 0.0 {
        libm::roundf(x / scale).clamp(-127.0, 127.0) as i8
    } else {
        0
    }
}

/// One agent's recurrent state in integers: the hidden vector in Q15 and the previous action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QAgentState<const H: usize> {
    /// The GRU's output of the last step, Q15 (zero at the start of an episode).
    pub hidden: [i16; H],
    /// The previous action, `None` before the first.
    pub prev_action: Option<u8>,
}

impl<const H: usize> Default for QAgentState<H> {
    fn default() -> Self {
        QAgentState {
            hidden: [0; H],
            prev_action: None,
        }
    }
}

impl<const H: usize> QAgentState<H> {
    /// Back to the start of an episode.
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// A quantised policy over borrowed rows and weights (for instance `static` arrays in
/// flash), hidden size up to `H`: builds inputs and makes decisions.
#[derive(Debug, Clone, Copy)]
pub struct QuantRef<'a, const H: usize> {
    header: PolicyHeader,
    rows: &'a [QRow],
    weights: &'a [i8],
}

/// A quantised policy in fixed storage: up to `W` weights and `R` rows, hidden size up to
/// `H`, inputs up to `I`. Its decisions are [`QuantRef`]'s.
#[derive(Debug, Clone)]
pub struct QuantPolicy<const W: usize, const R: usize, const H: usize, const I: usize> {
    header: PolicyHeader,
    rows: [QRow; R],
    weights: [i8; W],
}

impl<const W: usize, const R: usize, const H: usize, const I: usize> QuantPolicy<W, R, H, I> {
    /// Copies a validated file's network into fixed storage, checking the capacities (hidden
    /// size, input length, rows, weights: the first one exceeded its
    /// [`PolicyError::Capacity`]).
    pub fn load(file: &QuantFile<'_>) -> Result<Self, PolicyError> {
        let h = *file.header();
        for (what, got, max) in [
            ("hidden size", h.hidden, H),
            ("input length", h.input, I),
            ("row count", row_count(h.hidden, h.n_actions), R),
            (
                "weight count",
                weight_count(h.input, h.hidden, h.n_actions),
                W,
            ),
        ] {
            if got > max {
                return Err(PolicyError::Capacity { what, got, max });
            }
        }
        let mut rows = [QRow::default(); R];
        for (r, v) in rows.iter_mut().zip(file.rows()) {
            *r = v;
        }
        let mut weights = [0i8; W];
        for (w, v) in weights.iter_mut().zip(file.weights()) {
            *w = v;
        }
        Ok(QuantPolicy {
            header: h,
            rows,
            weights,
        })
    }

    /// The file's header.
    pub fn header(&self) -> &PolicyHeader {
        &self.header
    }

    /// The decisions, over this policy's storage.
    pub fn as_ref(&self) -> QuantRef<'_, H> {
        let h = &self.header;
        QuantRef {
            header: self.header,
            rows: &self.rows[..row_count(h.hidden, h.n_actions)],
            weights: &self.weights[..weight_count(h.input, h.hidden, h.n_actions)],
        }
    }
}

impl<'a, const H: usize> QuantRef<'a, H> {
    /// The decisions of a file with header `header` over `rows` and `weights` (in file
    /// order), checking their numbers and the hidden capacity.
    pub fn new(
        header: PolicyHeader,
        rows: &'a [QRow],
        weights: &'a [i8],
    ) -> Result<Self, PolicyError> {
        check_header(&header)?;
        check_len(
            "rows",
            row_count(header.hidden, header.n_actions),
            rows.len(),
        )?;
        check_len(
            "weights",
            weight_count(header.input, header.hidden, header.n_actions),
            weights.len(),
        )?;
        if header.hidden > H {
            return Err(PolicyError::Capacity {
                what: "hidden size",
                got: header.hidden,
                max: H,
            });
        }
        Ok(QuantRef {
            header,
            rows,
            weights,
        })
    }

    /// The file's header.
    pub fn header(&self) -> &PolicyHeader {
        &self.header
    }

    /// Builds agent `agent`'s quantised input `[obs, onehot(previous action), onehot(agent),
    /// goal]` into `out` (length I; a one is [`ONE`]) from the quantised observation and
    /// goal ([`QuantFile::quantize_input`]); `goal` is empty for the exploration policy.
    pub fn write_input(
        &self,
        agent: usize,
        state: &QAgentState<H>,
        obs: &[i8],
        goal: &[i8],
        out: &mut [i8],
    ) -> Result<(), PolicyError> {
        write_input_of(
            &self.header,
            agent,
            state.prev_action,
            obs,
            goal,
            out,
            0,
            ONE,
        )
    }

    /// One step of the network on `input` (length I), in integers only: updates
    /// `state.hidden` and writes the Q12 logits of every action into `logits` (length A).
    /// No allocation; the same integers on every target.
    pub fn forward(
        &self,
        state: &mut QAgentState<H>,
        input: &[i8],
        logits: &mut [i32],
    ) -> Result<(), PolicyError> {
        let hd = &self.header;
        let (ni, nh, na) = (hd.input, hd.hidden, hd.n_actions);
        check_len("input", ni, input.len())?;
        check_len("logits buffer", na, logits.len())?;
        let (fc, rest) = self.rows.split_at(nh);
        let (ih, rest) = rest.split_at(3 * nh);
        let (hh, head) = rest.split_at(3 * nh);
        let (fc_w, rest) = self.weights.split_at(nh * ni);
        let (ih_w, rest) = rest.split_at(3 * nh * nh);
        let (hh_w, head_w) = rest.split_at(3 * nh * nh);
        // z = relu(fc): column by column, the zero inputs skipped (adding w · 0 changes none).
        let mut acc = [0i32; H];
        for (a, r) in acc.iter_mut().zip(fc) {
            *a = r.bias;
        }
        for (&x, col) in input.iter().zip(fc_w.chunks_exact(nh)) {
            if x != 0 {
                for (a, &w) in acc.iter_mut().zip(col) {
                    *a = a.wrapping_add(w as i32 * x as i32);
                }
            }
        }
        let mut z = [0i16; H];
        for ((z, &a), r) in z.iter_mut().zip(&acc).zip(fc) {
            *z = sat16(r.requant(a.max(0))).max(0);
        }
        let h_old = state.hidden;
        if nh == FIXED_HIDDEN && H >= FIXED_HIDDEN {
            // Rows of a constant length: every dot product unrolled.
            let (ih_w, hh_w) = (ih_w.as_chunks().0, hh_w.as_chunks().0);
            let (z, h) = (fixed(&z)?, fixed(&h_old)?);
            let mut out = [0i16; FIXED_HIDDEN];
            gru_fixed(ih, hh, ih_w, hh_w, z, h, &mut out);
            state.hidden[..FIXED_HIDDEN].copy_from_slice(&out);
        } else {
            gru_general::<H>(ih, hh, ih_w, hh_w, &z[..nh], &mut state.hidden[..nh]);
        }
        let mut y = [0i16; H];
        normalise(&state.hidden[..nh], &mut y[..nh]);
        if nh == FIXED_HIDDEN {
            for (a, (l, r)) in logits.iter_mut().zip(head).enumerate() {
                let s = r
                    .bias
                    .wrapping_add(kernel::dot_i8(&head_w[a * nh..(a + 1) * nh], &y[..nh]));
                *l = r.requant(s);
            }
        } else {
            kernel::qrows(head, head_w, &y[..nh], nh, logits);
        }
        Ok(())
    }

    /// One greedy decision: the network step on `input`, then the highest logit among the
    /// available actions (the lowest index on ties). Records the action as the previous one.
    /// An empty mask gives action 0 (stay).
    pub fn act(
        &self,
        state: &mut QAgentState<H>,
        input: &[i8],
        avail: ActionMask,
    ) -> Result<u8, PolicyError> {
        let na = self.header.n_actions;
        let mut buf = [0i32; 32];
        let logits = buf.get_mut(..na).ok_or(PolicyError::Capacity {
            what: "action count",
            got: na,
            max: 32,
        })?;
        self.forward(state, input, logits)?;
        let mut best: Option<(usize, i32)> = None;
        for (a, &l) in logits.iter().enumerate() {
            if avail.contains(a as u8) && best.is_none_or(|(_, b)| l > b) {
                best = Some((a, l));
            }
        }
        let action = best.map_or(0, |(a, _)| a as u8);
        state.prev_action = Some(action);
        Ok(action)
    }
}

/// The multiplier and shift of a real factor `m > 0`: `(mult, shift)` with
/// `mult / 2^shift` within a relative 2^-15 of `m`, 2^14 <= mult < 2^15 unless the shift is
/// at its bounds.
fn fixed_point(m: f64) -> Result<(u16, u8), PolicyError> {
    if !(m.is_finite() && m > 0.0) {
        return Err(PolicyError::Quantize(
            "a row's scale is not a positive finite number",
        ));
    }
    let (mut v, mut shift) = (m, 0u8);
    while v < 16_384.0 && shift < MAX_SHIFT {
        v *= 2.0;
        shift += 1;
    }
    let mut mult = libm::round(v);
    if mult >= 32_768.0 && shift > 0 {
        mult = libm::round(v / 2.0);
        shift -= 1;
    }
    if mult >= 65_536.0 {
        return Err(PolicyError::Quantize(
            "a row's scale is too large for a 16-bit multiplier",
        ));
    }
    Ok((mult as u16, shift))
}

/// Writes one row: its weights for `c` in `0..cols` (`col(c).0`: real, already times their
/// inputs' scales; `col(c).1` the mean of their quantised inputs) at `weights[c * stride]`, its record into `row` (8 bytes). The row's scale
/// is `max(max |w| / 127, |bias| / 2^30)` (so the bias always fits), `out_factor` the real
/// factor from the row's real output to its output format (for instance 4096 for Q12).
fn quantize_row(
    cols: usize,
    col: impl Fn(usize) -> (f64, f64),
    bias: f64,
    out_factor: f64,
    weights: &mut [u8],
    stride: usize,
    row: &mut [u8],
) -> Result<(), PolicyError> {
    let w = |c: usize| col(c).0;
    let mut big = 0.0f64;
    for c in 0..cols {
        big = big.max(libm::fabs(w(c)));
    }
    let mut scale = (big / 127.0).max(libm::fabs(bias) / (1u64 << 30) as f64);
    if !scale.is_finite() {
        return Err(PolicyError::Quantize("a weight or bias is not finite"));
    }
    if scale == 0.0 {
        scale = 1.0;
    }
    // Bias correction: what the rounding of the weights takes from the sum at the inputs'
    // mean goes back into the bias.
    let mut correction = 0.0f64;
    for c in 0..cols {
        let q = libm::round(w(c) / scale).clamp(-127.0, 127.0);
        correction += (w(c) / scale - q) * col(c).1;
        weights[c * stride] = q as i8 as u8;
    }
    let b = libm::round(bias / scale + correction).clamp(-2_147_483_647.0, 2_147_483_647.0) as i32;
    let (mult, shift) = fixed_point(scale * out_factor)?;
    row[..4].copy_from_slice(&b.to_le_bytes());
    row[4..6].copy_from_slice(&mult.to_le_bytes());
    row[6] = shift;
    row[7] = 0;
    Ok(())
}

/// What calibration episodes say of a policy's activations, in real units (each slice one
/// value per column or unit).
#[derive(Debug, Clone, Copy)]
pub struct Calibration<'a> {
    /// The scale of each input column (length I): the largest magnitude the column took
    /// divided by 127, or a step that keeps whole numbers exact; the one-hot columns' are set
    /// to 1/127 whatever is given.
    pub input_scales: &'a [f32],
    /// The scale of the fc's output: its largest ReLU output divided by 32767.
    pub z_scale: f32,
    /// The mean of each input column (length I).
    pub input_mean: &'a [f32],
    /// The mean of each fc output after the ReLU (length H).
    pub z_mean: &'a [f32],
    /// The mean of each unit of the hidden state a step starts from (length H).
    pub h_mean: &'a [f32],
    /// The mean of each unit of the normalised hidden state (the LayerNorm before its
    /// affine part; length H).
    pub y_mean: &'a [f32],
}

/// The quantiser: writes the version-3 file of the f32 policy `file` into `out` (of exactly
/// [`file_len`] bytes), with the scales and means of `cal`. Every row's weights are rounded
/// to the nearest of 255 levels of its largest, and what the rounding takes from the row's
/// sum at its inputs' mean goes into its bias (bias correction). Rows and weights as the
/// module docs lay them out; the header, goal indices and stored goals are the f32 file's.
pub fn quantize(
    file: &PolicyFile<'_>,
    cal: &Calibration<'_>,
    out: &mut [u8],
) -> Result<(), PolicyError> {
    let h = *file.header();
    let (ni, nh, na) = (h.input, h.hidden, h.n_actions);
    let (input_scales, z_scale) = (cal.input_scales, cal.z_scale);
    check_len("input scales", ni, input_scales.len())?;
    check_len("input means", ni, cal.input_mean.len())?;
    check_len("fc output means", nh, cal.z_mean.len())?;
    check_len("hidden state means", nh, cal.h_mean.len())?;
    check_len("normalised state means", nh, cal.y_mean.len())?;
    check_len("quantised policy buffer", file_len(&h), out.len())?;
    if !(z_scale.is_finite() && z_scale > 0.0) {
        return Err(PolicyError::Quantize(
            "the fc output's scale is not positive",
        ));
    }
    let bytes = file.bytes;
    let wat = h.weights_at();
    let p = |k: usize| {
        let at = wat + 4 * k;
        f32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as f64
    };
    // Offsets of the f32 parameters (param_layout order).
    let fc_w = 0;
    let fc_b = fc_w + nh * ni;
    let w_ih = fc_b + nh;
    let w_hh = w_ih + 3 * nh * nh;
    let b_ih = w_hh + 3 * nh * nh;
    let b_hh = b_ih + 3 * nh;
    let ln_w = b_hh + 3 * nh;
    let ln_b = ln_w + nh;
    let hd_w = ln_b + nh;
    let hd_b = hd_w + na * nh;
    out[..wat].copy_from_slice(&bytes[..wat]);
    let version = match h.task {
        super::PolicyTask::Builtin(_) => QUANT_VERSION,
        super::PolicyTask::Scenario(_) => QUANT_SCENARIO_VERSION,
    };
    out[8..10].copy_from_slice(&version.to_le_bytes());
    let one_hot = h.obs_dim..h.obs_dim + h.n_actions + h.n_agents;
    let scale_of = |c: usize| -> f64 {
        if one_hot.contains(&c) {
            1.0 / 127.0
        } else {
            input_scales[c] as f64
        }
    };
    for c in 0..ni {
        let s = scale_of(c) as f32;
        if !(s.is_finite() && s >= 0.0) {
            return Err(PolicyError::Quantize(
                "an input scale is negative or not finite",
            ));
        }
        out[wat + 4 * c..wat + 4 * c + 4].copy_from_slice(&s.to_le_bytes());
    }
    let rows_at = rows_at(&h);
    let w_at = qweights_at(&h);
    let (rows, weights) = out[rows_at..].split_at_mut(w_at - rows_at);
    let mut row_k = 0usize;
    let mut next_row = || {
        row_k += 1;
        ROW_LEN * (row_k - 1)
    };
    let sz = z_scale as f64;
    let sh = 1.0 / 32_768.0;
    // fc, by column: weight (j, c) at c * H + j.
    for j in 0..nh {
        let at = next_row();
        quantize_row(
            ni,
            |c| {
                let s = scale_of(c);
                (p(fc_w + j * ni + c) * s, cal.input_mean[c] as f64 / s)
            },
            p(fc_b + j),
            1.0 / sz,
            &mut weights[j..],
            nh,
            &mut rows[at..at + ROW_LEN],
        )?;
    }
    let mut wk = nh * ni;
    // ih over z, then hh over h: PyTorch's rows (reset, update, candidate) and biases.
    for (w_at, b_at, scale, mean) in [(w_ih, b_ih, sz, cal.z_mean), (w_hh, b_hh, sh, cal.h_mean)] {
        for r in 0..3 * nh {
            let at = next_row();
            quantize_row(
                nh,
                |c| (p(w_at + r * nh + c) * scale, mean[c] as f64 / scale),
                p(b_at + r),
                4096.0,
                &mut weights[wk..],
                1,
                &mut rows[at..at + ROW_LEN],
            )?;
            wk += nh;
        }
    }
    // head with the LayerNorm's affine part folded in, over Q12 inputs.
    for a in 0..na {
        let mut bias = p(hd_b + a);
        for j in 0..nh {
            bias += p(hd_w + a * nh + j) * p(ln_b + j);
        }
        let at = next_row();
        quantize_row(
            nh,
            |j| {
                let w = p(hd_w + a * nh + j) * p(ln_w + j) / 4096.0;
                (w, cal.y_mean[j] as f64 * 4096.0)
            },
            bias,
            4096.0,
            &mut weights[wk..],
            1,
            &mut rows[at..at + ROW_LEN],
        )?;
        wk += nh;
    }
    let end = out.len() - 4;
    let crc = crc32(&out[..end]);
    out[end..].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_table_is_the_formula() {
        for (k, &v) in SIGMOID_Q15.iter().enumerate() {
            let x = (k as f64 - 128.0) / 16.0;
            assert_eq!(
                v as f64,
                (32768.0 / (1.0 + (-x).exp())).round(),
                "entry {k}"
            );
        }
    }
}
