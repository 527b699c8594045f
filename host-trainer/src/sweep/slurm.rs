//! `isa sweep --slurm`: the sweep as one Slurm job array.
//!
//! The batch script asks for one array element per run still to train (`--array=` their
//! indices in the sweep), `--requeue` and `--open-mode=append`, and each element runs
//! `isa sweep element DIR --index $SLURM_ARRAY_TASK_ID`: the run of that index, resumed
//! from its checkpoint when it has one. A preempted or requeued element gets SIGTERM, writes
//! its checkpoint at the next loop boundary and stops; when Slurm starts it again it
//! continues from there, and ends with the metrics of an uninterrupted run. The scripts go
//! to `DIR/slurm/job-{k}.sh`, the elements' output to `DIR/slurm/{job}_{index}.out`, and
//! every submitted job's id and indices to `DIR/slurm/jobs.json`, which `isa sweep status`
//! and a later `isa sweep --slurm` ask `squeue` about (a run whose element is pending or
//! running is not submitted again).

use std::fs;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::{pending, Plan};
use crate::error::{bail, Context, Result};

/// The folder of a sweep's Slurm files.
pub const SLURM_DIR: &str = "slurm";
/// The record of the submitted jobs.
pub const JOBS: &str = "jobs.json";

/// What the batch script asks of Slurm, beyond the array.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// CPUs per element (`--cpus-per-task`).
    pub cpus_per_task: usize,
    /// Threads of each element's PPO update (`isa sweep element --threads`).
    pub threads: usize,
    /// More `#SBATCH` options, each as given (`--partition=debug`, `--time=2:00:00`).
    pub sbatch_args: Vec<String>,
    /// Env steps between checkpoints, passed to each element.
    pub checkpoint_every: usize,
    /// The `isa` binary the elements run (an absolute path the nodes can reach).
    pub isa: PathBuf,
}

/// One submitted job array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submitted {
    /// Slurm's job id.
    pub job: String,
    /// The sweep's run indices it holds (its array indices).
    pub indices: Vec<usize>,
    /// The script submitted.
    pub script: PathBuf,
}

/// `text` quoted for bash (single quotes).
fn quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// `--array=` of `indices` (runs of consecutive indices as ranges: `0-3,5,7-8`).
pub fn array_spec(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        let mut end = start;
        while k + 1 < indices.len() && indices[k + 1] == end + 1 {
            k += 1;
            end += 1;
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        k += 1;
    }
    parts.join(",")
}

/// Refuses what the batch script cannot hold as written: an `--sbatch-arg` with a line
/// break (it would start a line of its own in the script) and a sweep folder whose path holds
/// whitespace (an `#SBATCH --output=` line ends at the first blank).
fn check_script_inputs(dir: &Path, o: &SlurmOptions) -> Result<()> {
    if let Some(a) = o.sbatch_args.iter().find(|a| a.contains(['\n', '\r'])) {
        let start: String = a.chars().take(60).collect();
        bail!(
            "--sbatch-arg {start:?} ({} characters) holds a line break: an #SBATCH option is \
             one line; give each option as its own --sbatch-arg",
            a.chars().count()
        );
    }
    let shown = dir.display().to_string();
    if shown.chars().any(char::is_whitespace) {
        bail!(
            "the sweep folder {shown:?} holds whitespace, which an #SBATCH --output line cannot \
             hold: give an --out without blanks"
        );
    }
    Ok(())
}

/// The batch script of the runs `indices` of the sweep folder `dir` (absolute); an error for
/// what it cannot hold (an option with a line break, a folder path with whitespace).
pub fn script(dir: &Path, indices: &[usize], o: &SlurmOptions) -> Result<String> {
    check_script_inputs(dir, o)?;
    let name = dir
        .file_name()
        .map_or("sweep".into(), |n| n.to_string_lossy().into_owned());
    let log = dir.join(SLURM_DIR).join("%A_%a.out");
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name=isa-{name}\n");
    s += &format!("#SBATCH --array={}\n", array_spec(indices));
    s += &format!("#SBATCH --cpus-per-task={}\n", o.cpus_per_task);
    s += &format!("#SBATCH --output={}\n", log.display());
    s += "#SBATCH --open-mode=append\n#SBATCH --requeue\n";
    for a in &o.sbatch_args {
        s += &format!("#SBATCH {a}\n");
    }
    s += &format!(
        "# Written by `isa sweep --slurm`: array element K trains run K of {} (resuming from\n\
         # its checkpoint when it has one). `isa sweep status {}` tells what is done.\n",
        dir.join(super::SWEEP_FILE).display(),
        dir.display()
    );
    s += "export RAYON_NUM_THREADS=1\n";
    s += &format!(
        "exec {} sweep element {} --index \"$SLURM_ARRAY_TASK_ID\" --checkpoint-every {} \
         --threads {}\n",
        quote(&o.isa.display().to_string()),
        quote(&dir.display().to_string()),
        o.checkpoint_every,
        o.threads.max(1)
    );
    Ok(s)
}

