//! Benchmarks of isa-core's hot paths.
//!
//! `env_step`: one environment step of each grid task at its default agent count, including
//! the uniform choice of every agent's action among its available ones
//! (`avail_actions(i).sample(&mut rng)`) and the reset when an episode ends. Throughput is one
//! element per step, so criterion reports env steps per second.
//!
//! Run with `cargo bench -p isa-core --bench core -- --warm-up-time 1 --measurement-time 3`.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use isa_core::env::MultiAgentEnv;
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::rng::Rng;

fn env_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    for kind in GridTaskKind::ALL {
        let n = kind.default_agents();
        let mut env = GridTask::new(kind, n).expect("default agent count is valid");
        let mut rng = Rng::new(0);
        let mut actions = [0u8; GridTask::MAX_AGENTS];
        let actions = &mut actions[..n];
        group.bench_function(format!("{}/{n}", kind.name()), |b| {
            b.iter(|| {
                for (i, a) in actions.iter_mut().enumerate() {
                    *a = env.avail_actions(i).sample(&mut rng);
                }
                let out = env.step(black_box(&*actions)).expect("valid joint action");
                if out.done {
                    env.reset(0);
                }
                black_box(out)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, env_step);
criterion_main!(benches);
