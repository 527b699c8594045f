//! Benchmarks of isa-core's hot paths.
//!
//! `env_step`: one environment step of each grid task at its default agent count, including
//! the uniform choice of every agent's action among its available ones
//! (`avail_actions(i).sample(&mut rng)`) and the reset when an episode ends. Throughput is one
//! element per step, so criterion reports env steps per second.
//!
//! `skirmish_step`: the same for the Skirmish scenarios (8m is the figure we track: at least
//! 200,000 env steps per second on one core), and `skirmish_step_obs` for 8m with every
//! agent's observation and the state written after each step, as a trainer's rollout does.
//! Each runs twice: in wall time, and in the thread's CPU time (`*_cpu`), which on a shared
//! machine still measures one core's throughput (wall time there also counts the time
//! other processes hold the core).
//!
//! Run with `cargo bench -p isa-core --bench core -- --warm-up-time 1 --measurement-time 3`.

use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use isa_core::env::MultiAgentEnv;
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::rng::Rng;
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions, MAX_ALLIES};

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

/// Skirmish scenarios under random actions; `measure` names the group's clock.
fn skirmish<M: Measurement>(c: &mut Criterion<M>, measure: &str) {
    let mut group = c.benchmark_group(format!("skirmish_step{measure}"));
    group.throughput(Throughput::Elements(1));
    for name in ["3m", "8m", "10m_vs_11m", "2s_vs_1sc"] {
        let scenario = Scenario::builtin(name).expect("a built-in scenario");
        let mut env = Skirmish::new(&scenario, SkirmishOptions::default());
        let n = env.n_agents();
        let mut rng = Rng::new(0);
        let mut seed = 0;
        let mut actions = [0u8; MAX_ALLIES];
        let actions = &mut actions[..n];
        group.bench_function(name, |b| {
            b.iter(|| {
                for (i, a) in actions.iter_mut().enumerate() {
                    *a = env.avail_actions(i).sample(&mut rng);
                }
                let out = env.step(black_box(&*actions)).expect("valid joint action");
                if out.done {
                    seed += 1;
                    env.reset(seed);
                }
                black_box(out)
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group(format!("skirmish_step_obs{measure}"));
    group.throughput(Throughput::Elements(1));
    let scenario = Scenario::builtin("8m").expect("a built-in scenario");
    let mut env = Skirmish::new(&scenario, SkirmishOptions::default());
    let (n, obs_dim) = (env.n_agents(), env.obs_dim());
    let mut rng = Rng::new(0);
    let mut seed = 0;
    let mut actions = [0u8; MAX_ALLIES];
    let actions = &mut actions[..n];
    let mut obs = vec![0.0f32; n * obs_dim];
    let mut state = vec![0.0f32; env.state_dim()];
    group.bench_function("8m", |b| {
        b.iter(|| {
            for (i, a) in actions.iter_mut().enumerate() {
                *a = env.avail_actions(i).sample(&mut rng);
            }
            let out = env.step(black_box(&*actions)).expect("valid joint action");
            if out.done {
                seed += 1;
                env.reset(seed);
            }
            for (i, o) in obs.chunks_exact_mut(obs_dim).enumerate() {
                env.write_obs(i, o).expect("sized buffer");
            }
            env.write_state(&mut state).expect("sized buffer");
            black_box((obs[0], state[0], out))
        })
    });
    group.finish();
}

fn skirmish_wall(c: &mut Criterion) {
    skirmish(c, "");
}

fn skirmish_cpu(c: &mut Criterion<ThreadCpuTime>) {
    skirmish(c, "_cpu");
}

/// The calling thread's CPU time: unlike wall time, it does not count the time other
/// processes hold the core, so it measures "steps per second on one core" on a shared
/// machine too.
struct ThreadCpuTime;

impl ThreadCpuTime {
    fn now() -> Duration {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is supported
        // on every unix host we bench on (Linux, macOS), and the call only writes `ts`.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
        Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;

    fn start(&self) -> Duration {
        Self::now()
    }
    fn end(&self, start: Duration) -> Duration {
        Self::now() - start
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, value: &Duration) -> f64 {
        value.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // The same units as wall time (nanoseconds).
        const WALL: &WallTime = &WallTime;
        WALL.formatter()
    }
}

criterion_group!(benches, env_step, skirmish_wall);
criterion_group! {
    name = cpu_benches;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = skirmish_cpu
}
criterion_main!(benches, cpu_benches);
