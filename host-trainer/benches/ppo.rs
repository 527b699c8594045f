//! One PPO update and the recurrent unroll it is made of, at two tasks' shapes:
//! - navigation (`ppo/update/*`, `ppo/unroll/*`): 32 episodes x 7 agents = 224 sequences of
//!   60 steps, 30 input features, H = 12, 5 actions. `unroll/*` compares the fused kernel's
//!   forward and backward pass with candle's autograd through a loop of primitive steps, in the
//!   same run;
//! - 3m (`ppo-3m/*`): 64 episodes x 3 agents = 192 sequences of 14 to 29 steps and every 16th
//!   episode a 60-step time-out (about 24 steps on average, as the skirmish's episodes), 42 input
//!   features, H = 64, 9 actions.
//!
//! Run: `RAYON_NUM_THREADS=1 cargo bench -p host-trainer --bench ppo`

use criterion::{criterion_group, criterion_main, Criterion};

/// The allocator of the `isa` binary, so that the figures are the binary's.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use host_trainer::kernel::{self, Batch, Tape};
use host_trainer::ppo::{Learner, PpoParams, Sequence};
use isa_core::rng::Rng;

/// A task's shapes.
struct Shapes {
    /// Sequences: episodes x agents, each episode's agents of one length.
    episodes: usize,
    agents: usize,
    /// Length of episode `k`.
    len: fn(usize, &mut Rng) -> usize,
    input: usize,
    hidden: usize,
    actions: usize,
}

const NAVIGATION: Shapes = Shapes {
    episodes: 32,
    agents: 7,
    len: |_, _| 60,
    input: 30,
    hidden: 12,
    actions: 5,
};

const SKIRMISH_3M: Shapes = Shapes {
    episodes: 64,
    agents: 3,
    len: |k, rng| {
        if k % 16 == 15 {
            60
        } else {
            14 + rng.below(16) as usize
        }
    },
    input: 42,
    hidden: 64,
    actions: 9,
};

fn sequences(sh: &Shapes, rng: &mut Rng) -> Vec<Sequence> {
    let mut seqs = Vec::new();
    for k in 0..sh.episodes {
        let len = (sh.len)(k, rng);
        for _ in 0..sh.agents {
            seqs.push(Sequence {
                inputs: (0..len * sh.input).map(|_| rng.next_f32() * 4.0).collect(),
                critic_inputs: Vec::new(),
                actions: (0..len).map(|_| rng.below(sh.actions as u32)).collect(),
                avail: vec![1.0; len * sh.actions],
                log_probs: vec![-(sh.actions as f32).ln(); len],
                values: (0..len).map(|_| rng.next_f32()).collect(),
                rewards: (0..len).map(|_| rng.next_f32() * 0.1).collect(),
                bootstrap: 0.5,
                terminal: false,
            });
        }
    }
    seqs
}

fn params(epochs: usize) -> PpoParams {
    PpoParams {
        gamma: 0.9,
        gae_lambda: 0.95,
        clip_coef: 0.2,
        vf_coef: 0.5,
        ent_coef: 0.001,
        max_grad_norm: 10.0,
        update_epochs: epochs,
        chunk: 32,
        threads: 1,
    }
}

/// `group/update/8-epochs`, `group/update/1-epoch` and `group/unroll/kernel-forward-backward`
/// at `sh`'s shapes; with `stepwise`, also candle's autograd through primitive steps.
fn bench_shapes(c: &mut Criterion, group: &str, sh: &Shapes, stepwise: bool) {
    let mut rng = Rng::new(0);
    let data = sequences(sh, &mut rng);
    let mut learner =
        Learner::new(sh.input, sh.hidden, sh.actions, 5e-4, 1e-5, &mut rng).expect("a learner");
    let mut group = c.benchmark_group(group);
    group.sample_size(10);
    group.bench_function("update/8-epochs", |b| {
        b.iter(|| learner.update(&data, &params(8)).expect("an update"))
    });
    group.bench_function("update/1-epoch", |b| {
        b.iter(|| learner.update(&data, &params(1)).expect("an update"))
    });
    // The same network's forward and backward pass over the batch: the fused kernel against
    // candle's autograd through a loop of primitive steps.
    let mut sorted: Vec<&Sequence> = data.iter().collect();
    sorted.sort_by_key(|s| std::cmp::Reverse(s.actions.len()));
    let inputs: Vec<&[f32]> = sorted.iter().map(|s| s.inputs.as_slice()).collect();
    let batch = Batch::new(sh.input, &inputs).expect("a batch");
    let dims = learner.actor.dims();
    let flat_params = learner
        .actor
        .flat_parameters()
        .and_then(|p| Ok(p.to_vec1::<f32>()?))
        .expect("parameters");
    let mut tape = Tape::default();
    let mut grad = vec![0.0f32; dims.param_count()];
    group.bench_function("unroll/kernel-forward-backward", |b| {
        b.iter(|| {
            kernel::forward(dims, &flat_params, &batch, &mut tape);
            tape.dout.clear();
            tape.dout.extend(tape.out.iter().map(|&y| 2.0 * y));
            kernel::backward(dims, &flat_params, &batch, &mut tape, &mut grad);
        })
    });
    if stepwise {
        // (Every sequence of this shape has the same length: no padding.)
        let steps = data[0].actions.len();
        let flat: Vec<f32> = data.iter().flat_map(|s| s.inputs.iter().copied()).collect();
        let x =
            candle_core::Tensor::from_vec(flat, (data.len(), steps, sh.input), learner.device())
                .expect("a tensor");
        group.bench_function("unroll/stepwise-forward-backward", |b| {
            b.iter(|| {
                let y = learner.actor.unroll_stepwise(&x).expect("unroll");
                y.sqr()
                    .and_then(|y| y.sum_all())
                    .and_then(|l| l.backward())
                    .expect("backward")
            })
        });
    }
    group.finish();
}

fn ppo(c: &mut Criterion) {
    bench_shapes(c, "ppo", &NAVIGATION, true);
    bench_shapes(c, "ppo-3m", &SKIRMISH_3M, false);
}

criterion_group!(benches, ppo);
criterion_main!(benches);
