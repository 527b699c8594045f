//! QMIX's learner (pymarl2's `NQLearner`, `src/learners/nq_learner.py`): the agent network
//! shared by all agents, the mixer, their target copies, one Adam over both, and the learner
//! step on a batch of episodes.
//!
//! The agent network is the trainer's [`RecurrentNet`] under the name `actor` (so a QMIX run's
//! policy file is read by `isa eval` and `isa export` as a PPO actor's): its Q-values are the
//! head's outputs, and the greedy action (the highest Q among the available actions) is the
//! `.isa` policy's (the highest logit among them). Its input is pymarl2's: the observation,
//! the previous action one-hot and the agent id one-hot (`obs_last_action`, `obs_agent_id`).
//! Its weights start as PyTorch's defaults, as pymarl2's `n_rnn` agent with its default
//! `use_orthogonal = False` (`n_rnn_agent.py`'s getattr default; qmix.yaml does not set it) (`nn.Linear`: uniform in +-1/sqrt(fan_in); `nn.GRUCell`: uniform in
//! +-1/sqrt(H)). It differs from that agent in one way, an option pymarl2 itself has
//! (`use_layer_norm`, default False in `n_rnn_agent.py`): the LayerNorm on the GRU output feeding the head,
//! because the `.isa` format's network is Linear+ReLU, GRUCell, LayerNorm, Linear and the
//! firmware runs it as it is (the carried hidden state is the raw GRU output, as pymarl2's).

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use candle_nn::{ParamsAdamW, VarMap};
use isa_core::rng::Rng;

use super::buffer::Episode;
use super::maths::{batch_masks, double_q_max, td_lambda_targets};
use super::mixer::{Mixer, MixerShape};
use super::{QmixConfig, ADAM_EPS};
use crate::adam::Adam;
use crate::error::{bail, err, Context, Result};
use crate::input::Features;
use crate::net::{NetShape, RecurrentNet};
use crate::ppo::named_tensors;

/// The settings of a learner step.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerParams {
    /// Discount (`gamma`).
    pub gamma: f32,
    /// Gradient-norm clip over every parameter at once (`grad_norm_clip`).
    pub max_grad_norm: f64,
    /// QMIX's own keys.
    pub qmix: QmixConfig,
}

/// The agent network, the mixer and their targets, with Adam.
pub struct QLearner {
    /// The online parameters: `actor.*` (the agent network) and `mixer.*`.
    pub vars: VarMap,
    /// The target parameters, under the same names.
    pub target_vars: VarMap,
    /// The agent network.
    pub agent: RecurrentNet,
    target_agent: RecurrentNet,
    mixer: Mixer,
    target_mixer: Mixer,
    /// Adam over every online parameter.
    pub opt: Adam,
    features: Features,
    state_dim: usize,
    params: LearnerParams,
    /// The episode count at the last target update (pymarl2's `last_target_update_episode`).
    pub last_target_update_episode: usize,
    dev: Device,
}

/// A batch of episodes laid out for the networks, padded to its longest episode's `t` steps.
struct Batch {
    b: usize,
    t: usize,
    /// Agent inputs `(b * n, t + 1, width)`, rows episode-major then agent.
    x: Tensor,
    /// Availability, `(b * n, t + 1, a)` flattened (padding: none available).
    avail: Vec<f32>,
    /// Actions taken `(b * n, t, 1)` (padding: 0).
    actions: Tensor,
    /// States `(b, t + 1, S)`.
    states: Tensor,
    rewards: Vec<f32>,
    terminated: Vec<f32>,
    mask: Vec<f32>,
}

impl QLearner {
    /// A fresh learner for the agents of `features` (no goal), states of `state_dim` values and
    /// hidden size `hidden`, its weights drawn from `rng`; the targets start as copies.
    pub fn new(
        features: &Features,
        state_dim: usize,
        hidden: usize,
        params: LearnerParams,
        rng: &mut Rng,
    ) -> Result<Self> {
        let dev = Device::Cpu;
        let net = NetShape {
            input: features.width(false),
            hidden,
            output: features.n_actions,
        };
        let mix = MixerShape {
            agents: features.n_agents,
            state: state_dim,
            embed: params.qmix.mixing_embed,
            hypernet: params.qmix.hypernet_embed,
        };
        let mut vars = VarMap::new();
        // The trainer's orthogonal draws are thrown away: PyTorch's defaults replace them.
        let agent = RecurrentNet::new(&mut vars, "actor", net, 1.0, &mut Rng::new(0), &dev)?;
        torch_default_init(&vars, net, rng)?;
        let mixer = Mixer::new(&mut vars, "mixer", mix, rng, &dev)?;
        // The targets' own draws are thrown away: they start as copies of the online nets.
        let mut scratch = Rng::new(0);
        let mut target_vars = VarMap::new();
        let target_agent =
            RecurrentNet::new(&mut target_vars, "actor", net, 1.0, &mut scratch, &dev)?;
        let target_mixer = Mixer::new(&mut target_vars, "mixer", mix, &mut scratch, &dev)?;
        let opt = Adam::new(
            &vars,
            ParamsAdamW {
                lr: params.qmix.learning_rate,
                beta1: 0.9,
                beta2: 0.999,
                eps: ADAM_EPS,
                weight_decay: 0.0,
            },
        )?;
        let mut learner = QLearner {
            vars,
            target_vars,
            agent,
            target_agent,
            mixer,
            target_mixer,
            opt,
            features: *features,
            state_dim,
            params,
            last_target_update_episode: 0,
            dev,
        };
        learner.update_targets()?;
        Ok(learner)
    }

