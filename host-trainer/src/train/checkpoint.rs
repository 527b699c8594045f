//! Checkpoints of `isa train`, and resuming a stopped run so that it ends as the
//! uninterrupted run does.
//!
//! A checkpoint is taken at the top of the training loop, after the greedy test that falls
//! due there and before the next rollout: a loop boundary, where no episode batch is half
//! collected and no update half done. Everything the rest of the run depends on is saved:
//! the acting policy's actor and critic, their Adam moments and step counts, the value-norm
//! statistics, both random generators, the phase, the visit counters, the goal buffer, the
//! buffer of finished episodes, every environment's episode in flight (its sequences, its
//! previous actions, its goal, the recurrent states), the rolling train-success window and
//! the metrics bookkeeping (rows written, next test step, last test, summary so far with the
//! best tests, time shares and wall time). The influence scopes are recorded too: phase A is
//! recomputed from the seed on resume (milliseconds, deterministic) and must give the
//! recorded sets.
//!
//! The best policies (`explore-best.safetensors`, `goal-best.safetensors`, `goals-best.json`)
//! are files of their own, not in the checkpoint. A killed run may have written a best after
//! its last checkpoint: the resumed run replays those tests bit for bit and writes the same
//! files again at the same tests, so it ends with the uninterrupted run's files; until it
//! gets there, the files can be newer than the best its checkpoint recorded. A checkpoint of
//! a build before the best policies were kept records none: the resumed run's best counts
//! from the resume on.
//!
//! # File
//!
//! `RUN/checkpoint.safetensors`, one [safetensors] file (any safetensors reader opens it):
//!
//! | tensor | dtype | contents |
//! | --- | --- | --- |
//! | `actor.*`, `critic.*` | F32 | the acting policy's parameters, as in `goal.safetensors` |
//! | `adam.m.<param>`, `adam.v.<param>` | F32 | Adam's first and second moments |
//! | `collector.h_actor`, `collector.h_critic` | F32 | recurrent states, `(envs * agents, H)` |
//! | `episodes.*` | | the episodes the next updates train on, one sequence per agent |
//! | `inflight.*` | | each environment's episode so far, one sequence per agent |
//! | `slot.<e>.state` | F32 | environment `e`'s state (checked after replaying its actions) |
//! | `slot.<e>.goal.{padded,common,special.<i>}` | F32 | its episode's goal, in phase C |
//! | `goals` | F32 | the goal buffer, `(len, state dims)`, oldest first |
//! | `counter.common.*`, `counter.special.<i>.*` | U64, U32 | visit counters as (hash, count) |
//!
//! A sequence set `<p>` is `<p>.len` (U64, steps of each sequence), `<p>.inputs`,
//! `<p>.avail`, `<p>.log_probs`, `<p>.values`, `<p>.rewards`, `<p>.bootstrap` (F32),
//! `<p>.actions` (U32) and `<p>.terminal` (U8), each the sequences' values end to end.
//!
//! The header's `__metadata__` holds `format` (`isa-train-checkpoint`), `version` (`1`),
//! `state` (JSON: task, seed, configuration, counters of the loop, generator states, Adam
//! step counts, bookkeeping; every float that reaches an output is stored as its bit
//! pattern) and `crc32`: the CRC-32 (IEEE) of `state` followed by every tensor's name and
//! bytes in name order.
//!
//! The file is written to `checkpoint.safetensors.tmp`, synced, and renamed over the
//! previous checkpoint (then the directory is synced): a crash at any moment leaves the
//! previous checkpoint or the new one, whole. The metrics files are synced first, so they
//! always hold at least the rows the checkpoint counts.
//!
//! # Resume
//!
//! `isa train --resume DIR` takes the run's task, seed and configuration from the checkpoint
//! ([`RunOf`]); given another task, seed or configuration by a flag, it refuses the
//! checkpoint (naming the keys that differ), one whose networks have other shapes, and a damaged or truncated file; it cuts
//! `metrics.csv` and `metrics.jsonl` back to the rows the checkpoint counts and continues.
//! The rows then written are the uninterrupted run's, bit for bit, except `sps` (wall
//! clock); `tests/checkpoint.rs` checks it.
//!
//! [safetensors]: https://huggingface.co/docs/safetensors

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::error::{bail, err, Context, Result};
use candle_core::Tensor;
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::{
    BestTest, Collector, EpisodeGoal, Features, Isa, Phase, Rolling, RunFiles, Summary, TimeShares,
    TrainOptions, Trainee,
};
use crate::config::TrainConfig;
use crate::ppo::{Learner, Sequence, UpdateStats, ValueNorm};
use crate::scope::TeamScopes;
use crate::task::{make_task, TaskName};

