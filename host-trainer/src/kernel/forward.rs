//! The forward pass's stages (see [`super`]): each step's first layer and gate
//! projections, GRU cell, LayerNorm and head, each with its portable and its blocked body.

#![allow(clippy::needless_range_loop)]

use super::{axpy, blocked_available, grown, sigmoid_v, tanh_v, Batch, Dims, Step, Tape};
#[cfg(target_arch = "x86_64")]
use super::{blocked, gemm, ln_affine};

#[inline(always)]
pub(super) fn forward_impl<const FMA: bool, const BLOCKED: bool>(
    d: Dims,
    p: &[f32],
    batch: &Batch,
    tape: &mut Tape,
) {
    const { assert!(!BLOCKED || (FMA && blocked_available())) };
    let (nh, no) = (d.hidden, d.output);
    let (b, t) = (batch.b, batch.t);
    // Every buffer below is written at each (step, live sequence) before it is read, so none
    // needs clearing, except h_0 = 0.
    grown(&mut tape.z, t * nh * b);
    grown(&mut tape.h, (t + 1) * nh * b);
    tape.h[..nh * b].fill(0.0);
    for v in [&mut tape.r, &mut tape.u, &mut tape.n, &mut tape.hpn] {
        grown(v, t * nh * b);
    }
    grown(&mut tape.xhat, t * nh * b);
    grown(&mut tape.rstd, t * b);
    grown(&mut tape.out, t * no * b);
    grown(&mut tape.xp, 3 * nh * b);
    grown(&mut tape.hp, 3 * nh * b);
    grown(&mut tape.row, 2 * b);
    if BLOCKED {
        grown(&mut tape.y, nh * b);
    }
    let at = Step {
        d,
        o: d.offsets(),
        p,
        b,
    };
    for s in 0..t {
        let bt = batch.active[s];
        input_forward::<FMA, BLOCKED>(&at, batch, s, bt, tape);
        gru_forward(&at, s, bt, tape);
        layer_norm_forward::<FMA>(&at, s, bt, tape);
        head_forward::<FMA, BLOCKED>(&at, s, bt, tape);
    }
}

/// Step `s` of the forward pass, stage 1: `z = relu(W_fc x + b_fc)` into `tape.z`, and the
/// gates' input and recurrent projections (`W_ih z + b_ih` into `tape.xp`, `W_hh h_{t-1} +
/// b_hh` into `tape.hp`).
#[inline(always)]
fn input_forward<const FMA: bool, const BLOCKED: bool>(
    at: &Step<'_>,
    batch: &Batch,
    s: usize,
    bt: usize,
    tape: &mut Tape,
) {
    let (ni, nh, b, p, o) = (at.d.input, at.d.hidden, at.b, at.p, &at.o);
    let hb = nh * b;
    let x = &batch.x[s * ni * b..(s + 1) * ni * b];
    let z = &mut tape.z[s * hb..(s + 1) * hb];
    let h_prev = &tape.h[s * hb..(s + 1) * hb];
    #[cfg(target_arch = "x86_64")]
    if BLOCKED {
        use blocked::{Init, Lhs};
        let w =
            |at: usize, rows: usize, cols: usize| Lhs::row_major(&p[at..at + rows * cols], cols);
        // SAFETY: (the three products) `BLOCKED` passes run on AVX2 and FMA only.
        unsafe {
            let fc_b = Init::Bias(&p[o.fc_b..o.fc_b + nh]);
            gemm(nh, bt, ni, w(o.fc_w, nh, ni), x, b, z, b, fc_b);
            for j in 0..nh {
                for v in &mut z[j * b..j * b + bt] {
                    *v = v.max(0.0);
                }
            }
            let (g3, b_ih) = (3 * nh, Init::Bias(&p[o.b_ih..o.b_ih + 3 * nh]));
            gemm(g3, bt, nh, w(o.w_ih, g3, nh), z, b, &mut tape.xp, b, b_ih);
            let b_hh = Init::Bias(&p[o.b_hh..o.b_hh + 3 * nh]);
            gemm(
                g3,
                bt,
                nh,
                w(o.w_hh, g3, nh),
                h_prev,
                b,
                &mut tape.hp,
                b,
                b_hh,
            );
        }
        return;
    }
    for j in 0..nh {
        let zj = &mut z[j * b..j * b + bt];
        zj.fill(p[o.fc_b + j]);
        for i in 0..ni {
            axpy::<FMA>(zj, p[o.fc_w + j * ni + i], &x[i * b..i * b + bt]);
        }
        for v in zj.iter_mut() {
            *v = v.max(0.0);
        }
    }
    for g in 0..3 * nh {
        let xg = &mut tape.xp[g * b..g * b + bt];
        xg.fill(p[o.b_ih + g]);
        for k in 0..nh {
            axpy::<FMA>(xg, p[o.w_ih + g * nh + k], &z[k * b..k * b + bt]);
        }
        let hg = &mut tape.hp[g * b..g * b + bt];
        hg.fill(p[o.b_hh + g]);
        for k in 0..nh {
            axpy::<FMA>(hg, p[o.w_hh + g * nh + k], &h_prev[k * b..k * b + bt]);
        }
    }
}

