//! PPO's objective for one network over a whole update batch as a single candle op
//! ([`objective`]), forward and backward, computed by [`crate::kernel`].
//!
//! The op's input is the network's parameters, concatenated into one flat vector (so that the
//! gradient reaches every `Var` through candle's `cat`); its output is the scalar loss. The
//! batch (inputs, actions, availability, advantages, targets) is fixed data carried by the op.
//! Since its output is a scalar that is always differentiated, the forward pass computes the
//! gradient at once (one pass forward, one back-propagation through time) and the backward
//! pass only scales it by the incoming gradient.
//!
//! Measured against candle's autograd through primitive steps, this is the difference between
//! 150+ tensor operations per time step and one op per epoch (`cargo bench -p host-trainer
//! --bench ppo`); `tests/net.rs` checks that both give the same loss and gradients.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use isa_core::env::ActionMask;

use crate::kernel::{self, ActorStats, ActorSums, Batch, Dims, Tape, Targets};

/// Which loss the op computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// `policy_loss - ent_coef * entropy` over the actor's logits.
    Actor {
        /// Actions per agent (at most [`ActionMask::CAPACITY`]).
        n_actions: usize,
        /// Ratio clip.
        clip: f32,
        /// Entropy bonus weight.
        ent_coef: f32,
    },
    /// The clipped value loss over the critic's values.
    Critic {
        /// Value clip.
        clip: f32,
    },
}

/// Sequences per chunk of an update's batch by default (see [`UpdateBatch`]; the config key
/// `update_chunk`).
///
/// A fixed number, not one derived from the thread count: the partition, and with it every
/// sum the update computes, is the same however many threads share the chunks. Measured
/// with `isa bench --task 3m` on one thread: chunks of 32 cost what one batch of 192 does,
/// chunks of 16 about 1.15 times as much (the weight gradients are accumulated once per step
/// and chunk).
pub const CHUNK_SEQUENCES: usize = 32;

/// One chunk of an update's batch: its sequences, longest first, and what the losses compare
/// against.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// The inputs.
    pub batch: Batch,
    /// A centralised critic's inputs (MAPPO's V(s)), of the same sequences and steps as
    /// `batch`; `None` when the critic reads `batch`.
    pub critic_batch: Option<Batch>,
    /// The losses' targets.
    pub targets: Targets,
}

impl Chunk {
    /// The inputs of `loss`'s network: the critic's own when it has them, else `batch`.
    pub fn inputs(&self, loss: Loss) -> &Batch {
        match (loss, &self.critic_batch) {
            (Loss::Critic { .. }, Some(critic)) => critic,
            _ => &self.batch,
        }
    }
}

/// One update's batch, shared by every epoch and by both networks, cut into a fixed partition
/// of chunks that threads evaluate side by side ([`objective`]).
///
/// With `b` sequences given longest first and `n` sequences per chunk, chunk `c` holds
/// sequences `c * n .. (c + 1) * n` (the last one fewer): consecutive runs of the sorted order, so
/// that the sequences of a chunk have like lengths and few of its steps run on a handful of
/// live sequences (chunks dealt out one sequence in `K` took about 1.5 times as long on one
/// thread at 3m's shapes, each of them walking a long sequence's tail). The chunks' cells
/// differ (the first holds the longest sequences): in [`objective`] threads claim them
/// as they come free, longest first. Each chunk's losses are means over the whole batch's
/// cells, and every sum over chunks (the gradient, the losses' parts) runs in chunk order, so
/// the result is the same, bit for bit, on any number of threads. A batch of at most `n`
/// sequences is one chunk, computed as the whole batch always was.
#[derive(Debug, Clone)]
pub struct UpdateBatch {
    chunks: Vec<Chunk>,
    per_chunk: usize,
    input: usize,
    /// The centralised critic's input width, `None` when the critic reads the actor's input.
    critic_input: Option<usize>,
    n_actions: usize,
    sequences: usize,
    cells: usize,
}

