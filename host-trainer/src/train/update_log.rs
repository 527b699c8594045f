//! `isa train --update-log`: `RUN/updates.jsonl`, one JSON line per PPO update with what the
//! update computed before its epochs, for finding out why a run learns what it learns (a
//! policy that finds wins and loses them: which episodes' agents got which advantages).
//!
//! A line: `env_step` (the run's env steps when the update ran), `phase` (`explore`, `goal`
//! or `team`), `new_episodes` (how many of the buffered episodes, the newest, arrived since
//! the previous update), `value_norm` (the value normaliser's mean and standard deviation
//! before the update's returns), `stats` (the update's losses, entropy, approximate KL and
//! clip fraction of its last epoch) and `episodes`: the buffered episodes, oldest first, each
//! a list of its agents' [`SequenceReport`]s (`len`, `terminal`, `reward_sum`, `reward_max`,
//! `value_first`, `value_first_acting`, `return_first`, `advantage_first`,
//! `advantage_mean`; values and returns in
//! return units, advantages normalised as the update used them).
//!
//! A resumed run keeps the lines up to its checkpoint's env step and appends from there, so
//! the file is the uninterrupted run's.

use std::fs;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::trainee::Trainee;
use crate::error::{bail, Context, Result};
use crate::ppo::{SequenceReport, UpdateStats};

/// The file's name in the run directory.
pub const UPDATE_LOG: &str = "updates.jsonl";

/// An open `RUN/updates.jsonl`.
pub(super) struct UpdateLog {
    path: PathBuf,
    file: fs::File,
}

#[derive(Serialize)]
struct Line<'a> {
    env_step: usize,
    phase: &'static str,
    new_episodes: usize,
    value_norm: (f64, f64),
    stats: UpdateStats,
    episodes: Vec<&'a [SequenceReport]>,
}

impl UpdateLog {
    /// A fresh log in `dir`, or with `resumed_at` the existing one cut after the last line at
    /// or before that env step (a missing one started).
    pub(super) fn open(dir: &Path, resumed_at: Option<usize>) -> Result<Self> {
        let path = dir.join(UPDATE_LOG);
        let kept = match resumed_at {
            Some(step) if path.exists() => kept_lines(&path, step)?,
            _ => String::new(),
        };
        let mut file =
            fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        file.write_all(kept.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(UpdateLog { path, file })
    }

    /// The line of the update `trainee` just made at `env_step` in `phase`.
    pub(super) fn write(
        &mut self,
        env_step: usize,
        phase: &'static str,
        trainee: &Trainee,
    ) -> Result<()> {
        let report = trainee.learner.last_report();
        let mut episodes = Vec::with_capacity(trainee.episodes.len());
        let mut at = 0;
        for episode in &trainee.episodes {
            let Some(agents) = report.sequences.get(at..at + episode.len()) else {
                bail!("the last update's report does not cover the buffered episodes");
            };
            episodes.push(agents);
            at += episode.len();
        }
        let line = Line {
            env_step,
            phase,
            new_episodes: trainee.last_new_episodes,
            value_norm: report.value_norm,
            stats: trainee.last,
            episodes,
        };
        let mut text = serde_json::to_string(&line).context("an update log line")?;
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

/// The lines of `path` whose `env_step` is at most `step`.
fn kept_lines(path: &Path, step: usize) -> Result<String> {
    let file = fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let mut kept = String::new();
    for (k, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        let at: Option<usize> = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v.get("env_step")?.as_u64())
            .map(|s| s as usize);
        let Some(at) = at else {
            bail!(
                "{} line {}: not an update log line (no env_step)",
                path.display(),
                k + 1
            );
        };
        if at > step {
            break;
        }
        kept.push_str(&line);
        kept.push('\n');
    }
    Ok(kept)
}