/// Stage 2: the GRU cell, h_t into `tape.h` (and its gates into `tape.r`, `tape.u`, `tape.n`,
/// `tape.hpn` for the backward pass). Every slice below has length `bt`, so that the loops
/// carry no bounds checks and vectorise.
#[inline(always)]
fn gru_forward(at: &Step<'_>, s: usize, bt: usize, tape: &mut Tape) {
    let (nh, b) = (at.d.hidden, at.b);
    let hb = nh * b;
    let (h_prev, h_rest) = tape.h[s * hb..].split_at_mut(hb);
    let h_new = &mut h_rest[..hb];
    for k in 0..nh {
        let at = s * hb + k * b;
        let xr = &tape.xp[k * b..][..bt];
        let xu = &tape.xp[(nh + k) * b..][..bt];
        let xn = &tape.xp[(2 * nh + k) * b..][..bt];
        let hr = &tape.hp[k * b..][..bt];
        let hu = &tape.hp[(nh + k) * b..][..bt];
        let hn = &tape.hp[(2 * nh + k) * b..][..bt];
        let hp = &h_prev[k * b..][..bt];
        let hw = &mut h_new[k * b..][..bt];
        let rs = &mut tape.r[at..][..bt];
        let us = &mut tape.u[at..][..bt];
        let ns = &mut tape.n[at..][..bt];
        let hpns = &mut tape.hpn[at..][..bt];
        for q in 0..bt {
            let r = sigmoid_v(xr[q] + hr[q]);
            let u = sigmoid_v(xu[q] + hu[q]);
            let n = tanh_v(xn[q] + r * hn[q]);
            hw[q] = n + u * (hp[q] - n);
            rs[q] = r;
            us[q] = u;
            ns[q] = n;
            hpns[q] = hn[q];
        }
    }
}

/// Stage 3: LayerNorm's normalisation over the H units, per sequence: `xhat` and `rstd`.
#[inline(always)]
fn layer_norm_forward<const FMA: bool>(at: &Step<'_>, s: usize, bt: usize, tape: &mut Tape) {
    let (nh, b) = (at.d.hidden, at.b);
    let hb = nh * b;
    let h_new = &tape.h[(s + 1) * hb..(s + 2) * hb];
    let (mean, var) = tape.row.split_at_mut(b);
    let (mean, var) = (&mut mean[..bt], &mut var[..bt]);
    mean.fill(0.0);
    for k in 0..nh {
        axpy::<FMA>(mean, 1.0 / nh as f32, &h_new[k * b..][..bt]);
    }
    var.fill(0.0);
    for k in 0..nh {
        let hk = &h_new[k * b..][..bt];
        for q in 0..bt {
            let c = hk[q] - mean[q];
            var[q] += c * c;
        }
    }
    let rstd = &mut tape.rstd[s * b..][..bt];
    for q in 0..bt {
        rstd[q] = 1.0 / (var[q] / nh as f32 + 1e-5).sqrt();
    }
    let xhat = &mut tape.xhat[s * hb..(s + 1) * hb];
    for k in 0..nh {
        let (hk, xk) = (&h_new[k * b..][..bt], &mut xhat[k * b..][..bt]);
        for q in 0..bt {
            xk[q] = (hk[q] - mean[q]) * rstd[q];
        }
    }
}

/// Stage 4: LayerNorm's affine part and the head, `out = W_head (xhat * w_ln + b_ln) +
/// b_head` into `tape.out`.
#[inline(always)]
fn head_forward<const FMA: bool, const BLOCKED: bool>(
    at: &Step<'_>,
    s: usize,
    bt: usize,
    tape: &mut Tape,
) {
    let (nh, no, b, p, o) = (at.d.hidden, at.d.output, at.b, at.p, &at.o);
    let hb = nh * b;
    let xhat = &tape.xhat[s * hb..(s + 1) * hb];
    let out = &mut tape.out[s * no * b..(s + 1) * no * b];
    #[cfg(target_arch = "x86_64")]
    if BLOCKED {
        let y = &mut tape.y;
        ln_affine(y, xhat, p, o, nh, b, bt);
        let head_w = blocked::Lhs::row_major(&p[o.head_w..o.head_w + no * nh], nh);
        let head_b = blocked::Init::Bias(&p[o.head_b..o.head_b + no]);
        // SAFETY: `BLOCKED` passes run on AVX2 and FMA only.
        unsafe { gemm(no, bt, nh, head_w, y, b, out, b, head_b) };
        return;
    }
    for c in 0..no {
        out[c * b..c * b + bt].fill(p[o.head_b + c]);
    }
    // The affine part one unit at a time, in the statistics' scratch row (read no more).
    let y = &mut tape.row[b..][..bt];
    for k in 0..nh {
        let (w, bias) = (p[o.ln_w + k], p[o.ln_b + k]);
        for (y, &x) in y.iter_mut().zip(&xhat[k * b..][..bt]) {
            *y = x * w + bias;
        }
        for c in 0..no {
            axpy::<FMA>(&mut out[c * b..c * b + bt], p[o.head_w + c * nh + k], y);
        }
    }
}