/// The checkpoint's file name in the run directory.
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// Env steps between checkpoints unless told otherwise (21 in a 2.1M-step run).
pub const DEFAULT_CHECKPOINT_EVERY: usize = 100_000;

const FORMAT: &str = "isa-train-checkpoint";
const VERSION: u32 = 1;

/// How a run writes and resumes checkpoints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpoints {
    /// Env steps between checkpoints; one is also written when the budget is spent. 0: none.
    pub every: usize,
    /// Continue the run in `TrainOptions::out` from its checkpoint instead of starting anew.
    pub resume: bool,
    /// For tests: stop with an error at the first loop boundary at or after this env step
    /// (after its checkpoint, if one is due), as a killed run would stop.
    pub stop_at: Option<usize>,
}

impl Default for Checkpoints {
    fn default() -> Self {
        Checkpoints {
            every: DEFAULT_CHECKPOINT_EVERY,
            resume: false,
            stop_at: None,
        }
    }
}

/// Set by [`interrupt`]: every run of the process stops at its next loop boundary, after
/// writing its checkpoint there (so Ctrl-C loses no work; `isa train --resume` continues).
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Asks every run of the process to checkpoint and stop at its next loop boundary (what
/// `isa train` does on Ctrl-C, SIGTERM or SIGHUP).
pub fn interrupt() {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Whether [`interrupt`] was called.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// The run's state, borrowed from `train` for a save or a restore.
pub(super) struct Run<'r, 'a> {
    pub opts: &'r TrainOptions,
    pub scopes: &'r TeamScopes,
    pub features: &'r Features,
    pub start: Instant,
    pub steps: &'r mut usize,
    pub phase: &'r mut Phase,
    pub rng: &'r mut Rng,
    pub test_rng: &'r mut Rng,
    pub trainee: &'r mut Trainee,
    pub isa: &'r mut Isa<'a>,
    pub collector: &'r mut Collector,
    pub train_success: &'r mut Rolling,
    pub next_test: &'r mut usize,
    pub last_test: &'r mut Option<usize>,
    pub summary: &'r mut Summary,
    pub time: &'r mut TimeShares,
    pub files: &'r mut RunFiles,
}

/// When the next checkpoint is due.
pub(super) struct Checkpointer {
    every: usize,
    next: usize,
    stop_at: Option<usize>,
}

impl Checkpointer {
    /// Checkpoints every `ck.every` env steps from `steps` on (at the multiples of `every`).
    pub fn new(ck: &Checkpoints, steps: usize) -> Self {
        Checkpointer {
            every: ck.every,
            next: next_multiple(steps, ck.every),
            stop_at: ck.stop_at,
        }
    }

    /// At a loop boundary: saves a checkpoint if one is due (or the budget is spent), then
    /// stops the run if the test hook says so.
    pub fn at_boundary(&mut self, run: &mut Run<'_, '_>) -> Result<()> {
        let steps = *run.steps;
        let stop = interrupted();
        if self.every > 0 && (steps >= self.next || steps >= run.opts.config.total_steps || stop) {
            save(run).with_context(|| format!("writing the checkpoint at env step {steps}"))?;
            self.next = next_multiple(steps, self.every);
        }
        if stop {
            let dir = run.opts.out.display();
            if self.every == 0 {
                bail!(
                    "interrupted at env step {steps}, without a checkpoint (--checkpoint-every \
                     0): the run cannot be resumed"
                );
            }
            bail!(
                "interrupted at env step {steps}: checkpoint written to {dir}/{CHECKPOINT}; \
                 continue with `isa train --resume {dir}`"
            );
        }
        if let Some(stop) = self.stop_at.filter(|&k| steps >= k) {
            bail!("stopped at env step {steps} (asked to stop at {stop})");
        }
        Ok(())
    }
}

/// The smallest multiple of `every` above `steps` (`usize::MAX` when `every` is 0).
fn next_multiple(steps: usize, every: usize) -> usize {
    if every == 0 {
        return usize::MAX;
    }
    (steps / every + 1).saturating_mul(every)
}

// ---------------------------------------------------------------------------------------------
// The state in the header
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Serialize, Deserialize)]
struct State {
    task: String,
    seed: u64,
    config: TrainConfig,
    scopes: ScopesRecord,
    steps: usize,
    phase: String,
    rng: (u64, u64),
    test_rng: (u64, u64),
    metrics_rows: usize,
    next_test: usize,
    last_test: Option<usize>,
    /// `Summary::final_success_rate`'s bits, and the first steps at 0.5 and 0.9.
    final_success_rate: u32,
    first_step_at_0_5: Option<usize>,
    first_step_at_0_9: Option<usize>,
    /// The best greedy tests so far (success rate's bits, env step) of the exploration and the
    /// goal-conditioned policy (absent in checkpoints of builds before they were kept).
    #[serde(default)]
    best_explore: Option<(u32, usize)>,
    #[serde(default)]
    best_goal: Option<(u32, usize)>,
    /// Influence scope, data collection, credit assignment, training, evaluation (seconds).
    time: [f64; 5],
    wall_seconds: f64,
    train_success: Vec<bool>,
    trainee: TraineeRecord,
    slots: Vec<SlotRecord>,
}

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct ScopesRecord {
    /// D(a) of every agent and action.
    d_action: Vec<Vec<Vec<usize>>>,
    d_c: Vec<usize>,
}

