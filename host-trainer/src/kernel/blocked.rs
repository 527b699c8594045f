//! Register-tiled matrix products for the kernel's AVX2 + FMA compilation.
//!
//! At H = 64 an update's time goes into products of a weight matrix with the batch's
//! activations at one step (`3H x H` by `H x b`) and into the weight gradients (`3H x b` by
//! `b x H`). Written as rows of `y += w * x` (as the portable passes do), each multiply-add
//! loads and stores its output row; [`gemm`] keeps a 6 x 16 tile of the output in twelve
//! registers instead, broadcasting one value of A and loading 16 of B per step of the
//! reduction: 12 FMAs for 8 loads, no store until the tile is done.
//!
//! Each output element's sum runs over the reduction index in increasing order, one FMA per
//! term, starting from its initial value: the same rounding as the portable loops'
//! `mul_add`s in that order, so that the passes built on it give the FMA compilation's bits.

#![deny(clippy::undocumented_unsafe_blocks)]

use std::arch::x86_64::*;

/// How a product's accumulators start.
#[derive(Debug, Clone, Copy)]
pub(super) enum Init<'a> {
    /// From zero: `C = A B`.
    Zero,
    /// From what C holds: `C += A B`.
    Load,
    /// From `bias[i]` in row `i`: `C = A B + bias`.
    Bias(&'a [f32]),
}

/// The left operand of a product: element (i, k) at `a[i * rs + k * cs]` (`cs = 1` for a
/// row-major matrix, `rs = 1` for the transpose of one).
#[derive(Debug, Clone, Copy)]
pub(super) struct Lhs<'a> {
    a: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Lhs<'a> {
    /// The matrix whose row `i` starts at `a[i * ld]`.
    pub(super) fn row_major(a: &'a [f32], ld: usize) -> Self {
        Lhs { a, rs: ld, cs: 1 }
    }

    /// The transpose of the matrix whose row `k` starts at `a[k * ld]`.
    pub(super) fn transposed(a: &'a [f32], ld: usize) -> Self {
        Lhs { a, rs: 1, cs: ld }
    }
}

/// Lanes `0..r` of a mask, for `r` in `0..=8`: `MASKS[8 - r..16 - r]`.
static MASKS: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];

const MR: usize = 6;
const MR512: usize = 8;

/// `C[i][j] = init + sum_k A(i, k) * B[k][j]` for `i < m`, `j < n`, `k < depth`: B's row
/// `k` starts at `b[k * ldb]`, C's row `i` at `c[i * ldc]`; C's other entries are not
/// touched (nor are B's read). In AVX-512 registers when the CPU has AVX-512F (the same
/// sums, so the same bits). *O*(m n depth), no allocation.
///
/// # Panics
///
/// If a slice is too short for the shapes given.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
pub(super) fn gemm(
    m: usize,
    n: usize,
    depth: usize,
    a: Lhs<'_>,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    init: Init<'_>,
) {
    let wide = std::is_x86_feature_detected!("avx512f");
    gemm_in(wide, m, n, depth, a, b, ldb, c, ldc, init)
}

/// [`gemm`] in AVX-512 registers if `wide`, in AVX2's otherwise.
///
/// # Panics
///
/// As [`gemm`], and if `wide` on a CPU without AVX-512F.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
fn gemm_in(
    wide: bool,
    m: usize,
    n: usize,
    depth: usize,
    a: Lhs<'_>,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    init: Init<'_>,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!((m - 1) * ldc + n <= c.len(), "gemm: C too short");
    if depth > 0 {
        let last_a = (m - 1) * a.rs + (depth - 1) * a.cs;
        assert!(last_a < a.a.len(), "gemm: A too short");
        assert!((depth - 1) * ldb + n <= b.len(), "gemm: B too short");
    }
    if let Init::Bias(bias) = init {
        assert!(bias.len() >= m, "gemm: bias too short");
    }
    let ops = Operands {
        depth,
        a: a.a.as_ptr(),
        rs: a.rs,
        cs: a.cs,
        b: b.as_ptr(),
        ldb,
        c: c.as_mut_ptr(),
        ldc,
        init,
    };
    if wide {
        assert!(
            std::is_x86_feature_detected!("avx512f"),
            "gemm: no AVX-512F"
        );
        // SAFETY: the CPU has AVX-512F (just checked); the operands are checked for `m x n`.
        unsafe { ops.gemm512(m, n) };
    } else {
        // SAFETY: the operands are checked for `m x n`.
        unsafe { ops.gemm256(m, n) };
    }
}

/// [`gemm`]'s operands, their bounds checked.
#[derive(Clone, Copy)]
struct Operands<'a> {
    depth: usize,
    a: *const f32,
    rs: usize,
    cs: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    init: Init<'a>,
}

