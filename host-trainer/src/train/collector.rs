//! Acting: the parallel environments with their episodes in flight (the rollout of Algorithm
//! 1's phases B and C), and the greedy test episodes.

use std::time::Instant;

use candle_core::Tensor;
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::task::Task;
use serde::{Deserialize, Serialize};

use super::checkpoint::{Reader, Tensors};
use super::isa::{EpisodeGoal, Isa};
use super::phase::Phase;
use super::summary::{Rolling, TimeShares};
use super::trainee::Trainee;
use crate::config::TrainConfig;
use crate::error::{bail, err, Context, Result};
use crate::input::Features;
use crate::kernel::MASKED_LOGIT;
use crate::net::RecurrentNet;
use crate::ppo::{Learner, Sequence};
use crate::task::{make_task, TaskSpec};

/// One environment with its in-flight episode.
struct Slot {
    env: Task,
    /// Each agent's sequence so far.
    seqs: Vec<Sequence>,
    /// Previous action of each agent (for the input), `None` before its first.
    prev: Vec<Option<u8>>,
    /// The global goal of this episode (phase C) and each agent's individual goal and segments.
    goal: Option<EpisodeGoal>,
    /// The seed of this episode's reset (a checkpoint replays the episode from it).
    seed: u64,
}

/// The parallel environments, their episodes in flight and the acting policy's recurrent
/// states.
pub(super) struct Collector {
    slots: Vec<Slot>,
    h_actor: Tensor,
    h_critic: Tensor,
    n: usize,
    n_actions: usize,
    rows: usize,
    state: Vec<f32>,
    next_state: Vec<f32>,
    rewards: Vec<f32>,
}

impl Collector {
    /// `num_envs` fresh environments of `task` with `n` agents, in phase B (no goals).
    pub(super) fn new(
        task: &TaskSpec,
        n: usize,
        n_actions: usize,
        num_envs: usize,
        trainee: &Trainee,
        rng: &mut Rng,
    ) -> Result<Self> {
        let mut slots: Vec<Slot> = (0..num_envs)
            .map(|_| -> Result<Slot> {
                Ok(Slot {
                    env: make_task(task, Some(n))?,
                    seqs: vec![Sequence::default(); n],
                    prev: vec![None; n],
                    goal: None,
                    seed: 0,
                })
            })
            .collect::<Result<_>>()?;
        for s in &mut slots {
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
        }
        let rows = num_envs * n;
        let dims = slots.first().map_or(0, |s| s.env.state_dim());
        Ok(Collector {
            h_actor: trainee.learner.actor.zero_hidden(rows)?,
            h_critic: trainee.learner.critic.zero_hidden(rows)?,
            slots,
            n,
            n_actions,
            rows,
            state: vec![0.0; dims],
            next_state: vec![0.0; dims],
            rewards: vec![0.0; n],
        })
    }

    /// Restarts every environment with a goal for `trainee` (the switch to phase C): partial
    /// episodes are dropped (their steps stay counted), hidden states start from zero.
    pub(super) fn restart(
        &mut self,
        trainee: &Trainee,
        isa: &Isa<'_>,
        features: &Features,
        rng: &mut Rng,
    ) -> Result<()> {
        for s in &mut self.slots {
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
            s.seqs = vec![Sequence::default(); self.n];
            s.prev.fill(None);
            s.goal = Some(isa.draw_goal(rng, features.goal_len)?);
        }
        self.h_actor = trainee.learner.actor.zero_hidden(self.rows)?;
        self.h_critic = trainee.learner.critic.zero_hidden(self.rows)?;
        Ok(())
    }

