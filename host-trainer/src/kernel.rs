//! The PPO objective of one network over a whole batch of episodes, forward and backward, in
//! plain loops: the compute kernel of [`crate::fused`].
//!
//! At ISA's shapes (H = 12, a few dozen inputs, 5 actions) every tensor of an update is tiny,
//! and candle's cost per operation (allocating and zeroing each result, walking its layout)
//! outweighs the arithmetic many times over. So the whole network
//! (`Linear + ReLU -> GRUCell -> LayerNorm -> Linear`, as [`crate::net::RecurrentNet`]) and the
//! clipped losses run here as one pass forward and one pass of back-propagation through time,
//! writing into buffers that are reused from epoch to epoch.
//!
//! Layout: time-major, the batch innermost (`[t][unit][b]`), every sequence starting from a
//! zero hidden state, sequences sorted longest first, so that at step `t` the live sequences
//! are the first `active[t]` and every inner loop is a contiguous run over them (which the
//! compiler vectorises). Padded steps after an episode's end are not computed at all.
//!
//! On x86-64 CPUs with AVX2 and FMA (checked at run time) the passes are compiled a second
//! time, and each step's matrix products (the gates' `W z` and `W h` over the live
//! sequences, the head, the gradients carried back through them, and the weight gradients
//! `dW += dG X^T`) run as register-tiled products (`kernel/blocked.rs`, in AVX-512 registers where
//! the CPU has them) instead of rows of `axpy`s: at the skirmish's H = 64 this is what an
//! update's time goes into. They compute the same sums in the same order as the portable
//! loops (each element's terms in increasing index, fused), so the outputs, losses and the
//! gradients carried to activations keep the FMA compilation's bits; only the weight
//! gradients' sums over the batch run in another order (per step and sequence, sequentially,
//! where the portable loops sum 16 lanes per step): they differ in the last bits.
//!
//! Each pass (`kernel/forward.rs`, `kernel/backward.rs`) is a loop over the steps of named
//! stages, each holding its portable body and its blocked one (`if BLOCKED { ..; return; }` at its top): forward `input_forward` (first layer
//! and gate projections), `gru_forward`, `layer_norm_forward`, `head_forward`; backward
//! `head_backward` (head and LayerNorm's affine part), `layer_norm_backward`, `gru_backward`,
//! `gates_backward` (gate projections) and `input_backward` (ReLU and first layer).
//!
//! Parameters are one flat vector, in the order of [`Dims::params`] (PyTorch's names and
//! layouts, gate order r, z, n).
//!
//! The gradients equal candle's autograd through the primitive steps except at exact ties of
//! measure zero, where the two pick different subgradients: a ratio exactly at 1 +- clip (or a
//! value change exactly at +-clip), where candle's `clamp` splits the gradient, and a ReLU
//! input exactly 0, where candle passes it and this kernel does not.

// The loops walk several parallel slices of one length; indexing them reads more plainly than
// zipping six iterators, and the slices are cut to that length so that no bounds check remains.
#![allow(clippy::needless_range_loop)]

mod backward;
#[cfg(target_arch = "x86_64")]
mod blocked;
mod forward;

use isa_core::env::ActionMask;

/// Logit given to unavailable actions before the softmax (as MAPPO: `-1e10`), here and in
/// the rollout's sampler.
pub const MASKED_LOGIT: f64 = -1e10;

/// The shape of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Input features.
    pub input: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// Outputs (actions for the actor, 1 for the critic).
    pub output: usize,
}

/// Where each parameter starts in the flat vector.
#[derive(Debug, Clone, Copy)]
struct Offsets {
    fc_w: usize,
    fc_b: usize,
    w_ih: usize,
    w_hh: usize,
    b_ih: usize,
    b_hh: usize,
    ln_w: usize,
    ln_b: usize,
    head_w: usize,
    head_b: usize,
}

