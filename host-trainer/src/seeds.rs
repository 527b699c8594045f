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
    let jobs = jobs.clamp(1, seeds.len().max(1));
    let multi = MultiProgress::new();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Summary>>>> =
        Mutex::new((0..seeds.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&seed) = seeds.get(k) else {
                    break;
                };
                // After Ctrl-C no seed starts (the running ones checkpoint and stop).
                if crate::train::checkpoint::interrupted() {
                    results.lock().unwrap_or_else(|p| p.into_inner())[k] = Some(Err(err!(
                        "seed {seed} not started: interrupted; `isa train --resume {} --seeds \
                         ...` starts it",
                        dir.display()
                    )));
                    continue;
                }
                let opts = TrainOptions {
                    seed,
                    out: seed_dir(dir, seed),
                    shared_bars: Some((multi.clone(), format!("seed {seed:<3} "))),
                    ..base.clone()
                };
                let ck = Checkpoints {
                    resume: ck.resume && opts.out.join(CHECKPOINT).exists(),
                    ..ck.clone()
                };
                let outcome = train::train_with(&opts, &ck)
                    .with_context(|| format!("seed {seed} ({})", opts.out.display()));
                if let Ok(s) = &outcome {
                    // Printed above the bars, so that a finished seed stays on screen.
                    let at = s
                        .first_step_at_0_9
                        .map_or("never".into(), |v| v.to_string());
                    multi
                        .println(format!(
                            "seed {seed}: final success {:.2}, 0.9 first at {at}, {:.0} s",
                            s.final_success_rate, s.wall_seconds
                        ))
                        .ok();
                }
                results.lock().unwrap_or_else(|p| p.into_inner())[k] = Some(outcome);
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    seeds
        .iter()
        .zip(results)
        .map(|(&seed, r)| {
            let r = r.unwrap_or_else(|| Err(err!("seed {seed} did not run")));
            (seed, r)
        })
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