/// The jobs submitted for the sweep folder `dir`.
pub fn submitted(dir: &Path) -> Result<Vec<Submitted>> {
    let path = dir.join(SLURM_DIR).join(JOBS);
    match fs::read_to_string(&path) {
        Ok(t) => serde_json::from_str(&t).with_context(|| format!("reading {}", path.display())),
        Err(e) if e.kind() == ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// States of a job that is over (`squeue` may list it for a while after).
const OVER: [&str; 10] = [
    "COMPLETED",
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "OUT_OF_MEMORY",
    "NODE_FAIL",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
    "SPECIAL_EXIT",
];

/// The array elements (`{job}_{index}`) of the sweep's jobs that `squeue` lists as not
/// over (pending, running, requeued, ...); `None` when the sweep submitted no job. An error
/// when `squeue` cannot be run or fails.
pub fn active_elements(dir: &Path) -> Result<Option<Vec<String>>> {
    let jobs = submitted(dir)?;
    if jobs.is_empty() {
        return Ok(None);
    }
    let ids: Vec<&str> = jobs.iter().map(|j| j.job.as_str()).collect();
    let out = Command::new("squeue")
        .args(["-h", "-r", "-o", "%i %T", "-j", &ids.join(",")])
        .output();
    let out = match out {
        Ok(o) => o,
        Err(e) if e.kind() == ErrorKind::NotFound => {
            bail!(
                "`squeue` is not on PATH: cannot ask Slurm about jobs {}",
                ids.join(", ")
            )
        }
        Err(e) => return Err(e).context("running squeue"),
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        // Jobs Slurm has forgotten are over.
        if stderr.contains("Invalid job id") {
            return Ok(Some(Vec::new()));
        }
        bail!("squeue failed ({}): {}", out.status, stderr.trim());
    }
    Ok(Some(
        stdout
            .lines()
            .filter_map(|l| l.split_once(' '))
            .filter(|(_, state)| !OVER.contains(&state.trim()))
            .map(|(id, _)| id.trim().to_string())
            .collect(),
    ))
}

/// The sweep's runs that `active` (from [`active_elements`]) says Slurm holds.
pub fn queued_indices(dir: &Path, active: &[String]) -> Result<Vec<usize>> {
    let mut v = Vec::new();
    for j in submitted(dir)? {
        for &k in &j.indices {
            if active.iter().any(|a| *a == format!("{}_{k}", j.job)) {
                v.push(k);
            }
        }
    }
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// The runs of `plan` in `dir` still to train: not done, not running, and not pending or
/// running in the sweep's Slurm jobs (asked of `squeue`); with notes on those left out. With
/// `strict`, a sweep that has submitted jobs and cannot ask `squeue` is an error (a run could
/// be trained twice); otherwise `squeue`'s absence is ignored.
pub fn to_train(plan: &Plan, dir: &Path, strict: bool) -> Result<(Vec<usize>, Vec<String>)> {
    let active = if strict {
        active_elements(dir).context(
            "the sweep has submitted Slurm jobs, and without squeue a run could be trained twice",
        )?
    } else {
        active_elements(dir).ok().flatten()
    };
    let (mut todo, mut notes) = pending(plan, dir, active.as_deref());
    if let Some(active) = &active {
        let queued = queued_indices(dir, active)?;
        for k in &queued {
            if todo.contains(k) {
                notes.push(format!(
                    "{} is queued in Slurm: left to it",
                    plan.runs[*k].name()
                ));
            }
        }
        todo.retain(|k| !queued.contains(k));
    }
    Ok((todo, notes))
}

/// What [`submit`] did.
#[derive(Debug, Clone)]
pub enum Submission {
    /// Every run is done or in Slurm's hands: nothing was submitted.
    Nothing,
    /// The script that would be submitted (`--dry-run`).
    DryRun(String),
    /// The job submitted.
    Job(Submitted),
}

/// Submits the runs of `plan` in `dir` that are not done, not running and not queued, as
/// one job array (or, with `dry_run`, returns its script). Also returns notes on the runs
/// left out. A missing or failing `sbatch` is an error with its message.
pub fn submit(
    plan: &Plan,
    dir: &Path,
    o: &SlurmOptions,
    dry_run: bool,
) -> Result<(Submission, Vec<String>)> {
    let (todo, notes) = to_train(plan, dir, !dry_run)?;
    if todo.is_empty() {
        return Ok((Submission::Nothing, notes));
    }
    let text = script(dir, &todo, o)?;
    if dry_run {
        return Ok((Submission::DryRun(text), notes));
    }
    let slurm_dir = dir.join(SLURM_DIR);
    fs::create_dir_all(&slurm_dir).with_context(|| format!("creating {}", slurm_dir.display()))?;
    let mut jobs = submitted(dir)?;
    let path = slurm_dir.join(format!("job-{}.sh", jobs.len()));
    crate::atomic::write(&path, text.as_bytes())?;
    let out = match Command::new("sbatch").arg("--parsable").arg(&path).output() {
        Ok(o) => o,
        Err(e) if e.kind() == ErrorKind::NotFound => bail!(
            "`sbatch` is not on PATH: this is not a Slurm machine (the script is in {}; \
             `isa sweep FILE --local` runs the sweep here)",
            path.display()
        ),
        Err(e) => return Err(e).context("running sbatch"),
    };
    if !out.status.success() {
        bail!(
            "sbatch failed ({}) on {}: {}",
            out.status,
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    // `--parsable` prints `id` or `id;cluster`.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let job = stdout
        .trim()
        .split(';')
        .next()
        .filter(|j| !j.is_empty() && j.chars().all(|c| c.is_ascii_digit()))
        .with_context(|| format!("sbatch printed no job id: `{}`", stdout.trim()))?
        .to_string();
    let s = Submitted {
        job,
        indices: todo,
        script: path,
    };
    jobs.push(s.clone());
    let record = slurm_dir.join(JOBS);
    crate::atomic::write_json(&record, &jobs)?;
    Ok((Submission::Job(s), notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_indices_make_ranges() {
        assert_eq!(array_spec(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_spec(&[0, 2, 3, 5, 7, 8]), "0,2-3,5,7-8");
        assert_eq!(array_spec(&[4]), "4");
    }

    #[test]
    fn paths_are_quoted_for_bash() {
        assert_eq!(quote("/a b/it's"), r"'/a b/it'\''s'");
    }
}
