//! The influence-scope phase (`isa scope`'s collection, then the estimate) on each task with
//! its preset: the grid tasks (2,000 transitions per agent; the estimate's target on
//! navigation: under 5 ms), and the skirmish scenarios 3m, 2s_vs_1sc (2-step window) and 8m
//! (10,000 transitions per agent), the "influence scope" share of ISA's overhead.
//!
//! Run: `cargo bench -p host-trainer --bench scope`

use criterion::{criterion_group, criterion_main, Criterion};
use host_trainer::scope::{analyse, collect, ScopeConfig, Scoring};
use host_trainer::task::{make_task, TaskPresets};
use isa_core::task::TaskId;

fn scope_estimate(c: &mut Criterion) {
    let mut group = c.benchmark_group("scope");
    group.sample_size(10);
    for task in [
        TaskId::Navigation,
        TaskId::Unlock,
        TaskId::Shooting,
        TaskId::M3,
        TaskId::S2Vs1Sc,
        TaskId::M8,
    ] {
        let preset = task.scope_preset();
        let cfg = ScopeConfig {
            task: task.into(),
            agents: task.default_agents(),
            seed: 0,
            delta: 0.3,
            transitions: preset.transitions,
            episodes_per_draw: preset.episodes_per_draw,
            scoring: Scoring::Conditioned,
            w_bin: preset.w_bin,
            windows: preset.windows,
        };
        let mut env = make_task(task, None).expect("a built-in task");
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
