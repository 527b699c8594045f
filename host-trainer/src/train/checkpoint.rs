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
//! `state` (JSON: task, for a scenario file its record (name, path, fnv1a64 hash, text:
//! [`crate::task::ScenarioRecord`]), seed, configuration, counters of the loop, generator states, Adam
//! step counts, bookkeeping; every float that reaches an output is stored as its bit
//! pattern) and `crc32`: the CRC-32 (IEEE) of `state` followed by every tensor's name and
//! bytes in name order.
//!
//! Each part is saved and restored beside its owner's definition (`Trainee::save`,
//! `Collector::save`, `Isa::save`, `Counts::save`, `Summary::to_record`, and the run's own
//! fields in `Run::save_checkpoint`); this module holds the format: the tensors, the header,
//! the CRC, the atomic write, and the checks that a checkpoint fits the run resuming it. The
//! header's arrays (`time`, `value_norm`, `last`, the best tests) are the on-disk form of
//! named Rust fields, converted in one place each, so that checkpoints of earlier builds
//! (version 1) still resume.
//!
//! The file is written to `checkpoint.safetensors.tmp`, synced, and renamed over the
//! previous checkpoint (then the directory is synced): a crash at any moment leaves the
//! previous checkpoint or the new one, whole. The metrics files are synced first, so they
//! always hold at least the rows the checkpoint counts.
//!
//! # Resume
//!
//! `isa train --resume DIR` takes the run's task, seed and configuration from the checkpoint
//! ([`RunOf`]; a scenario file's run plays the recorded text, the file is not read again);
//! given another task (or a `--scenario` file whose name or bytes differ from the recorded
//! one), seed or configuration by a flag, it refuses the
//! checkpoint (naming the keys that differ), one whose networks have other shapes, and a damaged or truncated file; it cuts
//! `metrics.csv` and `metrics.jsonl` back to the rows the checkpoint counts and continues.
//! The rows then written are the uninterrupted run's, bit for bit, except `sps` (wall
//! clock); `tests/checkpoint.rs` checks it.
//!
//! [safetensors]: https://huggingface.co/docs/safetensors

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{bail, err, Context, Result};
use candle_core::Tensor;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::ppo::Sequence;
use crate::task::{ScenarioRecord, TaskSpec};
use crate::weights::crc_of;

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