impl ScopesRecord {
    fn of(s: &TeamScopes) -> Self {
        let dims =
            |d: Option<&isa_core::scope::DimSet>| d.map_or(Vec::new(), |d| d.iter().collect());
        ScopesRecord {
            d_action: (0..s.n_agents())
                .map(|i| (0..s.n_actions()).map(|a| dims(s.d_action(i, a))).collect())
                .collect(),
            d_c: s.d_c().iter().collect(),
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct TraineeRecord {
    with_goal: bool,
    /// Network input width, hidden size and actions.
    input: usize,
    hidden: usize,
    n_actions: usize,
    actor_adam_steps: usize,
    critic_adam_steps: usize,
    /// `ValueNorm` beta, mean, mean square and debiasing term, as bits.
    value_norm: [u64; 4],
    episodes: usize,
    new_episodes: usize,
    /// The last update's policy loss, value loss, entropy, approx KL and clip fraction, bits.
    last: [u32; 5],
}

#[derive(Debug, Serialize, Deserialize)]
struct SlotRecord {
    prev: Vec<usize>,
    goal: bool,
    /// The episode's reset seed (the grid tasks ignore it; a skirmish shuffles by it).
    #[serde(default)]
    seed: u64,
}

// ---------------------------------------------------------------------------------------------
// Tensors in and out
// ---------------------------------------------------------------------------------------------

/// Named raw tensors, in name order.
#[derive(Default)]
struct Tensors(BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>);

impl Tensors {
    fn put(&mut self, name: impl Into<String>, dtype: Dtype, shape: Vec<usize>, bytes: Vec<u8>) {
        self.0.insert(name.into(), (dtype, shape, bytes));
    }
    fn f32(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[f32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::F32, shape, bytes);
    }
    fn f32_flat(&mut self, name: impl Into<String>, v: &[f32]) {
        self.f32(name, vec![v.len()], v);
    }
    fn u32_flat(&mut self, name: impl Into<String>, v: &[u32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::U32, vec![v.len()], bytes);
    }
    fn u64_flat(&mut self, name: impl Into<String>, v: &[u64]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::U64, vec![v.len()], bytes);
    }
    fn tensor(&mut self, name: impl Into<String>, t: &Tensor) -> Result<()> {
        let shape = t.dims().to_vec();
        self.f32(name, shape, &t.flatten_all()?.to_vec1::<f32>()?);
        Ok(())
    }
    fn sequences<'s>(&mut self, prefix: &str, seqs: impl Iterator<Item = &'s Sequence>) {
        let mut s = Sequence::default();
        let (mut lens, mut bootstrap, mut terminal) = (Vec::new(), Vec::new(), Vec::new());
        for q in seqs {
            lens.push(q.len() as u64);
            s.inputs.extend_from_slice(&q.inputs);
            s.actions.extend_from_slice(&q.actions);
            s.avail.extend_from_slice(&q.avail);
            s.log_probs.extend_from_slice(&q.log_probs);
            s.values.extend_from_slice(&q.values);
            s.rewards.extend_from_slice(&q.rewards);
            bootstrap.push(q.bootstrap);
            terminal.push(q.terminal as u8);
        }
        self.u64_flat(format!("{prefix}.len"), &lens);
        self.f32_flat(format!("{prefix}.inputs"), &s.inputs);
        self.u32_flat(format!("{prefix}.actions"), &s.actions);
        self.f32_flat(format!("{prefix}.avail"), &s.avail);
        self.f32_flat(format!("{prefix}.log_probs"), &s.log_probs);
        self.f32_flat(format!("{prefix}.values"), &s.values);
        self.f32_flat(format!("{prefix}.rewards"), &s.rewards);
        self.f32_flat(format!("{prefix}.bootstrap"), &bootstrap);
        let terminal_len = terminal.len();
        self.put(
            format!("{prefix}.terminal"),
            Dtype::U8,
            vec![terminal_len],
            terminal,
        );
    }

    /// CRC-32 of `state` then of every tensor's name and bytes, in name order.
    fn crc(&self, state: &str) -> u32 {
        crc_of(
            state,
            self.0
                .iter()
                .map(|(k, (_, _, b))| (k.as_str(), b.as_slice())),
        )
    }
}

fn crc_of<'a>(state: &str, tensors: impl Iterator<Item = (&'a str, &'a [u8])>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(state.as_bytes());
    for (name, bytes) in tensors {
        h.update(name.as_bytes());
        h.update(bytes);
    }
    h.finalize()
}

