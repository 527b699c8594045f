//! A policy being trained: its IPPO learner and its buffer of finished episodes.

use std::collections::VecDeque;

use candle_core::Tensor;
use isa_core::rng::Rng;
use serde::{Deserialize, Serialize};

use super::checkpoint::{Reader, Tensors};
use crate::config::TrainConfig;
use crate::error::{bail, err, Context, Result};
use crate::input::Features;
use crate::ppo::{Learner, PpoParams, Sequence, UpdateStats, ValueNorm};

/// A policy being trained: its learner and its buffer of finished episodes.
pub(super) struct Trainee {
    pub(super) learner: Learner,
    pub(super) with_goal: bool,
    /// Finished episodes, each one `Sequence` per agent, newest last.
    pub(super) episodes: VecDeque<Vec<Sequence>>,
    pub(super) new_episodes: usize,
    pub(super) last: UpdateStats,
    /// The new episodes the last update saw (the newest of `episodes`).
    pub(super) last_new_episodes: usize,
}

impl Trainee {
    /// A fresh learner for the exploration policy, or (`with_goal`) the goal-conditioned one;
    /// its critic centralised (on [`Features::central_width`] inputs) for MAPPO.
    pub(super) fn new(
        features: &Features,
        cfg: &TrainConfig,
        with_goal: bool,
        rng: &mut Rng,
    ) -> Result<Self> {
        let (input, lr, eps) = (features.width(with_goal), cfg.learning_rate, cfg.adam_eps);
        let (hidden, n_actions) = (cfg.hidden, features.n_actions);
        let critic_input = cfg.algo.central_critic().then(|| features.central_width());
        let learner = Learner::with_critic(input, critic_input, hidden, n_actions, lr, eps, rng)?;
        Ok(Trainee {
            learner,
            with_goal,
            episodes: VecDeque::new(),
            new_episodes: 0,
            last: UpdateStats::default(),
            last_new_episodes: 0,
        })
    }

    pub(super) fn push(&mut self, episode: Vec<Sequence>, cfg: &TrainConfig) {
        self.episodes.push_back(episode);
        while self.episodes.len() > cfg.buffer_episodes {
            self.episodes.pop_front();
        }
        self.new_episodes += 1;
    }

    pub(super) fn maybe_update(&mut self, p: &PpoParams, cfg: &TrainConfig) -> Result<bool> {
        if self.new_episodes < cfg.episodes_per_update {
            return Ok(false);
        }
        self.update(p)?;
        Ok(true)
    }

    /// One PPO update on every buffered episode.
    pub(super) fn update(&mut self, p: &PpoParams) -> Result<()> {
        let seqs: Vec<&Sequence> = self.episodes.iter().flatten().collect();
        self.last = self.learner.update(&seqs, p)?;
        self.last_new_episodes = self.new_episodes;
        self.new_episodes = 0;
        Ok(())
    }

    /// The (step, agent) cells of the buffered episodes: what an update trains on.
    pub(super) fn buffered_steps(&self) -> usize {
        self.episodes.iter().flatten().map(Sequence::len).sum()
    }

    /// Puts the learner (`actor.*`, `critic.*`, `adam.m.*`, `adam.v.*`) and the episode
    /// buffer (`episodes.*`) into `t`; the rest of its state is the record returned.
    pub(super) fn save(&self, t: &mut Tensors) -> Result<TraineeRecord> {
        let learner = &self.learner;
        for vars in [&learner.actor_vars, &learner.critic_vars] {
            let data = vars
                .data()
                .lock()
                .map_err(|_| err!("a parameter lock was poisoned"))?;
            for (name, var) in data.iter() {
                t.tensor(name.clone(), var.as_tensor())?;
                let shape = var.dims().to_vec();
                let opt = if name.starts_with("actor.") {
                    &learner.actor_opt
                } else {
                    &learner.critic_opt
                };
                let (_, m, v) = opt
                    .moments()
                    .find(|(n, _, _)| n == name)
                    .with_context(|| format!("no Adam moments for {name}"))?;
                t.f32(format!("adam.m.{name}"), shape.clone(), m);
                t.f32(format!("adam.v.{name}"), shape, v);
            }
        }
        t.sequences("episodes", self.episodes.iter().flatten());
        let shape = learner.actor.shape();
        Ok(TraineeRecord {
            with_goal: self.with_goal,
            input: shape.input,
            hidden: shape.hidden,
            n_actions: shape.output,
            actor_adam_steps: learner.actor_opt.step_count(),
            critic_adam_steps: learner.critic_opt.step_count(),
            value_norm: learner.value_norm.into(),
            episodes: self.episodes.len(),
            new_episodes: self.new_episodes,
            last: self.last.into(),
        })
    }