/// What the losses need of one (step, sequence) cell.
#[derive(Debug, Clone, Copy)]
pub struct CellTargets<'a> {
    /// The action taken.
    pub action: u32,
    /// Availability of each action (1.0 / 0.0), `n_actions` values.
    pub avail: &'a [f32],
    /// `log pi_old(a)`.
    pub old_log_prob: f32,
    /// The normalised advantage.
    pub advantage: f32,
    /// The critic's value when acting, normalised.
    pub old_value: f32,
    /// The value target, normalised.
    pub ret: f32,
}

impl UpdateBatch {
    /// A batch of no sequence, whose buffers [`UpdateBatch::refill`] fills.
    pub fn empty(input: usize) -> Self {
        UpdateBatch {
            chunks: Vec::new(),
            per_chunk: CHUNK_SEQUENCES,
            input,
            critic_input: None,
            n_actions: 0,
            sequences: 0,
            cells: 0,
        }
    }

    /// Cuts `seqs` (each sequence's inputs, `len * input` values, given longest first) into
    /// chunks of `per_chunk` sequences, reusing this batch's buffers; every cell's targets are
    /// then written with [`UpdateBatch::set`]. With `critic`, `(width, inputs)`, the critic
    /// reads inputs of its own (a centralised critic): one per sequence, `len * width` values
    /// of the same `len`, cut into the same chunks. Errors on a ragged input, a wrong order,
    /// critic inputs that do not match the sequences or a chunk of no sequence (the batch is
    /// left empty).
    pub fn refill(
        &mut self,
        input: usize,
        n_actions: usize,
        per_chunk: usize,
        seqs: &[&[f32]],
        critic: Option<(usize, &[&[f32]])>,
    ) -> Result<(), String> {
        (self.input, self.n_actions, self.sequences, self.cells) = (input, n_actions, 0, 0);
        self.critic_input = critic.map(|(w, _)| w);
        // The whole batch is checked first, so that the chunks' own checks cannot fail; a
        // refused batch holds no chunk (none of an earlier batch is left to compute on).
        let checked = Batch::check(input, seqs)
            .and_then(|()| match critic {
                Some((width, critic_seqs)) => check_critic(input, seqs, width, critic_seqs),
                None => Ok(()),
            })
            .and_then(|()| match per_chunk {
                0 => Err("update batch: a chunk holds at least 1 sequence".to_string()),
                _ => Ok(()),
            });
        if let Err(e) = checked {
            self.chunks.clear();
            return Err(e);
        }
        let cs = per_chunk;
        self.per_chunk = cs;
        let k = seqs.len().div_ceil(cs);
        self.chunks.truncate(k);
        while self.chunks.len() < k {
            self.chunks.push(Chunk {
                batch: Batch::empty(input),
                critic_batch: None,
                targets: Targets::default(),
            });
        }
        let mut mine: Vec<&[f32]> = Vec::with_capacity(cs.min(seqs.len()));
        for (c, chunk) in self.chunks.iter_mut().enumerate() {
            mine.clear();
            mine.extend(seqs.iter().skip(c * cs).take(cs));
            chunk.batch.refill(input, &mine)?;
            match critic {
                Some((width, critic_seqs)) => {
                    mine.clear();
                    mine.extend(critic_seqs.iter().skip(c * cs).take(cs));
                    let batch = chunk
                        .critic_batch
                        .get_or_insert_with(|| Batch::empty(width));
                    batch.refill(width, &mine)?;
                }
                None => chunk.critic_batch = None,
            }
            chunk
                .targets
                .resize(chunk.batch.b * chunk.batch.t, n_actions);
            self.cells += chunk.batch.cells();
        }
        self.sequences = seqs.len();
        Ok(())
    }

