//! A run folder is owned by one process: [`RunLock::take`] holds `RUN/running.json` (who
//! trains it: host, process id, Slurm job) under an exclusive lock of the operating system
//! (`flock`) for as long as the run trains, so that a second writer fails at once with a
//! message naming the owner.
//!
//! The lock dies with its process: a file left by a killed run is stale, and the next run
//! takes it over. `isa sweep status` reads the same file ([`crate::sweep::run_state`]) to
//! tell a running run from one that died (a file whose process is gone).

use std::fs::{self, File, OpenOptions, TryLockError};
use std::io::Write;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{bail, Context, Result};

/// The owner's file in a run folder.
pub const RUNNING: &str = "running.json";

/// Who trains a run: written to `RUN/running.json` while it trains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Runner {
    /// The host name.
    pub host: String,
    /// The process id.
    pub pid: u32,
    /// `SLURM_ARRAY_JOB_ID_SLURM_ARRAY_TASK_ID` of a Slurm element.
    pub slurm_job: Option<String>,
}

impl Runner {
    /// This process.
    pub fn this() -> Self {
        let job = match (
            std::env::var("SLURM_ARRAY_JOB_ID"),
            std::env::var("SLURM_ARRAY_TASK_ID"),
        ) {
            (Ok(j), Ok(t)) => Some(format!("{j}_{t}")),
            _ => std::env::var("SLURM_JOB_ID").ok(),
        };
        Runner {
            host: hostname(),
            pid: std::process::id(),
            slurm_job: job,
        }
    }

    /// Whether it is alive: on this host, its process exists; elsewhere, `squeue` (when
    /// `active` is given, the Slurm jobs it lists as pending or running) decides, and
    /// without it the marker is believed.
    pub(crate) fn alive(&self, active: Option<&[String]>) -> bool {
        match (&self.slurm_job, active) {
            (Some(job), Some(active)) => active.iter().any(|a| a == job),
            _ if self.host == hostname() => Path::new(&format!("/proc/{}", self.pid)).exists(),
            _ => true,
        }
    }

    /// `host pid N`, or `Slurm job J on host`.
    pub fn describe(&self) -> String {
        match &self.slurm_job {
            Some(j) => format!("Slurm job {j} on {}", self.host),
            None => format!("{} pid {}", self.host, self.pid),
        }
    }
}

/// This machine's host name (Linux's `/proc/sys/kernel/hostname`).
pub fn hostname() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "localhost".into())
}

/// The ownership of a run folder, released (the file removed) when dropped.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    /// The folder, when this lock created it (removed again if still empty).
    created: Option<PathBuf>,
    /// Holds the lock.
    _file: File,
}

impl RunLock {
    /// Takes `dir` (created if missing) for this process, or fails at once naming the
    /// process that holds it.
    pub fn take(dir: &Path) -> Result<RunLock> {
        let created = (!dir.exists()).then(|| dir.to_path_buf());
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(RUNNING);
        // An owner that releases between our open and our lock has removed the file we
        // opened: locking it would own nothing, so open again.
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("opening {}", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let owner = fs::read_to_string(&path)
                        .ok()
                        .and_then(|t| serde_json::from_str::<Runner>(&t).ok())
                        .map_or_else(|| "another process".to_string(), |r| r.describe());
                    bail!(
                        "{} is in use: {owner} writes it ({}); wait for it to end or choose \
                         another folder",
                        dir.display(),
                        path.display()
                    );
                }
                Err(TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("locking {}", path.display()));
                }
            }
            let same = fs::metadata(&path).is_ok_and(|m| {
                file.metadata()
                    .is_ok_and(|f| (f.dev(), f.ino()) == (m.dev(), m.ino()))
            });
            if !same {
                continue;
            }
            let owner = serde_json::to_string(&Runner::this())?;
            let written = file
                .set_len(0)
                .and_then(|()| file.write_all(owner.as_bytes()))
                .and_then(|()| file.sync_all())
                .with_context(|| format!("writing {}", path.display()));
            if written.is_err() {
                // A full disk: no empty owner file is left (removed while still locked), and
                // a folder this call made goes too.
                fs::remove_file(&path).ok();
                if let Some(d) = &created {
                    fs::remove_dir(d).ok();
                }
            }
            written?;
            return Ok(RunLock {
                path,
                created,
                _file: file,
            });
        }
        bail!(
            "{}: its owner file keeps changing; is another process taking the folder?",
            path.display()
        )
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Removed while still locked, so that no other process locks the file in between.
        fs::remove_file(&self.path).ok();
        if let Some(dir) = &self.created {
            fs::remove_dir(dir).ok();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("isa-lock-{tag}-{}", std::process::id()))
    }

    #[test]
    fn a_folder_is_taken_once_and_released_on_drop() {
        let dir = scratch("once");
        let lock = RunLock::take(&dir).unwrap();
        let owner: Runner =
            serde_json::from_str(&fs::read_to_string(dir.join(RUNNING)).unwrap()).unwrap();
        assert_eq!(owner, Runner::this());
        // A second taker (another open file, as another process's) fails naming the owner.
        let msg = format!("{:#}", RunLock::take(&dir).unwrap_err());
        assert!(
            msg.contains("is in use") && msg.contains(&Runner::this().describe()),
            "{msg}"
        );
        drop(lock);
        // Released: the file is gone, and so is the folder the lock created.
        assert!(!dir.exists());
    }

    #[test]
    fn a_stale_owner_file_is_taken_over() {
        let dir = scratch("stale");
        fs::create_dir_all(&dir).unwrap();
        let stale = Runner {
            host: hostname(),
            pid: u32::MAX,
            slurm_job: None,
        };
        assert!(!stale.alive(None));
        fs::write(
            dir.join(RUNNING),
            serde_json::to_string(&stale).unwrap() + "garbage",
        )
        .unwrap();
        fs::write(dir.join("metrics.csv"), "kept\n").unwrap();
        let lock = RunLock::take(&dir).unwrap();
        let owner: Runner =
            serde_json::from_str(&fs::read_to_string(dir.join(RUNNING)).unwrap()).unwrap();
        assert_eq!(owner.pid, std::process::id());
        drop(lock);
        // The folder existed before: it stays, with its files.
        assert_eq!(
            fs::read_to_string(dir.join("metrics.csv")).unwrap(),
            "kept\n"
        );
        assert!(!dir.join(RUNNING).exists());
        fs::remove_dir_all(&dir).ok();
    }
}
