//! `isa train --algo qmix`: pymarl2's training loop (`src/run.py`'s `run_sequential` with its
//! parallel runner, `src/runners/parallel_runner.py`) over the pieces of [`crate::qmix`].
//!
//! Each iteration plays one whole episode in each of the `num_envs` environments at once
//! (epsilon-greedy, epsilon fixed for the batch at the env steps so far), puts the episodes in
//! the replay buffer and, once it holds `qmix.batch_episodes`, takes one learner step on that
//! many episodes drawn from it. The greedy tests, the metrics files, the summary, the best
//! policy and the checkpoints are the PPO runs' ([`super`]): a QMIX run's directory reads
//! as an IPPO run's (`team` phase; `value_loss` is the TD loss, `policy_loss` and `entropy`
//! are 0), and its agent network is `explore.safetensors`' actor.
//!
//! The budget is checked between iterations, as pymarl2 checks `t_max`: a run ends within
//! one batch of episodes past it. A checkpoint holds the replay buffer, so a resumed run is
//! the uninterrupted run, bit for bit (`tests/checkpoint.rs`).

use std::time::Instant;

use candle_core::Tensor;
use indicatif::ProgressBar;
use isa_core::env::{ActionMask, MultiAgentEnv};
use isa_core::rng::Rng;
use isa_core::task::Task;
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, Checkpointer, Checkpoints, Reader, Saved, Tensors};
use super::files::{MetricsRow, RunFiles, EXPLORE_BEST_POLICY, EXPLORE_POLICY, GOALS, SUMMARY};
use super::isa::EpisodeGoal;
use super::summary::{beats, BestTest, Rolling, Summary, SummaryRecord, TimeShares};
use super::{Phase, TrainOptions};
use crate::config::TrainConfig;
use crate::error::{bail, Context, Result};
use crate::input::Features;
use crate::ppo::named_tensors;
use crate::qmix::buffer::{Episode, EpisodeBuffer};
use crate::qmix::learner::{LearnerParams, QLearner};
use crate::qmix::maths::{epsilon_greedy, EpsilonSchedule};
use crate::task::{make_task, ScenarioRecord};

/// A QMIX run: everything its loop changes, and what it reads.
struct QmixRun<'a> {
    opts: &'a TrainOptions,
    cfg: &'a TrainConfig,
    features: Features,
    state_dim: usize,
    learner: QLearner,
    buffer: EpisodeBuffer,
    schedule: EpsilonSchedule,
    envs: Vec<Task>,
    /// The wall clock's start (moved back by the time before a resumed checkpoint).
    start: Instant,
    /// Env steps so far.
    steps: usize,
    /// Training episodes played so far (pymarl2's `episode`).
    episodes: usize,
    /// Fresh weights, episode seeds, epsilon-greedy and batch draws.
    rng: Rng,
    train_success: Rolling,
    /// The last learner step's TD loss.
    last_loss: f32,
    next_test: usize,
    last_test: Option<usize>,
    summary: Summary,
    files: RunFiles,
}

/// Trains QMIX as `opts` says, with checkpoints as `ck` says (see [`super::train_with`]).
pub(super) fn train(opts: &TrainOptions, ck: &Checkpoints) -> Result<Summary> {
    let opened =
        super::open_run::<QmixRecord>(opts, ck, |r| (r.metrics_rows, r.summary.wall_seconds))?;
    let mut run = QmixRun::new(opts, opened.files, opened.start, opened.scope_seconds)?;
    if let Some((saved, record)) = &opened.resumed {
        run.restore(saved, record)
            .with_context(|| format!("resuming from {}", saved.path().display()))?;
    }
    let bar = opened.bar;
    bar.set_prefix(Phase::Team.name());
    bar.set_position(run.steps as u64);
    let mut checkpoints = Checkpointer::new(ck, run.steps);
    let outcome = run.train_loop(&mut checkpoints, &bar);
    bar.finish_and_clear();
    run.finish(outcome)
}

