//! The IPPO learner as ISA trains it: GAE, value normalisation, the episode sequences, and
//! the update (its losses and their gradients are the fused kernel's, [`crate::fused`]).
//!
//! GAE and the value statistics are checked against worked values computed with NumPy (the
//! snippets are in `tests/ppo.rs`), and the fused losses against candle tensor forms of the
//! same losses (`tests/reference`, themselves checked against NumPy in `tests/ppo.rs`). Conventions follow CleanRL's `ppo.py` and the MAPPO code the
//! authors built on:
//! - padded steps (after an episode's end) carry a `valid` mask of 0 and count in no mean;
//! - true terminal states (success, defeat) bootstrap from 0, time-outs from the critic;
//! - GAE takes its values from the critic of the update, not from the one that acted: an
//!   episode is trained on in several updates ([`Learner::values_now`]); the time-out's
//!   bootstrap is the one stored when acting (the state after the last step is not kept);
//! - advantages are normalised over the valid steps of the batch;
//! - value targets are normalised by running statistics (MAPPO's `ValueNorm`).

use crate::error::{bail, err, Result};
use candle_core::{backprop::GradStore, Device, Var};
use candle_nn::{ParamsAdamW, VarMap};
use isa_core::rng::Rng;
use serde::Serialize;

use std::borrow::Borrow;
use std::sync::{Arc, Mutex};

use crate::adam::Adam;
use crate::fused::{objective, CellTargets, Loss, UpdateBatch, Workspace};
use crate::net::{NetShape, RecurrentNet};

// ---------------------------------------------------------------------------------------------
// GAE
// ---------------------------------------------------------------------------------------------

/// Generalised advantage estimation over one agent's episode.
///
/// `rewards` and `values` hold steps `0..T` (values denormalised); `bootstrap` is the value of
/// the state after the last step, 0 when the episode ended on a true terminal state. Writes
/// the advantages and the returns (`advantage + value`) into slices of length `T`:
///
/// delta_t = r_t + gamma * v_{t+1} - v_t,  A_t = delta_t + gamma * lambda * A_{t+1}.
///
/// *O*(T), no allocation.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    bootstrap: f32,
    gamma: f32,
    gae_lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) -> Result<()> {
    let t = rewards.len();
    if values.len() != t || advantages.len() != t || returns.len() != t {
        bail!(
            "gae: rewards {t}, values {}, advantages {}, returns {}: all must have the same length",
            values.len(),
            advantages.len(),
            returns.len()
        );
    }
    let mut next_value = bootstrap;
    let mut last = 0.0f32;
    for k in (0..t).rev() {
        let delta = rewards[k] + gamma * next_value - values[k];
        last = delta + gamma * gae_lambda * last;
        advantages[k] = last;
        returns[k] = last + values[k];
        next_value = values[k];
    }
    Ok(())
}

