//! The backward pass's stages (see [`super`]): each step's head and LayerNorm's affine part,
//! LayerNorm's normalisation, GRU cell, gate projections, and ReLU and first layer, each with
//! its portable and its blocked body.

#![allow(clippy::needless_range_loop)]

use super::{axpy, blocked_available, dot, grown, sized, sum, Batch, Dims, Step, Tape};
#[cfg(target_arch = "x86_64")]
use super::{blocked, gemm, ln_affine};

#[inline(always)]
pub(super) fn backward_impl<const FMA: bool, const BLOCKED: bool>(
    d: Dims,
    p: &[f32],
    batch: &Batch,
    tape: &mut Tape,
    grad: &mut [f32],
) {
    const { assert!(!BLOCKED || (FMA && blocked_available())) };
    let (ni, nh) = (d.input, d.hidden);
    let (b, t) = (batch.b, batch.t);
    let o = d.offsets();
    grad.fill(0.0);
    let hb = nh * b;
    sized(&mut tape.dh_next, hb);
    grown(&mut tape.dh, hb);
    grown(&mut tape.dy, hb);
    grown(&mut tape.dz, hb);
    grown(&mut tape.row, 2 * b);
    if BLOCKED {
        grown(&mut tape.ht, b * nh.max(ni));
        grown(&mut tape.y, hb);
    }
    // tape.xp / tape.hp hold the gate gradients d(xp) and d(hp) here.
    grown(&mut tape.xp, 3 * hb);
    grown(&mut tape.hp, 3 * hb);
    let at = Step { d, o, p, b };
    for s in (0..t).rev() {
        let bt = batch.active[s];
        head_backward::<FMA, BLOCKED>(&at, s, bt, tape, grad);
        layer_norm_backward(&at, s, bt, tape);
        gru_backward(&at, s, bt, tape);
        gates_backward::<FMA, BLOCKED>(&at, s, bt, tape, grad);
        input_backward::<FMA, BLOCKED>(&at, batch, s, bt, tape, grad);
    }
}

/// Step `s` of the backward pass, stage 1: the head and LayerNorm's affine part. From the
/// outputs' gradient `tape.dout`, the head's and the affine part's parameter gradients, and
/// d(xhat) into `tape.dy`.
#[inline(always)]
fn head_backward<const FMA: bool, const BLOCKED: bool>(
    at: &Step<'_>,
    s: usize,
    bt: usize,
    tape: &mut Tape,
    grad: &mut [f32],
) {
    let (nh, no, b, p, o) = (at.d.hidden, at.d.output, at.b, at.p, &at.o);
    let hb = nh * b;
    let dout = &tape.dout[s * no * b..(s + 1) * no * b];
    let xhat = &tape.xhat[s * hb..(s + 1) * hb];
    #[cfg(target_arch = "x86_64")]
    if BLOCKED {
        use blocked::{Init, Lhs};
        let y = &mut tape.y;
        ln_affine(y, xhat, p, o, nh, b, bt);
        let head_w = &p[o.head_w..o.head_w + no * nh];
        // SAFETY: (the products and the transpose) `BLOCKED` passes run on AVX2 and FMA.
        unsafe {
            let dy = &mut tape.dy;
            gemm(
                nh,
                bt,
                no,
                Lhs::transposed(head_w, nh),
                dout,
                b,
                dy,
                b,
                Init::Zero,
            );
            blocked::transpose(nh, bt, y, b, &mut tape.ht, nh);
            let gw = &mut grad[o.head_w..o.head_w + no * nh];
            let dout = Lhs::row_major(dout, b);
            gemm(no, nh, bt, dout, &tape.ht, nh, gw, nh, Init::Load);
        }
        for k in 0..nh {
            let w = p[o.ln_w + k];
            let (dy, xk) = (&mut tape.dy[k * b..][..bt], &xhat[k * b..][..bt]);
            grad[o.ln_w + k] += dot::<FMA>(dy, xk);
            grad[o.ln_b + k] += sum(dy);
            for v in dy.iter_mut() {
                *v *= w; // now d(xhat)
            }
        }
        head_bias_backward(at, dout, bt, grad);
        return;
    }
    let y = &mut tape.row[..bt];
    for k in 0..nh {
        let (w, bias) = (p[o.ln_w + k], p[o.ln_b + k]);
        let xk = &xhat[k * b..][..bt];
        for (y, &x) in y.iter_mut().zip(xk) {
            *y = x * w + bias;
        }
        let dy = &mut tape.dy[k * b..][..bt];
        dy.fill(0.0);
        for c in 0..no {
            let dc = &dout[c * b..][..bt];
            grad[o.head_w + c * nh + k] += dot::<FMA>(dc, y);
            axpy::<FMA>(dy, p[o.head_w + c * nh + k], dc);
        }
        grad[o.ln_w + k] += dot::<FMA>(dy, xk);
        grad[o.ln_b + k] += sum(dy);
        for v in dy.iter_mut() {
            *v *= w; // now d(xhat)
        }
    }
    head_bias_backward(at, dout, bt, grad);
}