    /// Writes the targets of step `t` of sequence `k` (in the order given to
    /// [`UpdateBatch::refill`]). Errors if there is no such cell, `cell.avail` is not one
    /// value per action or the action is not one of them.
    pub fn set(&mut self, k: usize, t: usize, cell: CellTargets<'_>) -> Result<(), String> {
        let n_actions = self.n_actions;
        if k >= self.sequences {
            return Err(format!(
                "update batch: no sequence {k} (the batch holds {})",
                self.sequences
            ));
        }
        if cell.avail.len() != n_actions || cell.action as usize >= n_actions {
            return Err(format!(
                "update batch: sequence {k} step {t} gives action {} and {} availabilities, \
                 for {n_actions} actions",
                cell.action,
                cell.avail.len()
            ));
        }
        let cs = self.per_chunk;
        let (chunk, q) = (&mut self.chunks[k / cs], k % cs);
        let (b, batch) = (chunk.batch.b, &chunk.batch);
        if t >= batch.t || batch.active[t] <= q {
            return Err(format!("update batch: sequence {k} has no step {t}"));
        }
        let c = batch.cell(t, q);
        let tg = &mut chunk.targets;
        tg.actions[c] = cell.action;
        for (a, &v) in cell.avail.iter().enumerate() {
            tg.avail[(t * n_actions + a) * b + q] = v;
        }
        tg.old_log_prob[c] = cell.old_log_prob;
        tg.advantages[c] = cell.advantage;
        tg.old_values[c] = cell.old_value;
        tg.returns[c] = cell.ret;
        Ok(())
    }

    /// The chunks, in their fixed order.
    pub fn chunks(&self) -> &[Chunk] {
        &self.chunks
    }

    /// Input features.
    pub fn input(&self) -> usize {
        self.input
    }

    /// Input features of `loss`'s network: a centralised critic's own width, else
    /// [`UpdateBatch::input`].
    pub fn input_of(&self, loss: Loss) -> usize {
        match (loss, self.critic_input) {
            (Loss::Critic { .. }, Some(width)) => width,
            _ => self.input,
        }
    }

    /// Sequences in all.
    pub fn sequences(&self) -> usize {
        self.sequences
    }

    /// Valid (step, sequence) cells in all.
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// Valid cells of each chunk, in order.
    pub fn chunk_cells(&self) -> Vec<usize> {
        self.chunks.iter().map(|c| c.batch.cells()).collect()
    }
}

/// What [`UpdateBatch::refill`] checks of a centralised critic's inputs: a width of at least
/// 1, one sequence of them per sequence of `seqs`, each of the same number of steps.
fn check_critic(
    input: usize,
    seqs: &[&[f32]],
    width: usize,
    critic: &[&[f32]],
) -> Result<(), String> {
    Batch::check(width, critic)?;
    if critic.len() != seqs.len() {
        return Err(format!(
            "update batch: {} sequences of critic inputs for {} sequences",
            critic.len(),
            seqs.len()
        ));
    }
    for (k, (s, c)) in seqs.iter().zip(critic).enumerate() {
        if s.len() / input != c.len() / width {
            return Err(format!(
                "update batch: sequence {k} has {} steps, its critic inputs {}",
                s.len() / input,
                c.len() / width
            ));
        }
    }
    Ok(())
}

/// One chunk's buffers and results in a network's [`Workspace`].
#[derive(Debug, Default)]
struct ChunkWork {
    tape: Tape,
    grad: Vec<f32>,
    actor: ActorSums,
    critic: f64,
}

/// Buffers of one network's op, kept between epochs and updates, and what the last forward
/// pass measured.
#[derive(Debug, Default)]
pub struct Workspace {
    chunks: Vec<ChunkWork>,
    grad: Vec<f32>,
    /// The last loss.
    pub loss: f64,
    /// The parts of the last actor loss.
    pub actor: ActorStats,
    /// Wall time spent in the chunks' passes (the part threads share), summed over the
    /// applications of the op since it was last reset.
    pub pass_seconds: f64,
}