impl Dims {
    /// The parameters in flat order: name (as registered by [`crate::net::RecurrentNet`]) and
    /// number of values; the layout of the exported policy file too
    /// ([`isa_core::policy::param_layout`]).
    pub fn params(&self) -> [(&'static str, usize); 10] {
        isa_core::policy::param_layout(self.input, self.hidden, self.output)
    }

    /// Floating-point operations (a multiply-add counted as 2) of the matrix products of one
    /// valid cell in one forward and backward pass: forward `W_fc x`, `W_ih z`, `W_hh h`,
    /// `W_head y`; backward the head's and the gates' products carried to their inputs and
    /// every weight gradient (`2 (2 H I + 18 H^2 + 3 O H)`). The element-wise work (gates,
    /// LayerNorm, losses) is not counted.
    pub fn update_flops(&self) -> usize {
        let (i, h, o) = (self.input, self.hidden, self.output);
        2 * (2 * h * i + 18 * h * h + 3 * o * h)
    }

    /// Length of the flat parameter vector.
    pub fn param_count(&self) -> usize {
        self.params().iter().map(|p| p.1).sum()
    }

    fn offsets(&self) -> Offsets {
        let mut at = [0usize; 10];
        let mut sum = 0;
        for (k, (_, n)) in self.params().iter().enumerate() {
            at[k] = sum;
            sum += n;
        }
        Offsets {
            fc_w: at[0],
            fc_b: at[1],
            w_ih: at[2],
            w_hh: at[3],
            b_ih: at[4],
            b_hh: at[5],
            ln_w: at[6],
            ln_b: at[7],
            head_w: at[8],
            head_b: at[9],
        }
    }
}

/// A batch of episodes, time-major with the batch innermost, longest first.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Sequences.
    pub b: usize,
    /// Steps of the longest.
    pub t: usize,
    /// Input features.
    pub input: usize,
    /// `active[t]`: sequences longer than `t` (non-increasing).
    pub active: Vec<usize>,
    /// Inputs, `[t][i][b]`.
    x: Vec<f32>,
    /// The same, `[t][b][i]` (for the first layer's weight gradient as one product per step).
    xt: Vec<f32>,
}

impl Batch {
    /// Builds a batch from each sequence's inputs (`len * input` values, row-major by step),
    /// given longest first. Errors on a ragged input or a wrong order.
    pub fn new(input: usize, seqs: &[&[f32]]) -> Result<Self, String> {
        let mut batch = Batch::empty(input);
        batch.refill(input, seqs)?;
        Ok(batch)
    }

    /// A batch of no sequence, whose buffers [`Batch::refill`] fills.
    pub fn empty(input: usize) -> Self {
        Batch {
            b: 0,
            t: 0,
            input,
            active: Vec::new(),
            x: Vec::new(),
            xt: Vec::new(),
        }
    }

    /// [`Batch::new`] into this batch's buffers (reused: no allocation once they are large
    /// enough). On an error the batch is left empty.
    pub fn refill(&mut self, input: usize, seqs: &[&[f32]]) -> Result<(), String> {
        (self.b, self.t, self.input) = (0, 0, input);
        self.active.clear();
        Batch::check(input, seqs)?;
        let b = seqs.len();
        let t = seqs.first().map_or(0, |s| s.len() / input);
        self.active
            .extend((0..t).map(|step| seqs.iter().filter(|s| s.len() / input > step).count()));
        // Padded cells are never read: the buffer is not cleared.
        self.x.resize(t * input * b, 0.0);
        self.xt.resize(t * b * input, 0.0);
        for (k, s) in seqs.iter().enumerate() {
            for (step, row) in s.chunks_exact(input).enumerate() {
                for (i, &v) in row.iter().enumerate() {
                    self.x[(step * input + i) * b + k] = v;
                }
                self.xt[(step * b + k) * input..][..input].copy_from_slice(row);
            }
        }
        (self.b, self.t) = (b, t);
        Ok(())
    }

    /// What [`Batch::refill`] checks of its input: a width of at least 1, no sequence ragged,
    /// none longer than the one before it.
    pub fn check(input: usize, seqs: &[&[f32]]) -> Result<(), String> {
        if input == 0 {
            return Err("batch: input width must be at least 1".into());
        }
        let mut prev = usize::MAX;
        for (k, s) in seqs.iter().enumerate() {
            if s.len() % input != 0 {
                return Err(format!(
                    "batch: sequence {k} holds {} values, not a multiple of the input width {input}",
                    s.len()
                ));
            }
            let len = s.len() / input;
            if prev < len {
                return Err(format!(
                    "batch: sequence {k} is longer than the one before it"
                ));
            }
            prev = len;
        }
        Ok(())
    }

    /// Valid (step, sequence) cells.
    pub fn cells(&self) -> usize {
        self.active.iter().sum()
    }