/// Normalises `advantages` in place over the entries whose `valid` flag is set: subtract the
/// mean, divide by the (population) standard deviation plus 1e-5. Invalid entries become 0.
pub fn normalize_advantages(advantages: &mut [f32], valid: &[bool]) -> Result<()> {
    if advantages.len() != valid.len() {
        bail!(
            "normalize_advantages: {} advantages but {} valid flags",
            advantages.len(),
            valid.len()
        );
    }
    let n = valid.iter().filter(|&&v| v).count();
    if n == 0 {
        advantages.fill(0.0);
        return Ok(());
    }
    let mean = advantages
        .iter()
        .zip(valid)
        .filter(|(_, &v)| v)
        .map(|(&a, _)| a as f64)
        .sum::<f64>()
        / n as f64;
    let var = advantages
        .iter()
        .zip(valid)
        .filter(|(_, &v)| v)
        .map(|(&a, _)| (a as f64 - mean).powi(2))
        .sum::<f64>()
        / n as f64;
    let scale = 1.0 / (var.sqrt() + 1e-5);
    for (a, &v) in advantages.iter_mut().zip(valid) {
        *a = if v {
            ((*a as f64 - mean) * scale) as f32
        } else {
            0.0
        };
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Value normalisation
// ---------------------------------------------------------------------------------------------

/// Running statistics of the value targets, as MAPPO's `ValueNorm` (beta = 0.99999, debiased
/// exponential moving averages of the mean and the mean square; the variance is floored at
/// 1e-2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValueNorm {
    /// Weight of the old statistics in each update.
    pub beta: f64,
    running_mean: f64,
    running_mean_sq: f64,
    debiasing_term: f64,
}

impl Default for ValueNorm {
    fn default() -> Self {
        Self::new(0.99999)
    }
}

impl ValueNorm {
    const EPSILON: f64 = 1e-5;
    const MIN_VAR: f64 = 1e-2;

    /// Empty statistics with update weight `beta`.
    pub fn new(beta: f64) -> Self {
        ValueNorm {
            beta,
            running_mean: 0.0,
            running_mean_sq: 0.0,
            debiasing_term: 0.0,
        }
    }

    /// The raw state (mean, mean square, debiasing term), e.g. for a checkpoint.
    pub fn to_parts(&self) -> [f64; 3] {
        [self.running_mean, self.running_mean_sq, self.debiasing_term]
    }

    /// Restores statistics saved with [`ValueNorm::to_parts`].
    pub fn from_parts(beta: f64, parts: [f64; 3]) -> Self {
        ValueNorm {
            beta,
            running_mean: parts[0],
            running_mean_sq: parts[1],
            debiasing_term: parts[2],
        }
    }

    /// Folds one batch of targets into the statistics (an empty batch changes nothing).
    pub fn update(&mut self, batch: &[f32]) {
        if batch.is_empty() {
            return;
        }
        let n = batch.len() as f64;
        let mean = batch.iter().map(|&x| x as f64).sum::<f64>() / n;
        let mean_sq = batch.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / n;
        let w = self.beta;
        self.running_mean = self.running_mean * w + mean * (1.0 - w);
        self.running_mean_sq = self.running_mean_sq * w + mean_sq * (1.0 - w);
        self.debiasing_term = self.debiasing_term * w + (1.0 - w);
    }

    /// The debiased mean and variance.
    pub fn mean_var(&self) -> (f64, f64) {
        let d = self.debiasing_term.max(Self::EPSILON);
        let mean = self.running_mean / d;
        let mean_sq = self.running_mean_sq / d;
        (mean, (mean_sq - mean * mean).max(Self::MIN_VAR))
    }

    /// `(x - mean) / std`.
    pub fn normalize(&self, x: f32) -> f32 {
        let (mean, var) = self.mean_var();
        ((x as f64 - mean) / var.sqrt()) as f32
    }

    /// `x * std + mean`.
    pub fn denormalize(&self, x: f32) -> f32 {
        let (mean, var) = self.mean_var();
        (x as f64 * var.sqrt() + mean) as f32
    }
}

// ---------------------------------------------------------------------------------------------
// The learner: actor, critic, their optimisers and the update
// ---------------------------------------------------------------------------------------------

/// PPO hyperparameters of one update (CleanRL's names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpoParams {
    /// Discount.
    pub gamma: f32,
    /// GAE lambda.
    pub gae_lambda: f32,
    /// Policy and value clip.
    pub clip_coef: f64,
    /// Critic loss weight.
    pub vf_coef: f64,
    /// Entropy bonus weight.
    pub ent_coef: f64,
    /// Gradient-norm clip, per network.
    pub max_grad_norm: f64,
    /// Full-batch epochs.
    pub update_epochs: usize,
    /// Sequences per chunk of the update's batch ([`crate::fused::UpdateBatch`]; at least 1).
    pub chunk: usize,
    /// Threads sharing each epoch's forward and backward passes (at least 1). Not a
    /// hyperparameter: the update's result is the same, bit for bit, for any number
    /// ([`crate::fused::UpdateBatch`]).
    pub threads: usize,
}

