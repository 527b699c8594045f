//! `isa bench`: the two halves of a training round, timed.

use std::time::Instant;

use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use serde::Serialize;

use super::collector::Collector;
use super::isa::Isa;
use super::phase::Phase;
use super::summary::{Rolling, TimeShares};
use super::trainee::Trainee;
use crate::config::ValidConfig;
use crate::error::{bail, Result};
use crate::input::Features;
use crate::ppo::PpoParams;
use crate::scope;
use crate::task::{make_task, TaskSpec};

/// What `isa bench` measured, medians over `repeats` rounds.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The task.
    pub task: String,
    /// Agents.
    pub agents: usize,
    /// Rounds measured.
    pub repeats: usize,
    /// One rollout batch: every environment stepped until `episodes_per_update` new episodes
    /// are in the buffer (the exploration policy, rewarded by the count bonus), seconds.
    pub rollout_batch_seconds: f64,
    /// Env steps in a rollout batch.
    pub rollout_batch_steps: usize,
    /// One PPO update on the `buffer_episodes` latest episodes, seconds (on the first of
    /// `threads`).
    pub update_seconds: f64,
    /// The same in milliseconds.
    pub update_ms: f64,
    /// Valid (step, agent) cells in the update's batch, median.
    pub update_cells: usize,
    /// The matrix products' floating-point operations per second of the update
    /// ([`crate::kernel::Dims::update_flops`] over its time), in GFLOP/s.
    pub update_gflops: f64,
    /// The thread counts measured, each round updating once with each (same batch).
    pub threads: Vec<usize>,
    /// The update's median time with each of `threads`, milliseconds.
    pub update_ms_by_threads: Vec<f64>,
    /// The speed-up of each thread count over the first: the median over rounds of the
    /// first's update time over its own in the same round (updates side by side, so that a
    /// change in the machine's load between rounds cancels; the first's is 1).
    pub speedup_by_threads: Vec<f64>,
    /// Share of a one-thread update's time in the passes threads share, median: the parallel
    /// fraction `p` of Amdahl's law. Measured when `threads` holds 1; otherwise from the first
    /// count's share `p_n` as the model below has it, `r p_n / ((1 - p_n) + r p_n)` with `r`
    /// the cells over the busiest thread's.
    pub parallel_fraction: f64,
    /// Valid cells of each chunk of the last update's batch (the units threads share).
    pub chunk_cells: Vec<usize>,
    /// The speed-up over one thread projected for 2, 4, 16 and 64 threads from
    /// `parallel_fraction` and the chunks: `1 / ((1 - p) + p * heaviest / cells)`, where
    /// `heaviest` is the cells of the busiest thread's chunks ([`crate::fused::deal`]). A
    /// model, not a measurement: it takes a chunk's time as proportional to its cells and
    /// leaves out thread start-up and memory bandwidth.
    pub projected_speedup: Vec<(usize, f64)>,
    /// Env steps per second of a round, rollout batch plus update (on the first of `threads`).
    pub steps_per_second: f64,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    match xs.len() {
        0 => f64::NAN,
        k if k % 2 == 1 => xs[k / 2],
        k => 0.5 * (xs[k / 2 - 1] + xs[k / 2]),
    }
}