    /// The device of the networks.
    pub fn device(&self) -> &Device {
        &self.dev
    }

    /// Copies the online parameters into the targets (pymarl2's `_update_targets`).
    pub fn update_targets(&mut self) -> Result<()> {
        copy_vars(&self.vars, &self.target_vars)
    }

    /// The agent network's parameters by name (`actor.*`): a policy file's tensors.
    pub fn policy_tensors(&self) -> Result<HashMap<String, Tensor>> {
        Ok(named_tensors(&self.vars)?
            .into_iter()
            .filter(|(k, _)| k.starts_with("actor."))
            .collect())
    }

    /// One learner step on `episodes` (pymarl2's `NQLearner.train`), the `episode_num`-th
    /// episode played so far: the masked mean of 0.5 (Q_tot - y)^2 with y the TD(lambda)
    /// targets of the target mixer on the double-Q values, one Adam step after a gradient-norm
    /// clip over every parameter, the targets updated when `target_update_episodes` have
    /// passed since the last update. Returns the loss; a loss that is not finite is an error.
    pub fn train(&mut self, episodes: &[&Episode], episode_num: usize) -> Result<f32> {
        let batch = self.batch(episodes)?;
        let loss = self.td_loss(&batch)?;
        let value = loss.to_scalar::<f32>()?;
        if !value.is_finite() {
            bail!("the TD loss is {value}");
        }
        let mut grads = loss.backward()?;
        crate::ppo::clip_grad_norm(&mut grads, self.opt.vars(), self.params.max_grad_norm)?;
        self.opt.step(&grads)?;
        let interval = self.params.qmix.target_update_episodes;
        if episode_num.saturating_sub(self.last_target_update_episode) >= interval {
            self.update_targets()?;
            self.last_target_update_episode = episode_num;
        }
        Ok(value)
    }