impl Operands<'_> {
    /// [`gemm`] in AVX2 registers: tiles of 6 x 16.
    ///
    /// # Safety
    ///
    /// The operands were checked for `m x n` by [`gemm`].
    #[target_feature(enable = "avx2,fma")]
    unsafe fn gemm256(&self, m: usize, n: usize) {
        let full = n / 16 * 16;
        let mut j = 0;
        // SAFETY: (every call) the columns are below `n` (the last vector masked to them).
        unsafe {
            while j < full {
                self.rows::<2, false>(m, j, 8);
                j += 16;
            }
            match n - full {
                0 => {}
                8 => self.rows::<1, false>(m, full, 8),
                r if r < 8 => self.rows::<1, true>(m, full, r),
                r => self.rows::<2, true>(m, full, r - 8),
            }
        }
    }

    /// [`gemm`] in AVX-512 registers: tiles of 8 x 32, the same sums in the same order.
    ///
    /// # Safety
    ///
    /// The operands were checked for `m x n` by [`gemm`].
    #[target_feature(enable = "avx512f")]
    unsafe fn gemm512(&self, m: usize, n: usize) {
        let full = n / 32 * 32;
        let mut j = 0;
        // SAFETY: (every call) the columns are below `n` (the last vector masked to them).
        unsafe {
            while j < full {
                self.rows512::<2, false>(m, j, !0);
                j += 32;
            }
            match n - full {
                0 => {}
                16 => self.rows512::<1, false>(m, full, !0),
                r if r < 16 => self.rows512::<1, true>(m, full, (1 << r) - 1),
                r => self.rows512::<2, true>(m, full, (1 << (r - 16)) - 1),
            }
        }
    }

    /// [`Self::rows`] in AVX-512 registers, tiles of [`MR512`] rows.
    ///
    /// # Safety
    ///
    /// As [`Self::rows`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn rows512<const NV: usize, const MASKED: bool>(&self, m: usize, j: usize, last: u16) {
        let mut i = 0;
        // SAFETY: (every call below) rows `i..i + R` are below `m`, columns as the caller's.
        unsafe {
            while i + MR512 <= m {
                self.tile512::<MR512, NV, MASKED>(i, j, last);
                i += MR512;
            }
            match m - i {
                1 => self.tile512::<1, NV, MASKED>(i, j, last),
                2 => self.tile512::<2, NV, MASKED>(i, j, last),
                3 => self.tile512::<3, NV, MASKED>(i, j, last),
                4 => self.tile512::<4, NV, MASKED>(i, j, last),
                5 => self.tile512::<5, NV, MASKED>(i, j, last),
                6 => self.tile512::<6, NV, MASKED>(i, j, last),
                7 => self.tile512::<7, NV, MASKED>(i, j, last),
                _ => {}
            }
        }
    }

    /// [`Self::tile`] in AVX-512 registers: columns `j..j + 16 * NV`, the last vector masked
    /// by `last` if `MASKED`.
    ///
    /// # Safety
    ///
    /// As [`Self::tile`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile512<const R: usize, const NV: usize, const MASKED: bool>(
        &self,
        i: usize,
        j: usize,
        last: u16,
    ) {
        let mask = |v: usize| if MASKED && v + 1 == NV { last } else { !0 };
        // SAFETY: as in `tile`: every address is an entry of A, B or C within the checked
        // shapes (masked lanes are not accessed).
        unsafe {
            let c = self.c.add(i * self.ldc + j);
            let mut acc = [[_mm512_setzero_ps(); NV]; R];
            match self.init {
                Init::Zero => {}
                Init::Load => {
                    for (r, row) in acc.iter_mut().enumerate() {
                        for (v, acc) in row.iter_mut().enumerate() {
                            *acc = _mm512_maskz_loadu_ps(mask(v), c.add(r * self.ldc + 16 * v));
                        }
                    }
                }
                Init::Bias(bias) => {
                    for (r, row) in acc.iter_mut().enumerate() {
                        *row = [_mm512_set1_ps(*bias.get_unchecked(i + r)); NV];
                    }
                }
            }
            let a = self.a.add(i * self.rs);
            for k in 0..self.depth {
                let bp = self.b.add(k * self.ldb + j);
                let mut bv = [_mm512_setzero_ps(); NV];
                for (v, bv) in bv.iter_mut().enumerate() {
                    *bv = _mm512_maskz_loadu_ps(mask(v), bp.add(16 * v));
                }
                let ak = a.add(k * self.cs);
                for (r, row) in acc.iter_mut().enumerate() {
                    let av = _mm512_set1_ps(*ak.add(r * self.rs));
                    for (acc, &bv) in row.iter_mut().zip(&bv) {
                        *acc = _mm512_fmadd_ps(av, bv, *acc);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (v, &acc) in row.iter().enumerate() {
                    _mm512_mask_storeu_ps(c.add(r * self.ldc + 16 * v), mask(v), acc);
                }
            }
        }
    }

    /// Every row of columns `j..j + 8 * NV` (the last vector cut to `last` lanes if
    /// `MASKED`), in tiles of [`MR`] rows.
    ///
    /// # Safety
    ///
    /// The columns are within the `n` that [`gemm`] checked the operands against.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rows<const NV: usize, const MASKED: bool>(&self, m: usize, j: usize, last: usize) {
        let mask = _mm256_loadu_si256(MASKS[8 - last..].as_ptr().cast());
        let mut i = 0;
        // SAFETY: (every call below) rows `i..i + MR'` are below `m`, columns as the caller's.
        unsafe {
            while i + MR <= m {
                self.tile::<MR, NV, MASKED>(i, j, mask);
                i += MR;
            }
            match m - i {
                1 => self.tile::<1, NV, MASKED>(i, j, mask),
                2 => self.tile::<2, NV, MASKED>(i, j, mask),
                3 => self.tile::<3, NV, MASKED>(i, j, mask),
                4 => self.tile::<4, NV, MASKED>(i, j, mask),
                5 => self.tile::<5, NV, MASKED>(i, j, mask),
                _ => {}
            }
        }
    }

    /// The tile of rows `i..i + R`, columns `j..j + 8 * NV` (the last vector masked by `mask`
    /// if `MASKED`).
    ///
    /// # Safety
    ///
    /// The rows are below `m` and the columns (as masked) below `n` of [`gemm`]'s checks.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile<const R: usize, const NV: usize, const MASKED: bool>(
        &self,
        i: usize,
        j: usize,
        mask: __m256i,
    ) {
        let masked = |v: usize| MASKED && v + 1 == NV;
        // SAFETY: every pointer below addresses A(i', k) for a row i' of the tile and k below
        // `depth`, B[k][j'] or C[i'][j'] for a column j' of the tile (masked lanes are not
        // accessed): within the slices `gemm` checked.
        unsafe {
            let c = self.c.add(i * self.ldc + j);
            let mut acc = [[_mm256_setzero_ps(); NV]; R];
            match self.init {
                Init::Zero => {}
                Init::Load => {
                    for (r, row) in acc.iter_mut().enumerate() {
                        for (v, acc) in row.iter_mut().enumerate() {
                            let p = c.add(r * self.ldc + 8 * v);
                            *acc = if masked(v) {
                                _mm256_maskload_ps(p, mask)
                            } else {
                                _mm256_loadu_ps(p)
                            };
                        }
                    }
                }
                Init::Bias(bias) => {
                    for (r, row) in acc.iter_mut().enumerate() {
                        *row = [_mm256_set1_ps(*bias.get_unchecked(i + r)); NV];
                    }
                }
            }
            let a = self.a.add(i * self.rs);
            for k in 0..self.depth {
                let bp = self.b.add(k * self.ldb + j);
                let mut bv = [_mm256_setzero_ps(); NV];
                for (v, bv) in bv.iter_mut().enumerate() {
                    *bv = if masked(v) {
                        _mm256_maskload_ps(bp.add(8 * v), mask)
                    } else {
                        _mm256_loadu_ps(bp.add(8 * v))
                    };
                }
                let ak = a.add(k * self.cs);
                for (r, row) in acc.iter_mut().enumerate() {
                    let av = _mm256_set1_ps(*ak.add(r * self.rs));
                    for (acc, &bv) in row.iter_mut().zip(&bv) {
                        *acc = _mm256_fmadd_ps(av, bv, *acc);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (v, &acc) in row.iter().enumerate() {
                    let p = c.add(r * self.ldc + 8 * v);
                    if masked(v) {
                        _mm256_maskstore_ps(p, mask, acc);
                    } else {
                        _mm256_storeu_ps(p, acc);
                    }
                }
            }
        }
    }
}

/// `dst[j * ldd + i] = src[i * lds + j]` for `i < rows`, `j < cols`: the transpose of a
/// `rows x cols` block. *O*(rows cols), no allocation.
///
/// # Panics
///
/// If a slice is too short for the shapes given.
#[target_feature(enable = "avx2,fma")]
pub(super) fn transpose(
    rows: usize,
    cols: usize,
    src: &[f32],
    lds: usize,
    dst: &mut [f32],
    ldd: usize,
) {
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(
        (rows - 1) * lds + cols <= src.len(),
        "transpose: source too short"
    );
    assert!(
        (cols - 1) * ldd + rows <= dst.len(),
        "transpose: destination too short"
    );
    let (rows8, cols8) = (rows / 8 * 8, cols / 8 * 8);
    for i in (0..rows8).step_by(8) {
        for j in (0..cols8).step_by(8) {
            // SAFETY: rows `i..i + 8` and columns `j..j + 8` of the source, and the transposed
            // block of the destination, are within the bounds just checked.
            unsafe {
                let (s, d) = (
                    src.as_ptr().add(i * lds + j),
                    dst.as_mut_ptr().add(j * ldd + i),
                );
                transpose8(s, lds, d, ldd);
            }
        }
    }
    for i in 0..rows {
        let from = if i < rows8 { cols8 } else { 0 };
        for j in from..cols {
            dst[j * ldd + i] = src[i * lds + j];
        }
    }
}

/// The 8 x 8 block at `s` (rows `lds` apart) into the one at `d` (rows `ldd` apart),
/// transposed.
///
/// # Safety
///
/// Both blocks are within their allocations.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn transpose8(s: *const f32, lds: usize, d: *mut f32, ldd: usize) {
    // SAFETY: the eight rows of eight values at `s` and at `d` are in bounds (the caller's).
    unsafe {
        let r: [__m256; 8] = core::array::from_fn(|k| _mm256_loadu_ps(s.add(k * lds)));
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        let out = [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ];
        for (k, &v) in out.iter().enumerate() {
            _mm256_storeu_ps(d.add(k * ldd), v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use isa_core::rng::Rng;

    /// What [`gemm`] must give, bit for bit: each sum in increasing `k`, one `mul_add` a term.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        m: usize,
        n: usize,
        depth: usize,
        a: Lhs<'_>,
        b: &[f32],
        ldb: usize,
        c: &mut [f32],
        ldc: usize,
        init: Init<'_>,
    ) {
        for i in 0..m {
            for j in 0..n {
                let mut acc = match init {
                    Init::Zero => 0.0,
                    Init::Load => c[i * ldc + j],
                    Init::Bias(bias) => bias[i],
                };
                for k in 0..depth {
                    acc = a.a[i * a.rs + k * a.cs].mul_add(b[k * ldb + j], acc);
                }
                c[i * ldc + j] = acc;
            }
        }
    }

    #[test]
    fn both_widths_give_the_sequential_sums_bit_for_bit() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        let mut widths = vec![false];
        if std::is_x86_feature_detected!("avx512f") {
            widths.push(true);
        }
        let mut rng = Rng::new(1);
        let mut val =
            |len: usize| -> Vec<f32> { (0..len).map(|_| rng.next_f32() * 2.0 - 1.0).collect() };
        // Every row remainder of both tile heights, every column remainder of both tile
        // widths, several whole tiles, a zero depth, both layouts of A.
        for (m, n, depth) in [
            (1, 1, 1),
            (5, 7, 3),
            (7, 9, 0),
            (13, 31, 5),
            (24, 33, 17),
            (36, 64, 12),
            (49, 47, 64),
            (192, 70, 64),
            (64, 192, 9),
        ] {
            for transposed in [false, true] {
                for init in 0..3 {
                    let (ldb, ldc) = (n + 3, n + 5);
                    let a_vals = val(m * depth.max(1));
                    let a = if transposed {
                        Lhs::transposed(&a_vals, m)
                    } else {
                        Lhs::row_major(&a_vals, depth.max(1))
                    };
                    let b = val(depth.max(1) * ldb);
                    let bias = val(m);
                    let init = match init {
                        0 => Init::Zero,
                        1 => Init::Load,
                        _ => Init::Bias(&bias),
                    };
                    let c0 = val(m * ldc);
                    let mut want = c0.clone();
                    reference(m, n, depth, a, &b, ldb, &mut want, ldc, init);
                    for &wide in &widths {
                        let mut got = c0.clone();
                        // SAFETY: the CPU has AVX2 and FMA (checked above).
                        unsafe { gemm_in(wide, m, n, depth, a, &b, ldb, &mut got, ldc, init) };
                        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                            assert_eq!(
                                g.to_bits(),
                                w.to_bits(),
                                "{m} x {n} x {depth}, transposed {transposed}, {init:?}, \
                                 wide {wide}: entry {k} is {g}, not {w}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn transpose_moves_every_entry() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        for (rows, cols) in [(5, 7), (8, 8), (12, 37), (64, 192), (17, 9)] {
            let (lds, ldd) = (cols + 2, rows + 1);
            let src: Vec<f32> = (0..rows * lds).map(|v| v as f32).collect();
            let mut dst = vec![-1.0f32; cols * ldd];
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            unsafe { transpose(rows, cols, &src, lds, &mut dst, ldd) };
            for j in 0..cols {
                for i in 0..rows {
                    assert_eq!(dst[j * ldd + i], src[i * lds + j], "{rows} x {cols}");
                }
                assert_eq!(dst[j * ldd + rows], -1.0, "padding left alone");
            }
        }
    }
}