    /// Index of cell (step `t`, sequence `k`) in a `[t][b]` array.
    pub fn cell(&self, t: usize, k: usize) -> usize {
        t * self.b + k
    }
}

/// Activations of a forward pass kept for the backward pass, plus scratch; reused between
/// passes (sized on first use).
#[derive(Debug, Default, Clone)]
pub struct Tape {
    /// ReLU outputs, `[t][H][b]`.
    z: Vec<f32>,
    /// Hidden states h_0 (zero) .. h_T, `[t][H][b]`.
    h: Vec<f32>,
    r: Vec<f32>,
    u: Vec<f32>,
    n: Vec<f32>,
    /// The recurrent n-projection `W_hn h + b_hn`.
    hpn: Vec<f32>,
    /// LayerNorm's normalised values, `[t][H][b]`, and `1 / std`, `[t][b]`.
    xhat: Vec<f32>,
    rstd: Vec<f32>,
    /// The head's outputs, `[t][O][b]`.
    pub out: Vec<f32>,
    /// Gradient of the objective with respect to `out`, `[t][O][b]`.
    pub dout: Vec<f32>,
    /// Scratch of a few rows of `b`.
    xp: Vec<f32>,
    hp: Vec<f32>,
    row: Vec<f32>,
    dh: Vec<f32>,
    dh_next: Vec<f32>,
    dy: Vec<f32>,
    dz: Vec<f32>,
    /// Scratch `[b][H]`: a step's h_{t-1}, z or y, transposed (the blocked passes).
    ht: Vec<f32>,
    /// Scratch `[H][b]`: a step's LayerNorm output `y = xhat * w_ln + b_ln` (the blocked
    /// passes).
    y: Vec<f32>,
}

/// LayerNorm's affine part of one step, `y = xhat * w_ln + b_ln`, for the `bt` live
/// sequences of each of the `nh` rows (row stride `b`): the head's input, in the forward pass
/// and again in the backward pass (which does not keep it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn ln_affine(y: &mut [f32], xhat: &[f32], p: &[f32], o: &Offsets, nh: usize, b: usize, bt: usize) {
    for k in 0..nh {
        let (w, bias) = (p[o.ln_w + k], p[o.ln_b + k]);
        for (y, &x) in y[k * b..][..bt].iter_mut().zip(&xhat[k * b..][..bt]) {
            *y = x * w + bias;
        }
    }
}

/// Makes `v` hold `n` values without clearing it: for buffers the pass writes at every index
/// it later reads (a stale value elsewhere is never read).
fn grown(v: &mut Vec<f32>, n: usize) {
    v.resize(n, 0.0);
}

/// Makes `v` hold `n` zeros.
fn sized(v: &mut Vec<f32>, n: usize) {
    v.clear();
    v.resize(n, 0.0);
}

/// What every stage of a pass reads: the network's shape, its parameters and where each
/// starts, and the batch's width.
struct Step<'p> {
    d: Dims,
    o: Offsets,
    p: &'p [f32],
    b: usize,
}

// ---------------------------------------------------------------------------------------------
// Vectorisable helpers (inlined into both compilations of the passes)
// ---------------------------------------------------------------------------------------------

/// The exponential, logistic and tanh of `isa-core`'s policy: branch-free, always inlined,
/// so that loops over them vectorise here too.
pub use isa_core::policy::{exp, sigmoid, tanh};

/// [`exp`], bit for bit, with its power of two built from the bits of the rounded
/// `x log2(e) + 1.5 * 2^23` instead of an `as i32` cast of `k`: a saturating conversion,
/// which LLVM does not vectorise for AVX2 (eight scalar conversions and NaN checks a vector).
/// The two agree on every input: `k` is an integer in `[-126, 127]`, and `k + 1.5 * 2^23`
/// holds it in its low mantissa bits.
#[inline(always)]
pub fn exp_vectorised(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    let x = x.clamp(-87.0, 88.0);
    let rounded = x * LOG2E + ROUND;
    let k = rounded - ROUND;
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let k_int = rounded.to_bits().wrapping_sub(ROUND.to_bits());
    p * f32::from_bits(k_int.wrapping_add(127) << 23)
}