/// The head's bias gradient: the outputs' gradient summed over the live sequences.
#[inline(always)]
fn head_bias_backward(at: &Step<'_>, dout: &[f32], bt: usize, grad: &mut [f32]) {
    let b = at.b;
    for c in 0..at.d.output {
        grad[at.o.head_b + c] += sum(&dout[c * b..][..bt]);
    }
}

/// Stage 2: LayerNorm's normalisation, `dh = dh_next + rstd * (dxhat - mean(dxhat) - xhat *
/// mean(dxhat * xhat))` into `tape.dh`.
#[inline(always)]
fn layer_norm_backward(at: &Step<'_>, s: usize, bt: usize, tape: &mut Tape) {
    let (nh, b) = (at.d.hidden, at.b);
    let hb = nh * b;
    let xhat = &tape.xhat[s * hb..(s + 1) * hb];
    let rstd = &tape.rstd[s * b..s * b + bt];
    let (m1, m2) = tape.row.split_at_mut(b);
    let (m1, m2) = (&mut m1[..bt], &mut m2[..bt]);
    m1.fill(0.0);
    m2.fill(0.0);
    for k in 0..nh {
        let (gk, xk) = (&tape.dy[k * b..][..bt], &xhat[k * b..][..bt]);
        for q in 0..bt {
            m1[q] += gk[q];
            m2[q] += gk[q] * xk[q];
        }
    }
    let inv = 1.0 / nh as f32;
    for k in 0..nh {
        let (gk, xk) = (&tape.dy[k * b..][..bt], &xhat[k * b..][..bt]);
        let (dh, dn) = (&mut tape.dh[k * b..][..bt], &tape.dh_next[k * b..][..bt]);
        for q in 0..bt {
            dh[q] = dn[q] + rstd[q] * (gk[q] - m1[q] * inv - xk[q] * m2[q] * inv);
        }
    }
}

/// Stage 3: the GRU cell. From `tape.dh`, the gates' gradients (`tape.xp` for the input
/// projections, `tape.hp` for the recurrent ones) and the direct part of d(h_{t-1}) into
/// `tape.dh_next`.
#[inline(always)]
fn gru_backward(at: &Step<'_>, s: usize, bt: usize, tape: &mut Tape) {
    let (nh, b) = (at.d.hidden, at.b);
    let hb = nh * b;
    let h_prev = &tape.h[s * hb..(s + 1) * hb];
    for k in 0..nh {
        let at = s * hb + k * b;
        let (rs, us) = (&tape.r[at..][..bt], &tape.u[at..][..bt]);
        let (ns, hpns) = (&tape.n[at..][..bt], &tape.hpn[at..][..bt]);
        let (dhs, hp) = (&tape.dh[k * b..][..bt], &h_prev[k * b..][..bt]);
        let (xr, rest) = tape.xp[k * b..].split_at_mut(nh * b);
        let (xu, rest) = rest.split_at_mut(nh * b);
        let (xr, xu, xn) = (&mut xr[..bt], &mut xu[..bt], &mut rest[..bt]);
        let (hr, rest) = tape.hp[k * b..].split_at_mut(nh * b);
        let (hu, rest) = rest.split_at_mut(nh * b);
        let (hr, hu, hn) = (&mut hr[..bt], &mut hu[..bt], &mut rest[..bt]);
        let dnext = &mut tape.dh_next[k * b..][..bt];
        for q in 0..bt {
            let (r, u, n) = (rs[q], us[q], ns[q]);
            let dh = dhs[q];
            let dn = dh * (1.0 - u);
            let du = dh * (hp[q] - n);
            let dan = dn * (1.0 - n * n);
            let dar = dan * hpns[q] * r * (1.0 - r);
            let dau = du * u * (1.0 - u);
            xr[q] = dar;
            hr[q] = dar;
            xu[q] = dau;
            hu[q] = dau;
            xn[q] = dan;
            hn[q] = dan * r;
            dnext[q] = dh * u;
        }
    }
}