    /// The masked TD loss of `batch` (differentiable in the online parameters).
    fn td_loss(&self, batch: &Batch) -> Result<Tensor> {
        let (n, a) = (self.features.n_agents, self.features.n_actions);
        let (b, t, s) = (batch.b, batch.t, self.state_dim);
        let q = self.agent.unroll_stepwise(&batch.x)?;
        let q_target = self.target_agent.unroll_stepwise(&batch.x)?.detach();
        // Double Q: the online net's argmax over available actions, valued by the target net.
        let flat = |x: &Tensor| -> Result<Vec<f32>> { Ok(x.detach().flatten_all()?.to_vec1()?) };
        let best = double_q_max(&flat(&q)?, &flat(&q_target)?, &batch.avail, a)?;
        // (e, i, k) -> (e, k, i): the mixer's rows are (episode, step), its columns agents.
        let mut target_max = vec![0.0f32; b * (t + 1) * n];
        for e in 0..b {
            for i in 0..n {
                for k in 0..=t {
                    target_max[(e * (t + 1) + k) * n + i] = best[(e * n + i) * (t + 1) + k];
                }
            }
        }
        let dev = self.device();
        let target_max = Tensor::from_vec(target_max, (b * (t + 1), n), dev)?;
        let all_states = batch.states.reshape((b * (t + 1), s))?;
        let q_tot_target = flat(&self.target_mixer.forward(&target_max, &all_states)?)?;
        let p = &self.params;
        let y = td_lambda_targets(
            &batch.rewards,
            &batch.terminated,
            &batch.mask,
            &q_tot_target,
            (b, t),
            p.gamma,
            p.qmix.td_lambda,
        )?;
        let chosen = q
            .narrow(1, 0, t)?
            .contiguous()?
            .gather(&batch.actions, 2)?
            .reshape((b, n, t))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b * t, n))?;
        let states = batch
            .states
            .narrow(1, 0, t)?
            .contiguous()?
            .reshape((b * t, s))?;
        let q_tot = self.mixer.forward(&chosen, &states)?;
        let y = Tensor::from_vec(y, b * t, dev)?;
        let mask_sum: f32 = batch.mask.iter().sum();
        let mask = Tensor::from_vec(batch.mask.clone(), b * t, dev)?;
        let td = (q_tot - y)?;
        let loss = ((td.sqr()? * 0.5)? * mask)?.sum_all()?;
        Ok((loss / mask_sum.max(1.0) as f64)?)
    }

    /// `episodes` as the networks read them (pymarl2's episode batch, truncated to its longest
    /// episode).
    fn batch(&self, episodes: &[&Episode]) -> Result<Batch> {
        let f = &self.features;
        let (n, a, o, s) = (f.n_agents, f.n_actions, f.obs_dim, self.state_dim);
        let b = episodes.len();
        let t = episodes.iter().map(|e| e.len).max().unwrap_or(0);
        if b == 0 || t == 0 {
            bail!("a learner step needs at least one episode of at least one step");
        }
        let width = f.width(false);
        let mut x = vec![0.0f32; b * n * (t + 1) * width];
        let mut avail = vec![0.0f32; b * n * (t + 1) * a];
        let mut actions = vec![0u32; b * n * t];
        let mut states = vec![0.0f32; b * (t + 1) * s];
        let mut rewards = vec![0.0f32; b * t];
        for (e, ep) in episodes.iter().enumerate() {
            check_episode(ep, n, a, o, s)?;
            for i in 0..n {
                let row = e * n + i;
                for k in 0..=ep.len {
                    let at = (row * (t + 1) + k) * width;
                    x[at..at + o].copy_from_slice(&ep.obs[(k * n + i) * o..(k * n + i + 1) * o]);
                    if k > 0 {
                        x[at + o + ep.actions[(k - 1) * n + i] as usize] = 1.0;
                    }
                    let av = (row * (t + 1) + k) * a;
                    avail[av..av + a]
                        .copy_from_slice(&ep.avail[(k * n + i) * a..(k * n + i + 1) * a]);
                }
                // The agent id on every step, padding too (as pymarl2's `_build_inputs`).
                for k in 0..=t {
                    x[(row * (t + 1) + k) * width + o + a + i] = 1.0;
                }
                for k in 0..ep.len {
                    actions[row * t + k] = ep.actions[k * n + i] as u32;
                }
            }
            let st = e * (t + 1) * s;
            states[st..st + (ep.len + 1) * s].copy_from_slice(&ep.state);
            rewards[e * t..e * t + ep.len].copy_from_slice(&ep.rewards);
        }
        let lens: Vec<(usize, bool)> = episodes.iter().map(|e| (e.len, e.terminal)).collect();
        let (terminated, mask) = batch_masks(&lens, t)?;
        let dev = self.device();
        Ok(Batch {
            b,
            t,
            x: Tensor::from_vec(x, (b * n, t + 1, width), dev)?,
            avail,
            actions: Tensor::from_vec(actions, (b * n, t, 1), dev)?,
            states: Tensor::from_vec(states, (b, t + 1, s), dev)?,
            rewards,
            terminated,
            mask,
        })
    }
}

/// Refuses an episode whose arrays do not fit `n` agents, `a` actions, observations of `o`
/// and states of `s` values.
fn check_episode(ep: &Episode, n: usize, a: usize, o: usize, s: usize) -> Result<()> {
    let l = ep.len;
    let want = [(l + 1) * n * o, (l + 1) * n * a, (l + 1) * s, l * n, l];
    let have = [
        ep.obs.len(),
        ep.avail.len(),
        ep.state.len(),
        ep.actions.len(),
        ep.rewards.len(),
    ];
    if want != have {
        bail!(
            "an episode of {l} steps holds {have:?} observation, availability, state, action and \
             reward values, {want:?} expected"
        );
    }
    if let Some(&bad) = ep.actions.iter().find(|&&x| x as usize >= a) {
        bail!("an episode holds action {bad} of {a}");
    }
    Ok(())
}