/// [`sigmoid`] through [`exp_vectorised`] (the same bits).
#[inline(always)]
fn sigmoid_v(x: f32) -> f32 {
    1.0 / (1.0 + exp_vectorised(-x))
}

/// [`tanh`] through [`exp_vectorised`] (the same bits).
#[inline(always)]
fn tanh_v(x: f32) -> f32 {
    1.0 - 2.0 / (exp_vectorised(2.0 * x) + 1.0)
}

/// `a * b + c`, fused when compiled for FMA.
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `y += a * x`.
#[inline(always)]
fn axpy<const FMA: bool>(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = madd::<FMA>(a, x, *y);
    }
}

const LANES: usize = 16;

/// `sum(a * b)` over 16 lanes (which vectorises; a plain fold would not reorder).
#[inline(always)]
fn dot<const FMA: bool>(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (ac, bc) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..LANES {
            acc[l] = madd::<FMA>(x[l], y[l], acc[l]);
        }
    }
    let mut s: f32 = ar.iter().zip(br).map(|(x, y)| x * y).sum();
    for v in acc {
        s += v;
    }
    s
}

/// `sum(a)` over 16 lanes.
#[inline(always)]
fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let ac = a.chunks_exact(LANES);
    let mut s: f32 = ac.remainder().iter().sum();
    for x in ac {
        for l in 0..LANES {
            acc[l] += x[l];
        }
    }
    for v in acc {
        s += v;
    }
    s
}

// ---------------------------------------------------------------------------------------------
// The network, forward
// ---------------------------------------------------------------------------------------------

/// Runs the network over `batch` with parameters `p`; fills `tape` (outputs in `tape.out`).
pub fn forward(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU was just seen to have the features `forward_avx2` is compiled for.
        unsafe { forward_avx2(d, p, batch, tape) };
        return;
    }
    forward::forward_impl::<false, false>(d, p, batch, tape)
}

/// [`forward`] as compiled for any CPU, whatever this one has (for tests and comparisons).
pub fn forward_portable(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape) {
    forward::forward_impl::<false, false>(d, p, batch, tape)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_avx2(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape) {
    forward::forward_impl::<true, true>(d, p, batch, tape)
}

/// `C = A B + init` ([`blocked::gemm`]) in a pass compiled with `BLOCKED`.
///
/// # Safety
///
/// Only in a function compiled for AVX2 and FMA (`BLOCKED` passes are).
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn gemm(
    m: usize,
    n: usize,
    depth: usize,
    a: blocked::Lhs<'_>,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    init: blocked::Init<'_>,
) {
    // SAFETY: the caller runs on a CPU with AVX2 and FMA.
    unsafe { blocked::gemm(m, n, depth, a, b, ldb, c, ldc, init) }
}

/// The passes' matrix products as register-tiled products (x86-64 with AVX2 and FMA only)
/// rather than rows of `axpy`s: the same sums in the same order (each output element's terms
/// in increasing index, fused), except the weight gradients', whose terms over the batch are
/// summed in another order.
const fn blocked_available() -> bool {
    cfg!(target_arch = "x86_64")
}

// ---------------------------------------------------------------------------------------------
// The network, backward
// ---------------------------------------------------------------------------------------------

/// Back-propagation through time of `tape.dout` (the objective's gradient with respect to the
/// outputs of the [`forward`] pass that filled `tape`, which must have run with the same `p`
/// and `batch`): writes the gradient of every parameter into `grad` (overwritten).
pub fn backward(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape, grad: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU was just seen to have the features `backward_avx2` is compiled for.
        unsafe { backward_avx2(d, p, batch, tape, grad) };
        return;
    }
    backward::backward_impl::<false, false>(d, p, batch, tape, grad)
}