/// One agent's stretch of an episode, as the update consumes it.
#[derive(Debug, Clone, Default)]
pub struct Sequence {
    /// Network inputs, `len * input` values.
    pub inputs: Vec<f32>,
    /// A centralised critic's inputs, `len * critic_input` values (MAPPO's V(s) on the
    /// agent-specific global state `[s, o_i, onehot(i, N)]`); empty when the critic reads
    /// `inputs`.
    pub critic_inputs: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<u32>,
    /// Availability, `len * n_actions` values of 0.0 or 1.0.
    pub avail: Vec<f32>,
    /// `log pi(a)` when acting.
    pub log_probs: Vec<f32>,
    /// Critic values when acting, denormalised (in return units); the update's GAE takes
    /// the current critic's instead ([`Learner::values_now`]).
    pub values: Vec<f32>,
    /// Rewards the agent is trained on.
    pub rewards: Vec<f32>,
    /// Critic value (denormalised) of the state after the last step, used on a time-out.
    pub bootstrap: f32,
    /// Whether the episode ended on a true terminal state (then the bootstrap is 0).
    pub terminal: bool,
}

impl Sequence {
    /// Steps in the sequence.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether it holds no step.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// What one update measured (CleanRL's `losses/*`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Policy loss of the last epoch.
    pub policy_loss: f32,
    /// Value loss of the last epoch.
    pub value_loss: f32,
    /// Mean entropy over valid steps, last epoch.
    pub entropy: f32,
    /// Approximate KL of the last epoch.
    pub approx_kl: f32,
    /// Clip fraction of the last epoch.
    pub clipfrac: f32,
}

impl UpdateStats {
    /// The five figures' bits, in field order (a checkpoint's form; exact comparisons).
    pub fn to_bits(&self) -> [u32; 5] {
        [
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clipfrac,
        ]
        .map(f32::to_bits)
    }
}

/// What one update computed for one of its sequences before its epochs: the figures behind
/// its advantages (`isa train --update-log` writes them).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SequenceReport {
    /// Steps (0: an empty sequence, which the update leaves out).
    pub len: usize,
    /// Whether it ended on a true terminal state.
    pub terminal: bool,
    /// The sum of its rewards.
    pub reward_sum: f32,
    /// The largest reward (0 for an empty sequence).
    pub reward_max: f32,
    /// The critic's value at its first step at this update (what its GAE used), in return
    /// units.
    pub value_first: f32,
    /// The critic's value at its first step when it was played (up to
    /// `buffer_episodes / episodes_per_update - 1` updates before), in return units.
    pub value_first_acting: f32,
    /// The GAE lambda-return at its first step, in return units.
    pub return_first: f32,
    /// The normalised advantage at its first step.
    pub advantage_first: f32,
    /// The mean normalised advantage over its steps.
    pub advantage_mean: f32,
}

/// What the last update computed before its epochs: the value normaliser's mean and standard
/// deviation it started from, and each sequence's figures, in the order the update got them.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct UpdateReport {
    /// The value normaliser's (mean, standard deviation) before the update's returns.
    pub value_norm: (f64, f64),
    /// One per sequence given to the update.
    pub sequences: Vec<SequenceReport>,
}

/// An actor, a critic (separate networks, each shared by all agents), their Adam optimisers
/// ([`crate::adam::Adam`], candle-nn's `AdamW` update with its state exposed) and the value
/// normaliser.
pub struct Learner {
    /// Actor parameters.
    pub actor_vars: VarMap,
    /// Critic parameters.
    pub critic_vars: VarMap,
    /// The actor.
    pub actor: RecurrentNet,
    /// The critic.
    pub critic: RecurrentNet,
    /// The actor's optimiser (its state is in the open for checkpoints).
    pub actor_opt: Adam,
    /// The critic's optimiser.
    pub critic_opt: Adam,
    /// Running statistics of the value targets.
    pub value_norm: ValueNorm,
    actor_work: Arc<Mutex<Workspace>>,
    critic_work: Arc<Mutex<Workspace>>,
    /// Whether the critic reads each sequence's `critic_inputs` (centralised) rather than its
    /// `inputs`.
    central: bool,
    /// The last update's batch, whose buffers the next update refills.
    update_data: Option<Arc<UpdateBatch>>,
    /// What the last update computed before its epochs.
    last_report: UpdateReport,
    n_actions: usize,
    device: Device,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner")
            .field("actor", &self.actor.shape())
            .field("critic", &self.critic.shape())
            .field("value_norm", &self.value_norm)
            .finish()
    }
}