    /// One step of every environment under `trainee`'s policy, rewarded as `phase` says;
    /// finished episodes go to `trainee`'s buffer. Returns the env steps taken.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn step(
        &mut self,
        trainee: &mut Trainee,
        isa: &mut Isa<'_>,
        features: &Features,
        phase: Phase,
        rng: &mut Rng,
        time: &mut TimeShares,
        train_success: &mut Rolling,
    ) -> Result<usize> {
        let t = Instant::now();
        let acted = self.act(trainee, features, rng)?;
        time.data_collection += t.elapsed().as_secs_f64();
        let (taken, timeouts) = self.step_envs(&acted, isa, time, train_success)?;
        if !timeouts.is_empty() {
            let t = Instant::now();
            self.bootstrap(trainee, features, &timeouts, acted.width)?;
            time.data_collection += t.elapsed().as_secs_f64();
        }
        self.start_finished(trainee, isa, features, phase, rng)?;
        Ok(taken)
    }

    /// Every agent's input, action, log-probability and value in every environment at once
    /// (the actor and critic step, their recurrent states carried forward, detached). A
    /// centralised critic (MAPPO) steps on every agent's `[s, obs_i, onehot(i, N)]` instead of
    /// its actor input.
    fn act(&mut self, trainee: &Trainee, features: &Features, rng: &mut Rng) -> Result<Acted> {
        let (rows, n_actions) = (self.rows, self.n_actions);
        let width = features.width(trainee.with_goal);
        let mut x = Vec::with_capacity(rows * width);
        let mut avail = Vec::with_capacity(rows * n_actions);
        for s in &self.slots {
            features.write_env(&s.env, &s.prev, s.goals(), &mut x, Some(&mut avail))?;
        }
        let critic_x = self.critic_inputs(trainee, features, 0..self.slots.len())?;
        let dev = trainee.learner.device();
        let xt = Tensor::from_slice(&x, (rows, width), dev)?;
        let (logits, h_a) = trainee.learner.actor.step(&xt, &self.h_actor)?;
        let (values, h_c) = match trainee.learner.critic_input() {
            Some(cw) => {
                let xc = Tensor::from_slice(&critic_x, (rows, cw), dev)?;
                trainee.learner.critic.step(&xc, &self.h_critic)?
            }
            None => trainee.learner.critic.step(&xt, &self.h_critic)?,
        };
        // Stored denormalised: an episode is trained on in several updates, and the value
        // statistics move between them.
        let vn = trainee.learner.value_norm;
        let values: Vec<f32> = values
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(|v| vn.denormalize(v))
            .collect();
        let (actions, log_probs) = choose(&logits, &avail, n_actions, false, rng)?;
        // Detached: acting builds no gradient graph, and a carried hidden state that kept its
        // graph would chain every step of the run together (memory, and a stack overflow when
        // the chain is finally dropped).
        self.h_actor = h_a.detach();
        self.h_critic = h_c.detach();
        Ok(Acted {
            x,
            critic_x,
            avail,
            width,
            values,
            actions,
            log_probs,
        })
    }

    /// A centralised critic's inputs (`[s, obs_i, onehot(i, N)]` of every agent) of the
    /// environments `envs`, environment-major; empty when `trainee`'s critic reads the actor's
    /// input.
    fn critic_inputs(
        &self,
        trainee: &Trainee,
        features: &Features,
        envs: impl IntoIterator<Item = usize>,
    ) -> Result<Vec<f32>> {
        let mut xc = Vec::new();
        if trainee.learner.critic_input().is_some() {
            for e in envs {
                features.write_central_inputs(&self.slots[e].env, &mut xc)?;
            }
        }
        Ok(xc)
    }

    /// Steps every environment with `acted`'s actions, rewards its agents (`isa`), appends
    /// the step to their sequences and ends the episodes that are done (a success's state
    /// into the goal buffer). Returns the env steps taken and the environments that timed out.
    fn step_envs(
        &mut self,
        acted: &Acted,
        isa: &mut Isa<'_>,
        time: &mut TimeShares,
        train_success: &mut Rolling,
    ) -> Result<(usize, Vec<usize>)> {
        let (n, n_actions, width) = (self.n, self.n_actions, acted.width);
        let cw = acted.critic_x.len() / self.rows;
        let mut taken = 0;
        let mut timeouts: Vec<usize> = Vec::new();
        for (e, s) in self.slots.iter_mut().enumerate() {
            let t = Instant::now();
            let acts_usize = &acted.actions[e * n..(e + 1) * n];
            let acts: Vec<u8> = acts_usize.iter().map(|&a| a as u8).collect();
            s.env.write_state(&mut self.state)?;
            let out = s.env.step(&acts)?;
            s.env.write_state(&mut self.next_state)?;
            taken += 1;
            time.data_collection += t.elapsed().as_secs_f64();

            let t = Instant::now();
            isa.rewards(
                &self.state,
                &self.next_state,
                s.goal.as_ref(),
                acts_usize,
                out.reward,
                out.done && out.success,
                &mut self.rewards,
            )?;
            time.credit_assignment += t.elapsed().as_secs_f64();

            for (i, (&a, &act)) in acts_usize.iter().zip(&acts).enumerate() {
                let r = e * n + i;
                let seq = &mut s.seqs[i];
                seq.inputs
                    .extend_from_slice(&acted.x[r * width..(r + 1) * width]);
                seq.critic_inputs
                    .extend_from_slice(&acted.critic_x[r * cw..(r + 1) * cw]);
                seq.actions.push(a as u32);
                seq.avail
                    .extend_from_slice(&acted.avail[r * n_actions..(r + 1) * n_actions]);
                seq.log_probs.push(acted.log_probs[r]);
                seq.values.push(acted.values[r]);
                seq.rewards.push(self.rewards[i]);
                s.prev[i] = Some(act);
            }
            if out.done {
                if out.success {
                    isa.goals.insert(&self.next_state).context("goal buffer")?;
                }
                train_success.push(out.success);
                if out.terminal {
                    for seq in &mut s.seqs {
                        seq.terminal = true;
                    }
                } else {
                    timeouts.push(e);
                }
            }
        }
        Ok((taken, timeouts))
    }

    /// The timed-out environments' sequences bootstrap from the critic's value of their
    /// final state.
    fn bootstrap(
        &mut self,
        trainee: &Trainee,
        features: &Features,
        timeouts: &[usize],
        width: usize,
    ) -> Result<()> {
        let n = self.n;
        let (xb, width) = match trainee.learner.critic_input() {
            Some(cw) => (
                self.critic_inputs(trainee, features, timeouts.iter().copied())?,
                cw,
            ),
            None => {
                let mut xb = Vec::new();
                for &e in timeouts {
                    let s = &self.slots[e];
                    features.write_env(&s.env, &s.prev, s.goals(), &mut xb, None)?;
                }
                (xb, width)
            }
        };
        let idx: Vec<u32> = timeouts
            .iter()
            .flat_map(|&e| (0..n).map(move |i| (e * n + i) as u32))
            .collect();
        let idx = Tensor::new(idx.as_slice(), trainee.learner.device())?;
        let hb = self.h_critic.index_select(&idx, 0)?;
        let xb = Tensor::from_vec(xb, (timeouts.len() * n, width), trainee.learner.device())?;
        let (vb, _) = trainee.learner.critic.step(&xb, &hb)?;
        let vb = vb.flatten_all()?.to_vec1::<f32>()?;
        let vn = trainee.learner.value_norm;
        for (k, &e) in timeouts.iter().enumerate() {
            for i in 0..n {
                self.slots[e].seqs[i].bootstrap = vn.denormalize(vb[k * n + i]);
            }
        }
        Ok(())
    }

    /// Finished episodes go to `trainee`'s buffer; their environments start anew (a goal
    /// drawn in phase C) with zero recurrent states.
    fn start_finished(
        &mut self,
        trainee: &mut Trainee,
        isa: &Isa<'_>,
        features: &Features,
        phase: Phase,
        rng: &mut Rng,
    ) -> Result<()> {
        let n = self.n;
        let mut keep = vec![1.0f32; self.rows];
        for (e, s) in self.slots.iter_mut().enumerate() {
            if !s.env.is_done() {
                continue;
            }
            let episode = std::mem::replace(&mut s.seqs, vec![Sequence::default(); n]);
            trainee.push(episode, isa.cfg);
            s.seed = rng.next_u64();
            s.env.reset(s.seed);
            s.prev.fill(None);
            s.goal = if phase == Phase::Goal {
                Some(isa.draw_goal(rng, features.goal_len)?)
            } else {
                None
            };
            keep[e * n..(e + 1) * n].fill(0.0);
        }
        if keep.contains(&0.0) {
            let keep = Tensor::from_vec(keep, (self.rows, 1), trainee.learner.device())?;
            self.h_actor = self.h_actor.broadcast_mul(&keep)?;
            self.h_critic = self.h_critic.broadcast_mul(&keep)?;
        }
        Ok(())
    }
}