/// [`backward`] as compiled for any CPU, whatever this one has (for tests and comparisons).
pub fn backward_portable(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape, grad: &mut [f32]) {
    backward::backward_impl::<false, false>(d, p, batch, tape, grad)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn backward_avx2(d: Dims, p: &[f32], batch: &Batch, tape: &mut Tape, grad: &mut [f32]) {
    backward::backward_impl::<true, true>(d, p, batch, tape, grad)
}

// ---------------------------------------------------------------------------------------------
// The clipped losses over the outputs
// ---------------------------------------------------------------------------------------------

/// What the losses need of every cell, `[t][b]` (`[t][a][b]` for availability), in the
/// order of a [`Batch`]; entries of padded cells are ignored.
#[derive(Debug, Clone, Default)]
pub struct Targets {
    /// Actions taken.
    pub actions: Vec<u32>,
    /// Availability (1.0 / 0.0), `[t][a][b]`.
    pub avail: Vec<f32>,
    /// `log pi_old(a)`.
    pub old_log_prob: Vec<f32>,
    /// Normalised advantages.
    pub advantages: Vec<f32>,
    /// Critic values when acting, normalised.
    pub old_values: Vec<f32>,
    /// Value targets, normalised.
    pub returns: Vec<f32>,
}

impl Targets {
    /// Sizes every buffer for `cells` cells of `n_actions` actions, keeping (not clearing)
    /// what they hold: the caller writes every valid cell.
    pub fn resize(&mut self, cells: usize, n_actions: usize) {
        self.actions.resize(cells, 0);
        self.avail.resize(cells * n_actions, 1.0);
        for v in [
            &mut self.old_log_prob,
            &mut self.advantages,
            &mut self.old_values,
            &mut self.returns,
        ] {
            v.resize(cells, 0.0);
        }
    }
}

/// Sums over the valid cells of one batch (a chunk of an update's batch) of the parts of the
/// actor's objective; [`ActorSums::mean`] turns the sums of every chunk into [`ActorStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActorSums {
    /// Of `-min(surr1, surr2)`.
    pub policy_loss: f64,
    /// Of the entropy over the available actions.
    pub entropy: f64,
    /// Of `(ratio - 1) - log ratio`.
    pub approx_kl: f64,
    /// Of the cells whose ratio left `[1 - clip, 1 + clip]`.
    pub clipfrac: f64,
}

impl ActorSums {
    /// Adds `other`'s sums to these.
    pub fn add(&mut self, other: &ActorSums) {
        self.policy_loss += other.policy_loss;
        self.entropy += other.entropy;
        self.approx_kl += other.approx_kl;
        self.clipfrac += other.clipfrac;
    }

    /// The means over `cells` valid cells (at least 1 is used).
    pub fn mean(&self, cells: usize) -> ActorStats {
        let n = cells.max(1) as f32 as f64;
        ActorStats {
            policy_loss: self.policy_loss / n,
            entropy: self.entropy / n,
            approx_kl: self.approx_kl / n,
            clipfrac: self.clipfrac / n,
        }
    }
}

/// Means over the valid cells of one evaluation of the actor's objective.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActorStats {
    /// The clipped surrogate loss.
    pub policy_loss: f64,
    /// Mean entropy over the available actions.
    pub entropy: f64,
    /// `mean((ratio - 1) - log ratio)`.
    pub approx_kl: f64,
    /// Share of cells whose ratio left `[1 - clip, 1 + clip]`.
    pub clipfrac: f64,
}