/// Draws the agent network's `actor.*` weights and biases as PyTorch initialises `nn.Linear`
/// (uniform in +-1/sqrt(fan_in)) and `nn.GRUCell` (uniform in +-1/sqrt(H)), in the order fc,
/// GRU, head; the LayerNorm keeps weight 1 and bias 0.
fn torch_default_init(vars: &VarMap, net: NetShape, rng: &mut Rng) -> Result<()> {
    let h = net.hidden;
    let params = [
        ("fc.weight", net.input),
        ("fc.bias", net.input),
        ("gru.weight_ih_l0", h),
        ("gru.weight_hh_l0", h),
        ("gru.bias_ih_l0", h),
        ("gru.bias_hh_l0", h),
        ("head.weight", h),
        ("head.bias", h),
    ];
    let data = vars
        .data()
        .lock()
        .map_err(|_| err!("a parameter lock was poisoned"))?;
    for (name, fan_in) in params {
        let var = data
            .get(&format!("actor.{name}"))
            .with_context(|| format!("no parameter actor.{name}"))?;
        let bound = 1.0 / (fan_in as f32).sqrt();
        let values: Vec<f32> = (0..var.elem_count())
            .map(|_| (2.0 * rng.next_f32() - 1.0) * bound)
            .collect();
        var.set(&Tensor::from_vec(values, var.dims(), var.device())?)?;
    }
    Ok(())
}

/// Sets every parameter of `to` from the one of the same name in `from`.
fn copy_vars(from: &VarMap, to: &VarMap) -> Result<()> {
    let from: HashMap<String, Tensor> = named_tensors(from)?.into_iter().collect();
    let to = to
        .data()
        .lock()
        .map_err(|_| err!("a parameter lock was poisoned"))?;
    for (name, var) in to.iter() {
        let t = from
            .get(name)
            .with_context(|| format!("no parameter {name} to copy"))?;
        var.set(&t.copy()?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two agents, two actions, observations of 1 value, states of 2: episodes where the
    /// reward is 1 when both agents take action 1.
    fn toy(len: usize, actions: &[[u8; 2]], terminal: bool) -> Episode {
        let n = 2;
        let rewards = actions
            .iter()
            .map(|a| (a == &[1, 1]) as u8 as f32)
            .collect();
        Episode {
            len,
            obs: (0..(len + 1) * n).map(|k| k as f32 * 0.1).collect(),
            avail: vec![1.0; (len + 1) * n * 2],
            state: (0..(len + 1) * 2).map(|k| (k % 3) as f32).collect(),
            actions: actions.iter().flatten().copied().collect(),
            rewards,
            terminal,
        }
    }

    fn learner(target_every: usize) -> QLearner {
        let features = Features {
            n_agents: 2,
            n_actions: 2,
            obs_dim: 1,
            state_dim: 2,
            goal_len: 0,
        };
        let params = LearnerParams {
            gamma: 0.9,
            max_grad_norm: 10.0,
            qmix: QmixConfig {
                mixing_embed: 4,
                hypernet_embed: 8,
                target_update_episodes: target_every,
                learning_rate: 1e-2,
                ..QmixConfig::default()
            },
        };
        QLearner::new(&features, 2, 8, params, &mut Rng::new(5)).unwrap()
    }

    #[test]
    fn a_learner_step_lowers_the_loss_and_the_targets_wait_their_interval() {
        let mut l = learner(1_000);
        let eps = [
            toy(3, &[[1, 1], [0, 1], [1, 1]], true),
            toy(1, &[[0, 0]], false),
            toy(2, &[[1, 0], [1, 1]], true),
        ];
        let batch: Vec<&Episode> = eps.iter().collect();
        let before = named_tensors(&l.target_vars).unwrap();
        let first = l.train(&batch, 3).unwrap();
        let mut last = first;
        for k in 0..60 {
            last = l.train(&batch, 3 + k).unwrap();
        }
        assert!(last < 0.5 * first, "the loss went from {first} to {last}");
        // No target update before the interval: the targets are still the initial copies.
        let after: HashMap<String, Tensor> =
            named_tensors(&l.target_vars).unwrap().into_iter().collect();
        for (k, v) in before {
            let (x, y) = (
                v.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                after[&k].flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            assert_eq!(x, y, "{k} moved");
        }
        // At the interval they become the online nets.
        l.train(&batch, 2_000).unwrap();
        assert_eq!(l.last_target_update_episode, 2_000);
        let online: HashMap<String, Tensor> = named_tensors(&l.vars).unwrap().into_iter().collect();
        for (k, v) in named_tensors(&l.target_vars).unwrap() {
            assert_eq!(
                v.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                online[&k].flatten_all().unwrap().to_vec1::<f32>().unwrap()
            );
        }
        assert_eq!(l.policy_tensors().unwrap().len(), 10);
    }

    #[test]
    fn a_malformed_episode_is_refused() {
        let mut l = learner(10);
        let mut bad = toy(2, &[[1, 0], [1, 1]], true);
        bad.state.pop();
        assert!(l.train(&[&bad], 1).is_err());
        let mut bad = toy(2, &[[1, 0], [1, 1]], true);
        bad.actions[0] = 7;
        assert!(l.train(&[&bad], 1).is_err());
        assert!(l.train(&[], 1).is_err());
    }
}