/// The lane (thread) of each chunk under the model of the update's schedule: the
/// chunks taken in order of decreasing cells (ties in chunk order), each by the lane that is
/// free first, a chunk's time taken as proportional to its cells (longest processing time
/// first). `isa bench` projects speed-ups with it; the threads themselves claim chunks as
/// they come free, so the real split follows their real speeds.
pub fn deal(cells: &[usize], threads: usize) -> Vec<usize> {
    let threads = threads.clamp(1, cells.len().max(1));
    let mut load = vec![0usize; threads];
    let mut lane = vec![0usize; cells.len()];
    for k in claim_order(cells) {
        let (least, _) = load
            .iter()
            .enumerate()
            .min_by_key(|&(j, l)| (*l, j))
            .unwrap_or((0, &0));
        lane[k] = least;
        load[least] += cells[k];
    }
    lane
}

/// The chunks in the order threads claim them: decreasing cells, ties in chunk order.
fn claim_order(cells: &[usize]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..cells.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse(cells[k]));
    order
}

/// Runs `f` on every chunk and its buffers, on `threads` threads (this one and `threads - 1`
/// scoped ones, never more than there are chunks). Each thread claims the next chunk in
/// order of decreasing cells as soon as it is free, so a thread that runs slower (another
/// program on its core) takes fewer. Which thread runs a chunk never changes what the chunk
/// computes: each has its own buffers, and nothing is summed here.
fn for_each_chunk<F>(threads: usize, chunks: &[Chunk], work: &mut [ChunkWork], f: F)
where
    F: Fn(&Chunk, &mut ChunkWork) + Sync,
{
    let threads = threads.clamp(1, chunks.len().max(1));
    if threads == 1 {
        for (c, w) in chunks.iter().zip(work.iter_mut()) {
            f(c, w);
        }
        return;
    }
    let cells: Vec<usize> = chunks.iter().map(|c| c.batch.cells()).collect();
    let order = claim_order(&cells);
    // One lock a chunk, each taken once a pass (never contended: a chunk is claimed once).
    let slots: Vec<Mutex<&mut ChunkWork>> = work.iter_mut().map(Mutex::new).collect();
    let next = AtomicUsize::new(0);
    let run = || loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        let Some(&k) = order.get(i) else { break };
        // A poisoned lock means a chunk's pass panicked on another thread: the scope re-raises
        // that panic when it ends, so this one's buffers are still only this chunk's.
        let mut w = slots[k].lock().unwrap_or_else(PoisonError::into_inner);
        f(&chunks[k], &mut w);
    };
    std::thread::scope(|s| {
        for _ in 1..threads {
            s.spawn(run);
        }
        run();
    });
}

struct Objective {
    dims: Dims,
    loss: Loss,
    data: Arc<UpdateBatch>,
    work: Arc<Mutex<Workspace>>,
    /// Threads sharing the chunks.
    threads: usize,
    /// The gradient this application's forward pass computed (its own, so that a later
    /// application on the same workspace cannot change it).
    grad: Mutex<Vec<f32>>,
}

fn lock(work: &Mutex<Workspace>) -> candle_core::Result<std::sync::MutexGuard<'_, Workspace>> {
    work.lock()
        .map_err(|_| candle_core::Error::Msg("ppo objective: a workspace lock was poisoned".into()))
}