/// The actor's objective `policy_loss - ent_coef * entropy` (means over `cells` valid cells:
/// this batch's, or the whole update's when `batch` is one chunk of it) over the logits in
/// `tape.out` (`[t][A][b]`, A = `n_actions`), and its gradient with respect to them into
/// `tape.dout`. Unavailable actions get the logit offset [`MASKED_LOGIT`], as the tests'
/// tensor reference (`tests/reference`) does. Returns the sums of the objective's parts over
/// this batch's cells ([`ActorSums::mean`] and [`actor_objective`] finish them).
pub fn actor_loss(
    batch: &Batch,
    n_actions: usize,
    tg: &Targets,
    clip: f32,
    ent_coef: f32,
    cells: usize,
    tape: &mut Tape,
) -> ActorSums {
    let (b, na) = (batch.b, n_actions);
    let n = cells.max(1) as f32;
    sized(&mut tape.dout, batch.t * na * b);
    let mut st = ActorSums::default();
    let mut logp = [0.0f32; ActionMask::CAPACITY];
    let mut prob = [0.0f32; ActionMask::CAPACITY];
    for s in 0..batch.t {
        let base = s * na * b;
        for q in 0..batch.active[s] {
            let c = batch.cell(s, q);
            let mut max = f32::NEG_INFINITY;
            for a in 0..na {
                let at = base + a * b + q;
                let l = tape.out[at] + (tg.avail[at] - 1.0) * -(MASKED_LOGIT as f32);
                logp[a] = l;
                max = max.max(l);
            }
            let mut z = 0.0f32;
            for l in &logp[..na] {
                z += (l - max).exp();
            }
            // (l - max) - ln z, in this order: with every action masked, `max + ln z` would
            // round back to `max` (-1e10) and lose the uniform distribution.
            let ln_z = z.ln();
            let (mut ent, mut mass) = (0.0f32, 0.0f32);
            for a in 0..na {
                logp[a] = (logp[a] - max) - ln_z;
                // (std's exp: masked actions must get exactly 0, not a denormal that would
                // slow every pass after it many times over.)
                prob[a] = logp[a].exp();
                let m = tg.avail[base + a * b + q];
                ent -= m * prob[a] * logp[a];
                mass += m * prob[a];
            }
            let act = tg.actions[c] as usize;
            let log_ratio = logp[act] - tg.old_log_prob[c];
            let ratio = exp(log_ratio);
            let adv = tg.advantages[c];
            let surr1 = ratio * adv;
            let inside = (1.0 - clip..=1.0 + clip).contains(&ratio);
            let surr2 = ratio.clamp(1.0 - clip, 1.0 + clip) * adv;
            // d min(surr1, surr2) / d log pi(a), ties split as candle's `minimum` does.
            let d1 = ratio * adv;
            let d2 = if inside { d1 } else { 0.0 };
            let dmin = if surr1 < surr2 {
                d1
            } else if surr2 < surr1 {
                d2
            } else {
                0.5 * (d1 + d2)
            };
            st.policy_loss -= surr1.min(surr2) as f64;
            st.entropy += ent as f64;
            st.approx_kl += ((ratio - 1.0) - log_ratio) as f64;
            st.clipfrac += ((ratio - 1.0).abs() > clip) as u8 as f64;
            // loss = -mean(min) - ent_coef * mean(entropy)
            let g_logp = -dmin / n;
            for a in 0..na {
                let m = tg.avail[base + a * b + q];
                let p = prob[a];
                let d_ent = -m * p * (logp[a] + 1.0) - p * ent + p * mass;
                let d_logp = if a == act { 1.0 - p } else { -p };
                tape.dout[base + a * b + q] = g_logp * d_logp - ent_coef / n * d_ent;
            }
        }
    }
    st
}

/// The actor's objective `policy_loss - ent_coef * entropy` from the means of its parts.
pub fn actor_objective(stats: &ActorStats, ent_coef: f32) -> f64 {
    stats.policy_loss - ent_coef as f64 * stats.entropy
}

/// The critic's clipped value loss `0.5 * mean(max((v - R)^2, (v_clip - R)^2))` (the mean
/// over `cells` valid cells: this batch's, or the whole update's when `batch` is one chunk of
/// it) over the values in `tape.out` (`[t][1][b]`), and its gradient into `tape.dout`.
/// Returns the sum of `max(..)` over this batch's cells ([`critic_objective`] finishes it).
pub fn critic_loss(batch: &Batch, tg: &Targets, clip: f32, cells: usize, tape: &mut Tape) -> f64 {
    let b = batch.b;
    let n = cells.max(1) as f32;
    sized(&mut tape.dout, batch.t * b);
    let mut total = 0.0f64;
    for s in 0..batch.t {
        for q in 0..batch.active[s] {
            let c = batch.cell(s, q);
            let (v, old, ret) = (tape.out[c], tg.old_values[c], tg.returns[c]);
            let delta = v - old;
            let v_clip = old + delta.clamp(-clip, clip);
            let (e1, e2) = (v - ret, v_clip - ret);
            let (l1, l2) = (e1 * e1, e2 * e2);
            let d1 = 2.0 * e1;
            let d2 = if (-clip..=clip).contains(&delta) {
                2.0 * e2
            } else {
                0.0
            };
            let dmax = if l1 > l2 {
                d1
            } else if l2 > l1 {
                d2
            } else {
                0.5 * (d1 + d2)
            };
            total += l1.max(l2) as f64;
            tape.dout[c] = 0.5 * dmax / n;
        }
    }
    total
}

/// The critic's loss, `0.5 * sum / cells`, from the sum [`critic_loss`] returns (summed over
/// the chunks of an update).
pub fn critic_objective(sum: f64, cells: usize) -> f64 {
    0.5 * sum / cells.max(1) as f32 as f64
}
