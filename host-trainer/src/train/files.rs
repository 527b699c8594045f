//! The run directory: the names of its files, the metrics files (`metrics.csv` and
//! `metrics.jsonl`, one row per greedy test), and what a fresh or a resumed run finds there.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;

use super::phase::Phase;
use crate::config::TrainConfig;
use crate::error::{bail, err, excerpt, Context, Result};
use crate::scope::ScopeReport;
use crate::task::TaskSpec;

/// The exploration policy's networks (actor and critic), written when phase C starts.
pub const EXPLORE_POLICY: &str = "explore.safetensors";
/// The goal-conditioned policy's networks, written at the end of the run.
pub const GOAL_POLICY: &str = "goal.safetensors";
/// The exploration (or IPPO or MAPPO) policy's networks as they were at its best greedy test,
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
pub fn default_run_dir(task: &TaskSpec, method: &str, seed: &str) -> PathBuf {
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

/// The first line of `metrics.csv`: the names of [`MetricsRow`]'s fields, in order (also the
/// keys of each `metrics.jsonl` line).
pub const CSV_HEADER: &str = "env_step,phase,test_success_rate,test_return,test_length,\
                              train_success_rate,policy_loss,value_loss,entropy,sps,goals";

/// Checks the lines of a metrics file a resumed run keeps (`csv`: `metrics.csv`, header
/// first; else `metrics.jsonl`): each row has every column of [`CSV_HEADER`], `env_step` and
/// `goals` whole numbers, `phase` a phase's name and the rest numbers (JSON `null` for a NaN).
/// Returns each row's `env_step`; the error names the file and the line.
fn check_kept(path: &Path, kept: &[u8], csv: bool) -> Result<Vec<u64>> {
    let line_of = |at: usize| kept[..at].iter().filter(|&&b| b == b'\n').count() + 1;
    let text = std::str::from_utf8(kept).map_err(|e| {
        err!(
            "refusing to resume: {} line {} is not UTF-8 text",
            path.display(),
            line_of(e.valid_up_to())
        )
    })?;
    let columns: Vec<&str> = CSV_HEADER.split(',').collect();
    let phases = [Phase::Scope, Phase::Explore, Phase::Goal, Phase::Team];
    let mut steps = Vec::new();
    let mut lines = text.lines().enumerate().map(|(k, l)| (k + 1, l));
    if csv {
        if let Some((_, first)) = lines.next() {
            if first != CSV_HEADER {
                bail!(
                    "refusing to resume: {} line 1 is not the metrics header `{CSV_HEADER}`: \
                     it is `{}`",
                    path.display(),
                    excerpt(first)
                );
            }
        }
    }
    for (n, line) in lines {
        let bad = |what: String| {
            err!(
                "refusing to resume: {} line {n}: {what} (the line: `{}`)",
                path.display(),
                excerpt(line)
            )
        };
        let cells: Vec<serde_json::Value> = if csv {
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != columns.len() {
                return Err(bad(format!(
                    "{} fields, a row has {}",
                    cells.len(),
                    columns.len()
                )));
            }
            cells
                .iter()
                .map(|c| serde_json::Value::String(c.to_string()))
                .collect()
        } else {
            let row: serde_json::Map<String, serde_json::Value> = serde_json::from_str(line)
                .map_err(|e| bad(format!("not a JSON object of a row ({e})")))?;
            if row.len() != columns.len() || columns.iter().any(|c| !row.contains_key(*c)) {
                return Err(bad(format!("its keys are not {CSV_HEADER}")));
            }
            columns.iter().map(|c| row[*c].clone()).collect()
        };
        for (col, cell) in columns.iter().zip(&cells) {
            let text = cell.as_str();
            let ok = match *col {
                "env_step" | "goals" => match text {
                    Some(t) => t.parse::<u64>().ok(),
                    None => cell.as_u64(),
                }
                .inspect(|&v| {
                    if *col == "env_step" {
                        steps.push(v);
                    }
                })
                .is_some(),
                "phase" => text.is_some_and(|t| phases.iter().any(|p| p.name() == t)),
                _ => match text {
                    Some(t) => t.parse::<f32>().is_ok(),
                    None => cell.is_number() || cell.is_null(),
                },
            };
            if !ok {
                return Err(bad(format!("`{col}` is {}", excerpt(&cell.to_string()))));
            }
        }
    }
    Ok(steps)
}

/// Everything a run writes, in its directory.
pub(super) struct RunFiles {
    /// The run directory (errors name its files).
    dir: PathBuf,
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
        writeln!(csv, "{CSV_HEADER}")
            .with_context(|| format!("writing {}", dir.join(METRICS_CSV).display()))?;
        Ok(RunFiles {
            dir: dir.to_path_buf(),
            csv,
            jsonl: open(METRICS_JSONL)?,
            rows: 0,
        })
    }

    pub(super) fn write(&mut self, m: &MetricsRow) -> Result<()> {
        let dir = &self.dir;
        let appending = |name: &str, done: std::io::Result<()>| {
            done.with_context(|| format!("appending a row to {}", dir.join(name).display()))
        };
        let csv = writeln!(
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
        )
        .and_then(|()| self.csv.flush());
        appending(METRICS_CSV, csv)?;
        let jsonl = serde_json::to_writer(&mut self.jsonl, m)
            .map_err(std::io::Error::from)
            .and_then(|()| writeln!(self.jsonl))
            .and_then(|()| self.jsonl.flush());
        appending(METRICS_JSONL, jsonl)?;
        self.rows += 1;
        Ok(())
    }

    /// Opens `dir`'s metrics files for appending, cut back to their first `rows` rows (the
    /// CSV keeps its header), after checking the rows kept ([`check_kept`]; both files'
    /// `env_step`s must agree). An error if either holds fewer.
    fn reopen(dir: &Path, rows: usize) -> Result<Self> {
        // Both files checked before either is cut: a refusal changes nothing.
        let kept = |name: &str, keep_lines: usize| -> Result<(PathBuf, u64, Vec<u64>)> {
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
            let steps = check_kept(&path, &text[..len], name == METRICS_CSV)?;
            Ok((path, len as u64, steps))
        };
        let cut = |(path, len, _): &(PathBuf, u64, Vec<u64>)| -> Result<fs::File> {
            let f = fs::OpenOptions::new()
                .append(true)
                .open(path)
                .with_context(|| format!("opening {}", path.display()))?;
            f.set_len(*len)
                .with_context(|| format!("truncating {}", path.display()))?;
            Ok(f)
        };
        let csv = kept(METRICS_CSV, rows + 1)?;
        let jsonl = kept(METRICS_JSONL, rows)?;
        let (csv_steps, jsonl_steps) = (&csv.2, &jsonl.2);
        if let Some(k) = (0..rows).find(|&k| csv_steps[k] != jsonl_steps[k]) {
            bail!(
                "refusing to resume: {} line {} is of env_step {}, {} line {} of {}",
                dir.join(METRICS_CSV).display(),
                k + 2,
                csv_steps[k],
                dir.join(METRICS_JSONL).display(),
                k + 1,
                jsonl_steps[k]
            );
        }
        Ok(RunFiles {
            dir: dir.to_path_buf(),
            csv: cut(&csv)?,
            jsonl: cut(&jsonl)?,
            rows,
        })
    }

    /// Both files on disk.
    pub(super) fn sync(&self) -> Result<()> {
        for (f, name) in [(&self.csv, METRICS_CSV), (&self.jsonl, METRICS_JSONL)] {
            f.sync_data()
                .with_context(|| format!("syncing {}", self.dir.join(name).display()))?;
        }
        Ok(())
    }

    /// The run directory `dir` made ready for a run of `cfg` with scopes `report`: created,
    /// its `config.toml` and `scope.json` written, then its metrics files created (a fresh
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
        // Before the metrics files: a run that cannot write its report leaves no empty ones.
        crate::atomic::write_json(&dir.join(SCOPE), report)?;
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
        Ok(files)
    }
}
