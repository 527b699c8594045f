//! Fused ops with their own backward passes: the GRU recurrence over whole sequences
//! ([`gru_sequence`]) and LayerNorm ([`layer_norm_fused`]).
//!
//! Unrolled with candle's primitives, a GRU costs about a dozen tensor operations per time step
//! forward and twice that backward, each allocating its result. [`gru_sequence`] does the
//! recurrence in plain loops, time-major with the batch innermost so that they vectorise: one
//! op forward, one op backward (back-propagation through time), from a zero initial state. At
//! navigation's shapes the network's forward and backward pass takes about half the time of
//! candle's autograd through primitive steps (`cargo bench -p host-trainer --bench ppo`).
//!
//! Inputs: `xp` `(batch, T, 3H)`, the input projections `W_ih x_t + b_ih` for every step (one
//! matmul outside the loop); `w_hh` `(3H, H)` and `b_hh` `(3H,)`, in PyTorch's gate order
//! (r, z, n). Output: the hidden states `(batch, T, H)`:
//!
//! ```text
//! hp = W_hh h + b_hh
//! r = sigmoid(xp_r + hp_r), z = sigmoid(xp_z + hp_z), n = tanh(xp_n + r * hp_n)
//! h' = (1 - z) * n + z * h
//! ```

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};

/// The op; see the module docs. Each application keeps its forward activations for its
/// backward pass.
#[derive(Default)]
struct GruSequence {
    trace: Mutex<Option<Trace>>,
}

/// The activations a forward pass stashed in `slot`, or (if an earlier backward pass through
/// the same node took them) `recompute()`d.
fn stashed_or<T>(
    slot: &Mutex<Option<T>>,
    recompute: impl FnOnce() -> candle_core::Result<T>,
) -> candle_core::Result<T> {
    match slot.lock().ok().and_then(|mut s| s.take()) {
        Some(trace) => Ok(trace),
        None => recompute(),
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// tanh through one `exp` (libm's `tanhf` is several times slower); exact to a few ulp, and
/// saturates correctly at both ends.
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let all = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&all[start..end]),
        None => candle_core::bail!("fused op: {what} must be contiguous"),
    }
}

/// Activations of the forward pass kept for the backward pass, all time-major with the batch
/// innermost (`[t][k][b]`), so that every inner loop runs over the batch and vectorises.
struct Trace {
    b: usize,
    t: usize,
    h: usize,
    /// Hidden states h_1..h_T.
    hs: Vec<f32>,
    /// Gates r, z, n and the recurrent n-projection hp_n.
    r: Vec<f32>,
    z: Vec<f32>,
    n: Vec<f32>,
    hp_n: Vec<f32>,
}

impl Trace {
    /// The hidden states in the op's output layout `(b, t, h)`.
    fn output(&self) -> Vec<f32> {
        let (b, t, h) = (self.b, self.t, self.h);
        let mut out = vec![0.0f32; b * t * h];
        for ti in 0..t {
            for k in 0..h {
                let src = &self.hs[(ti * h + k) * b..][..b];
                for (bi, &v) in src.iter().enumerate() {
                    out[(bi * t + ti) * h + k] = v;
                }
            }
        }
        out
    }
}

fn forward(xp: &[f32], w: &[f32], bias: &[f32], b: usize, t: usize, h: usize) -> Trace {
    let cells = b * t * h;
    let mut tr = Trace {
        b,
        t,
        h,
        hs: vec![0.0; cells],
        r: vec![0.0; cells],
        z: vec![0.0; cells],
        n: vec![0.0; cells],
        hp_n: vec![0.0; cells],
    };
    // x_t and hp, `[g][b]` for g in 0..3H.
    let mut x = vec![0.0f32; 3 * h * b];
    let mut hp = vec![0.0f32; 3 * h * b];
    let mut prev = vec![0.0f32; h * b];
    for ti in 0..t {
        for bi in 0..b {
            let src = &xp[(bi * t + ti) * 3 * h..][..3 * h];
            for (g, &v) in src.iter().enumerate() {
                x[g * b + bi] = v;
            }
        }
        for g in 0..3 * h {
            let row = &mut hp[g * b..(g + 1) * b];
            row.fill(bias[g]);
            for k in 0..h {
                let wk = w[g * h + k];
                for (o, &p) in row.iter_mut().zip(&prev[k * b..(k + 1) * b]) {
                    *o += wk * p;
                }
            }
        }
        let base = ti * h * b;
        for k in 0..h {
            for bi in 0..b {
                let (kr, kz, kn) = (k * b + bi, (h + k) * b + bi, (2 * h + k) * b + bi);
                let r = sigmoid(x[kr] + hp[kr]);
                let z = sigmoid(x[kz] + hp[kz]);
                let n = tanh(x[kn] + r * hp[kn]);
                let c = base + k * b + bi;
                tr.r[c] = r;
                tr.z[c] = z;
                tr.n[c] = n;
                tr.hp_n[c] = hp[kn];
                tr.hs[c] = (1.0 - z) * n + z * prev[k * b + bi];
            }
        }
        prev.copy_from_slice(&tr.hs[base..base + h * b]);
    }
    tr
}