impl<'a> QmixRun<'a> {
    fn new(
        opts: &'a TrainOptions,
        files: RunFiles,
        start: Instant,
        scope_seconds: f64,
    ) -> Result<Self> {
        let cfg = &opts.config;
        let envs: Vec<Task> = (0..cfg.num_envs)
            .map(|_| make_task(&opts.task, Some(cfg.agents)))
            .collect::<Result<_>>()?;
        let features = Features::new(&envs[0], 0);
        let state_dim = envs[0].state_dim();
        let mut rng = Rng::with_stream(opts.seed, 1_000);
        let params = LearnerParams {
            gamma: cfg.gamma,
            max_grad_norm: cfg.max_grad_norm,
            qmix: cfg.qmix,
        };
        let learner = QLearner::new(&features, state_dim, cfg.hidden, params, &mut rng)?;
        let q = &cfg.qmix;
        Ok(QmixRun {
            opts,
            cfg,
            features,
            state_dim,
            learner,
            buffer: EpisodeBuffer::new(q.buffer_episodes)?,
            schedule: EpsilonSchedule {
                start: q.epsilon_start,
                finish: q.epsilon_finish,
                anneal_steps: q.epsilon_anneal_steps,
            },
            envs,
            start,
            steps: 0,
            episodes: 0,
            rng,
            train_success: Rolling::default(),
            last_loss: 0.0,
            next_test: 0,
            last_test: None,
            summary: Summary::new(TimeShares {
                influence_scope: scope_seconds,
                ..TimeShares::default()
            }),
            files,
        })
    }

    /// Until the budget is spent: a greedy test every `test_interval` env steps, a checkpoint
    /// where `checkpoints` asks, one batch of episodes and a learner step per iteration; and a
    /// last greedy test at the end.
    fn train_loop(&mut self, checkpoints: &mut Checkpointer, bar: &ProgressBar) -> Result<()> {
        loop {
            if self.steps >= self.next_test {
                let row = self.greedy_test()?;
                self.last_test = Some(self.steps);
                let epsilon = self.schedule.at(self.steps);
                bar.set_message(format!(
                    "test success {:.2}, epsilon {epsilon:.2}",
                    row.test_success_rate
                ));
                self.next_test += self.cfg.test_interval;
            }
            let (steps, budget, dir) = (self.steps, self.cfg.total_steps, &self.opts.out);
            checkpoints.at_boundary(steps, budget, dir, || self.save_checkpoint())?;
            if self.steps >= self.cfg.total_steps {
                break;
            }
            self.play_and_learn()?;
            bar.set_position(self.steps as u64);
        }
        if self.last_test != Some(self.steps) {
            self.greedy_test()?;
        }
        Ok(())
    }