/// What [`Collector::act`] decided for every row (environment-major, agent-minor).
struct Acted {
    /// The network inputs, `width` values a row.
    x: Vec<f32>,
    /// A centralised critic's inputs, the same rows (empty without one).
    critic_x: Vec<f32>,
    /// The action availabilities, 0/1, `n_actions` a row.
    avail: Vec<f32>,
    /// Values of one row's input.
    width: usize,
    /// The critic's values, denormalised.
    values: Vec<f32>,
    /// The sampled actions.
    actions: Vec<usize>,
    /// Their log-probabilities.
    log_probs: Vec<f32>,
}

/// Samples (or, greedy, takes the argmax of) the masked policy for every row.
fn choose(
    logits: &Tensor,
    avail: &[f32],
    n_actions: usize,
    greedy: bool,
    rng: &mut Rng,
) -> Result<(Vec<usize>, Vec<f32>)> {
    let rows = logits.to_vec2::<f32>()?;
    let mut actions = Vec::with_capacity(rows.len());
    let mut log_probs = Vec::with_capacity(rows.len());
    for (r, row) in rows.iter().enumerate() {
        let mask = &avail[r * n_actions..(r + 1) * n_actions];
        let masked: Vec<f64> = row
            .iter()
            .zip(mask)
            .map(|(&l, &m)| if m > 0.0 { l as f64 } else { MASKED_LOGIT })
            .collect();
        let max = masked.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let exp: Vec<f64> = masked.iter().map(|&l| (l - max).exp()).collect();
        let z: f64 = exp.iter().sum();
        if !(z.is_finite() && z > 0.0) {
            bail!("the actor's logits are not finite (row {r}): {row:?}");
        }
        let a = if greedy {
            (0..n_actions)
                .filter(|&a| mask[a] > 0.0)
                .max_by(|&x, &y| masked[x].total_cmp(&masked[y]).then(y.cmp(&x)))
                .unwrap_or(0)
        } else {
            let u = rng.next_f32() as f64 * z;
            let mut acc = 0.0;
            let mut pick = n_actions - 1;
            for (a, &e) in exp.iter().enumerate() {
                acc += e;
                if u < acc {
                    pick = a;
                    break;
                }
            }
            pick
        };
        actions.push(a);
        log_probs.push(((exp[a] / z).max(1e-30)).ln() as f32);
    }
    Ok((actions, log_probs))
}