/// Sum with 8 independent accumulators, so that the compiler can vectorise it (a plain
/// `f32` sum is a sequential dependency chain).
fn lanes_sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for (s, &v) in acc.iter_mut().zip(c) {
            *s += v;
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Dot product with 8 independent accumulators (see [`lanes_sum`]).
fn lanes_dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let rest: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for ((s, &p), &q) in acc.iter_mut().zip(x).zip(y) {
            *s += p * q;
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Back-propagation through time: from the gradient of the output `(b, t, h)` to those of
/// `xp` `(b, t, 3h)`, `w_hh` and `b_hh`.
fn backward(tr: &Trace, w: &[f32], grad: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (b, t, h) = (tr.b, tr.t, tr.h);
    let mut dxp = vec![0.0f32; b * t * 3 * h];
    let mut dw = vec![0.0f32; 3 * h * h];
    let mut db = vec![0.0f32; 3 * h];
    let mut dh_next = vec![0.0f32; h * b];
    let mut dh = vec![0.0f32; h * b];
    let mut dhp = vec![0.0f32; 3 * h * b];
    let zeros = vec![0.0f32; h * b];
    for ti in (0..t).rev() {
        let base = ti * h * b;
        let prev = if ti == 0 {
            &zeros[..]
        } else {
            &tr.hs[base - h * b..base]
        };
        for k in 0..h {
            for bi in 0..b {
                let c = base + k * b + bi;
                let d = grad[(bi * t + ti) * h + k] + dh_next[k * b + bi];
                let (r, z, n, hpn) = (tr.r[c], tr.z[c], tr.n[c], tr.hp_n[c]);
                let dn_pre = d * (1.0 - z) * (1.0 - n * n);
                let dz_pre = d * (prev[k * b + bi] - n) * z * (1.0 - z);
                let dr_pre = dn_pre * hpn * r * (1.0 - r);
                dhp[k * b + bi] = dr_pre;
                dhp[(h + k) * b + bi] = dz_pre;
                dhp[(2 * h + k) * b + bi] = dn_pre * r;
                let dx = &mut dxp[(bi * t + ti) * 3 * h..][..3 * h];
                dx[k] = dr_pre;
                dx[h + k] = dz_pre;
                dx[2 * h + k] = dn_pre;
                dh[k * b + bi] = d * z;
            }
        }
        for g in 0..3 * h {
            let dg = &dhp[g * b..(g + 1) * b];
            db[g] += lanes_sum(dg);
            for k in 0..h {
                let pk = &prev[k * b..(k + 1) * b];
                dw[g * h + k] += lanes_dot(dg, pk);
                let wk = w[g * h + k];
                for (o, &v) in dh[k * b..(k + 1) * b].iter_mut().zip(dg) {
                    *o += wk * v;
                }
            }
        }
        std::mem::swap(&mut dh_next, &mut dh);
    }
    (dxp, dw, db)
}

impl CustomOp3 for GruSequence {
    fn name(&self) -> &'static str {
        "gru-sequence"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, t, h3) = l1.shape().dims3()?;
        let (rows, h) = l2.shape().dims2()?;
        if h3 != 3 * h || rows != 3 * h || l3.shape().elem_count() != 3 * h {
            candle_core::bail!(
                "gru_sequence: xp {:?}, w_hh {:?}, b_hh {:?} do not fit one hidden size",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let tr = forward(
            contiguous(s1, l1, "xp")?,
            contiguous(s2, l2, "w_hh")?,
            contiguous(s3, l3, "b_hh")?,
            b,
            t,
            h,
        );
        let hs = tr.output();
        if let Ok(mut slot) = self.trace.lock() {
            *slot = Some(tr);
        }
        Ok((CpuStorage::F32(hs), Shape::from((b, t, h))))
    }

    fn bwd(
        &self,
        xp: &Tensor,
        w_hh: &Tensor,
        b_hh: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, t, h3) = xp.dims3()?;
        let h = h3 / 3;
        let w = w_hh.flatten_all()?.to_vec1::<f32>()?;
        let g = grad.flatten_all()?.to_vec1::<f32>()?;
        let tr = stashed_or(&self.trace, || {
            let xp_v = xp.flatten_all()?.to_vec1::<f32>()?;
            let bias = b_hh.flatten_all()?.to_vec1::<f32>()?;
            Ok(forward(&xp_v, &w, &bias, b, t, h))
        })?;
        let (dxp, dw, db) = backward(&tr, &w, &g);
        let dev = xp.device();
        Ok((
            Some(Tensor::from_vec(dxp, (b, t, 3 * h), dev)?),
            Some(Tensor::from_vec(dw, (3 * h, h), dev)?),
            Some(Tensor::from_vec(db, 3 * h, dev)?),
        ))
    }
}

/// The hidden states `(batch, T, H)` of a GRU run from a zero state over input projections
/// `xp` `(batch, T, 3H)`, with recurrent weights `w_hh` `(3H, H)` and bias `b_hh` `(3H,)`.
/// Differentiable in all three inputs.
pub fn gru_sequence(xp: &Tensor, w_hh: &Tensor, b_hh: &Tensor) -> candle_core::Result<Tensor> {
    xp.contiguous()?.apply_op3(
        &w_hh.contiguous()?,
        &b_hh.contiguous()?,
        GruSequence::default(),
    )
}

// ---------------------------------------------------------------------------------------------
// LayerNorm as one op
// ---------------------------------------------------------------------------------------------

/// Activations of a LayerNorm forward pass: the normalised rows and each row's 1 / sigma.
struct NormTrace {
    xhat: Vec<f32>,
    inv_std: Vec<f32>,
}

/// LayerNorm over the last dimension as one op with its own backward pass (candle-nn's fused
/// kernel has none, and the primitive version costs about 10 tensor passes forward and 20
/// backward).
#[derive(Default)]
struct LayerNormOp {
    trace: Mutex<Option<NormTrace>>,
}

const LN_EPS: f32 = 1e-5;

fn ln_forward(x: &[f32], w: &[f32], bias: &[f32], h: usize) -> (Vec<f32>, NormTrace) {
    let rows = x.len() / h;
    let mut y = vec![0.0f32; x.len()];
    let mut xhat = vec![0.0f32; x.len()];
    let mut inv_std = vec![0.0f32; rows];
    for r in 0..rows {
        let row = &x[r * h..(r + 1) * h];
        let mean = row.iter().sum::<f32>() / h as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / h as f32;
        let inv = 1.0 / (var + LN_EPS).sqrt();
        inv_std[r] = inv;
        for k in 0..h {
            let xh = (row[k] - mean) * inv;
            xhat[r * h + k] = xh;
            y[r * h + k] = xh * w[k] + bias[k];
        }
    }
    (y, NormTrace { xhat, inv_std })
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let h = l1.shape().dims().last().copied().unwrap_or(0);
        if h == 0 || l2.shape().elem_count() != h || l3.shape().elem_count() != h {
            candle_core::bail!(
                "layer_norm: x {:?}, weight {:?}, bias {:?} do not fit",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let (y, tr) = ln_forward(
            contiguous(s1, l1, "x")?,
            contiguous(s2, l2, "weight")?,
            contiguous(s3, l3, "bias")?,
            h,
        );
        if let Ok(mut slot) = self.trace.lock() {
            *slot = Some(tr);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let h = w.elem_count();
        let wv = w.flatten_all()?.to_vec1::<f32>()?;
        let g = grad.flatten_all()?.to_vec1::<f32>()?;
        let tr = stashed_or(&self.trace, || {
            let xv = x.flatten_all()?.to_vec1::<f32>()?;
            let bv = b.flatten_all()?.to_vec1::<f32>()?;
            Ok(ln_forward(&xv, &wv, &bv, h).1)
        })?;
        let rows = g.len() / h;
        let mut dx = vec![0.0f32; g.len()];
        let mut dw = vec![0.0f32; h];
        let mut db = vec![0.0f32; h];
        let mut dxhat = vec![0.0f32; h];
        for r in 0..rows {
            let gr = &g[r * h..(r + 1) * h];
            let xr = &tr.xhat[r * h..(r + 1) * h];
            let (mut m1, mut m2) = (0.0f32, 0.0f32);
            for k in 0..h {
                dw[k] += gr[k] * xr[k];
                db[k] += gr[k];
                dxhat[k] = gr[k] * wv[k];
                m1 += dxhat[k];
                m2 += dxhat[k] * xr[k];
            }
            m1 /= h as f32;
            m2 /= h as f32;
            let inv = tr.inv_std[r];
            for k in 0..h {
                dx[r * h + k] = inv * (dxhat[k] - m1 - xr[k] * m2);
            }
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dw, w.shape(), dev)?),
            Some(Tensor::from_vec(db, b.shape(), dev)?),
        ))
    }
}

/// LayerNorm over the last dimension, `(x - mean) / sqrt(var + 1e-5) * weight + bias`, as one
/// differentiable op.
pub fn layer_norm_fused(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, LayerNormOp::default())
}
