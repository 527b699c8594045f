//! The recurrent network shared by all agents, for the actor and for the critic:
//! `Linear(in, H) + ReLU -> GRUCell(H, H) -> LayerNorm(H) -> Linear(H, out)`.
//!
//! As in the authors' code (MAPPO's `R_Actor`/`R_Critic`): the carried hidden state is the raw
//! GRU output and the LayerNorm only feeds the head; the Linear layers get orthogonal weights
//! (gain 1 for `fc`, `head_gain` for the head: 0.01 for the actor, 1 for the critic) and zero
//! biases; the GRU's weights are orthogonal too (gain 1, zero biases), as MAPPO's `RNNLayer`.
//! Parameters are registered under stable names (`{role}.fc.weight`, `{role}.gru.weight_ih_l0`,
//! `{role}.norm.weight`, `{role}.head.bias`, ...) so that checkpoints keep their keys.

use crate::error::{bail, Result};
use candle_core::D;

use crate::kernel::Dims;
use candle_core::{DType, Device, Tensor};
use candle_nn::{Init, Linear, Module, VarBuilder, VarMap};
use isa_core::rng::Rng;

/// An orthogonal `(rows, cols)` matrix times `gain`, row-major, as `torch.nn.init.orthogonal_`:
/// the QR decomposition of a standard Gaussian matrix (of shape `(max, min)`), with the signs
/// of Q's columns fixed by R's diagonal, transposed back when `rows < cols`. So the columns
/// are orthonormal when `rows >= cols`, the rows otherwise. Deterministic for a given `rng`.
pub fn orthogonal(rows: usize, cols: usize, gain: f32, rng: &mut Rng) -> Vec<f32> {
    let (m, n) = (rows.max(cols), rows.min(cols));
    // Gaussian m x n by Box-Muller, then modified Gram-Schmidt on its columns (in f64).
    let mut a: Vec<f64> = (0..m * n)
        .map(|_| {
            let u1 = (rng.next_u32() as f64 + 1.0) / 4_294_967_297.0;
            let u2 = rng.next_u32() as f64 / 4_294_967_296.0;
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        })
        .collect();
    for j in 0..n {
        for k in 0..j {
            let dot: f64 = (0..m).map(|i| a[i * n + j] * a[i * n + k]).sum();
            for i in 0..m {
                a[i * n + j] -= dot * a[i * n + k];
            }
        }
        // The norm is R's diagonal entry, positive, so Q's signs already match torch's fix.
        let norm = (0..m).map(|i| a[i * n + j].powi(2)).sum::<f64>().sqrt();
        for i in 0..m {
            a[i * n + j] /= norm;
        }
    }
    let mut out = vec![0.0f32; rows * cols];
    for i in 0..m {
        for j in 0..n {
            let v = (a[i * n + j] * gain as f64) as f32;
            if rows >= cols {
                out[i * cols + j] = v;
            } else {
                out[j * cols + i] = v;
            }
        }
    }
    out
}

/// The shape of a [`RecurrentNet`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetShape {
    /// Input features.
    pub input: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// Outputs (actions for the actor, 1 for the critic).
    pub output: usize,
}

/// `Linear + ReLU -> GRUCell -> LayerNorm -> Linear`, one step at a time.
#[derive(Debug, Clone)]
pub struct RecurrentNet {
    shape: NetShape,
    fc: Linear,
    fc_bias: Tensor,
    /// GRU weights in PyTorch's layout and gate order (r, z, n).
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
    norm_weight: Tensor,
    norm_bias: Tensor,
    head: Linear,
    head_bias: Tensor,
}

/// LayerNorm over the last dimension, `(x - mean) / sqrt(var + 1e-5) * weight + bias`, from
/// differentiable primitives. (candle-nn's `LayerNorm` module takes a fused kernel for
/// contiguous inputs that has no backward pass: gradients would stop at it.)
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let centred = x.broadcast_sub(&mean)?;
    let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
    let normed = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
    Ok(normed.broadcast_mul(weight)?.broadcast_add(bias)?)
}

