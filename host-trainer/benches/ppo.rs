//! One PPO update and the recurrent unroll it is made of, at navigation's shapes: 32 episodes
//! x 7 agents = 224 sequences of 60 steps, 28 input features (30 with the goal), H = 12,
//! 5 actions. `unroll/*` compares the fused kernel's forward and backward pass with candle's
//! autograd through a loop of primitive steps, in the same run.
//!
//! Run: `RAYON_NUM_THREADS=1 cargo bench -p host-trainer --bench ppo`

use criterion::{criterion_group, criterion_main, Criterion};

/// The allocator of the `isa` binary, so that the figures are the binary's.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use host_trainer::kernel::{self, Batch, Tape};
use host_trainer::ppo::{Learner, PpoParams, Sequence};
use isa_core::rng::Rng;

const SEQS: usize = 32 * 7;
const STEPS: usize = 60;
const INPUT: usize = 30;
const ACTIONS: usize = 5;

fn sequences(rng: &mut Rng) -> Vec<Sequence> {
    (0..SEQS)
        .map(|_| Sequence {
            inputs: (0..STEPS * INPUT).map(|_| rng.next_f32() * 4.0).collect(),
            actions: (0..STEPS).map(|_| rng.below(ACTIONS as u32)).collect(),
            avail: vec![1.0; STEPS * ACTIONS],
            log_probs: vec![-(ACTIONS as f32).ln(); STEPS],
            values: (0..STEPS).map(|_| rng.next_f32()).collect(),
            rewards: (0..STEPS).map(|_| rng.next_f32() * 0.1).collect(),
            bootstrap: 0.5,
            terminal: false,
        })
        .collect()
}

fn ppo(c: &mut Criterion) {
    let mut rng = Rng::new(0);
    let data = sequences(&mut rng);
    let mut learner = Learner::new(INPUT, 12, ACTIONS, 5e-4, 1e-5, &mut rng).expect("a learner");
    let params = |epochs| PpoParams {
        gamma: 0.9,
        gae_lambda: 0.95,
        clip_coef: 0.2,
        vf_coef: 0.5,
        ent_coef: 0.001,
        max_grad_norm: 10.0,
        update_epochs: epochs,
    };
    let mut group = c.benchmark_group("ppo");
    group.sample_size(10);
    group.bench_function("update/8-epochs", |b| {
        b.iter(|| learner.update(&data, &params(8)).expect("an update"))
    });
    group.bench_function("update/1-epoch", |b| {
        b.iter(|| learner.update(&data, &params(1)).expect("an update"))
    });
    let flat: Vec<f32> = data.iter().flat_map(|s| s.inputs.iter().copied()).collect();
    let x = candle_core::Tensor::from_vec(flat, (SEQS, STEPS, INPUT), learner.device())
        .expect("a tensor");
    // The same network's forward and backward pass over the batch: the fused kernel against
    // candle's autograd through a loop of primitive steps.
    let inputs: Vec<&[f32]> = data.iter().map(|s| s.inputs.as_slice()).collect();
    let batch = Batch::new(INPUT, &inputs).expect("a batch");
    let dims = learner.actor.dims();
    let params = learner
        .actor
        .flat_parameters()
        .and_then(|p| Ok(p.to_vec1::<f32>()?))
        .expect("parameters");
    let mut tape = Tape::default();
    let mut grad = vec![0.0f32; dims.param_count()];
    group.bench_function("unroll/kernel-forward-backward", |b| {
        b.iter(|| {
            kernel::forward(dims, &params, &batch, &mut tape);
            tape.dout.clear();
            tape.dout.extend(tape.out.iter().map(|&y| 2.0 * y));
            kernel::backward(dims, &params, &batch, &mut tape, &mut grad);
        })
    });
    group.bench_function("unroll/stepwise-forward-backward", |b| {
        b.iter(|| {
            let y = learner.actor.unroll_stepwise(&x).expect("unroll");
            y.sqr()
                .and_then(|y| y.sum_all())
                .and_then(|l| l.backward())
                .expect("backward")
        })
    });
    group.finish();
}

criterion_group!(benches, ppo);
criterion_main!(benches);