/// How a run that did not finish is named in messages: after Ctrl-C, `stopped
/// (interrupted)` (each checkpointed at once or not started, as its message says), else
/// `failed`.
pub fn unfinished_word() -> &'static str {
    if interrupted() {
        "stopped (interrupted)"
    } else {
        "failed"
    }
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

    /// At a loop boundary of the run in `dir`, `steps` env steps into a budget of `budget`:
    /// `save`s a checkpoint if one is due (or the budget is spent, or the process was
    /// interrupted), then stops the run if it was interrupted or the test hook says so.
    pub fn at_boundary(
        &mut self,
        steps: usize,
        budget: usize,
        dir: &Path,
        save: impl FnOnce() -> Result<()>,
    ) -> Result<()> {
        let stop = interrupted();
        if self.every > 0 && (steps >= self.next || steps >= budget || stop) {
            save().with_context(|| format!("writing the checkpoint at env step {steps}"))?;
            self.next = next_multiple(steps, self.every);
        }
        if stop {
            let dir = dir.display();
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
// Tensors in and out
// ---------------------------------------------------------------------------------------------

/// Named raw tensors, in name order.
#[derive(Default)]
pub(super) struct Tensors(BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>);

impl Tensors {
    fn put(&mut self, name: impl Into<String>, dtype: Dtype, shape: Vec<usize>, bytes: Vec<u8>) {
        self.0.insert(name.into(), (dtype, shape, bytes));
    }
    pub(super) fn f32(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[f32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::F32, shape, bytes);
    }
    pub(super) fn f32_flat(&mut self, name: impl Into<String>, v: &[f32]) {
        self.f32(name, vec![v.len()], v);
    }
    pub(super) fn u32_flat(&mut self, name: impl Into<String>, v: &[u32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::U32, vec![v.len()], bytes);
    }
    pub(super) fn u64_flat(&mut self, name: impl Into<String>, v: &[u64]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.put(name, Dtype::U64, vec![v.len()], bytes);
    }
    pub(super) fn tensor(&mut self, name: impl Into<String>, t: &Tensor) -> Result<()> {
        let shape = t.dims().to_vec();
        self.f32(name, shape, &t.flatten_all()?.to_vec1::<f32>()?);
        Ok(())
    }
    pub(super) fn sequences<'s>(&mut self, prefix: &str, seqs: impl Iterator<Item = &'s Sequence>) {
        let mut s = Sequence::default();
        let (mut lens, mut bootstrap, mut terminal) = (Vec::new(), Vec::new(), Vec::new());
        for q in seqs {
            lens.push(q.len() as u64);
            s.inputs.extend_from_slice(&q.inputs);
            s.critic_inputs.extend_from_slice(&q.critic_inputs);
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
        // Only a centralised critic's (MAPPO): the other runs' checkpoints are as they were.
        if !s.critic_inputs.is_empty() {
            self.f32_flat(format!("{prefix}.critic_inputs"), &s.critic_inputs);
        }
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

/// A parsed checkpoint's tensors, read with their dtype and shape checked.
pub(super) struct Reader<'d>(SafeTensors<'d>);

impl<'d> Reader<'d> {
    /// Whether the checkpoint has a tensor `name`.
    pub(super) fn has(&self, name: &str) -> bool {
        self.0.tensor(name).is_ok()
    }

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
    pub(super) fn f32(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let t = self.view(name, Dtype::F32)?;
        if t.shape() != shape {
            bail!(
                "checkpoint tensor `{name}` has shape {:?}, this run's is {shape:?}",
                t.shape()
            );
        }
        let values: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // The CRC vouches for the bytes, not for what wrote them.
        crate::weights::check_finite("the checkpoint", &format!("tensor `{name}`"), &values)?;
        Ok(values)
    }
    /// The values of `name`, whatever its shape.
    pub(super) fn f32_flat(&self, name: &str) -> Result<Vec<f32>> {
        let shape = self.view(name, Dtype::F32)?.shape().to_vec();
        self.f32(name, &shape)
    }
    pub(super) fn u32_flat(&self, name: &str) -> Result<Vec<u32>> {
        Ok(self
            .view(name, Dtype::U32)?
            .data()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    pub(super) fn u64_flat(&self, name: &str) -> Result<Vec<u64>> {
        Ok(self
            .view(name, Dtype::U64)?
            .data()
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect())
    }
    /// `count` sequences of `input` features, `critic_input` features of a centralised
    /// critic's inputs (0: none) and `n_actions` actions, stored under `prefix`.
    pub(super) fn sequences(
        &self,
        prefix: &str,
        count: usize,
        (input, critic_input): (usize, usize),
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
        // Written only when there are some (see `Tensors::sequences`).
        let critic_inputs = match critic_input * total {
            0 => Vec::new(),
            _ => get("critic_inputs")?,
        };
        if lens.len() != count
            || bootstrap.len() != count
            || terminal.len() != count
            || inputs.len() != total * input
            || critic_inputs.len() != total * critic_input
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
                critic_inputs: critic_inputs[r.start * critic_input..r.end * critic_input].to_vec(),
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
// The file
// ---------------------------------------------------------------------------------------------

/// Writes a checkpoint of `state` (serialised as the header's `state`) and the tensors `t`
/// into `dir` (temporary file, sync, rename, directory sync).
pub(super) fn write(dir: &Path, state: &impl Serialize, t: &Tensors) -> Result<()> {
    let state = serde_json::to_string(state)?;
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

    crate::atomic::write(&dir.join(CHECKPOINT), &bytes)
}

/// The part of the state that says which run a checkpoint is of.
#[derive(Debug, Deserialize)]
struct Header {
    task: String,
    /// A scenario file's record (its text and hash); none for a built-in task.
    #[serde(default)]
    scenario: Option<ScenarioRecord>,
    seed: u64,
    config: TrainConfig,
}

/// What a run's checkpoint says the run is: its task, seed and configuration. `isa train
/// --resume DIR` starts from these, so that a run resumes with no flag repeated.
#[derive(Debug, Clone)]
pub struct RunOf {
    /// The task (a scenario file's from the checkpoint's record of it).
    pub task: TaskSpec,
    /// The seed.
    pub seed: u64,
    /// The configuration.
    pub config: TrainConfig,
}

impl RunOf {
    /// Reads the checkpoint in `dir` (refused as `Saved::read` refuses it: missing, damaged,
    /// or of a task this build does not know).
    pub fn read(dir: &Path) -> Result<Self> {
        let saved = Saved::load(dir)?;
        let h = &saved.header;
        let whose = format!("refusing {}", saved.path.display());
        let task = TaskSpec::recorded(&h.task, h.scenario.as_ref(), &whose)?;
        Ok(RunOf {
            task,
            seed: saved.header.seed,
            config: saved.header.config,
        })
    }
}

/// A checkpoint read from disk (its format, version and checksum checked).
pub(super) struct Saved {
    path: PathBuf,
    bytes: Vec<u8>,
    state: String,
    header: Header,
}

impl Saved {
    /// The checkpoint of the run in `dir`.
    fn load(dir: &Path) -> Result<Self> {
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
        let damaged = || {
            format!(
                "refusing {}: the file is damaged or truncated",
                path.display()
            )
        };
        let state = parse(&bytes).with_context(damaged)?;
        let header: Header = serde_json::from_str(&state)
            .context("its state does not parse")
            .with_context(damaged)?;
        Ok(Saved {
            path,
            bytes,
            state,
            header,
        })
    }

    /// Reads the checkpoint in `dir` and refuses it unless it is whole and of the run of
    /// `task`, `seed` and `config`.
    pub fn read(dir: &Path, task: &TaskSpec, seed: u64, config: &TrainConfig) -> Result<Self> {
        let saved = Saved::load(dir)?;
        let (h, path) = (&saved.header, &saved.path);
        // A scenario file's run is refused for another file of the same name too.
        if h.scenario.is_some() || task.file().is_some() {
            let whose = format!("refusing {}: the checkpoint", path.display());
            TaskSpec::recorded(&h.task, h.scenario.as_ref(), &whose)?.check_same(task, &whose)?;
        }
        let theirs = format!("task {} (seed {})", h.task, h.seed);
        if h.task != task.name() || h.seed != seed {
            bail!(
                "refusing {}: it is a checkpoint of {theirs}, this run is task {} (seed {}); \
                 resume without --task and --seed (the checkpoint gives them)",
                path.display(),
                task.name(),
                seed
            );
        }
        // A larger budget extends the run: nothing before the end of a budget depends on it
        // (the checkpoint at its end is taken before the last greedy test, whose metrics row
        // the resume cuts), so the extended run is the run of the larger budget.
        let mut saved_config = h.config.clone();
        if config.total_steps > saved_config.total_steps {
            saved_config.total_steps = config.total_steps;
        }
        let diff = config_diff(&saved_config, config)?;
        if !diff.is_empty() {
            bail!(
                "refusing {}: it was written with another configuration ({}); resume without \
                 the flags that change it (the checkpoint gives the run's configuration)",
                path.display(),
                diff.join(", ")
            );
        }
        Ok(saved)
    }

    /// The checkpoint's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header's state, parsed as `T`.
    pub fn state<T: DeserializeOwned>(&self) -> Result<T> {
        serde_json::from_str(&self.state)
            .context("its state does not parse")
            .with_context(|| {
                format!(
                    "refusing {}: the file is damaged or truncated",
                    self.path.display()
                )
            })
    }

    /// The tensors.
    pub fn reader(&self) -> Result<Reader<'_>> {
        Ok(Reader(SafeTensors::deserialize(&self.bytes)?))
    }
}

/// The checkpoint's state, after its format, version and checksum are checked.
fn parse(bytes: &[u8]) -> Result<String> {
    let st = SafeTensors::deserialize(bytes).context("not a valid safetensors file")?;
    let (_, meta) = SafeTensors::read_metadata(bytes).context("not a valid safetensors file")?;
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
    Ok(state.to_string())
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
