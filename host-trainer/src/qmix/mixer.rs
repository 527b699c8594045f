//! QMIX's monotonic mixing network (pymarl2's `Mixer`, `src/modules/mixers/nmix.py`, the one
//! its `nq_learner` builds for `mixer: "qmix"`): hypernetworks on the global state s give the
//! weights and biases of a two-layer network from the agents' chosen Q-values to Q_tot,
//!
//! ```text
//! w1 = |Linear(64 -> N*E)(ReLU(Linear(S -> 64)(s)))|   b1 = Linear(S -> E)(s)
//! w2 = |Linear(64 -> E)(ReLU(Linear(S -> 64)(s)))|     b2 = Linear(E -> 1)(ReLU(Linear(S -> E)(s)))
//! Q_tot = ELU(q . w1 + b1) . w2 + b2
//! ```
//!
//! (E = `mixing_embed_dim`, 64 = `hypernet_embed`). The absolute values make every weight
//! from a Q_i to Q_tot non-negative, so dQ_tot/dQ_i >= 0: the argmax of Q_tot is the agents'
//! own argmaxes. Parameters start as PyTorch's `nn.Linear` default (weights and biases
//! uniform in +-1/sqrt(fan_in)).

use candle_core::{DType, Device, Tensor};
use candle_nn::{Init, Linear, Module, VarBuilder, VarMap};
use isa_core::rng::Rng;

use crate::error::{bail, Result};

/// The mixer's sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MixerShape {
    /// Agents N.
    pub agents: usize,
    /// State length S.
    pub state: usize,
    /// `mixing_embed_dim` E.
    pub embed: usize,
    /// `hypernet_embed`.
    pub hypernet: usize,
}

/// The monotonic mixing network.
#[derive(Debug, Clone)]
pub struct Mixer {
    shape: MixerShape,
    w1_in: Linear,
    w1_out: Linear,
    b1: Linear,
    w2_in: Linear,
    w2_out: Linear,
    b2_in: Linear,
    b2_out: Linear,
}

/// ELU (alpha 1) from differentiable primitives: `relu(x) + exp(-relu(-x)) - 1`.
fn elu(x: &Tensor) -> Result<Tensor> {
    let neg = x.neg()?.relu()?.neg()?.exp()?;
    Ok(((x.relu()? + neg)? - 1.0)?)
}

impl Mixer {
    /// Registers the parameters under `{role}.*` in `varmap`, initialised from `rng`.
    pub fn new(
        varmap: &mut VarMap,
        role: &str,
        shape: MixerShape,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self> {
        let MixerShape {
            agents: n,
            state: s,
            embed: e,
            hypernet: h,
        } = shape;
        if n == 0 || s == 0 || e == 0 || h == 0 {
            bail!("mixer {role}: every dimension must be at least 1, got {shape:?}");
        }
        let vb = VarBuilder::from_varmap(varmap, DType::F32, device).pp(role);
        let mut linear = |name: &str, fan_in: usize, out: usize| -> Result<Linear> {
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut uniform = |len: usize| -> Vec<f32> {
                (0..len)
                    .map(|_| (2.0 * rng.next_f32() - 1.0) * bound)
                    .collect()
            };
            let (w, b) = (uniform(out * fan_in), uniform(out));
            let zero = Init::Const(0.0);
            let weight = vb.pp(name).get_with_hints((out, fan_in), "weight", zero)?;
            let bias = vb.pp(name).get_with_hints(out, "bias", zero)?;
            let key = |p: &str| format!("{role}.{name}.{p}");
            varmap.set_one(key("weight"), Tensor::from_vec(w, (out, fan_in), device)?)?;
            varmap.set_one(key("bias"), Tensor::from_vec(b, out, device)?)?;
            Ok(Linear::new(weight, Some(bias)))
        };
        Ok(Mixer {
            shape,
            w1_in: linear("hyper_w1.0", s, h)?,
            w1_out: linear("hyper_w1.2", h, n * e)?,
            b1: linear("hyper_b1.0", s, e)?,
            w2_in: linear("hyper_w2.0", s, h)?,
            w2_out: linear("hyper_w2.2", h, e)?,
            b2_in: linear("hyper_b2.0", s, e)?,
            b2_out: linear("hyper_b2.2", e, 1)?,
        })
    }

    /// The sizes.
    pub fn shape(&self) -> MixerShape {
        self.shape
    }

    /// Q_tot `(rows,)` of the agents' Q-values `qs` `(rows, N)` in the states `states`
    /// `(rows, S)`.
    pub fn forward(&self, qs: &Tensor, states: &Tensor) -> Result<Tensor> {
        let MixerShape {
            agents: n,
            state: s,
            embed: e,
            ..
        } = self.shape;
        let (rows, agents) = qs.dims2()?;
        if agents != n || states.dims2()? != (rows, s) {
            bail!(
                "mixer: Q-values {:?} and states {:?}, expected (rows, {n}) and (rows, {s})",
                qs.dims(),
                states.dims()
            );
        }
        let w1 = self
            .w1_out
            .forward(&self.w1_in.forward(states)?.relu()?)?
            .abs()?
            .reshape((rows, n, e))?;
        let b1 = self.b1.forward(states)?.reshape((rows, 1, e))?;
        let w2 = self
            .w2_out
            .forward(&self.w2_in.forward(states)?.relu()?)?
            .abs()?
            .reshape((rows, e, 1))?;
        let b2 = self.b2_out.forward(&self.b2_in.forward(states)?.relu()?)?;
        let hidden = elu(&(qs.reshape((rows, 1, n))?.matmul(&w1)? + b1)?)?;
        let y = hidden.matmul(&w2)?.reshape((rows, 1))?;
        Ok((y + b2)?.reshape(rows)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn random(rng: &mut Rng, len: usize, scale: f32) -> Vec<f32> {
        (0..len)
            .map(|_| (2.0 * rng.next_f32() - 1.0) * scale)
            .collect()
    }

    fn params(vars: &VarMap) -> HashMap<String, Vec<f32>> {
        vars.data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    v.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
                )
            })
            .collect()
    }