impl Learner {
    /// A fresh learner for inputs of `input` features, `n_actions` actions and hidden size
    /// `hidden`, initialised from `rng`; the critic reads the actor's input (IPPO's
    /// decentralised V(tau_i)).
    pub fn new(
        input: usize,
        hidden: usize,
        n_actions: usize,
        learning_rate: f64,
        adam_eps: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        let (lr, eps) = (learning_rate, adam_eps);
        Self::with_critic(input, None, hidden, n_actions, lr, eps, rng)
    }

    /// [`Learner::new`], with `critic_input` `Some(width)` a centralised critic (MAPPO's V(s))
    /// that reads `width` features of its own, each sequence's [`Sequence::critic_inputs`];
    /// `None` is [`Learner::new`]'s. The actor and the critic draw their weights from `rng`
    /// in the same order either way.
    pub fn with_critic(
        input: usize,
        critic_input: Option<usize>,
        hidden: usize,
        n_actions: usize,
        learning_rate: f64,
        adam_eps: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let mut actor_vars = VarMap::new();
        let mut critic_vars = VarMap::new();
        let actor = RecurrentNet::new(
            &mut actor_vars,
            "actor",
            NetShape {
                input,
                hidden,
                output: n_actions,
            },
            0.01,
            rng,
            &device,
        )?;
        let critic = RecurrentNet::new(
            &mut critic_vars,
            "critic",
            NetShape {
                input: critic_input.unwrap_or(input),
                hidden,
                output: 1,
            },
            1.0,
            rng,
            &device,
        )?;
        let params = ParamsAdamW {
            lr: learning_rate,
            eps: adam_eps,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        };
        Ok(Learner {
            actor_opt: Adam::new(&actor_vars, params.clone())?,
            critic_opt: Adam::new(&critic_vars, params)?,
            actor_vars,
            critic_vars,
            actor,
            critic,
            value_norm: ValueNorm::default(),
            actor_work: Arc::default(),
            critic_work: Arc::default(),
            central: critic_input.is_some(),
            update_data: None,
            last_report: UpdateReport::default(),
            n_actions,
            device,
        })
    }

    /// Sets this learner's actor to `from`'s: every actor parameter copied, but the input
    /// layer's weights, of which `from`'s columns fill the first ones and the rest (inputs
    /// `from` does not have, appended after its own) are 0, so that the two actors give the
    /// same logits on the inputs they share. The critic and the optimisers are left alone.
    /// Shapes that do not fit (another hidden size, fewer inputs) are an error.
    pub fn warm_start_actor(&mut self, from: &Learner) -> Result<()> {
        let ours: std::collections::HashMap<String, Vec<usize>> = named_tensors(&self.actor_vars)?
            .into_iter()
            .map(|(name, t)| (name, t.dims().to_vec()))
            .collect();
        for (name, t) in named_tensors(&from.actor_vars)? {
            let Some(dims) = ours.get(&name) else {
                bail!("warm start: the actor has no parameter `{name}`");
            };
            // The input layer: `from`'s columns first, the inputs it lacks weighted 0.
            let value = match (name.as_str(), t.dims(), dims.as_slice()) {
                ("actor.fc.weight", &[h, narrow], &[h2, wide]) if h == h2 && narrow < wide => {
                    let zeros =
                        candle_core::Tensor::zeros((h, wide - narrow), t.dtype(), t.device())?;
                    candle_core::Tensor::cat(&[&t, &zeros], 1)?
                }
                _ => t,
            };
            if value.dims() != dims.as_slice() {
                bail!(
                    "warm start: `{name}` of shape {:?} does not fit {dims:?}",
                    value.dims()
                );
            }
            self.actor_vars.set_one(&name, value)?;
        }
        Ok(())
    }

    /// The device tensors live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The centralised critic's input width (each sequence's [`Sequence::critic_inputs`]), or
    /// `None` when the critic reads the actor's input.
    pub fn critic_input(&self) -> Option<usize> {
        self.central.then(|| self.critic.shape().input)
    }

