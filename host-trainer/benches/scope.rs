//! The influence-scope estimate once the data is collected: navigation, 7 agents, 2,400
//! transitions each, 28 dims, 5 actions, both scorings (target: under 5 ms).
//!
//! Run: `cargo bench -p host-trainer --bench scope`

use criterion::{criterion_group, criterion_main, Criterion};
use host_trainer::scope::{analyse, collect, ScopeConfig, Scoring};
use host_trainer::task::{make_task, TaskName};

fn scope_estimate(c: &mut Criterion) {
    let mut group = c.benchmark_group("scope");
    for (task, agents) in [
        (TaskName::Navigation, 7),
        (TaskName::Unlock, 7),
        (TaskName::Shooting, 3),
    ] {
        let cfg = ScopeConfig {
            task,
            agents,
            seed: 0,
            delta: 0.3,
            transitions: 2_000,
            episodes_per_draw: 8,
            scoring: Scoring::Conditioned,
            w_bin: 0.05,
            windows: 1,
        };
        let mut env = make_task(task, Some(agents)).expect("a built-in task");
        let data = collect(&mut env, &cfg).expect("collection succeeds");
        group.bench_function(format!("analyse/{}", task.name()), |b| {
            b.iter(|| analyse(std::hint::black_box(&data), &cfg).expect("scores"))
        });
        group.bench_function(format!("collect/{}", task.name()), |b| {
            b.iter(|| collect(&mut env, &cfg).expect("collection succeeds"))
        });
    }
    group.finish();
}

criterion_group!(benches, scope_estimate);
criterion_main!(benches);