impl RecurrentNet {
    /// Registers the parameters under `{role}.*` in `varmap` and initialises them from `rng`.
    pub fn new(
        varmap: &mut VarMap,
        role: &str,
        shape: NetShape,
        head_gain: f32,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self> {
        if shape.input == 0 || shape.hidden == 0 || shape.output == 0 {
            bail!("network {role}: every dimension must be at least 1, got {shape:?}");
        }
        let vb = VarBuilder::from_varmap(varmap, DType::F32, device).pp(role);
        let zero = Init::Const(0.0);
        let (i, h, o) = (shape.input, shape.hidden, shape.output);
        let fc_bias = vb.pp("fc").get_with_hints(h, "bias", zero)?;
        let fc = Linear::new(
            vb.pp("fc").get_with_hints((h, i), "weight", zero)?,
            Some(fc_bias.clone()),
        );
        let g = vb.pp("gru");
        let w_ih = g.get_with_hints((3 * h, h), "weight_ih_l0", zero)?;
        let w_hh = g.get_with_hints((3 * h, h), "weight_hh_l0", zero)?;
        let b_ih = g.get_with_hints(3 * h, "bias_ih_l0", zero)?;
        let b_hh = g.get_with_hints(3 * h, "bias_hh_l0", zero)?;
        let norm_weight = vb
            .pp("norm")
            .get_with_hints(h, "weight", Init::Const(1.0))?;
        let norm_bias = vb.pp("norm").get_with_hints(h, "bias", zero)?;
        let head_bias = vb.pp("head").get_with_hints(o, "bias", zero)?;
        let head = Linear::new(
            vb.pp("head").get_with_hints((o, h), "weight", zero)?,
            Some(head_bias.clone()),
        );
        let mut set = |name: &str, rows: usize, cols: usize, gain: f32| -> Result<()> {
            let w = Tensor::from_vec(orthogonal(rows, cols, gain, rng), (rows, cols), device)?;
            varmap.set_one(format!("{role}.{name}"), &w)?;
            Ok(())
        };
        set("fc.weight", h, i, 1.0)?;
        set("gru.weight_ih_l0", 3 * h, h, 1.0)?;
        set("gru.weight_hh_l0", 3 * h, h, 1.0)?;
        set("head.weight", o, h, head_gain)?;
        Ok(RecurrentNet {
            shape,
            fc,
            fc_bias,
            w_ih,
            w_hh,
            b_ih,
            b_hh,
            norm_weight,
            norm_bias,
            head,
            head_bias,
        })
    }

    /// The network's shape.
    pub fn shape(&self) -> NetShape {
        self.shape
    }

    /// A zero hidden state for `batch` rows, `(batch, H)`.
    pub fn zero_hidden(&self, batch: usize) -> Result<Tensor> {
        Ok(Tensor::zeros(
            (batch, self.shape.hidden),
            DType::F32,
            self.w_hh.device(),
        )?)
    }

    /// One GRU step from candle primitives (PyTorch's GRUCell).
    fn gru_step(&self, z: &Tensor, h: &Tensor) -> Result<Tensor> {
        let n = self.shape.hidden;
        let xp = z.matmul(&self.w_ih.t()?)?.broadcast_add(&self.b_ih)?;
        let hp = h.matmul(&self.w_hh.t()?)?.broadcast_add(&self.b_hh)?;
        let r = candle_nn::ops::sigmoid(&(xp.narrow(1, 0, n)? + hp.narrow(1, 0, n)?)?)?;
        let u = candle_nn::ops::sigmoid(&(xp.narrow(1, n, n)? + hp.narrow(1, n, n)?)?)?;
        let c = (xp.narrow(1, 2 * n, n)? + (r * hp.narrow(1, 2 * n, n)?)?)?.tanh()?;
        // h' = (1 - u) * c + u * h = c + u * (h - c)
        Ok((&c + (u * (h - &c)?)?)?)
    }

    /// One step: `x` `(batch, input)` and `h` `(batch, H)` give the head's output
    /// `(batch, output)` and the new hidden state `(batch, H)` (the raw GRU output).
    pub fn step(&self, x: &Tensor, h: &Tensor) -> Result<(Tensor, Tensor)> {
        let z = self.fc.forward(x)?.relu()?;
        let h_new = self.gru_step(&z, h)?;
        let normed = layer_norm(&h_new, &self.norm_weight, &self.norm_bias)?;
        let out = self.head.forward(&normed)?;
        Ok((out, h_new))
    }

    /// The parameters in the order of [`Dims::params`].
    pub fn parameters(&self) -> [&Tensor; 10] {
        [
            self.fc.weight(),
            &self.fc_bias,
            &self.w_ih,
            &self.w_hh,
            &self.b_ih,
            &self.b_hh,
            &self.norm_weight,
            &self.norm_bias,
            self.head.weight(),
            &self.head_bias,
        ]
    }

    /// The shape as the fused kernel names it.
    pub fn dims(&self) -> Dims {
        Dims {
            input: self.shape.input,
            hidden: self.shape.hidden,
            output: self.shape.output,
        }
    }

    /// Every parameter flattened and concatenated in the order of [`Dims::params`]: the input
    /// of [`crate::fused::objective`] (gradients flow back to each parameter).
    pub fn flat_parameters(&self) -> Result<Tensor> {
        let flat = self
            .parameters()
            .iter()
            .map(|t| t.flatten_all())
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Tensor::cat(&flat, 0)?)
    }

    /// Runs whole episodes from a zero hidden state as a loop of [`step`](Self::step)s: `x`
    /// `(batch, T, input)` gives `(batch, T, output)`. Differentiable through candle's
    /// primitives: the reference the fused objective ([`crate::fused`]) is tested against.
    pub fn unroll_stepwise(&self, x: &Tensor) -> Result<Tensor> {
        let (batch, steps, _) = x.dims3()?;
        let mut h = self.zero_hidden(batch)?;
        let mut outs = Vec::with_capacity(steps);
        for t in 0..steps {
            let (out, h_new) = self.step(&x.narrow(1, t, 1)?.squeeze(1)?, &h)?;
            outs.push(out);
            h = h_new;
        }
        Ok(Tensor::stack(&outs, 1)?)
    }
}