    /// Writes the actor's and the critic's parameters to one policy file
    /// ([`crate::weights::save`]: with their checksum, every value finite), under their
    /// registered names (`actor.fc.weight`, ..., `critic.head.bias`), atomically.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        let mut tensors = std::collections::HashMap::new();
        for vars in [&self.actor_vars, &self.critic_vars] {
            tensors.extend(named_tensors(vars)?);
        }
        crate::weights::save(path, &tensors)
    }

    /// One PPO update on `sequences` (each one agent's episode): GAE on the current critic's
    /// values of every sequence ([`Learner::values_now`]), advantage normalisation over real
    /// steps, value-target normalisation, then
    /// `update_epochs` full-batch epochs of the clipped losses with Adam and a gradient-norm
    /// clip per network. Each network's loss is one fused op ([`crate::fused::objective`]).
    /// A NaN in a loss stops with an error.
    pub fn update<S: Borrow<Sequence>>(
        &mut self,
        sequences: &[S],
        p: &PpoParams,
    ) -> Result<UpdateStats> {
        self.check(sequences)?;
        let a_n = self.n_actions;
        // Longest first, empty sequences left out: the kernel's layout.
        let mut indexed: Vec<(usize, &Sequence)> = sequences
            .iter()
            .map(Borrow::borrow)
            .enumerate()
            .filter(|(_, s)| !s.is_empty())
            .collect();
        indexed.sort_by_key(|(_, s)| std::cmp::Reverse(s.len()));
        if indexed.is_empty() {
            bail!("update: no steps to train on");
        }
        let order: Vec<&Sequence> = indexed.iter().map(|&(_, s)| s).collect();
        let value_norm = self.value_norm.mean_var();
        let values = self.values_now(&order)?;
        let (batch, reports) = self.batch_of(&order, &values, p)?;
        let data = Arc::new(batch);
        let mut sequences_report = vec![SequenceReport::default(); sequences.len()];
        for (&(k, _), r) in indexed.iter().zip(reports) {
            sequences_report[k] = r;
        }
        self.last_report = UpdateReport {
            value_norm: (value_norm.0, value_norm.1.sqrt()),
            sequences: sequences_report,
        };
        let actor_loss = Loss::Actor {
            n_actions: a_n,
            clip: p.clip_coef as f32,
            ent_coef: p.ent_coef as f32,
        };
        let critic_loss = Loss::Critic {
            clip: p.clip_coef as f32,
        };

        let mut stats = UpdateStats::default();
        lock(&self.actor_work)?.pass_seconds = 0.0;
        lock(&self.critic_work)?.pass_seconds = 0.0;
        for _ in 0..p.update_epochs {
            let la = objective(
                &self.actor.flat_parameters()?,
                self.actor.dims(),
                actor_loss,
                &data,
                &self.actor_work,
                p.threads,
            )?;
            let lc = objective(
                &self.critic.flat_parameters()?,
                self.critic.dims(),
                critic_loss,
                &data,
                &self.critic_work,
                p.threads,
            )?;
            let (actor, value_loss) = {
                let a = lock(&self.actor_work)?;
                (a.actor, lock(&self.critic_work)?.loss)
            };
            let total = actor.policy_loss - p.ent_coef * actor.entropy + p.vf_coef * value_loss;
            if !total.is_finite() {
                bail!(
                    "the PPO loss is {total} (policy {}, value {value_loss}): stopping",
                    actor.policy_loss
                );
            }
            let loss = (la + (lc * p.vf_coef)?)?;
            let mut grads = loss.backward()?;
            // In name order (the optimisers'), so that the norm's sum is the same every run.
            clip_grad_norm(&mut grads, self.actor_opt.vars(), p.max_grad_norm)?;
            clip_grad_norm(&mut grads, self.critic_opt.vars(), p.max_grad_norm)?;
            self.actor_opt.step(&grads)?;
            self.critic_opt.step(&grads)?;
            stats = UpdateStats {
                policy_loss: actor.policy_loss as f32,
                value_loss: value_loss as f32,
                entropy: actor.entropy as f32,
                approx_kl: actor.approx_kl as f32,
                clipfrac: actor.clipfrac as f32,
            };
        }
        self.update_data = Some(data);
        Ok(stats)
    }

    /// The current critic's values (in return units) at every step of `order` (non-empty
    /// sequences, longest first), each sequence unrolled from a zero hidden state, all in
    /// one batch.
    ///
    /// The update trains on the most recent `buffer_episodes` episodes, so an episode is in
    /// up to `buffer_episodes / episodes_per_update` updates (8 for the presets); GAE on the
    /// values stored when it was played would take its advantages and targets from a critic
    /// of up to 7 updates before. On 2s_vs_1sc that critic, grown optimistic while the team
    /// won, gave the losses that followed advantages too low for the current one and, with
    /// each loss's actions pushed down, the wins found were lost again (issue 14's
    /// investigation, host-trainer/README.md). The stored values stay the values when acting
    /// (the update log's `value_first_acting`); the clip of the value loss is taken around
    /// these, the values before this update, as PPO's is.
    pub fn values_now(&self, order: &[&Sequence]) -> Result<Vec<Vec<f32>>> {
        let width = self.critic.shape().input;
        let mut out: Vec<Vec<f32>> = order.iter().map(|s| Vec::with_capacity(s.len())).collect();
        let Some(longest) = order.first().map(|s| s.len()) else {
            return Ok(out);
        };
        let mut h = self.critic.zero_hidden(order.len())?;
        let mut x = Vec::new();
        for t in 0..longest {
            // Longest first: the sequences still running at step t are a prefix.
            let n = order.iter().take_while(|s| s.len() > t).count();
            x.clear();
            for s in &order[..n] {
                let inputs = if self.central {
                    &s.critic_inputs
                } else {
                    &s.inputs
                };
                x.extend_from_slice(&inputs[t * width..(t + 1) * width]);
            }
            let xt = candle_core::Tensor::from_slice(&x, (n, width), &self.device)?;
            let (v, h_next) = self.critic.step(&xt, &h.narrow(0, 0, n)?)?;
            for (k, v) in v.flatten_all()?.to_vec1::<f32>()?.into_iter().enumerate() {
                out[k].push(self.value_norm.denormalize(v));
            }
            h = h_next;
        }
        Ok(out)
    }

    /// Refuses sequences whose parts disagree in length (a centralised critic's inputs too;
    /// without one, `critic_inputs` is empty) or that hold an action the policy does not
    /// have.
    fn check<S: Borrow<Sequence>>(&self, sequences: &[S]) -> Result<()> {
        let input = self.actor.shape().input;
        let critic_input = self.critic_input().unwrap_or(0);
        let a_n = self.n_actions;
        for (k, s) in sequences.iter().enumerate() {
            let s = s.borrow();
            let len = s.len();
            if s.inputs.len() != len * input
                || s.critic_inputs.len() != len * critic_input
                || s.avail.len() != len * a_n
                || s.log_probs.len() != len
                || s.values.len() != len
                || s.rewards.len() != len
            {
                bail!("update: sequence {k} has inconsistent lengths");
            }
            if let Some(&a) = s.actions.iter().find(|&&a| a as usize >= a_n) {
                bail!("update: sequence {k} holds action {a}, the policy has {a_n}");
            }
        }
        Ok(())
    }

    /// The update's batch of `order` (non-empty sequences, longest first) in the previous
    /// update's buffers: GAE per sequence, advantages normalised over every real step, the
    /// value normaliser updated with the returns, and every cell's targets in the current
    /// normalised units; with each sequence's report, in `order`.
    fn batch_of(
        &mut self,
        order: &[&Sequence],
        values: &[Vec<f32>],
        p: &PpoParams,
    ) -> Result<(UpdateBatch, Vec<SequenceReport>)> {
        let input = self.actor.shape().input;
        let a_n = self.n_actions;
        let inputs: Vec<&[f32]> = order.iter().map(|s| s.inputs.as_slice()).collect();
        let critic_inputs: Vec<&[f32]> = order.iter().map(|s| s.critic_inputs.as_slice()).collect();
        let critic = self.critic_input().map(|w| (w, critic_inputs.as_slice()));
        // The previous update's buffers, refilled (the ops holding them are gone by now).
        let mut data = self
            .update_data
            .take()
            .and_then(|d| Arc::try_unwrap(d).ok())
            .unwrap_or_else(|| UpdateBatch::empty(input));
        data.refill(input, a_n, p.chunk, &inputs, critic)
            .map_err(crate::Error::Message)?;
        // GAE per sequence, then advantages normalised over every real step.
        let mut advantages: Vec<Vec<f32>> = Vec::with_capacity(order.len());
        let mut returns: Vec<Vec<f32>> = Vec::with_capacity(order.len());
        for (s, values) in order.iter().zip(values) {
            let len = s.len();
            let (mut adv, mut ret) = (vec![0.0f32; len], vec![0.0f32; len]);
            let bootstrap = if s.terminal { 0.0 } else { s.bootstrap };
            gae(
                &s.rewards,
                values,
                bootstrap,
                p.gamma,
                p.gae_lambda,
                &mut adv,
                &mut ret,
            )?;
            advantages.push(adv);
            returns.push(ret);
        }
        let mut flat_adv: Vec<f32> = advantages.iter().flatten().copied().collect();
        let all_real = vec![true; flat_adv.len()];
        normalize_advantages(&mut flat_adv, &all_real)?;
        let flat_ret: Vec<f32> = returns.iter().flatten().copied().collect();
        self.value_norm.update(&flat_ret);

        // Into the chunks' `[t][b]` layout; targets and the clip's reference values in the
        // current normalised units.
        let mut at = 0;
        for (k, (s, values)) in order.iter().zip(values).enumerate() {
            for (t, &value) in values.iter().enumerate().take(s.len()) {
                let cell = CellTargets {
                    action: s.actions[t],
                    avail: &s.avail[t * a_n..(t + 1) * a_n],
                    old_log_prob: s.log_probs[t],
                    advantage: flat_adv[at],
                    old_value: self.value_norm.normalize(value),
                    ret: self.value_norm.normalize(flat_ret[at]),
                };
                data.set(k, t, cell).map_err(crate::Error::Message)?;
                at += 1;
            }
        }
        let mut reports = Vec::with_capacity(order.len());
        let mut at = 0;
        for ((s, ret), values) in order.iter().zip(&returns).zip(values) {
            let len = s.len();
            let adv = &flat_adv[at..at + len];
            reports.push(SequenceReport {
                len,
                terminal: s.terminal,
                reward_sum: s.rewards.iter().sum(),
                reward_max: s.rewards.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                value_first: values[0],
                value_first_acting: s.values[0],
                return_first: ret[0],
                advantage_first: adv[0],
                advantage_mean: adv.iter().sum::<f32>() / len as f32,
            });
            at += len;
        }
        Ok((data, reports))
    }

    /// What the last update computed before its epochs (empty before the first).
    pub fn last_report(&self) -> &UpdateReport {
        &self.last_report
    }

    /// Of the last update: the wall time of the chunks' passes (the part its threads share),
    /// both networks and every epoch, and each chunk's cells.
    pub fn last_update_passes(&self) -> Result<(f64, Vec<usize>)> {
        let seconds = lock(&self.actor_work)?.pass_seconds + lock(&self.critic_work)?.pass_seconds;
        let cells = self
            .update_data
            .as_ref()
            .map_or_else(Vec::new, |d| d.chunk_cells());
        Ok((seconds, cells))
    }
}

fn lock(work: &Mutex<Workspace>) -> Result<std::sync::MutexGuard<'_, Workspace>> {
    work.lock()
        .map_err(|_| err!("a PPO workspace lock was poisoned"))
}

/// Scales the gradients of `vars` in `grads` so that their joint L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_grad_norm(grads: &mut GradStore, vars: &[Var], max_norm: f64) -> Result<f64> {
    let mut total = 0.0f64;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            total += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    let norm = total.sqrt();
    let scale = max_norm / (norm + 1e-6);
    if scale < 1.0 {
        for v in vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                let scaled = (g * scale)?;
                grads.insert(v.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}

/// Every parameter of `vars`, by its registered name (the tensors share the variables'
/// storage).
pub fn named_tensors(vars: &VarMap) -> Result<Vec<(String, candle_core::Tensor)>> {
    Ok(vars
        .data()
        .lock()
        .map_err(|_| err!("a parameter lock was poisoned"))?
        .iter()
        .map(|(name, var)| (name.clone(), var.as_tensor().clone()))
        .collect())
}
