//! Adam with its state in the open: candle-nn's `AdamW` update, step for step, with moments
//! and step count a checkpoint can save and restore.
//!
//! candle-nn's `AdamW` keeps its moments private, so a run that stops cannot resume with the
//! same optimiser. [`Adam`] computes exactly what `AdamW::step` computes on the CPU, in the
//! same `f32` operations and order (each constant rounded from `f64` to `f32` as candle's
//! `affine` does), so that N steps of one equal N steps of the other bit for bit
//! (`tests/adam.rs`):
//!
//! ```text
//! t      += 1
//! m       = m * beta1 + g * (1 - beta1)
//! v       = v * beta2 + g^2 * (1 - beta2)
//! m_hat   = m * (1 / (1 - beta1^t)),  v_hat = v * (1 / (1 - beta2^t))
//! theta   = theta * (1 - lr * weight_decay) - lr * m_hat / (sqrt(v_hat) + eps)
//! ```
//!
//! A parameter without a gradient in a step is left alone (its moments too), as in candle;
//! the step count still advances. The parameters are kept in name order, which also fixes
//! the order of [`crate::ppo::clip_grad_norm`]'s sum.
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::{Init, ParamsAdamW, VarBuilder, VarMap};
//! use host_trainer::adam::Adam;
//! # fn main() -> anyhow::Result<()> {
//! let vars = VarMap::new();
//! let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
//! let w = vb.get_with_hints(3, "w", Init::Const(1.0))?;
//! let mut opt = Adam::new(&vars, ParamsAdamW { lr: 0.1, weight_decay: 0.0, ..Default::default() })?;
//! let loss = w.sqr()?.sum_all()?;
//! opt.step(&loss.backward()?)?;
//! assert_eq!(opt.step_count(), 1);
//! assert!(w.to_vec1::<f32>()?[0] < 1.0);
//! # Ok(()) }
//! ```

use crate::error::{bail, err, Context, Result};
use candle_core::{backprop::GradStore, DType, Tensor, Var};
use candle_nn::{ParamsAdamW, VarMap};

/// Adam over the `f32` parameters of a [`VarMap`], as candle-nn's `AdamW` with the same
/// [`ParamsAdamW`].
#[derive(Debug)]
pub struct Adam {
    params: ParamsAdamW,
    step_t: usize,
    names: Vec<String>,
    vars: Vec<Var>,
    /// First moment of each parameter, flattened.
    m: Vec<Vec<f32>>,
    /// Second moment of each parameter, flattened.
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// Zero moments for every `f32` parameter of `vars` (others are skipped, as candle does
    /// with non-float ones), in name order. An error for a parameter of another float type.
    pub fn new(vars: &VarMap, params: ParamsAdamW) -> Result<Self> {
        let data = vars
            .data()
            .lock()
            .map_err(|_| err!("a parameter lock was poisoned"))?;
        let mut named: Vec<(String, Var)> = data
            .iter()
            .filter(|(_, v)| v.dtype().is_float())
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        if let Some((name, v)) = named.iter().find(|(_, v)| v.dtype() != DType::F32) {
            bail!(
                "Adam: parameter {name} is {:?}, only f32 is supported",
                v.dtype()
            );
        }
        let zeros = |v: &Var| vec![0.0f32; v.elem_count()];
        Ok(Adam {
            params,
            step_t: 0,
            m: named.iter().map(|(_, v)| zeros(v)).collect(),
            v: named.iter().map(|(_, v)| zeros(v)).collect(),
            vars: named.iter().map(|(_, v)| v.clone()).collect(),
            names: named.into_iter().map(|(k, _)| k).collect(),
        })
    }

    /// Steps taken (candle's `step_t`).
    pub fn step_count(&self) -> usize {
        self.step_t
    }

    /// The parameters, in name order.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// Each parameter's name with its first and second moments (flattened), in name order.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &[f32], &[f32])> {
        self.names
            .iter()
            .zip(&self.m)
            .zip(&self.v)
            .map(|((name, m), v)| (name.as_str(), m.as_slice(), v.as_slice()))
    }

    /// Restores the step count and the moments (as [`Adam::moments`] gives them) of every
    /// parameter; `moments(name)` returns the first and second moment of `name`. An error
    /// names a missing parameter or a length that is not the parameter's.
    pub fn set_state(
        &mut self,
        step_t: usize,
        mut moments: impl FnMut(&str) -> Result<(Vec<f32>, Vec<f32>)>,
    ) -> Result<()> {
        for (k, name) in self.names.iter().enumerate() {
            let (m, v) = moments(name).with_context(|| format!("Adam moments of {name}"))?;
            let n = self.vars[k].elem_count();
            if m.len() != n || v.len() != n {
                bail!(
                    "Adam moments of {name}: {} and {} values, the parameter has {n}",
                    m.len(),
                    v.len()
                );
            }
            self.m[k] = m;
            self.v[k] = v;
        }
        self.step_t = step_t;
        Ok(())
    }

    /// One Adam step on the gradients in `grads`: what candle-nn's `AdamW::step` computes.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let p = &self.params;
        // Candle's constants, computed in f64 and rounded to f32 where its `affine` does.
        let t = self.step_t as i32;
        let scale_m = (1f64 / (1f64 - p.beta1.powi(t))) as f32;
        let scale_v = (1f64 / (1f64 - p.beta2.powi(t))) as f32;
        let beta1 = p.beta1 as f32;
        let beta2 = p.beta2 as f32;
        let one_minus_beta1 = (1.0 - p.beta1) as f32;
        let one_minus_beta2 = (1.0 - p.beta2) as f32;
        let decay = (1f64 - p.lr * p.weight_decay) as f32;
        let eps = p.eps as f32;
        let lr = p.lr as f32;
        for ((var, m), v) in self.vars.iter().zip(&mut self.m).zip(&mut self.v) {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = g.flatten_all()?.to_vec1::<f32>()?;
            let mut theta = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            if g.len() != theta.len() {
                bail!(
                    "Adam: a gradient of {} values for a parameter of {}",
                    g.len(),
                    theta.len()
                );
            }
            for k in 0..theta.len() {
                // Each line is one candle op: `affine(mul, add)` is `x * mul + add`.
                let next_m = (m[k] * beta1 + 0.0) + (g[k] * one_minus_beta1 + 0.0);
                let next_v = (v[k] * beta2 + 0.0) + ((g[k] * g[k]) * one_minus_beta2 + 0.0);
                let m_hat = next_m * scale_m + 0.0;
                let v_hat = next_v * scale_v + 0.0;
                let decayed = theta[k] * decay + 0.0;
                let adjusted = m_hat / (v_hat.sqrt() * 1.0 + eps);
                theta[k] = decayed - (adjusted * lr + 0.0);
                m[k] = next_m;
                v[k] = next_v;
            }
            var.set(&Tensor::from_vec(theta, var.shape(), var.device())?)?;
        }
        Ok(())
    }
}
