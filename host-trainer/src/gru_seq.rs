//! The GRU recurrence over whole sequences as one candle op with its own backward pass.
//!
//! Unrolled with candle's primitives, a GRU costs about a dozen tensor operations per time step
//! forward and twice that backward; on ISA's tiny networks (H = 12, 60 steps) the per-operation
//! overhead, not the arithmetic, is the cost. [`gru_sequence`] does the recurrence in plain loops:
//! one op forward, one op backward (back-propagation through time), from a zero initial state.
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
        None => candle_core::bail!("gru_sequence: {what} must be contiguous"),
    }
}

/// Activations of the forward pass kept for the backward pass.
struct Trace {
    /// Hidden states h_1..h_T, `(b, t, h)`.
    hs: Vec<f32>,
    /// Gates r, z, n and the recurrent n-projection hp_n, each `(b, t, h)`.
    r: Vec<f32>,
    z: Vec<f32>,
    n: Vec<f32>,
    hp_n: Vec<f32>,
}

fn forward(xp: &[f32], w: &[f32], bias: &[f32], b: usize, t: usize, h: usize) -> Trace {
    let cells = b * t * h;
    let mut tr = Trace {
        hs: vec![0.0; cells],
        r: vec![0.0; cells],
        z: vec![0.0; cells],
        n: vec![0.0; cells],
        hp_n: vec![0.0; cells],
    };
    let mut hp = vec![0.0f32; 3 * h];
    let mut prev = vec![0.0f32; h];
    for bi in 0..b {
        prev.fill(0.0);
        for ti in 0..t {
            for (g, out) in hp.iter_mut().enumerate() {
                let row = &w[g * h..(g + 1) * h];
                *out = bias[g] + row.iter().zip(&prev).map(|(a, c)| a * c).sum::<f32>();
            }
            let x = &xp[(bi * t + ti) * 3 * h..][..3 * h];
            let base = (bi * t + ti) * h;
            for k in 0..h {
                let r = sigmoid(x[k] + hp[k]);
                let z = sigmoid(x[h + k] + hp[h + k]);
                let n = tanh(x[2 * h + k] + r * hp[2 * h + k]);
                let next = (1.0 - z) * n + z * prev[k];
                tr.r[base + k] = r;
                tr.z[base + k] = z;
                tr.n[base + k] = n;
                tr.hp_n[base + k] = hp[2 * h + k];
                tr.hs[base + k] = next;
            }
            prev.copy_from_slice(&tr.hs[base..base + h]);
        }
    }
    tr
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
        let hs = tr.hs.clone();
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
        // The activations of this application's forward pass, or (if they were taken by an
        // earlier backward pass through the same node) recomputed.
        let stashed = self.trace.lock().ok().and_then(|mut slot| slot.take());
        let tr = match stashed {
            Some(tr) => tr,
            None => {
                let xp_v = xp.flatten_all()?.to_vec1::<f32>()?;
                let bias = b_hh.flatten_all()?.to_vec1::<f32>()?;
                forward(&xp_v, &w, &bias, b, t, h)
            }
        };
        let mut dxp = vec![0.0f32; b * t * 3 * h];
        let mut dw = vec![0.0f32; 3 * h * h];
        let mut db = vec![0.0f32; 3 * h];
        let mut dh_next = vec![0.0f32; h];
        let mut dhp = vec![0.0f32; 3 * h];
        let zeros = vec![0.0f32; h];
        for bi in 0..b {
            dh_next.fill(0.0);
            for ti in (0..t).rev() {
                let base = (bi * t + ti) * h;
                let prev = if ti == 0 {
                    &zeros[..]
                } else {
                    &tr.hs[base - h..base]
                };
                let dx = &mut dxp[(bi * t + ti) * 3 * h..][..3 * h];
                for k in 0..h {
                    let dh = g[base + k] + dh_next[k];
                    let (r, z, n, hpn) = (
                        tr.r[base + k],
                        tr.z[base + k],
                        tr.n[base + k],
                        tr.hp_n[base + k],
                    );
                    let dn_pre = dh * (1.0 - z) * (1.0 - n * n);
                    let dz_pre = dh * (prev[k] - n) * z * (1.0 - z);
                    let dr_pre = dn_pre * hpn * r * (1.0 - r);
                    dx[k] = dr_pre;
                    dx[h + k] = dz_pre;
                    dx[2 * h + k] = dn_pre;
                    dhp[k] = dr_pre;
                    dhp[h + k] = dz_pre;
                    dhp[2 * h + k] = dn_pre * r;
                    dh_next[k] = dh * z;
                }
                for gi in 0..3 * h {
                    let d = dhp[gi];
                    db[gi] += d;
                    let row = &mut dw[gi * h..(gi + 1) * h];
                    for (wk, &p) in row.iter_mut().zip(prev) {
                        *wk += d * p;
                    }
                    let wrow = &w[gi * h..(gi + 1) * h];
                    for (dn, &wk) in dh_next.iter_mut().zip(wrow) {
                        *dn += wk * d;
                    }
                }
            }
        }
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
    xp.contiguous()?
        .apply_op3(&w_hh.contiguous()?, &b_hh.contiguous()?, GruSequence::default())
}