/// Stage 4: the gate projections. From the gates' gradients, the recurrent and input
/// weights' and biases' gradients, the recurrent part of d(h_{t-1}) added into
/// `tape.dh_next`, and the gradient at z (before the ReLU) into `tape.dz`.
#[inline(always)]
fn gates_backward<const FMA: bool, const BLOCKED: bool>(
    at: &Step<'_>,
    s: usize,
    bt: usize,
    tape: &mut Tape,
    grad: &mut [f32],
) {
    let (nh, b, p, o) = (at.d.hidden, at.b, at.p, &at.o);
    let hb = nh * b;
    let h_prev = &tape.h[s * hb..(s + 1) * hb];
    let z = &tape.z[s * hb..(s + 1) * hb];
    #[cfg(target_arch = "x86_64")]
    if BLOCKED {
        use blocked::{Init, Lhs};
        // W^T of a row-major `rows x cols` weight matrix at `at`.
        let wt =
            |at: usize, rows: usize, cols: usize| Lhs::transposed(&p[at..at + rows * cols], cols);
        // A `[rows][b]` activation block as the left operand.
        let act = |v| Lhs::row_major(v, b);
        let g3 = 3 * nh;
        for g in 0..g3 {
            grad[o.b_hh + g] += sum(&tape.hp[g * b..g * b + bt]);
            grad[o.b_ih + g] += sum(&tape.xp[g * b..g * b + bt]);
        }
        // SAFETY: (every product and transpose) `BLOCKED` passes run on AVX2 and FMA only.
        unsafe {
            // The gradient carried to h_{t-1}, then the recurrent weights'.
            let (dhp, dxp) = (&tape.hp[..g3 * b], &tape.xp[..g3 * b]);
            let dnext = &mut tape.dh_next;
            gemm(nh, bt, g3, wt(o.w_hh, g3, nh), dhp, b, dnext, b, Init::Load);
            blocked::transpose(nh, bt, h_prev, b, &mut tape.ht, nh);
            let gw = &mut grad[o.w_hh..o.w_hh + g3 * nh];
            gemm(g3, nh, bt, act(dhp), &tape.ht, nh, gw, nh, Init::Load);
            // The gradient at z, then the input weights'.
            let dz = &mut tape.dz;
            gemm(nh, bt, g3, wt(o.w_ih, g3, nh), dxp, b, dz, b, Init::Zero);
            blocked::transpose(nh, bt, z, b, &mut tape.ht, nh);
            let gw = &mut grad[o.w_ih..o.w_ih + g3 * nh];
            gemm(g3, nh, bt, act(dxp), &tape.ht, nh, gw, nh, Init::Load);
        }
        return;
    }
    // Recurrent weights, and the gradient carried to h_{t-1}.
    for g in 0..3 * nh {
        let dg = &tape.hp[g * b..g * b + bt];
        grad[o.b_hh + g] += sum(dg);
        for k in 0..nh {
            grad[o.w_hh + g * nh + k] += dot::<FMA>(dg, &h_prev[k * b..k * b + bt]);
            axpy::<FMA>(
                &mut tape.dh_next[k * b..k * b + bt],
                p[o.w_hh + g * nh + k],
                dg,
            );
        }
    }
    // Input weights, and the gradient at z.
    for k in 0..nh {
        tape.dz[k * b..k * b + bt].fill(0.0);
    }
    for g in 0..3 * nh {
        let dg = &tape.xp[g * b..g * b + bt];
        grad[o.b_ih + g] += sum(dg);
        for k in 0..nh {
            grad[o.w_ih + g * nh + k] += dot::<FMA>(dg, &z[k * b..k * b + bt]);
            axpy::<FMA>(&mut tape.dz[k * b..k * b + bt], p[o.w_ih + g * nh + k], dg);
        }
    }
}

/// Stage 5: the ReLU and the first layer. From `tape.dz`, the first layer's weight and bias
/// gradients (nothing flows further back: the inputs are data).
#[inline(always)]
fn input_backward<const FMA: bool, const BLOCKED: bool>(
    at: &Step<'_>,
    batch: &Batch,
    s: usize,
    bt: usize,
    tape: &mut Tape,
    grad: &mut [f32],
) {
    let (ni, nh, b, o) = (at.d.input, at.d.hidden, at.b, &at.o);
    let hb = nh * b;
    let z = &tape.z[s * hb..(s + 1) * hb];
    for j in 0..nh {
        let dz = &mut tape.dz[j * b..j * b + bt];
        for (g, &zv) in dz.iter_mut().zip(&z[j * b..j * b + bt]) {
            if zv <= 0.0 {
                *g = 0.0;
            }
        }
        grad[o.fc_b + j] += sum(dz);
        if !BLOCKED {
            let x = &batch.x[s * ni * b..(s + 1) * ni * b];
            for i in 0..ni {
                grad[o.fc_w + j * ni + i] += dot::<FMA>(dz, &x[i * b..i * b + bt]);
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    if BLOCKED {
        let xt = &batch.xt[s * b * ni..(s + 1) * b * ni];
        let gw = &mut grad[o.fc_w..o.fc_w + nh * ni];
        let dz = blocked::Lhs::row_major(&tape.dz, b);
        // SAFETY: `BLOCKED` passes run on AVX2 and FMA only.
        unsafe { gemm(nh, ni, bt, dz, xt, ni, gw, ni, blocked::Init::Load) };
    }
}