impl CustomOp1 for Objective {
    fn name(&self) -> &'static str {
        "ppo-objective"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let all = s.as_slice::<f32>()?;
        let p = match l.contiguous_offsets() {
            Some((start, end)) => &all[start..end],
            None => candle_core::bail!("ppo objective: the parameters must be contiguous"),
        };
        if p.len() != self.dims.param_count() {
            candle_core::bail!(
                "ppo objective: {} parameters given, the network {:?} has {}",
                p.len(),
                self.dims,
                self.dims.param_count()
            );
        }
        let (data, dims, loss) = (&*self.data, self.dims, self.loss);
        let mut w = lock(&self.work)?;
        let w = &mut *w;
        let cells = data.cells();
        w.chunks
            .resize_with(data.chunks().len(), ChunkWork::default);
        let started = std::time::Instant::now();
        for_each_chunk(self.threads, data.chunks(), &mut w.chunks, |chunk, cw| {
            let batch = chunk.inputs(loss);
            kernel::forward(dims, p, batch, &mut cw.tape);
            match loss {
                Loss::Actor {
                    n_actions,
                    clip,
                    ent_coef,
                } => {
                    cw.actor = kernel::actor_loss(
                        batch,
                        n_actions,
                        &chunk.targets,
                        clip,
                        ent_coef,
                        cells,
                        &mut cw.tape,
                    );
                }
                Loss::Critic { clip } => {
                    cw.critic =
                        kernel::critic_loss(batch, &chunk.targets, clip, cells, &mut cw.tape);
                }
            }
            cw.grad.resize(p.len(), 0.0);
            kernel::backward(dims, p, batch, &mut cw.tape, &mut cw.grad);
        });
        w.pass_seconds += started.elapsed().as_secs_f64();
        // The reduction, in the chunks' fixed order.
        w.grad.clear();
        w.grad.resize(p.len(), 0.0);
        let (mut actor, mut critic) = (ActorSums::default(), 0.0f64);
        for (k, cw) in w.chunks.iter().enumerate() {
            if k == 0 {
                w.grad.copy_from_slice(&cw.grad);
            } else {
                for (g, &c) in w.grad.iter_mut().zip(&cw.grad) {
                    *g += c;
                }
            }
            actor.add(&cw.actor);
            critic += cw.critic;
        }
        w.loss = match loss {
            Loss::Actor { ent_coef, .. } => {
                w.actor = actor.mean(cells);
                kernel::actor_objective(&w.actor, ent_coef)
            }
            Loss::Critic { .. } => kernel::critic_objective(critic, cells),
        };
        let mut mine = self
            .grad
            .lock()
            .map_err(|_| candle_core::Error::Msg("ppo objective: a lock was poisoned".into()))?;
        mine.clear();
        mine.extend_from_slice(&w.grad);
        Ok((CpuStorage::F32(vec![w.loss as f32]), Shape::from(())))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let grad = self
            .grad
            .lock()
            .map_err(|_| candle_core::Error::Msg("ppo objective: a lock was poisoned".into()))?
            .clone();
        let grad = Tensor::from_vec(grad, arg.shape(), arg.device())?;
        Ok(Some(grad.broadcast_mul(grad_res)?))
    }
}

/// The loss of the network with shape `dims` and flat parameters `params` (see
/// [`Dims::params`]) on `data`, as a differentiable scalar, its chunks shared by `threads`
/// threads (the result is the same, bit for bit, for any number). `work` keeps the buffers and
/// receives the loss's parts.
pub fn objective(
    params: &Tensor,
    dims: Dims,
    loss: Loss,
    data: &Arc<UpdateBatch>,
    work: &Arc<Mutex<Workspace>>,
    threads: usize,
) -> candle_core::Result<Tensor> {
    if let Loss::Actor { n_actions, .. } = loss {
        if n_actions == 0 || n_actions > ActionMask::CAPACITY || n_actions != dims.output {
            candle_core::bail!(
                "ppo objective: {n_actions} actions for a network with {} outputs (1 to {})",
                dims.output,
                ActionMask::CAPACITY
            );
        }
        if data.sequences > 0 && data.n_actions != n_actions {
            candle_core::bail!(
                "ppo objective: the batch holds targets for {} actions, the loss {n_actions}",
                data.n_actions
            );
        }
    } else if dims.output != 1 {
        candle_core::bail!("ppo objective: a critic has 1 output, not {}", dims.output);
    }
    if data.input_of(loss) != dims.input {
        candle_core::bail!(
            "ppo objective: the batch has {} input features, the network {}",
            data.input_of(loss),
            dims.input
        );
    }
    params.apply_op1(Objective {
        dims,
        loss,
        data: data.clone(),
        work: work.clone(),
        threads: threads.max(1),
        grad: Mutex::new(Vec::new()),
    })
}
