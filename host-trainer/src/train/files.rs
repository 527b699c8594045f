//! The run directory: the names of its files, the metrics files (`metrics.csv` and
//! `metrics.jsonl`, one row per greedy test), and what a fresh or a resumed run finds there.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;

use super::phase::Phase;
use crate::config::TrainConfig;
use crate::error::{bail, Context, Result};
use crate::scope::ScopeReport;
use isa_core::task::TaskId;

/// The exploration policy's networks (actor and critic), written when phase C starts.
pub const EXPLORE_POLICY: &str = "explore.safetensors";
/// The goal-conditioned policy's networks, written at the end of the run.
pub const GOAL_POLICY: &str = "goal.safetensors";
/// The exploration (or IPPO) policy's networks as they were at its best greedy test,
/// rewritten at each test that beats the best before it.
pub const EXPLORE_BEST_POLICY: &str = "explore-best.safetensors";
/// The goal-conditioned policy's networks as they were at its best greedy test.
pub const GOAL_BEST_POLICY: &str = "goal-best.safetensors";
/// The goal buffer at the end of the run.
pub const GOALS: &str = "goals.json";
/// The run's summary, written at its end.
pub const SUMMARY: &str = "summary.json";
/// The goal buffer as it was at the goal-conditioned policy's best greedy test (the goals
/// `--policy goal-best` draws from).
pub const GOALS_BEST: &str = "goals-best.json";
/// The run's resolved configuration, written at its start.
pub const CONFIG: &str = "config.toml";
/// The influence-scope report, written at the start.
pub const SCOPE: &str = "scope.json";
/// The metrics, one CSV row per greedy test.
pub const METRICS_CSV: &str = "metrics.csv";
/// The same rows as JSON lines.
pub const METRICS_JSONL: &str = "metrics.jsonl";

/// The files a run writes after it starts: a fresh run in the directory of an earlier one
/// removes them first, lest they be taken for its own.
const RUN_OUTPUTS: [&str; 7] = [
    EXPLORE_POLICY,
    GOAL_POLICY,
    EXPLORE_BEST_POLICY,
    GOAL_BEST_POLICY,
    GOALS,
    GOALS_BEST,
    SUMMARY,
];

/// The default run directory, `runs/{task}__{method}__{seed}__{unix_time}` (CleanRL's
/// naming; `method` as [`TrainConfig::method`], `seed` a seed or a list's name).
pub fn default_run_dir(task: TaskId, method: &str, seed: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
        .as_secs();
    PathBuf::from("runs").join(format!("{}__{method}__{seed}__{secs}", task.name()))
}

/// One row of `metrics.csv` / `metrics.jsonl`.
#[derive(Debug, Clone, Serialize)]
pub struct MetricsRow {
    /// Env steps so far (every phase).
    pub env_step: usize,
    /// Phase when the test ran.
    pub phase: Phase,
    /// Greedy test success rate (`charts/test_success_rate`).
    pub test_success_rate: f32,
    /// Mean greedy test team return.
    pub test_return: f32,
    /// Mean greedy test episode length.
    pub test_length: f32,
    /// Success rate of the last 32 training episodes.
    pub train_success_rate: f32,
    /// Last update's policy loss.
    pub policy_loss: f32,
    /// Last update's value loss.
    pub value_loss: f32,
    /// Last update's entropy.
    pub entropy: f32,
    /// Env steps per second of wall time so far (`charts/SPS`).
    pub sps: f32,
    /// Goals in the buffer.
    pub goals: usize,
}

/// Everything a run writes, in its directory.
pub(super) struct RunFiles {
    csv: fs::File,
    jsonl: fs::File,
    /// Rows written (the CSV's header not counted).
    pub(super) rows: usize,
}

impl RunFiles {
    fn create(dir: &Path) -> Result<Self> {
        let open = |name: &str| {
            let path = dir.join(name);
            fs::File::create(&path).with_context(|| format!("creating {}", path.display()))
        };
        let mut csv = open(METRICS_CSV)?;
        writeln!(
            csv,
            "env_step,phase,test_success_rate,test_return,test_length,train_success_rate,\
             policy_loss,value_loss,entropy,sps,goals"
        )?;
        Ok(RunFiles {
            csv,
            jsonl: open(METRICS_JSONL)?,
            rows: 0,
        })
    }

    pub(super) fn write(&mut self, m: &MetricsRow) -> Result<()> {
        writeln!(
            self.csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            m.env_step,
            m.phase.name(),
            m.test_success_rate,
            m.test_return,
            m.test_length,
            m.train_success_rate,
            m.policy_loss,
            m.value_loss,
            m.entropy,
            m.sps,
            m.goals
        )?;
        serde_json::to_writer(&mut self.jsonl, m)?;
        writeln!(self.jsonl)?;
        self.csv.flush()?;
        self.jsonl.flush()?;
        self.rows += 1;
        Ok(())
    }

    /// Opens `dir`'s metrics files for appending, cut back to their first `rows` rows (the
    /// CSV keeps its header). An error if either holds fewer.
    fn reopen(dir: &Path, rows: usize) -> Result<Self> {
        let cut = |name: &str, keep_lines: usize| -> Result<fs::File> {
            let path = dir.join(name);
            let text = fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            let ends: Vec<usize> = text
                .iter()
                .enumerate()
                .filter(|(_, &b)| b == b'\n')
                .map(|(i, _)| i + 1)
                .take(keep_lines)
                .collect();
            if ends.len() < keep_lines {
                bail!(
                    "{} holds {} complete lines, the checkpoint counts {keep_lines}",
                    path.display(),
                    ends.len()
                );
            }
            let len = ends.last().copied().unwrap_or(0);
            let f = fs::OpenOptions::new()
                .append(true)
                .open(&path)
                .with_context(|| format!("opening {}", path.display()))?;
            f.set_len(len as u64)
                .with_context(|| format!("truncating {}", path.display()))?;
            Ok(f)
        };
        Ok(RunFiles {
            csv: cut(METRICS_CSV, rows + 1)?,
            jsonl: cut(METRICS_JSONL, rows)?,
            rows,
        })
    }

    /// Both files on disk.
    pub(super) fn sync(&self) -> Result<()> {
        self.csv.sync_data().context("syncing metrics.csv")?;
        self.jsonl.sync_data().context("syncing metrics.jsonl")?;
        Ok(())
    }

    /// The run directory `dir` made ready for a run of `cfg` with scopes `report`: created,
    /// its `config.toml` and `scope.json` written, and its metrics files created (a fresh
    /// run, which first removes an earlier run's outputs) or, resuming a checkpoint that
    /// counts `resumed_rows` rows, cut back to them.
    pub(super) fn prepare(
        dir: &Path,
        cfg: &TrainConfig,
        report: &ScopeReport,
        resumed_rows: Option<usize>,
    ) -> Result<Self> {
        fs::create_dir_all(dir)
            .with_context(|| format!("creating the run directory {}", dir.display()))?;
        let resolved = toml::to_string_pretty(cfg)?;
        crate::atomic::write(&dir.join(CONFIG), resolved.as_bytes())?;
        let files = match resumed_rows {
            Some(rows) => RunFiles::reopen(dir, rows)?,
            None => {
                for f in RUN_OUTPUTS {
                    match fs::remove_file(dir.join(f)) {
                        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                            return Err(e).with_context(|| {
                                format!("removing the earlier run's {}", dir.join(f).display())
                            })
                        }
                        _ => {}
                    }
                }
                RunFiles::create(dir)?
            }
        };
        crate::atomic::write_json(&dir.join(SCOPE), report)?;
        Ok(files)
    }
}