    /// One episode in every environment, into the buffer; then a learner step on a batch
    /// drawn from it, once it holds enough.
    fn play_and_learn(&mut self) -> Result<()> {
        let t = Instant::now();
        let epsilon = self.schedule.at(self.steps);
        let played = play(
            &self.learner,
            &mut self.envs,
            &self.features,
            epsilon,
            &mut self.rng,
        )?;
        self.summary.time.data_collection += t.elapsed().as_secs_f64();
        let episode_num = self.episodes;
        for (episode, success) in played {
            self.steps += episode.len;
            self.episodes += 1;
            self.train_success.push(success);
            self.buffer.insert(episode);
        }
        let batch = self.cfg.qmix.batch_episodes;
        if self.buffer.can_sample(batch) {
            let t = Instant::now();
            let sample = self.buffer.sample(batch, &mut self.rng)?;
            self.last_loss = self
                .learner
                .train(&sample, episode_num)
                .with_context(|| format!("QMIX learner step at env step {}", self.steps))?;
            self.summary.time.training += t.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// A greedy test (the PPO runs' [`super::collector::evaluate_actor`]: the highest Q among
    /// the available actions), its metrics row written and folded into the summary, the agent
    /// network kept if it is the best so far.
    fn greedy_test(&mut self) -> Result<MetricsRow> {
        let t = Instant::now();
        let no_goal = None::<fn() -> Result<EpisodeGoal>>;
        let (success, ret, len) = super::collector::evaluate_actor(
            &self.learner.agent,
            no_goal,
            &self.features,
            &self.opts.task,
            self.cfg,
        )?;
        self.summary.time.evaluation += t.elapsed().as_secs_f64();
        let row = MetricsRow {
            env_step: self.steps,
            phase: Phase::Team,
            test_success_rate: success,
            test_return: ret,
            test_length: len,
            train_success_rate: self.train_success.rate(),
            policy_loss: 0.0,
            value_loss: self.last_loss,
            entropy: 0.0,
            sps: self.steps as f32 / self.start.elapsed().as_secs_f32().max(1e-6),
            goals: 0,
        };
        self.files.write(&row)?;
        self.summary.record(&row);
        if beats(self.summary.best_explore, success) {
            self.save_policy(EXPLORE_BEST_POLICY)
                .context("saving the best policy")?;
            self.summary.best_explore = Some(BestTest {
                success_rate: success,
                env_step: self.steps,
            });
        }
        Ok(row)
    }

    /// The agent network written as the run's policy file `name` (its `actor.*` tensors).
    fn save_policy(&self, name: &str) -> Result<()> {
        crate::weights::save(&self.opts.out.join(name), &self.learner.policy_tensors()?)
    }

    /// The end of the run, whatever its `outcome`: the agent network, an empty goal buffer (as
    /// an IPPO run's) and the summary written; the summary, or the first error.
    fn finish(mut self, outcome: Result<()>) -> Result<Summary> {
        let no_goals: &[Vec<f32>] = &[];
        let saved = self
            .save_policy(EXPLORE_POLICY)
            .and(crate::atomic::write_json(
                &self.opts.out.join(GOALS),
                &no_goals,
            ));
        self.summary.env_steps = self.steps;
        self.summary.wall_seconds = self.start.elapsed().as_secs_f64();
        let outcome = outcome.and(saved.context("saving the final policy"));
        self.summary.error = outcome.as_ref().err().map(|e| format!("{e:#}"));
        crate::atomic::write_json(&self.opts.out.join(SUMMARY), &self.summary)?;
        outcome?;
        Ok(self.summary)
    }
}

/// One episode in each of `envs` at once, each agent's action epsilon-greedy on the agent
/// network's Q-values (`epsilon` for the whole batch): the episodes, each with whether it
/// ended in success.
fn play(
    learner: &QLearner,
    envs: &mut [Task],
    features: &Features,
    epsilon: f32,
    rng: &mut Rng,
) -> Result<Vec<(Episode, bool)>> {
    let (n, width) = (features.n_agents, features.width(false));
    let mut played: Vec<(Episode, bool)> = Vec::with_capacity(envs.len());
    for env in envs.iter_mut() {
        env.reset(rng.next_u64());
        let mut episode = Episode {
            len: 0,
            obs: Vec::new(),
            avail: Vec::new(),
            state: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminal: false,
        };
        record(&mut episode, env, features)?;
        played.push((episode, false));
    }
    let mut live = vec![true; envs.len()];
    let mut prev = vec![None; envs.len() * n];
    let mut h = learner.agent.zero_hidden(envs.len() * n)?;
    while live.iter().any(|&l| l) {
        let mut x = Vec::with_capacity(envs.len() * n * width);
        for (k, env) in envs.iter().enumerate() {
            features.write_env(env, &prev[k * n..(k + 1) * n], None, &mut x, None)?;
        }
        let x = Tensor::from_vec(x, (envs.len() * n, width), learner.device())?;
        let (q, h_new) = learner.agent.step(&x, &h)?;
        h = h_new.detach();
        let q = q.to_vec2::<f32>()?;
        for (k, env) in envs.iter_mut().enumerate() {
            if !live[k] {
                continue;
            }
            let acts: Vec<u8> = (0..n)
                .map(|i| epsilon_greedy(&q[k * n + i], env.avail_actions(i), epsilon, rng))
                .collect();
            let out = env.step(&acts)?;
            let (episode, success) = &mut played[k];
            for (p, &a) in prev[k * n..(k + 1) * n].iter_mut().zip(&acts) {
                *p = Some(a);
            }
            episode.actions.extend_from_slice(&acts);
            episode.rewards.push(out.reward);
            episode.len += 1;
            record(episode, env, features)?;
            if out.done {
                live[k] = false;
                episode.terminal = out.terminal;
                *success = out.success;
            }
        }
    }
    Ok(played)
}

/// Appends `env`'s observations, availabilities and state now to `episode`.
fn record(episode: &mut Episode, env: &Task, features: &Features) -> Result<()> {
    let (o, a) = (features.obs_dim, features.n_actions);
    for i in 0..features.n_agents {
        let at = episode.obs.len();
        episode.obs.resize(at + o, 0.0);
        env.write_obs(i, &mut episode.obs[at..])?;
        let mask = env.avail_actions(i);
        episode
            .avail
            .extend((0..a).map(|x| mask.contains(x as u8) as u8 as f32));
    }
    let at = episode.state.len();
    episode.state.resize(at + env.state_dim(), 0.0);
    env.write_state(&mut episode.state[at..])?;
    Ok(())
}

/// The state a QMIX checkpoint's header holds (task, seed and configuration first, as every
/// checkpoint's); the tensors beside it are the networks (`actor.*`, `mixer.*`, their targets
/// `target.*`), Adam's moments (`adam.m.*`, `adam.v.*`) and the replay buffer (`replay.*`).
#[derive(Debug, Serialize, Deserialize)]
struct QmixRecord {
    task: String,
    /// A scenario file's record (none for a built-in task).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scenario: Option<ScenarioRecord>,
    seed: u64,
    config: TrainConfig,
    steps: usize,
    episodes: usize,
    rng: (u64, u64),
    /// Rows of the metrics files the checkpoint counts.
    metrics_rows: usize,
    next_test: usize,
    last_test: Option<usize>,
    #[serde(flatten)]
    summary: SummaryRecord,
    train_success: Vec<bool>,
    /// The last TD loss's bits.
    last_loss: u32,
    adam_steps: usize,
    last_target_update_episode: usize,
    /// The replay buffer's next slot.
    replay_next: usize,
}

impl QmixRun<'_> {
    /// Writes the run's checkpoint (the metrics rows it counts synced first).
    fn save_checkpoint(&self) -> Result<()> {
        let mut t = Tensors::default();
        let l = &self.learner;
        for (name, v) in named_tensors(&l.vars)? {
            t.tensor(name, &v)?;
        }
        for (name, v) in named_tensors(&l.target_vars)? {
            t.tensor(format!("target.{name}"), &v)?;
        }
        for (name, m, v) in l.opt.moments() {
            t.f32_flat(format!("adam.m.{name}"), m);
            t.f32_flat(format!("adam.v.{name}"), v);
        }
        let (slots, replay_next) = self.buffer.slots();
        save_replay(&mut t, slots, self.features.n_actions);
        let record = QmixRecord {
            task: self.opts.task.name().to_string(),
            scenario: self.opts.task.record(),
            seed: self.opts.seed,
            config: self.cfg.clone(),
            steps: self.steps,
            episodes: self.episodes,
            rng: self.rng.to_parts(),
            metrics_rows: self.files.rows,
            next_test: self.next_test,
            last_test: self.last_test,
            summary: self.summary.to_record(self.start.elapsed().as_secs_f64()),
            train_success: self.train_success.to_vec(),
            last_loss: self.last_loss.to_bits(),
            adam_steps: l.opt.step_count(),
            last_target_update_episode: l.last_target_update_episode,
            replay_next,
        };
        self.files.sync()?;
        checkpoint::write(&self.opts.out, &record, &t)
    }

    /// Puts a checkpoint's state into the run (freshly set up by [`QmixRun::new`]).
    fn restore(&mut self, saved: &Saved, st: &QmixRecord) -> Result<()> {
        let r = saved.reader()?;
        let dev = self.learner.device().clone();
        for (prefix, vars) in [
            ("", &self.learner.vars),
            ("target.", &self.learner.target_vars),
        ] {
            for (name, v) in named_tensors(vars)? {
                let values = r.f32(&format!("{prefix}{name}"), v.dims())?;
                let var = vars
                    .data()
                    .lock()
                    .map_err(|_| crate::error::err!("a parameter lock was poisoned"))?[&name]
                    .clone();
                var.set(&Tensor::from_vec(values, v.dims(), &dev)?)?;
            }
        }
        self.learner.opt.set_state(st.adam_steps, |name| {
            Ok((
                r.f32_flat(&format!("adam.m.{name}"))?,
                r.f32_flat(&format!("adam.v.{name}"))?,
            ))
        })?;
        self.learner.last_target_update_episode = st.last_target_update_episode;
        let episodes = load_replay(&r, &self.features, self.state_dim)?;
        self.buffer =
            EpisodeBuffer::from_slots(self.cfg.qmix.buffer_episodes, episodes, st.replay_next)?;
        self.steps = st.steps;
        self.episodes = st.episodes;
        self.rng = Rng::from_parts(st.rng.0, st.rng.1);
        self.next_test = st.next_test;
        self.last_test = st.last_test;
        self.summary.restore(&st.summary);
        self.train_success = Rolling::from_slice(&st.train_success);
        self.last_loss = f32::from_bits(st.last_loss);
        Ok(())
    }
}

/// The replay buffer's episodes as `replay.*` tensors, end to end: `len` (U64), `terminal`
/// (U32, 0 or 1), `obs`, `state`, `rewards` (F32), `actions` and `avail` (U32: one action
/// mask per agent and time step).
fn save_replay(t: &mut Tensors, episodes: &[Episode], n_actions: usize) {
    let cat = |f: fn(&Episode) -> &[f32]| -> Vec<f32> {
        episodes.iter().flat_map(|e| f(e).iter().copied()).collect()
    };
    let lens: Vec<u64> = episodes.iter().map(|e| e.len as u64).collect();
    let terminal: Vec<u32> = episodes.iter().map(|e| e.terminal as u32).collect();
    let actions: Vec<u32> = episodes
        .iter()
        .flat_map(|e| e.actions.iter().map(|&a| a as u32))
        .collect();
    let avail: Vec<u32> = episodes
        .iter()
        .flat_map(|e| e.avail.chunks(n_actions))
        .map(|row| {
            row.iter()
                .enumerate()
                .fold(0u32, |m, (a, &v)| m | ((v > 0.0) as u32) << a)
        })
        .collect();
    t.u64_flat("replay.len", &lens);
    t.u32_flat("replay.terminal", &terminal);
    t.f32_flat("replay.obs", &cat(|e| &e.obs));
    t.f32_flat("replay.state", &cat(|e| &e.state));
    t.f32_flat("replay.rewards", &cat(|e| &e.rewards));
    t.u32_flat("replay.actions", &actions);
    t.u32_flat("replay.avail", &avail);
}

/// The episodes [`save_replay`] wrote; an error names a length that does not add up.
fn load_replay(r: &Reader<'_>, f: &Features, state_dim: usize) -> Result<Vec<Episode>> {
    let (n, a, o) = (f.n_agents, f.n_actions, f.obs_dim);
    let lens = r.u64_flat("replay.len")?;
    let terminal = r.u32_flat("replay.terminal")?;
    let (obs, state, rewards) = (
        r.f32_flat("replay.obs")?,
        r.f32_flat("replay.state")?,
        r.f32_flat("replay.rewards")?,
    );
    let (actions, avail) = (r.u32_flat("replay.actions")?, r.u32_flat("replay.avail")?);
    let steps: usize = lens.iter().map(|&l| l as usize).sum();
    let times = steps + lens.len();
    let want = [
        lens.len(),
        times * n * o,
        times * state_dim,
        steps,
        steps * n,
        times * n,
    ];
    let have = [
        terminal.len(),
        obs.len(),
        state.len(),
        rewards.len(),
        actions.len(),
        avail.len(),
    ];
    if want != have || actions.iter().any(|&x| x as usize >= a) {
        bail!("the checkpoint's replay buffer does not add up: {have:?} values, {want:?} expected (or an action beyond {a})");
    }
    let (mut at_t, mut at_s) = (0usize, 0usize);
    let mut out = Vec::with_capacity(lens.len());
    for (k, &len) in lens.iter().enumerate() {
        let len = len as usize;
        let (t0, t1) = (at_t, at_t + len + 1);
        let (s0, s1) = (at_s, at_s + len);
        out.push(Episode {
            len,
            obs: obs[t0 * n * o..t1 * n * o].to_vec(),
            avail: avail[t0 * n..t1 * n]
                .iter()
                .flat_map(|&m| (0..a).map(move |x| ActionMask(m).contains(x as u8) as u8 as f32))
                .collect(),
            state: state[t0 * state_dim..t1 * state_dim].to_vec(),
            actions: actions[s0 * n..s1 * n].iter().map(|&x| x as u8).collect(),
            rewards: rewards[s0..s1].to_vec(),
            terminal: terminal[k] != 0,
        });
        (at_t, at_s) = (t1, s1);
    }
    Ok(out)
}