    /// The mixer written out in f64 loops from its parameters (`nmix.py`'s forward, step by
    /// step), for one row.
    fn reference(p: &HashMap<String, Vec<f32>>, sh: MixerShape, q: &[f32], s: &[f32]) -> f64 {
        let lin = |name: &str, x: &[f64], out: usize| -> Vec<f64> {
            let (w, b) = (
                &p[&format!("m.{name}.weight")],
                &p[&format!("m.{name}.bias")],
            );
            (0..out)
                .map(|o| {
                    b[o] as f64
                        + (0..x.len())
                            .map(|i| w[o * x.len() + i] as f64 * x[i])
                            .sum::<f64>()
                })
                .collect()
        };
        let relu = |v: Vec<f64>| v.into_iter().map(|x| x.max(0.0)).collect::<Vec<_>>();
        let s: Vec<f64> = s.iter().map(|&x| x as f64).collect();
        let (n, e, h) = (sh.agents, sh.embed, sh.hypernet);
        let w1 = lin("hyper_w1.2", &relu(lin("hyper_w1.0", &s, h)), n * e);
        let b1 = lin("hyper_b1.0", &s, e);
        let w2 = lin("hyper_w2.2", &relu(lin("hyper_w2.0", &s, h)), e);
        let b2 = lin("hyper_b2.2", &relu(lin("hyper_b2.0", &s, e)), 1)[0];
        let mut y = b2;
        for k in 0..e {
            let z = b1[k]
                + (0..n)
                    .map(|i| q[i] as f64 * w1[i * e + k].abs())
                    .sum::<f64>();
            let hidden = if z > 0.0 { z } else { z.exp() - 1.0 };
            y += hidden * w2[k].abs();
        }
        y
    }

    #[test]
    fn q_tot_is_the_reference_and_monotonic_in_every_q() {
        let dev = Device::Cpu;
        for seed in 0..6u64 {
            let mut rng = Rng::new(seed);
            let shape = MixerShape {
                agents: 1 + seed as usize,
                state: 5,
                embed: 4,
                hypernet: 6,
            };
            let mut vars = VarMap::new();
            let mixer = Mixer::new(&mut vars, "m", shape, &mut rng, &dev).unwrap();
            // Random weights of a larger scale than the initialisation, so that hypernetwork
            // outputs of both signs reach the abs().
            for (name, v) in params(&vars) {
                let t = vars.data().lock().unwrap()[&name]
                    .as_tensor()
                    .dims()
                    .to_vec();
                let w = Tensor::from_vec(random(&mut rng, v.len(), 2.0), t, &dev).unwrap();
                vars.set_one(&name, w).unwrap();
            }
            let rows = 64;
            let q = candle_core::Var::from_tensor(
                &Tensor::from_vec(
                    random(&mut rng, rows * shape.agents, 5.0),
                    (rows, shape.agents),
                    &dev,
                )
                .unwrap(),
            )
            .unwrap();
            let s = Tensor::from_vec(random(&mut rng, rows * 5, 3.0), (rows, 5), &dev).unwrap();
            let y = mixer.forward(q.as_tensor(), &s).unwrap();
            let p = params(&vars);
            let (yv, qv, sv) = (
                y.to_vec1::<f32>().unwrap(),
                q.as_tensor().to_vec2::<f32>().unwrap(),
                s.to_vec2::<f32>().unwrap(),
            );
            for r in 0..rows {
                let want = reference(&p, shape, &qv[r], &sv[r]);
                assert!(
                    (yv[r] as f64 - want).abs() < 1e-3 * (1.0 + want.abs()),
                    "{} vs {want}",
                    yv[r]
                );
            }
            // dQ_tot/dQ_i >= 0 everywhere (rows are independent, so the gradient of the sum is
            // each row's own).
            let grads = y.sum_all().unwrap().backward().unwrap();
            let g = grads
                .get(q.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert!(g.iter().all(|&d| d >= 0.0), "a negative dQtot/dQi: {g:?}");
            assert!(g.iter().any(|&d| d > 0.0));
            // And Q_tot rises with every Q_i along a finite step too.
            let bumped: Vec<f32> = qv
                .iter()
                .flatten()
                .enumerate()
                .map(|(k, &x)| x + (k % shape.agents == 0) as u8 as f32)
                .collect();
            let qb = Tensor::from_vec(bumped, (rows, shape.agents), &dev).unwrap();
            let yb = mixer.forward(&qb, &s).unwrap().to_vec1::<f32>().unwrap();
            assert!(yb.iter().zip(&yv).all(|(b, a)| b >= a));
        }
    }

    #[test]
    fn wrong_shapes_are_refused() {
        let dev = Device::Cpu;
        let shape = MixerShape {
            agents: 3,
            state: 4,
            embed: 2,
            hypernet: 3,
        };
        let mixer = Mixer::new(&mut VarMap::new(), "m", shape, &mut Rng::new(1), &dev).unwrap();
        let q = Tensor::zeros((2, 2), DType::F32, &dev).unwrap();
        let s = Tensor::zeros((2, 4), DType::F32, &dev).unwrap();
        assert!(mixer.forward(&q, &s).is_err());
        assert!(Mixer::new(
            &mut VarMap::new(),
            "m",
            MixerShape { agents: 0, ..shape },
            &mut Rng::new(1),
            &dev
        )
        .is_err());
    }
}