/// `test_episodes` greedy episodes of the current policy: (success rate, mean team return,
/// mean length).
pub(super) fn evaluate(
    trainee: &Trainee,
    isa: &Isa<'_>,
    features: &Features,
    task: &TaskSpec,
    cfg: &TrainConfig,
    rng: &mut Rng,
) -> Result<(f32, f32, f32)> {
    let goals = || isa.draw_goal(rng, features.goal_len);
    let goal = trainee.with_goal.then_some(goals);
    evaluate_actor(&trainee.learner.actor, goal, features, task, cfg)
}

/// [`evaluate`] of the network `actor` (its greedy action: the highest output among the
/// available actions), each episode's goal drawn by `goal` (none without); episode `k` of the
/// test is reset with seed `k`, as `isa eval`'s.
pub(super) fn evaluate_actor(
    actor: &RecurrentNet,
    mut goal: Option<impl FnMut() -> Result<EpisodeGoal>>,
    features: &Features,
    task: &TaskSpec,
    cfg: &TrainConfig,
) -> Result<(f32, f32, f32)> {
    let n = features.n_agents;
    let a_n = features.n_actions;
    let width = features.width(goal.is_some());
    // Greedy choices draw nothing.
    let mut rng = Rng::new(0);
    let (mut successes, mut total_return, mut total_len) = (0usize, 0.0f32, 0usize);
    let mut done = 0;
    while done < cfg.test_episodes {
        let batch = (cfg.test_episodes - done).min(cfg.num_envs);
        // Test episode k is reset with seed k, as `isa eval`'s episode k: a skirmish shuffles
        // its units' order by it (the grid tasks ignore it), so the test's episodes are
        // different episodes, the same ones at every test.
        let mut envs: Vec<Task> = (0..batch)
            .map(|e| {
                let mut env = make_task(task, Some(n))?;
                env.reset((done + e) as u64);
                Ok(env)
            })
            .collect::<Result<_>>()?;
        let goals: Vec<Option<EpisodeGoal>> = (0..batch)
            .map(|_| goal.as_mut().map(|draw| draw()).transpose())
            .collect::<Result<_>>()?;
        let mut prev = vec![None; batch * n];
        let mut h = actor.zero_hidden(batch * n)?;
        let mut finished = vec![false; batch];
        while finished.iter().any(|f| !f) {
            let mut x = Vec::with_capacity(batch * n * width);
            let mut avail = Vec::with_capacity(batch * n * a_n);
            for (e, env) in envs.iter().enumerate() {
                let prevs = &prev[e * n..(e + 1) * n];
                let goal = goals[e].as_ref().map(|g| g.padded.as_slice());
                features.write_env(env, prevs, goal, &mut x, Some(&mut avail))?;
            }
            let xt = Tensor::from_vec(x, (batch * n, width), h.device())?;
            let (logits, h_new) = actor.step(&xt, &h)?;
            h = h_new.detach();
            let (actions, _) = choose(&logits, &avail, a_n, true, &mut rng)?;
            for (e, env) in envs.iter_mut().enumerate() {
                if finished[e] {
                    continue;
                }
                let acts: Vec<u8> = actions[e * n..(e + 1) * n]
                    .iter()
                    .map(|&a| a as u8)
                    .collect();
                let out = env.step(&acts)?;
                for (p, &a) in prev[e * n..(e + 1) * n].iter_mut().zip(&acts) {
                    *p = Some(a);
                }
                total_return += out.reward;
                if out.done {
                    finished[e] = true;
                    successes += out.success as usize;
                    total_len += env.steps();
                }
            }
        }
        done += batch;
    }
    let k = cfg.test_episodes as f32;
    Ok((successes as f32 / k, total_return / k, total_len as f32 / k))
}