/// Times the two halves of a training round with `cfg`'s settings: one rollout batch and one
/// PPO update on a full buffer, `repeats` times each (after the scope phase and an untimed
/// filling of the buffer). The policy is phase B's; phase C's input is wider by the goal.
/// With several `threads`, each round updates once on each count, in turn, on the same
/// buffer: their times are measured side by side, under the same load.
pub fn bench(
    task: impl Into<TaskSpec>,
    seed: u64,
    cfg: &ValidConfig,
    repeats: usize,
    threads: &[usize],
) -> Result<BenchReport> {
    if repeats == 0 {
        bail!("bench: --repeats must be at least 1");
    }
    if cfg.algo == crate::config::Algo::Qmix {
        bail!(
            "bench: it times the PPO learners' rounds (ISA, IPPO, MAPPO); a QMIX run reports \
             its env steps per second in metrics.csv (`sps`)"
        );
    }
    if threads.is_empty() || threads.contains(&0) {
        bail!("bench: give one or more thread counts, each at least 1 (--threads 1,2)");
    }
    let task = task.into();
    let mut env = make_task(&task, Some(cfg.agents))?;
    let (n, n_actions) = (env.n_agents(), env.n_actions());
    let scope_cfg = cfg.scope_config(&task, n, seed);
    let report = scope::analyse(&scope::collect(&mut env, &scope_cfg)?, &scope_cfg)?;
    let scopes = &*report.scopes;
    let features = Features::new(&env, scopes.goal_len());
    let ppo = cfg.ppo_params();
    let mut rng = Rng::with_stream(seed, 1_000);
    let mut trainee = Trainee::new(&features, cfg, false, &mut rng)?;
    let mut isa = Isa::new(cfg, scopes, env.state_dim(), n)?;
    let mut collector = Collector::new(&task, n, n_actions, cfg.num_envs, &trainee, &mut rng)?;
    let mut time = TimeShares::default();
    let mut success = Rolling::default();
    let mut step = |trainee: &mut Trainee, isa: &mut Isa<'_>, rng: &mut Rng| {
        collector.step(
            trainee,
            isa,
            &features,
            Phase::Explore,
            rng,
            &mut time,
            &mut success,
        )
    };
    while trainee.episodes.len() < cfg.buffer_episodes {
        step(&mut trainee, &mut isa, &mut rng)?;
    }
    trainee.new_episodes = 0;
    let (mut rollouts, mut sizes, mut cells) = (Vec::new(), Vec::new(), Vec::new());
    let mut updates: Vec<Vec<f64>> = vec![Vec::new(); threads.len()];
    let mut fractions: Vec<Vec<f64>> = vec![Vec::new(); threads.len()];
    for _ in 0..repeats {
        let t = Instant::now();
        let mut taken = 0;
        while trainee.new_episodes < cfg.episodes_per_update {
            taken += step(&mut trainee, &mut isa, &mut rng)?;
        }
        rollouts.push(t.elapsed().as_secs_f64());
        sizes.push(taken as f64);
        cells.push(trainee.buffered_steps() as f64);
        for (k, &n) in threads.iter().enumerate() {
            let ppo = PpoParams { threads: n, ..ppo };
            let t = Instant::now();
            trainee.update(&ppo)?;
            let seconds = t.elapsed().as_secs_f64();
            updates[k].push(seconds);
            fractions[k].push(trainee.learner.last_update_passes()?.0 / seconds);
        }
    }
    let round: Vec<f64> = rollouts
        .iter()
        .zip(&updates[0])
        .map(|(r, u)| r + u)
        .collect();
    let steps_per_second = median(
        sizes
            .iter()
            .zip(&round)
            .map(|(s, t)| s / t.max(1e-12))
            .collect(),
    );
    let by_threads: Vec<f64> = updates.iter().cloned().map(median).collect();
    let chunk_cells = trainee.learner.last_update_passes()?.1;
    let (parallel_fraction, projected_speedup) = scaling(&chunk_cells, threads, fractions);
    let update_cells = median(cells) as usize;
    let flops = ppo.update_epochs as f64
        * update_cells as f64
        * (trainee.learner.actor.dims().update_flops()
            + trainee.learner.critic.dims().update_flops()) as f64;
    Ok(BenchReport {
        task: task.name().to_string(),
        agents: n,
        repeats,
        rollout_batch_seconds: median(rollouts),
        rollout_batch_steps: median(sizes) as usize,
        update_seconds: by_threads[0],
        update_ms: by_threads[0] * 1e3,
        update_cells,
        update_gflops: flops / by_threads[0] / 1e9,
        threads: threads.to_vec(),
        speedup_by_threads: (0..threads.len())
            .map(|k| {
                median(
                    updates[0]
                        .iter()
                        .zip(&updates[k])
                        .map(|(a, b)| a / b)
                        .collect(),
                )
            })
            .collect(),
        update_ms_by_threads: by_threads.iter().map(|t| t * 1e3).collect(),
        parallel_fraction,
        chunk_cells,
        projected_speedup,
        steps_per_second,
    })
}

/// The parallel fraction of a one-thread update (measured if `threads` holds 1, else derived
/// from the first count's) and the speed-up it and the chunks project on 2, 4, 16 and 64
/// threads (see [`BenchReport::projected_speedup`]). `fractions[k]`: each round's share of
/// the update with `threads[k]` spent in the chunks' passes.
fn scaling(
    chunk_cells: &[usize],
    threads: &[usize],
    mut fractions: Vec<Vec<f64>>,
) -> (f64, Vec<(usize, f64)>) {
    let total = chunk_cells.iter().sum::<usize>().max(1) as f64;
    // The cells of the busiest of `n` threads over all cells.
    let busiest = |n: usize| {
        let mut load = vec![0usize; n];
        for (c, lane) in chunk_cells.iter().zip(crate::fused::deal(chunk_cells, n)) {
            load[lane] += c;
        }
        load.into_iter().max().unwrap_or(0) as f64 / total
    };
    let p = match threads.iter().position(|&n| n == 1) {
        Some(k) => median(fractions.swap_remove(k)),
        None => {
            let pn = median(fractions.swap_remove(0));
            let r = 1.0 / busiest(threads[0]).max(1e-12);
            r * pn / ((1.0 - pn) + r * pn)
        }
    };
    let projected = [2, 4, 16, 64]
        .into_iter()
        .map(|n| (n, 1.0 / ((1.0 - p) + p * busiest(n))))
        .collect();
    (p, projected)
}