/// A parsed checkpoint's tensors, read with their dtype and shape checked.
struct Reader<'d>(SafeTensors<'d>);

impl<'d> Reader<'d> {
    fn view(&self, name: &str, dtype: Dtype) -> Result<TensorView<'d>> {
        let t = self
            .0
            .tensor(name)
            .map_err(|_| err!("the checkpoint has no tensor `{name}`"))?;
        if t.dtype() != dtype {
            bail!(
                "checkpoint tensor `{name}` is {:?}, expected {dtype:?}",
                t.dtype()
            );
        }
        Ok(t)
    }
    /// The values of `name`, whose shape must be `shape`.
    fn f32(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let t = self.view(name, Dtype::F32)?;
        if t.shape() != shape {
            bail!(
                "checkpoint tensor `{name}` has shape {:?}, this run's is {shape:?}",
                t.shape()
            );
        }
        Ok(t.data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    /// The values of `name`, whatever its shape.
    fn f32_flat(&self, name: &str) -> Result<Vec<f32>> {
        let shape = self.view(name, Dtype::F32)?.shape().to_vec();
        self.f32(name, &shape)
    }
    fn u32_flat(&self, name: &str) -> Result<Vec<u32>> {
        Ok(self
            .view(name, Dtype::U32)?
            .data()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    fn u64_flat(&self, name: &str) -> Result<Vec<u64>> {
        Ok(self
            .view(name, Dtype::U64)?
            .data()
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect())
    }
    /// `count` sequences of `input` features and `n_actions` actions, stored under `prefix`.
    fn sequences(
        &self,
        prefix: &str,
        count: usize,
        input: usize,
        n_actions: usize,
    ) -> Result<Vec<Sequence>> {
        let lens = self.u64_flat(&format!("{prefix}.len"))?;
        let get = |k: &str| self.f32_flat(&format!("{prefix}.{k}"));
        let (inputs, avail) = (get("inputs")?, get("avail")?);
        let (log_probs, values, rewards) = (get("log_probs")?, get("values")?, get("rewards")?);
        let bootstrap = get("bootstrap")?;
        let actions = self.u32_flat(&format!("{prefix}.actions"))?;
        let terminal = self.view(&format!("{prefix}.terminal"), Dtype::U8)?.data();
        let total: usize = lens.iter().map(|&l| l as usize).sum();
        if lens.len() != count
            || bootstrap.len() != count
            || terminal.len() != count
            || inputs.len() != total * input
            || avail.len() != total * n_actions
            || [actions.len(), log_probs.len(), values.len(), rewards.len()] != [total; 4]
        {
            bail!("the checkpoint's `{prefix}` sequences have inconsistent lengths");
        }
        let mut at = 0;
        let mut out = Vec::with_capacity(count);
        for (k, &len) in lens.iter().enumerate() {
            let r = at..at + len as usize;
            out.push(Sequence {
                inputs: inputs[r.start * input..r.end * input].to_vec(),
                actions: actions[r.clone()].to_vec(),
                avail: avail[r.start * n_actions..r.end * n_actions].to_vec(),
                log_probs: log_probs[r.clone()].to_vec(),
                values: values[r.clone()].to_vec(),
                rewards: rewards[r.clone()].to_vec(),
                bootstrap: bootstrap[k],
                terminal: terminal[k] != 0,
            });
            at = r.end;
        }
        Ok(out)
    }
}

// ---------------------------------------------------------------------------------------------
// Save
// ---------------------------------------------------------------------------------------------

fn learner_tensors(t: &mut Tensors, learner: &Learner) -> Result<()> {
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
    Ok(())
}

/// Writes `run`'s checkpoint into its run directory (temporary file, sync, rename).
fn save(run: &mut Run<'_, '_>) -> Result<()> {
    let features = run.features;
    let trainee = &*run.trainee;
    let learner = &trainee.learner;
    let mut t = Tensors::default();
    learner_tensors(&mut t, learner)?;
    t.sequences("episodes", trainee.episodes.iter().flatten());
    let c = &*run.collector;
    t.sequences("inflight", c.slots.iter().flat_map(|s| s.seqs.iter()));
    t.tensor("collector.h_actor", &c.h_actor)?;
    t.tensor("collector.h_critic", &c.h_critic)?;
    let mut state_buf = vec![0.0f32; c.state.len()];
    for (e, s) in c.slots.iter().enumerate() {
        s.env.write_state(&mut state_buf)?;
        t.f32_flat(format!("slot.{e}.state"), &state_buf);
        if let Some(g) = &s.goal {
            let flat: Vec<f32> = g.padded.iter().flatten().copied().collect();
            t.f32(
                format!("slot.{e}.goal.padded"),
                vec![g.padded.len(), features.goal_len],
                &flat,
            );
            t.f32_flat(format!("slot.{e}.goal.common"), &g.common);
            for (i, sp) in g.special.iter().enumerate() {
                t.f32_flat(format!("slot.{e}.goal.special.{i}"), sp);
            }
        }
    }
    let isa = &*run.isa;
    let goals: Vec<f32> = isa.goals.iter().flatten().copied().collect();
    t.f32("goals", vec![isa.goals.len(), isa.goals.dims()], &goals);
    let counters = std::iter::once(("counter.common".to_string(), &isa.common_counter)).chain(
        isa.special_counters
            .iter()
            .enumerate()
            .map(|(i, c)| (format!("counter.special.{i}"), c)),
    );
    for (name, counter) in counters {
        let (hashes, counts): (Vec<u64>, Vec<u32>) = counter.entries().unzip();
        t.u64_flat(format!("{name}.hashes"), &hashes);
        t.u32_flat(format!("{name}.counts"), &counts);
    }

    let vn = learner.value_norm.to_parts();
    let last = trainee.last;
    let time = *run.time;
    let shape = learner.actor.shape();
    let state = State {
        task: run.opts.task.name().to_string(),
        seed: run.opts.seed,
        config: run.opts.config.clone(),
        scopes: ScopesRecord::of(run.scopes),
        steps: *run.steps,
        phase: run.phase.name().to_string(),
        rng: run.rng.to_parts(),
        test_rng: run.test_rng.to_parts(),
        metrics_rows: run.files.rows,
        next_test: *run.next_test,
        last_test: *run.last_test,
        final_success_rate: run.summary.final_success_rate.to_bits(),
        first_step_at_0_5: run.summary.first_step_at_0_5,
        first_step_at_0_9: run.summary.first_step_at_0_9,
        best_explore: run.summary.best_explore.map(BestTest::to_parts),
        best_goal: run.summary.best_goal.map(BestTest::to_parts),
        time: [
            time.influence_scope,
            time.data_collection,
            time.credit_assignment,
            time.training,
            time.evaluation,
        ],
        wall_seconds: run.start.elapsed().as_secs_f64(),
        train_success: run.train_success.0.iter().copied().collect(),
        trainee: TraineeRecord {
            with_goal: trainee.with_goal,
            input: shape.input,
            hidden: shape.hidden,
            n_actions: shape.output,
            actor_adam_steps: learner.actor_opt.step_count(),
            critic_adam_steps: learner.critic_opt.step_count(),
            value_norm: [
                learner.value_norm.beta.to_bits(),
                vn[0].to_bits(),
                vn[1].to_bits(),
                vn[2].to_bits(),
            ],
            episodes: trainee.episodes.len(),
            new_episodes: trainee.new_episodes,
            last: [
                last.policy_loss.to_bits(),
                last.value_loss.to_bits(),
                last.entropy.to_bits(),
                last.approx_kl.to_bits(),
                last.clipfrac.to_bits(),
            ],
        },
        slots: c
            .slots
            .iter()
            .map(|s| SlotRecord {
                prev: s.prev.clone(),
                goal: s.goal.is_some(),
                seed: s.seed,
            })
            .collect(),
    };
    let state = serde_json::to_string(&state)?;
    let metadata = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("version".to_string(), VERSION.to_string()),
        ("crc32".to_string(), format!("{:08x}", t.crc(&state))),
        ("state".to_string(), state),
    ]);
    let views =
        t.0.iter()
            .map(|(k, (dtype, shape, bytes))| {
                Ok((k.as_str(), TensorView::new(*dtype, shape.clone(), bytes)?))
            })
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let bytes = safetensors::serialize(views, Some(metadata))?;

    // The rows the checkpoint counts are on disk before it is.
    run.files.sync()?;
    let dir = &run.opts.out;
    let path = dir.join(CHECKPOINT);
    let tmp = dir.join(format!("{CHECKPOINT}.tmp"));
    let mut f = fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(&bytes)
        .and_then(|()| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    drop(f);
    fs::rename(&tmp, &path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    // The rename itself on disk.
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing {}", dir.display()))?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Read and restore
// ---------------------------------------------------------------------------------------------

/// What a run's checkpoint says the run is: its task, seed and configuration. `isa train
/// --resume DIR` starts from these, so that a run resumes with no flag repeated.
#[derive(Debug, Clone)]
pub struct RunOf {
    pub task: TaskName,
    pub seed: u64,
    pub config: TrainConfig,
}

impl RunOf {
    /// Reads the checkpoint in `dir` (refused as `Saved::read` refuses it: missing, damaged,
    /// or of a task this build does not know).
    pub fn read(dir: &Path) -> Result<Self> {
        let (path, _, state) = load(dir)?;
        let task = TaskName::from_name(&state.task).with_context(|| {
            format!(
                "refusing {}: it is a checkpoint of task `{}`, which this build does not know",
                path.display(),
                state.task
            )
        })?;
        Ok(RunOf {
            task,
            seed: state.seed,
            config: state.config,
        })
    }
}

/// The checkpoint of the run in `dir`: its path, bytes and parsed state.
fn load(dir: &Path) -> Result<(PathBuf, Vec<u8>, State)> {
    let path = dir.join(CHECKPOINT);
    let bytes = match fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
            "no checkpoint to resume: {} does not exist (was the run started with \
             --checkpoint-every 0, or stopped before its first checkpoint?)",
            path.display()
        ),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let state = parse(&bytes).with_context(|| {
        format!(
            "refusing {}: the file is damaged or truncated",
            path.display()
        )
    })?;
    Ok((path, bytes, state))
}

/// A checkpoint read from disk and checked against the run that resumes it.
pub(super) struct Saved {
    path: PathBuf,
    bytes: Vec<u8>,
    state: State,
}

impl Saved {
    /// Reads `opts.out`'s checkpoint and refuses it unless it is whole and of the same task,
    /// seed and configuration as `opts`.
    pub fn read(opts: &TrainOptions) -> Result<Self> {
        let (path, bytes, state) = load(&opts.out)?;
        let theirs = format!("task {} (seed {})", state.task, state.seed);
        if state.task != opts.task.name() || state.seed != opts.seed {
            bail!(
                "refusing {}: it is a checkpoint of {theirs}, this run is task {} (seed {}); \
                 resume without --task and --seed (the checkpoint gives them)",
                path.display(),
                opts.task.name(),
                opts.seed
            );
        }
        let diff = config_diff(&state.config, &opts.config)?;
        if !diff.is_empty() {
            bail!(
                "refusing {}: it was written with another configuration ({}); resume without \
                 the flags that change it (the checkpoint gives the run's configuration)",
                path.display(),
                diff.join(", ")
            );
        }
        Ok(Saved { path, bytes, state })
    }

    /// Rows of `metrics.csv` (without its header) and `metrics.jsonl` the checkpoint counts.
    pub fn metrics_rows(&self) -> usize {
        self.state.metrics_rows
    }

    /// The run's start, moved back by the wall time before the checkpoint (for `sps`).
    pub fn start(&self) -> Instant {
        let before = Duration::try_from_secs_f64(self.state.wall_seconds).unwrap_or_default();
        Instant::now()
            .checked_sub(before)
            .unwrap_or_else(Instant::now)
    }

    /// Puts the checkpoint's state into `run` (freshly set up by `train`).
    pub fn restore(&self, run: &mut Run<'_, '_>) -> Result<()> {
        self.restore_inner(run)
            .with_context(|| format!("resuming from {}", self.path.display()))
    }

    fn restore_inner(&self, run: &mut Run<'_, '_>) -> Result<()> {
        let st = &self.state;
        let r = Reader(SafeTensors::deserialize(&self.bytes)?);
        if ScopesRecord::of(run.scopes) != st.scopes {
            bail!(
                "the influence scopes recomputed from the seed differ from the checkpoint's \
                 (was it written by another build?)"
            );
        }
        let cfg = &run.opts.config;
        *run.steps = st.steps;
        *run.phase = match st.phase.as_str() {
            "explore" => Phase::Explore,
            "goal" => Phase::Goal,
            "team" if cfg.algo == crate::config::Algo::Ippo => Phase::Team,
            other => bail!("the checkpoint's phase `{other}` is not one of this run's"),
        };
        *run.rng = Rng::from_parts(st.rng.0, st.rng.1);
        *run.test_rng = Rng::from_parts(st.test_rng.0, st.test_rng.1);
        *run.next_test = st.next_test;
        *run.last_test = st.last_test;
        run.summary.final_success_rate = f32::from_bits(st.final_success_rate);
        run.summary.first_step_at_0_5 = st.first_step_at_0_5;
        run.summary.first_step_at_0_9 = st.first_step_at_0_9;
        run.summary.best_explore = st.best_explore.map(BestTest::from_parts);
        run.summary.best_goal = st.best_goal.map(BestTest::from_parts);
        let [a, b, c, d, e] = st.time;
        *run.time = TimeShares {
            influence_scope: a,
            data_collection: b,
            credit_assignment: c,
            training: d,
            evaluation: e,
        };
        run.train_success.0 = st.train_success.iter().copied().collect();

        // The trainee: a fresh learner of the checkpoint's kind, then its parameters and
        // optimiser state (the generator that draws a fresh learner's weights is restored
        // above, so this draw is thrown away).
        let tr = &st.trainee;
        let mut scratch = Rng::new(0);
        let mut trainee = Trainee::new(run.features, cfg, tr.with_goal, &mut scratch)?;
        let shape = trainee.learner.actor.shape();
        if (shape.input, shape.hidden, shape.output) != (tr.input, tr.hidden, tr.n_actions) {
            bail!(
                "the checkpoint's networks have input {}, hidden {} and {} actions, this \
                 run's have {}, {} and {}",
                tr.input,
                tr.hidden,
                tr.n_actions,
                shape.input,
                shape.hidden,
                shape.output
            );
        }
        restore_learner(&r, &mut trainee.learner, tr)?;
        let (input, n_actions) = (shape.input, shape.output);
        let n = run.features.n_agents;
        let seqs = r.sequences("episodes", tr.episodes * n, input, n_actions)?;
        trainee.episodes = seqs.chunks(n.max(1)).map(|c| c.to_vec()).collect();
        trainee.new_episodes = tr.new_episodes;
        let l = tr.last.map(f32::from_bits);
        trainee.last = UpdateStats {
            policy_loss: l[0],
            value_loss: l[1],
            entropy: l[2],
            approx_kl: l[3],
            clipfrac: l[4],
        };
        *run.trainee = trainee;

        restore_isa(&r, run.isa)?;
        restore_collector(&r, st, run, input, n_actions)?;
        Ok(())
    }
}

/// The checkpoint's state, after its format, version and checksum are checked.
fn parse(bytes: &[u8]) -> Result<State> {
    let st =
        SafeTensors::deserialize(bytes).map_err(|e| err!("not a valid safetensors file: {e}"))?;
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| err!("not a valid safetensors file: {e}"))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let field = |k: &str| {
        meta.get(k)
            .map(String::as_str)
            .with_context(|| format!("not an `isa train` checkpoint (no `{k}` in its header)"))
    };
    if field("format")? != FORMAT {
        bail!(
            "not an `isa train` checkpoint (format `{}`)",
            field("format")?
        );
    }
    if field("version")? != VERSION.to_string() {
        bail!(
            "checkpoint format version {}, this build reads version {VERSION}",
            field("version")?
        );
    }
    let state = field("state")?;
    let mut names = st.names();
    names.sort_unstable();
    let views: Vec<(&str, TensorView<'_>)> = names
        .into_iter()
        .map(|n| Ok((n, st.tensor(n)?)))
        .collect::<Result<_, safetensors::SafeTensorError>>(
    )?;
    let computed = crc_of(state, views.iter().map(|(n, v)| (*n, v.data())));
    let stored = field("crc32")?;
    if format!("{computed:08x}") != stored {
        bail!("checksum mismatch (stored {stored}, computed {computed:08x})");
    }
    serde_json::from_str(state).context("its state does not parse")
}

/// The keys whose values differ between two configurations, as "`key` is A in the
/// checkpoint, B here".
fn config_diff(saved: &TrainConfig, ours: &TrainConfig) -> Result<Vec<String>> {
    let a = toml::Table::try_from(saved)?;
    let b = toml::Table::try_from(ours)?;
    Ok(a.iter()
        .filter(|(k, v)| b.get(*k) != Some(*v))
        .map(|(k, v)| {
            let here = b.get(k).map_or("absent".to_string(), |x| x.to_string());
            format!("`{k}` is {v} in the checkpoint, {here} here")
        })
        .collect())
}

fn restore_learner(r: &Reader<'_>, learner: &mut Learner, tr: &TraineeRecord) -> Result<()> {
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
        (&mut learner.actor_opt, tr.actor_adam_steps),
        (&mut learner.critic_opt, tr.critic_adam_steps),
    ] {
        opt.set_state(steps, |name| {
            Ok((
                r.f32_flat(&format!("adam.m.{name}"))?,
                r.f32_flat(&format!("adam.v.{name}"))?,
            ))
        })?;
    }
    let [beta, m, s, d] = tr.value_norm.map(f64::from_bits);
    learner.value_norm = ValueNorm::from_parts(beta, [m, s, d]);
    Ok(())
}

fn restore_isa(r: &Reader<'_>, isa: &mut Isa<'_>) -> Result<()> {
    let dims = isa.goals.dims();
    let goals = r.f32_flat("goals")?;
    if dims == 0 || goals.len() % dims != 0 {
        bail!("the checkpoint's goal buffer does not hold states of {dims} values");
    }
    isa.goals.clear();
    for g in goals.chunks_exact(dims) {
        match isa.goals.insert(g) {
            Ok(isa_core::goal_buffer::Inserted::New) => {}
            other => bail!("the checkpoint's goal buffer does not restore ({other:?})"),
        }
    }
    let n = isa.special_counters.len();
    let counters = std::iter::once(("counter.common".to_string(), &mut isa.common_counter)).chain(
        isa.special_counters
            .iter_mut()
            .enumerate()
            .map(|(i, c)| (format!("counter.special.{i}"), c)),
    );
    for (name, counter) in counters {
        let hashes = r.u64_flat(&format!("{name}.hashes"))?;
        let counts = r.u32_flat(&format!("{name}.counts"))?;
        if hashes.len() != counts.len() || counts.contains(&0) {
            bail!("the checkpoint's `{name}` entries are inconsistent");
        }
        counter.clear();
        for (h, c) in hashes.into_iter().zip(counts) {
            counter
                .add_hash(h, c)
                .map_err(|e| err!("restoring `{name}`: {e}"))?;
        }
    }
    if r.0.tensor(&format!("counter.special.{n}.hashes")).is_ok() {
        bail!("the checkpoint has visit counters for more than {n} agents");
    }
    Ok(())
}

fn restore_collector(
    r: &Reader<'_>,
    st: &State,
    run: &mut Run<'_, '_>,
    input: usize,
    n_actions: usize,
) -> Result<()> {
    let c = &mut *run.collector;
    let n = c.n;
    if st.slots.len() != c.slots.len() {
        bail!(
            "the checkpoint has {} environments, this run {}",
            st.slots.len(),
            c.slots.len()
        );
    }
    let mut seqs = r
        .sequences("inflight", c.slots.len() * n, input, n_actions)?
        .into_iter();
    let mut state = vec![0.0f32; c.state.len()];
    for (e, (slot, rec)) in c.slots.iter_mut().zip(&st.slots).enumerate() {
        slot.seqs = seqs.by_ref().take(n).collect();
        if rec.prev.len() != n {
            bail!(
                "environment {e}: {} previous actions for {n} agents",
                rec.prev.len()
            );
        }
        slot.prev = rec.prev.clone();
        // The environment: a fresh episode (tasks are deterministic from their reset seed),
        // replayed through the actions of its episode so far, then checked against the saved
        // state.
        let mut env = make_task(run.opts.task, Some(n))?;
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
            let g = run.features.goal_len;
            let padded = r.f32(&format!("slot.{e}.goal.padded"), &[n, g])?;
            Some(EpisodeGoal {
                padded: padded.chunks(g.max(1)).map(|c| c.to_vec()).collect(),
                common: r.f32_flat(&format!("slot.{e}.goal.common"))?,
                special: (0..n)
                    .map(|i| r.f32_flat(&format!("slot.{e}.goal.special.{i}")))
                    .collect::<Result<_>>()?,
            })
        } else {
            None
        };
    }
    let hidden = run.trainee.learner.actor.shape().hidden;
    let dev = run.trainee.learner.device().clone();
    let rows = c.rows;
    c.h_actor = Tensor::from_vec(
        r.f32("collector.h_actor", &[rows, hidden])?,
        (rows, hidden),
        &dev,
    )?;
    c.h_critic = Tensor::from_vec(
        r.f32("collector.h_critic", &[rows, hidden])?,
        (rows, hidden),
        &dev,
    )?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The metrics files of a resumed run
// ---------------------------------------------------------------------------------------------

impl RunFiles {
    /// Opens `dir`'s metrics files for appending, cut back to their first `rows` rows (the
    /// CSV keeps its header). An error if either holds fewer.
    pub(super) fn reopen(dir: &Path, rows: usize) -> Result<Self> {
        let cut = |name: &str, keep_lines: usize| -> Result<fs::File> {
            let path = dir.join(name);
            let text = fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            let ends: Vec<usize> = text
                .iter()
                .enumerate()
                .filter(|(_, &b)| b == b'\n')
                .map(|(i, _)| i + 1)
                .take(keep_lines)
                .collect();
            if ends.len() < keep_lines {
                bail!(
                    "{} holds {} complete lines, the checkpoint counts {keep_lines}",
                    path.display(),
                    ends.len()
                );
            }
            let len = ends.last().copied().unwrap_or(0);
            let f = fs::OpenOptions::new()
                .append(true)
                .open(&path)
                .with_context(|| format!("opening {}", path.display()))?;
            f.set_len(len as u64)
                .with_context(|| format!("truncating {}", path.display()))?;
            Ok(f)
        };
        Ok(RunFiles {
            csv: cut("metrics.csv", rows + 1)?,
            jsonl: cut("metrics.jsonl", rows)?,
            rows,
        })
    }

    /// Both files on disk.
    fn sync(&self) -> Result<()> {
        self.csv.sync_data().context("syncing metrics.csv")?;
        self.jsonl.sync_data().context("syncing metrics.jsonl")?;
        Ok(())
    }
}