impl Slot {
    /// Each agent's padded individual goal, in phase C.
    fn goals(&self) -> Option<&[Vec<f32>]> {
        self.goal.as_ref().map(|g| g.padded.as_slice())
    }
}

impl Collector {
    /// Puts the episodes in flight (`inflight.*`), the recurrent states
    /// (`collector.h_actor`, `collector.h_critic`) and each environment's state and goal
    /// (`slot.<e>.*`) into `t`; the rest is the records returned, one per environment.
    pub(super) fn save(&self, t: &mut Tensors, features: &Features) -> Result<Vec<SlotRecord>> {
        t.sequences("inflight", self.slots.iter().flat_map(|s| s.seqs.iter()));
        t.tensor("collector.h_actor", &self.h_actor)?;
        t.tensor("collector.h_critic", &self.h_critic)?;
        let mut state = vec![0.0f32; self.state.len()];
        for (e, s) in self.slots.iter().enumerate() {
            s.env.write_state(&mut state)?;
            t.f32_flat(format!("slot.{e}.state"), &state);
            if let Some(g) = &s.goal {
                g.save(t, &format!("slot.{e}.goal"), features.goal_len);
            }
        }
        Ok(self
            .slots
            .iter()
            .map(|s| SlotRecord {
                prev: s
                    .prev
                    .iter()
                    .map(|p| p.map_or(self.n_actions, usize::from))
                    .collect(),
                goal: s.goal.is_some(),
                seed: s.seed,
            })
            .collect())
    }

