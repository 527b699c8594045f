//! `isa train --seeds`: one configuration over several seeds, into one folder.
//!
//! Each seed's run goes to `DIR/seed-{s}`, a complete run directory of its own, so that
//! `isa plot DIR` draws their mean and band and `isa eval --run DIR/seed-1` reads one. The
//! runs go one after another, or `jobs` at a time on as many threads (each run is
//! single-threaded and deterministic: running two at once changes their wall time only).
//! A failing seed does not stop the others; its error is reported with its seed. `--resume
//! DIR` continues a killed sweep: seeds with a checkpoint resume, the others start.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use crate::error::{bail, err, Context, Result};
use indicatif::MultiProgress;

use crate::train::checkpoint::CHECKPOINT;
use crate::train::{self, Checkpoints, Summary, TrainOptions};

/// Most seeds one `--seeds` list may name.
pub const MAX_SEEDS: usize = 1_000;

/// Parses a seed list: `A..B` (half-open, as Rust's ranges: `0..5` is 0, 1, 2, 3, 4),
/// `A..=B` (inclusive), or comma-separated seeds (`0,3,7`). Duplicates are an error.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let text = text.trim();
    let number = |s: &str| -> Result<u64> {
        s.trim()
            .parse::<u64>()
            .with_context(|| format!("`{}` in the seed list `{text}` is not a seed", s.trim()))
    };
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..") {
        let (b, inclusive) = match b.strip_prefix('=') {
            Some(b) => (b, true),
            None => (b, false),
        };
        let (a, b) = (number(a)?, number(b)?);
        let end = u128::from(b) + u128::from(inclusive);
        if end <= u128::from(a) {
            bail!("the seed range `{text}` is empty");
        }
        let count = end - u128::from(a);
        if count > MAX_SEEDS as u128 {
            bail!("the seed range `{text}` names more than {MAX_SEEDS} seeds");
        }
        (0..count as u64).map(|k| a + k).collect()
    } else {
        text.split(',').map(number).collect::<Result<_>>()?
    };
    if seeds.len() > MAX_SEEDS {
        bail!("the seed list names more than {MAX_SEEDS} seeds");
    }
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        bail!("seed {} appears twice in `{text}`", w[0]);
    }
    Ok(seeds)
}

/// The run directory of `seed` in the folder `dir`.
pub fn seed_dir(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("seed-{seed}"))
}

/// Runs `base` once per seed (its `seed` and `out` replaced), `jobs` at a time, into
/// `seed_dir(dir, seed)`. Returns each seed's outcome in the order of `seeds`.
pub fn run(
    base: &TrainOptions,
    ck: &Checkpoints,
    dir: &Path,
    seeds: &[u64],
    jobs: usize,
) -> Vec<(u64, Result<Summary>)> {
    let runs: Vec<Job> = seeds
        .iter()
        .map(|&seed| {
            let opts = TrainOptions {
                seed,
                out: seed_dir(dir, seed),
                ..base.clone()
            };
            let ck = Checkpoints {
                resume: ck.resume && opts.out.join(CHECKPOINT).exists(),
                ..ck.clone()
            };
            Job {
                label: format!("seed {seed}"),
                opts,
                ck,
            }
        })
        .collect();
    let hint = format!(
        "`isa train --resume {} --seeds ...` starts it",
        dir.display()
    );
    seeds
        .iter()
        .copied()
        .zip(run_jobs(&runs, jobs, &hint, train::train_with))
        .collect()
}

/// One run of a pool ([`run_jobs`]): its label in messages and bars, and how it runs.
#[derive(Debug, Clone)]
pub struct Job {
    /// Names the run in its bar and its messages (`seed 3`, `navigation/isa/seed-3`).
    pub label: String,
    /// The run (its `shared_bars` is set by the pool).
    pub opts: TrainOptions,
    /// Its checkpoints.
    pub ck: Checkpoints,
}

/// Runs `runs` with `train` (`train::train_with`, or a wrapper of it), `jobs` at a time on
/// as many threads, each with a bar of its own; returns each run's outcome in the order of
/// `runs`. After Ctrl-C no further run starts: its outcome is an error ending with
/// `resume_hint` (the command that starts it).
pub fn run_jobs<F>(runs: &[Job], jobs: usize, resume_hint: &str, train: F) -> Vec<Result<Summary>>
where
    F: Fn(&TrainOptions, &Checkpoints) -> Result<Summary> + Sync,
{
    let jobs = jobs.clamp(1, runs.len().max(1));
    let multi = MultiProgress::new();
    let next = AtomicUsize::new(0);
    let width = runs.iter().map(|r| r.label.len()).max().unwrap_or(0);
    let results: Mutex<Vec<Option<Result<Summary>>>> =
        Mutex::new((0..runs.len()).map(|_| None).collect());
    let train = &train;
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = runs.get(k) else {
                    break;
                };
                let label = &job.label;
                // After Ctrl-C no run starts (the running ones checkpoint and stop).
                if crate::train::checkpoint::interrupted() {
                    results.lock().unwrap_or_else(|p| p.into_inner())[k] =
                        Some(Err(err!("{label} not started: interrupted; {resume_hint}")));
                    continue;
                }
                let opts = TrainOptions {
                    shared_bars: Some((multi.clone(), format!("{label:<width$} "))),
                    ..job.opts.clone()
                };
                let outcome = train(&opts, &job.ck)
                    .with_context(|| format!("{label} ({})", opts.out.display()));
                if let Ok(s) = &outcome {
                    // Printed above the bars, so that a finished run stays on screen.
                    let at = s
                        .first_step_at_0_9
                        .map_or("never".into(), |v| v.to_string());
                    multi
                        .println(format!(
                            "{label}: final success {:.2}, 0.9 first at {at}, {:.0} s",
                            s.final_success_rate, s.wall_seconds
                        ))
                        .ok();
                }
                results.lock().unwrap_or_else(|p| p.into_inner())[k] = Some(outcome);
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    runs.iter()
        .zip(results)
        .map(|(job, r)| r.unwrap_or_else(|| Err(err!("{} did not run", job.label))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists() {
        assert_eq!(parse_seeds("0..5").unwrap(), vec![0, 1, 2, 3, 4]);
        assert_eq!(parse_seeds("2..=4").unwrap(), vec![2, 3, 4]);
        assert_eq!(parse_seeds(" 7 ").unwrap(), vec![7]);
        assert_eq!(parse_seeds("0, 3,7").unwrap(), vec![0, 3, 7]);
        let err = |s: &str| parse_seeds(s).unwrap_err().to_string();
        assert!(err("3..3").contains("empty"));
        assert!(err("4..2").contains("empty"));
        assert!(err("0..x").contains("`x`"));
        assert!(err("1,2,1").contains("seed 1 appears twice"));
        assert!(err("0..100000").contains("more than 1000"));
        assert!(err("").contains("not a seed"));
        assert!(err("-1").contains("not a seed"));
        assert!(err("0..=18446744073709551615").contains("more than 1000"));
        assert_eq!(
            parse_seeds("18446744073709551614..=18446744073709551615").unwrap(),
            vec![u64::MAX - 1, u64::MAX]
        );
    }
}