    /// The trainee a checkpoint holds (`rec` and its tensors), for a run of `features` and
    /// `cfg`: a fresh learner of the checkpoint's kind, then its parameters, optimiser state,
    /// value statistics and episodes.
    pub(super) fn restore(
        r: &Reader<'_>,
        rec: &TraineeRecord,
        features: &Features,
        cfg: &TrainConfig,
    ) -> Result<Self> {
        // The generator that draws a fresh learner's weights is the run's, restored on its
        // own: this draw is thrown away.
        let mut scratch = Rng::new(0);
        let mut trainee = Trainee::new(features, cfg, rec.with_goal, &mut scratch)?;
        let shape = trainee.learner.actor.shape();
        if (shape.input, shape.hidden, shape.output) != (rec.input, rec.hidden, rec.n_actions) {
            bail!(
                "the checkpoint's networks have input {}, hidden {} and {} actions, this \
                 run's have {}, {} and {}",
                rec.input,
                rec.hidden,
                rec.n_actions,
                shape.input,
                shape.hidden,
                shape.output
            );
        }
        let learner = &mut trainee.learner;
        let dev = learner.device().clone();
        for vars in [&mut learner.actor_vars, &mut learner.critic_vars] {
            let names: Vec<(String, Vec<usize>)> = vars
                .data()
                .lock()
                .map_err(|_| err!("a parameter lock was poisoned"))?
                .iter()
                .map(|(k, v)| (k.clone(), v.dims().to_vec()))
                .collect();
            for (name, shape) in names {
                let values = r.f32(&name, &shape)?;
                vars.set_one(&name, Tensor::from_vec(values, shape, &dev)?)?;
            }
        }
        for (opt, steps) in [
            (&mut learner.actor_opt, rec.actor_adam_steps),
            (&mut learner.critic_opt, rec.critic_adam_steps),
        ] {
            opt.set_state(steps, |name| {
                Ok((
                    r.f32_flat(&format!("adam.m.{name}"))?,
                    r.f32_flat(&format!("adam.v.{name}"))?,
                ))
            })?;
        }
        learner.value_norm = rec.value_norm.into();
        let n = features.n_agents;
        let widths = (shape.input, trainee.learner.critic_input().unwrap_or(0));
        let seqs = r.sequences("episodes", rec.episodes * n, widths, shape.output)?;
        trainee.episodes = seqs.chunks(n.max(1)).map(|c| c.to_vec()).collect();
        trainee.new_episodes = rec.new_episodes;
        trainee.last = rec.last.into();
        Ok(trainee)
    }
}

/// A checkpoint's record of a [`Trainee`] beside its tensors.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct TraineeRecord {
    with_goal: bool,
    /// Network input width, hidden size and actions.
    input: usize,
    hidden: usize,
    n_actions: usize,
    actor_adam_steps: usize,
    critic_adam_steps: usize,
    value_norm: ValueNormBits,
    /// Finished episodes in the buffer.
    episodes: usize,
    new_episodes: usize,
    last: UpdateStatsBits,
}

/// [`ValueNorm`]'s statistics, bit for bit; stored as `[beta, mean, mean square, debiasing
/// term]`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(from = "[u64; 4]", into = "[u64; 4]")]
struct ValueNormBits {
    beta: f64,
    running_mean: f64,
    running_mean_sq: f64,
    debiasing_term: f64,
}

impl From<ValueNorm> for ValueNormBits {
    fn from(v: ValueNorm) -> Self {
        let [running_mean, running_mean_sq, debiasing_term] = v.to_parts();
        ValueNormBits {
            beta: v.beta,
            running_mean,
            running_mean_sq,
            debiasing_term,
        }
    }
}

impl From<ValueNormBits> for ValueNorm {
    fn from(v: ValueNormBits) -> Self {
        ValueNorm::from_parts(
            v.beta,
            [v.running_mean, v.running_mean_sq, v.debiasing_term],
        )
    }
}

impl From<[u64; 4]> for ValueNormBits {
    fn from(bits: [u64; 4]) -> Self {
        let [beta, running_mean, running_mean_sq, debiasing_term] = bits.map(f64::from_bits);
        ValueNormBits {
            beta,
            running_mean,
            running_mean_sq,
            debiasing_term,
        }
    }
}

impl From<ValueNormBits> for [u64; 4] {
    fn from(v: ValueNormBits) -> Self {
        [v.beta, v.running_mean, v.running_mean_sq, v.debiasing_term].map(f64::to_bits)
    }
}

/// The last update's [`UpdateStats`], bit for bit; stored as `[policy loss, value loss,
/// entropy, approx KL, clip fraction]`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(from = "[u32; 5]", into = "[u32; 5]")]
struct UpdateStatsBits(UpdateStats);

impl From<UpdateStats> for UpdateStatsBits {
    fn from(s: UpdateStats) -> Self {
        UpdateStatsBits(s)
    }
}

impl From<UpdateStatsBits> for UpdateStats {
    fn from(UpdateStatsBits(s): UpdateStatsBits) -> Self {
        s
    }
}

impl From<[u32; 5]> for UpdateStatsBits {
    fn from(bits: [u32; 5]) -> Self {
        let [policy_loss, value_loss, entropy, approx_kl, clipfrac] = bits.map(f32::from_bits);
        UpdateStatsBits(UpdateStats {
            policy_loss,
            value_loss,
            entropy,
            approx_kl,
            clipfrac,
        })
    }
}

impl From<UpdateStatsBits> for [u32; 5] {
    fn from(UpdateStatsBits(s): UpdateStatsBits) -> Self {
        s.to_bits()
    }
}