    /// Puts back what [`Collector::save`] wrote: each environment is reset from its episode's
    /// seed and replayed through the actions of its episode so far (tasks are deterministic
    /// from their reset seed), then checked against the saved state.
    pub(super) fn restore(
        &mut self,
        r: &Reader<'_>,
        records: &[SlotRecord],
        task: &TaskSpec,
        features: &Features,
        learner: &Learner,
    ) -> Result<()> {
        let n = self.n;
        if records.len() != self.slots.len() {
            bail!(
                "the checkpoint has {} environments, this run {}",
                records.len(),
                self.slots.len()
            );
        }
        let shape = learner.actor.shape();
        let critic_input = learner.critic_input().unwrap_or(0);
        let mut seqs = r
            .sequences(
                "inflight",
                self.slots.len() * n,
                (shape.input, critic_input),
                shape.output,
            )?
            .into_iter();
        let mut state = vec![0.0f32; self.state.len()];
        for (e, (slot, rec)) in self.slots.iter_mut().zip(records).enumerate() {
            slot.seqs = seqs.by_ref().take(n).collect();
            if rec.prev.len() != n {
                bail!(
                    "environment {e}: {} previous actions for {n} agents",
                    rec.prev.len()
                );
            }
            slot.prev = rec
                .prev
                .iter()
                .map(|&p| match u8::try_from(p) {
                    _ if p == self.n_actions => Ok(None),
                    Ok(a) if p < self.n_actions => Ok(Some(a)),
                    _ => Err(err!(
                        "environment {e}: previous action {p} of {} actions",
                        self.n_actions
                    )),
                })
                .collect::<Result<_>>()?;
            let mut env = make_task(task, Some(n))?;
            env.reset(rec.seed);
            slot.seed = rec.seed;
            let len = slot.seqs.first().map_or(0, Sequence::len);
            if slot.seqs.iter().any(|s| s.len() != len) {
                bail!("environment {e}: its agents' sequences differ in length");
            }
            for t in 0..len {
                let acts: Vec<u8> = slot.seqs.iter().map(|s| s.actions[t] as u8).collect();
                env.step(&acts)
                    .with_context(|| format!("replaying environment {e}'s step {t}"))?;
            }
            env.write_state(&mut state)?;
            let saved = r.f32(&format!("slot.{e}.state"), &[state.len()])?;
            let same = saved
                .iter()
                .zip(&state)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            if !same || env.is_done() {
                bail!("environment {e} does not replay to the checkpoint's state");
            }
            slot.env = env;
            slot.goal = if rec.goal {
                let prefix = format!("slot.{e}.goal");
                Some(EpisodeGoal::restore(r, &prefix, n, features.goal_len)?)
            } else {
                None
            };
        }
        let (rows, hidden) = (self.rows, shape.hidden);
        let dev = learner.device();
        self.h_actor = Tensor::from_vec(
            r.f32("collector.h_actor", &[rows, hidden])?,
            (rows, hidden),
            dev,
        )?;
        self.h_critic = Tensor::from_vec(
            r.f32("collector.h_critic", &[rows, hidden])?,
            (rows, hidden),
            dev,
        )?;
        Ok(())
    }
}

/// A checkpoint's record of one environment beside its tensors.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct SlotRecord {
    /// Each agent's previous action, `n_actions` before its first (the checkpoint format's
    /// encoding of the run's `None`).
    prev: Vec<usize>,
    /// Whether the episode has a goal (phase C).
    goal: bool,
    /// The episode's reset seed (the grid tasks ignore it; a skirmish shuffles by it).
    #[serde(default)]
    seed: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Algo;
    use crate::input::agent_input;
    use crate::scope;

    /// The greedy test's episode `k` is reset with seed `k` (3m shuffles its units' order by
    /// it): a team that attacks the first enemy in range, else walks east, plays different
    /// episodes, not seed 0's 16 times; and which seeds play does not depend on how many
    /// environments run at once.
    #[test]
    fn a_test_plays_episode_k_from_seed_k() {
        let task = TaskSpec::from(isa_core::task::TaskId::M3);
        let cfg = TrainConfig {
            algo: Algo::Ippo,
            hidden: 8,
            ..TrainConfig::preset(&task)
        };
        let env = make_task(&task, None).unwrap();
        let scope_cfg = cfg.scope_config(&task, env.n_agents(), 0);
        let report = scope::unscoped(&scope_cfg, env.state_dim(), env.n_actions()).unwrap();
        let features = Features::new(&env, report.scopes.goal_len());
        let mut trainee = Trainee::new(&features, &cfg, false, &mut Rng::new(3)).unwrap();
        // 0 no-op, 1 stop, 2..5 north, south, east, west, 6.. attack enemy j.
        let bias = [0.0f32, 0.0, 0.0, 0.0, 5.0, 0.0, 10.0, 9.0, 8.0];
        let bias = Tensor::new(&bias[..], &candle_core::Device::Cpu).unwrap();
        trainee
            .learner
            .actor_vars
            .set_one("actor.head.bias", bias)
            .unwrap();
        let test = |episodes: usize, num_envs: usize| {
            let cfg = TrainConfig {
                test_episodes: episodes,
                num_envs,
                ..cfg.clone()
            };
            let none = None::<fn() -> Result<EpisodeGoal>>;
            evaluate_actor(&trainee.learner.actor, none, &features, &task, &cfg).unwrap()
        };
        let seed_0 = test(1, 8);
        let sixteen = test(16, 8);
        assert_eq!(sixteen.0, 5.0 / 16.0, "seeds 0-15: 5 wins");
        assert_ne!(sixteen, seed_0, "16 episodes are not seed 0's 16 times");
        assert_eq!(sixteen, test(16, 16));
        assert_eq!(sixteen, test(16, 3));
    }

    /// A MAPPO rollout on 3m: every in-flight step's critic input is `[s_t, obs_i,
    /// onehot(i, 3)]`, `s_t` and `obs_i` the global state and agent i's observation of the
    /// environment replayed from its reset seed through the recorded actions (what the agents
    /// acted on, before the step), or `[0, 0, onehot(i, 3)]` once agent i is dead (its only
    /// available action the no-op: skirmish.md's rule, MAPPO's death masking); its actor input
    /// IPPO's `[obs_i, onehot(prev), onehot(i)]`; and each stored value the critic's on those
    /// critic inputs from a zero hidden state, denormalised (to 1e-5).
    #[test]
    fn a_central_critic_steps_on_the_state_the_observation_and_the_agent_id() {
        let task = TaskSpec::from(isa_core::task::TaskId::M3);
        let cfg = TrainConfig {
            algo: Algo::Mappo,
            hidden: 8,
            num_envs: 4,
            ..TrainConfig::preset(&task)
        };
        let env = make_task(&task, None).unwrap();
        let (n, n_actions, state_dim) = (env.n_agents(), env.n_actions(), env.state_dim());
        let obs_dim = env.obs_dim();
        let scope_cfg = cfg.scope_config(&task, n, 0);
        let report = scope::unscoped(&scope_cfg, state_dim, n_actions).unwrap();
        let features = Features::new(&env, report.scopes.goal_len());
        let mut rng = Rng::new(7);
        let mut trainee = Trainee::new(&features, &cfg, false, &mut rng).unwrap();
        assert_eq!((state_dim, obs_dim), (48, 30), "3m's state and observation");
        let cw = state_dim + obs_dim + n;
        assert_eq!(trainee.learner.critic_input(), Some(cw));
        let mut isa = Isa::new(&cfg, &report.scopes, state_dim, n).unwrap();
        let mut c = Collector::new(&task, n, n_actions, cfg.num_envs, &trainee, &mut rng).unwrap();
        let (mut time, mut success) = (TimeShares::default(), Rolling::default());
        for _ in 0..45 {
            let (phase, time, success) = (Phase::Team, &mut time, &mut success);
            c.step(
                &mut trainee,
                &mut isa,
                &features,
                phase,
                &mut rng,
                time,
                success,
            )
            .unwrap();
        }
        let (width, vn) = (features.width(false), trainee.learner.value_norm);
        let (mut alive, mut dead) = (0, 0);
        for slot in &c.slots {
            let mut replay = make_task(&task, None).unwrap();
            replay.reset(slot.seed);
            let mut prev = vec![None; n];
            let mut h = trainee.learner.critic.zero_hidden(n).unwrap();
            for t in 0..slot.seqs[0].len() {
                let mut state = vec![0.0; state_dim];
                replay.write_state(&mut state).unwrap();
                let mut want = Vec::new();
                for (i, seq) in slot.seqs.iter().enumerate() {
                    let got = &seq.critic_inputs[t * cw..(t + 1) * cw];
                    let mut obs = vec![0.0; obs_dim];
                    replay.write_obs(i, &mut obs).unwrap();
                    let only_noop = replay.avail_actions(i).iter().eq([0u8]);
                    if only_noop {
                        state.fill(0.0);
                        obs.fill(0.0);
                        dead += 1;
                    } else {
                        alive += 1;
                    }
                    let one_hot = (0..n).map(|j| (j == i) as u8 as f32);
                    let expected: Vec<f32> =
                        state.iter().chain(&obs).copied().chain(one_hot).collect();
                    assert_eq!(got, expected.as_slice(), "step {t} agent {i}");
                    let mut actor = Vec::new();
                    agent_input(&replay, i, prev[i], None, &mut actor).unwrap();
                    assert_eq!(&seq.inputs[t * width..(t + 1) * width], actor.as_slice());
                    want.extend_from_slice(got);
                    // The state of the agents after a dead one is the environment's again.
                    replay.write_state(&mut state).unwrap();
                }
                let x = Tensor::from_vec(want, (n, cw), trainee.learner.device()).unwrap();
                let (v, h_new) = trainee.learner.critic.step(&x, &h).unwrap();
                h = h_new;
                let v = v.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                // To rounding: the rollout steps every environment's rows in one product.
                for (i, seq) in slot.seqs.iter().enumerate() {
                    let want = vn.denormalize(v[i]);
                    let err = (seq.values[t] - want).abs();
                    assert!(err <= 1e-5 * want.abs().max(1.0), "step {t} agent {i}");
                }
                let acts: Vec<u8> = slot.seqs.iter().map(|s| s.actions[t] as u8).collect();
                replay.step(&acts).unwrap();
                prev = acts.into_iter().map(Some).collect();
            }
        }
        assert!(
            alive > 0 && dead > 0,
            "{alive} living and {dead} dead agent-steps checked"
        );
    }
}
