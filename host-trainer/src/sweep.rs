//! `isa sweep`: a grid of tasks x methods x seeds, one run directory each, run on this
//! machine (`--local --jobs J`) or as one Slurm job array (`--slurm`, [`slurm`]).
//!
//! The sweep file is TOML with the keys (each optional; an unknown key or value is an error
//! naming it):
//! - `tasks`: task names (default `["navigation"]`);
//! - `algos`: any of `"isa"`, `"ippo"`, `"mappo"` and `"qmix"` (default `["isa"]`), each a
//!   method of its own;
//! - `ablations`: ISA's ablations (`"no-scope"`, `"individual-goal"`, `"no-eq4"`, `"no-eq5"`;
//!   `"none"` is the full method), each adding the method `isa-{ablation}` (default: none);
//! - `seeds`: a list of seeds, or a seed list as `isa train --seeds` reads it (`"0..5"`)
//!   (default `[0]`);
//! - `steps`: the env-step budget of every run (default: each task's preset, 2,100,000);
//! - `[config]`: keys of `TrainConfig` laid over every task's preset (as `isa train
//!   --config`; `algo`, `ablation` and `total_steps` are the sweep's own keys and refused
//!   here).
//!
//! Every combination is one run in `DIR/{task}/{method}/seed-{s}`, a complete run directory
//! (`isa eval --run`, `isa plot DIR/{task}/{method}`); the runs are numbered in the order
//! task, method, seed (the Slurm array's indices). `DIR/sweep.toml` keeps the sweep file:
//! running the sweep again on DIR continues it (finished runs are kept, runs with a
//! checkpoint resume from it, the others start), and a DIR that holds another sweep, or
//! anything but a sweep, is refused rather than overwritten.
//!
//! While a run trains, its directory holds `running.json` (host, process id, Slurm job), the
//! lock file by which `isa train` owns a run folder ([`crate::lock`]), which `isa sweep
//! status` reads to tell a running run from one that died.

pub mod slurm;

use std::fs;
use std::path::{Path, PathBuf};

use crate::config::{Ablation, Algo, TrainConfig, ValidConfig};
use crate::error::{bail, cut_echoes, err, excerpt, Context, Result};
use crate::seeds::{self, Job};
use crate::train::{self, Checkpoints, TrainOptions, CHECKPOINT, SUMMARY};
use isa_core::task::TaskId;

/// The copy of the sweep file in the sweep folder.
pub const SWEEP_FILE: &str = "sweep.toml";
/// The marker of a run being trained (its owner's lock file, [`crate::lock`]).
pub use crate::lock::RUNNING;
/// The keys a sweep file may hold.
pub const KEYS: [&str; 6] = ["tasks", "algos", "ablations", "seeds", "steps", "config"];

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRun {
    /// Its task.
    pub task: TaskId,
    /// Its seed.
    pub seed: u64,
    /// Its resolved configuration (algorithm, ablation and budget included), checked.
    pub config: ValidConfig,
}

impl SweepRun {
    /// Its method's name (`isa`, `ippo`, `isa-no-eq4`).
    pub fn method(&self) -> String {
        self.config.method()
    }

    /// Its name in the sweep: `{task}/{method}/seed-{s}`.
    pub fn name(&self) -> String {
        format!("{}/{}/seed-{}", self.task.name(), self.method(), self.seed)
    }

    /// Its run directory in the sweep folder `dir`.
    pub fn dir(&self, dir: &Path) -> PathBuf {
        seeds::seed_dir(&dir.join(self.task.name()).join(self.method()), self.seed)
    }
}

/// A parsed sweep: every run, in index order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The runs, numbered by their position.
    pub runs: Vec<SweepRun>,
}

impl Plan {
    /// Parses the sweep file's text `text` (see the module's docs) and resolves every run's
    /// configuration; any error names the key, the value or the task at fault.
    pub fn parse(text: &str) -> Result<Self> {
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| err!("{}", cut_echoes(e.to_string().trim_end())))
            .context("not a valid TOML document")?;
        if let Some(k) = table.keys().find(|k| !KEYS.contains(&k.as_str())) {
            bail!(
                "unknown key `{}` (a sweep file's keys: {})",
                excerpt(k),
                KEYS.join(", ")
            );
        }
        let names = |key: &str| -> Result<Option<Vec<String>>> {
            let Some(v) = table.get(key) else {
                return Ok(None);
            };
            let list = v.as_array().with_context(|| {
                format!(
                    "`{key}` must be a list of names, got {}",
                    excerpt(&v.to_string())
                )
            })?;
            let names = list
                .iter()
                .map(|x| {
                    x.as_str()
                        .map(str::to_string)
                        .with_context(|| format!("`{key}`: {x} is not a name (a string)"))
                })
                .collect::<Result<Vec<_>>>()?;
            // `algos = []` beside ablations: a sweep of ISA's ablations alone.
            let ablations_alone = key == "algos"
                && table
                    .get("ablations")
                    .is_some_and(|a| a.as_array().is_some_and(|a| !a.is_empty()));
            if names.is_empty() && !ablations_alone {
                bail!("`{key}` is empty");
            }
            Ok(Some(names))
        };
        let tasks = names("tasks")?
            .unwrap_or_else(|| vec!["navigation".into()])
            .iter()
            .map(|t| {
                TaskId::from_name(t).with_context(|| {
                    format!(
                        "`tasks`: unknown task `{t}` (tasks: {})",
                        TaskId::ALL.map(|t| t.name()).join(", ")
                    )
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let algos = names("algos")?
            .unwrap_or_else(|| vec!["isa".into()])
            .iter()
            .map(|a| value_enum::<Algo>("algos", a))
            .collect::<Result<Vec<_>>>()?;
        let ablations = names("ablations")?
            .unwrap_or_default()
            .iter()
            .map(|a| value_enum::<Ablation>("ablations", a))
            .collect::<Result<Vec<_>>>()?;
        let mut methods: Vec<(Algo, Ablation)> =
            algos.iter().map(|&a| (a, Ablation::None)).collect();
        methods.extend(ablations.iter().map(|&a| (Algo::Isa, a)));
        let mut unique = Vec::new();
        for m in methods {
            if !unique.contains(&m) {
                unique.push(m);
            }
        }
        let seed_list = match table.get("seeds") {
            None => vec![0],
            Some(toml::Value::String(s)) => {
                seeds::parse_seeds(s).with_context(|| "`seeds`".to_string())?
            }
            Some(toml::Value::Array(list)) => {
                let v = list
                    .iter()
                    .map(|x| {
                        x.as_integer()
                            .and_then(|i| u64::try_from(i).ok())
                            .with_context(|| format!("`seeds`: {x} is not a seed"))
                    })
                    .collect::<Result<Vec<u64>>>()?;
                let text = v.iter().map(u64::to_string).collect::<Vec<_>>().join(",");
                seeds::parse_seeds(&text).context("`seeds`")?
            }
            Some(v) => {
                bail!(
                    "`seeds` must be a list of seeds or a range such as \"0..5\", got {}",
                    excerpt(&v.to_string())
                )
            }
        };
        let steps = match table.get("steps") {
            None => None,
            Some(v) => Some(
                v.as_integer()
                    .and_then(|i| usize::try_from(i).ok())
                    .filter(|&i| i > 0)
                    .with_context(|| {
                        format!(
                            "`steps` must be a positive number of env steps, got {}",
                            excerpt(&v.to_string())
                        )
                    })?,
            ),
        };
        let overrides = match table.get("config") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t.clone(),
            Some(v) => bail!(
                "`config` must be a table of TrainConfig keys, got {}",
                excerpt(&v.to_string())
            ),
        };
        for (key, instead) in [
            ("algo", "the sweep's `algos`"),
            ("ablation", "the sweep's `ablations`"),
            ("total_steps", "the sweep's `steps`"),
        ] {
            if overrides.contains_key(key) {
                bail!("`config.{key}`: give it as {instead}");
            }
        }
        let overrides = toml::to_string(&overrides).context("writing the [config] table")?;
        let mut runs = Vec::new();
        for &task in &tasks {
            let mut base = TrainConfig::preset(task)
                .overlay(&overrides)
                .with_context(|| format!("`config` on the task {}", task.name()))?;
            if let Some(s) = steps {
                base.total_steps = s;
            }
            for &(algo, ablation) in &unique {
                let config = TrainConfig {
                    algo,
                    ablation,
                    ..base.clone()
                };
                let method = config.method();
                let what = || format!("{} with {method}", task.name());
                let config = ValidConfig::new(config).with_context(what)?;
                let scope = config.agents * config.scope_transitions;
                if config.measures_scope() && config.total_steps <= scope {
                    bail!(
                        "{}: the budget of {} env steps does not cover the influence-scope \
                         phase ({} agents x {} transitions)",
                        what(),
                        config.total_steps,
                        config.agents,
                        config.scope_transitions
                    );
                }
                for &seed in &seed_list {
                    runs.push(SweepRun {
                        task,
                        seed,
                        config: config.clone(),
                    });
                }
            }
        }
        Ok(Plan { runs })
    }

    /// The plan of the sweep file `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in {}", path.display()))
    }

    /// The plan kept in the sweep folder `dir`.
    pub fn of_folder(dir: &Path) -> Result<Self> {
        let path = dir.join(SWEEP_FILE);
        if !path.exists() {
            bail!(
                "{} is not a sweep folder (it holds no {SWEEP_FILE})",
                dir.display()
            );
        }
        Self::read(&path)
    }
}

/// A `clap::ValueEnum` of the sweep file's key `key`, or an error naming the value and the
/// accepted ones.
fn value_enum<T: clap::ValueEnum>(key: &str, name: &str) -> Result<T> {
    T::from_str(name, false).map_err(|_| {
        let accepted: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string()))
            .collect();
        err!(
            "`{key}`: unknown value `{name}` (accepted: {})",
            accepted.join(", ")
        )
    })
}

/// Makes (or checks) the sweep folder `dir` for the sweep file `file`, returning its plan:
/// a new folder gets a copy of the file; a folder of the same sweep is continued; a folder
/// of another sweep, or one that is not empty and holds no sweep, is refused.
pub fn prepare(file: &Path, dir: &Path) -> Result<Plan> {
    let text = fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let plan = Plan::parse(&text).with_context(|| format!("in {}", file.display()))?;
    let kept = dir.join(SWEEP_FILE);
    if kept.exists() {
        let old = Plan::of_folder(dir)?;
        if old != plan {
            let differs = plan
                .runs
                .iter()
                .zip(&old.runs)
                .enumerate()
                .find(|(_, (a, b))| a != b)
                .map(|(i, (a, b))| {
                    if a.name() == b.name() {
                        format!("{} is configured differently", a.name())
                    } else {
                        format!("run {i} there is {}, here {}", b.name(), a.name())
                    }
                })
                .unwrap_or_else(|| {
                    format!("{} runs there, {} here", old.runs.len(), plan.runs.len())
                });
            bail!(
                "{} holds another sweep ({differs}): it is not overwritten; give another \
                 --out, or its own {SWEEP_FILE} to continue it",
                dir.display()
            );
        }
        return Ok(plan);
    }
    if dir.exists()
        && fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .next()
            .is_some()
    {
        bail!(
            "{} is not empty and holds no {SWEEP_FILE}: it is not a sweep folder, and is not \
             overwritten",
            dir.display()
        );
    }
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::atomic::write(&kept, text.as_bytes())?;
    Ok(plan)
}

/// What a run's directory says of it.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// Not started (no files yet).
    Pending,
    /// Not started, waiting in Slurm's queue as this array element.
    Queued(String),
    /// Being trained: by whom (`host pid N`, or a Slurm job), at which env step.
    Running {
        /// Where it runs.
        by: String,
        /// The env step of its last test.
        at: u64,
    },
    /// Finished: its final greedy test success rate and env steps.
    Done {
        /// The last test's success rate.
        final_rate: f32,
        /// Env steps taken.
        env_steps: usize,
    },
    /// Stopped before its budget (an error, an interruption, or killed).
    Failed {
        /// Why, as far as its files say.
        why: String,
        /// It has a checkpoint to continue from.
        resumable: bool,
    },
}

pub use crate::lock::{hostname, Runner};

/// The state of the run in `dir`; `active` is the Slurm array elements `squeue` lists as
/// pending or running, when it could be asked.
pub fn run_state(dir: &Path, active: Option<&[String]>) -> RunState {
    let last_step = || {
        crate::tensorboard::read_metrics(dir)
            .ok()
            .and_then(|rows| rows.last().map(|r| r.0))
            .unwrap_or(0)
    };
    let runner = fs::read_to_string(dir.join(RUNNING))
        .ok()
        .and_then(|t| serde_json::from_str::<Runner>(&t).ok());
    if let Some(r) = runner.as_ref().filter(|r| r.alive(active)) {
        return RunState::Running {
            by: r.describe(),
            at: last_step(),
        };
    }
    let summary = fs::read_to_string(dir.join(SUMMARY))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let resumable = dir.join(CHECKPOINT).exists();
    match summary {
        Some(s) if s.get("error").is_none_or(|e| e.is_null()) => RunState::Done {
            final_rate: s["final_success_rate"].as_f64().unwrap_or(f64::NAN) as f32,
            env_steps: s["env_steps"].as_u64().unwrap_or(0) as usize,
        },
        Some(s) => RunState::Failed {
            why: s["error"].as_str().unwrap_or("?").to_string(),
            resumable,
        },
        None if runner.is_some() || dir.join("metrics.csv").exists() => RunState::Failed {
            why: format!(
                "stopped at env step {} without a summary (killed{})",
                last_step(),
                runner.map_or(String::new(), |r| format!(", was {}", r.describe()))
            ),
            resumable,
        },
        None => RunState::Pending,
    }
}

/// The training options and checkpoints of `run` in the sweep folder `dir`: it resumes when
/// its directory holds a checkpoint.
fn job(run: &SweepRun, dir: &Path, checkpoint_every: usize, progress: bool, threads: usize) -> Job {
    let out = run.dir(dir);
    let ck = Checkpoints {
        every: checkpoint_every,
        resume: out.join(CHECKPOINT).exists(),
        stop_at: None,
    };
    Job {
        label: run.name(),
        opts: TrainOptions {
            task: run.task.into(),
            seed: run.seed,
            config: run.config.clone(),
            out,
            progress,
            shared_bars: None,
            update_log: false,
            threads,
        },
        ck,
    }
}

/// The runs of `plan` still to train in `dir` (not done, not running), with their indices.
/// A run another process trains is left out and named in the returned notes.
pub fn pending(plan: &Plan, dir: &Path, active: Option<&[String]>) -> (Vec<usize>, Vec<String>) {
    let mut todo = Vec::new();
    let mut notes = Vec::new();
    for (k, run) in plan.runs.iter().enumerate() {
        match run_state(&run.dir(dir), active) {
            RunState::Done { .. } => {}
            RunState::Running { by, .. } => {
                notes.push(format!("{} is running ({by}): left to it", run.name()))
            }
            _ => todo.push(k),
        }
    }
    (todo, notes)
}

/// The outcome of [`run_local`]: each trained run's name and result.
pub type Outcomes = Vec<(String, Result<train::Summary>)>;

/// Trains the runs of `plan` that are not done, `jobs` at a time (each update on `threads`
/// threads; by default the machine's cores shared out among the runs training at once), in
/// the sweep folder `dir`;
/// returns each trained run's name and outcome, and the runs left to other processes (or
/// to the sweep's Slurm jobs: a sweep that has submitted jobs needs `squeue` to run here).
pub fn run_local(
    plan: &Plan,
    dir: &Path,
    jobs: usize,
    threads: Option<usize>,
    checkpoint_every: usize,
    progress: bool,
) -> Result<(Outcomes, Vec<String>)> {
    // Runs queued or running in the sweep's Slurm jobs are left to them.
    let (todo, notes) = slurm::to_train(plan, dir, true)?;
    let threads =
        threads.unwrap_or_else(|| train::default_threads(jobs.clamp(1, todo.len().max(1))));
    let runs: Vec<Job> = todo
        .iter()
        .map(|&k| job(&plan.runs[k], dir, checkpoint_every, progress, threads))
        .collect();
    let hint = format!(
        "`isa sweep {} --local --out {}` continues it",
        dir.join(SWEEP_FILE).display(),
        dir.display()
    );
    let outcomes = seeds::run_jobs(&runs, jobs, &hint, train::train_with);
    Ok((
        runs.iter().map(|j| j.label.clone()).zip(outcomes).collect(),
        notes,
    ))
}

/// One element of a Slurm array (or any single run of the sweep by its index): trains run
/// `index` of the sweep folder `dir`, resuming from its checkpoint if it has one; a
/// finished run is left as it is.
pub fn run_element(
    dir: &Path,
    index: usize,
    checkpoint_every: usize,
    threads: usize,
) -> Result<(String, RunState)> {
    let plan = Plan::of_folder(dir)?;
    let Some(run) = plan.runs.get(index) else {
        bail!(
            "the sweep in {} has {} runs (indices 0 to {}), not an index {index}",
            dir.display(),
            plan.runs.len(),
            plan.runs.len().saturating_sub(1)
        );
    };
    let out = run.dir(dir);
    if let s @ RunState::Done { .. } = run_state(&out, None) {
        return Ok((run.name(), s));
    }
    let j = job(run, dir, checkpoint_every, false, threads);
    if j.ck.resume {
        println!(
            "{}: resuming from {}",
            run.name(),
            out.join(CHECKPOINT).display()
        );
    } else {
        println!("{}: starting in {}", run.name(), out.display());
    }
    train::train_with(&j.opts, &j.ck)
        .with_context(|| format!("{} ({})", run.name(), out.display()))?;
    Ok((run.name(), run_state(&out, None)))
}

/// Every run of the sweep folder `dir` with its state (`squeue` is asked about the sweep's
/// Slurm jobs, if it has any and `squeue` is there).
pub fn status(dir: &Path) -> Result<Vec<(String, RunState)>> {
    let plan = Plan::of_folder(dir)?;
    let active = slurm::active_elements(dir).ok().flatten();
    let queued = match &active {
        Some(a) => slurm::queued_indices(dir, a)?,
        None => Vec::new(),
    };
    Ok(plan
        .runs
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let state = match run_state(&r.dir(dir), active.as_deref()) {
                RunState::Pending if queued.contains(&k) => {
                    RunState::Queued(format!("array element {k}"))
                }
                s => s,
            };
            (r.name(), state)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_key_takes_its_default() {
        let p = Plan::parse("").unwrap();
        assert_eq!(p.runs.len(), 1);
        assert_eq!(p.runs[0].name(), "navigation/isa/seed-0");
        assert_eq!(*p.runs[0].config, TrainConfig::preset(TaskId::Navigation));
    }

    #[test]
    fn every_combination_is_one_run_in_task_method_seed_order() {
        let p = Plan::parse(
            "tasks = [\"navigation\", \"3m\"]\nalgos = [\"isa\", \"ippo\"]\n\
             ablations = [\"no-eq4\"]\nseeds = \"0..2\"\nsteps = 50000\n[config]\nhidden = 8\n",
        )
        .unwrap();
        let names: Vec<String> = p.runs.iter().map(SweepRun::name).collect();
        assert_eq!(names.len(), 2 * 3 * 2);
        assert_eq!(names[0], "navigation/isa/seed-0");
        assert_eq!(names[3], "navigation/ippo/seed-1");
        assert_eq!(names[4], "navigation/isa-no-eq4/seed-0");
        assert_eq!(names[6], "3m/isa/seed-0");
        assert!(p
            .runs
            .iter()
            .all(|r| r.config.total_steps == 50000 && r.config.hidden == 8));
        // Each task keeps its own preset under the overrides.
        assert_eq!(
            p.runs[6].config.gamma,
            TrainConfig::preset(TaskId::M3).gamma
        );
    }

    #[test]
    fn mappo_is_a_method_of_its_own() {
        let p = Plan::parse("tasks = [\"3m\"]\nalgos = [\"ippo\", \"mappo\"]\n").unwrap();
        let names: Vec<String> = p.runs.iter().map(SweepRun::name).collect();
        assert_eq!(names, ["3m/ippo/seed-0", "3m/mappo/seed-0"]);
        assert_eq!(p.runs[1].config.algo, Algo::Mappo);
        // Beside ISA's ablations, which stay ISA's.
        let p = Plan::parse("algos = [\"mappo\"]\nablations = [\"no-eq5\"]\n").unwrap();
        let names: Vec<String> = p.runs.iter().map(SweepRun::name).collect();
        assert_eq!(
            names,
            ["navigation/mappo/seed-0", "navigation/isa-no-eq5/seed-0"]
        );
    }

    #[test]
    fn a_sweep_may_hold_ablations_alone() {
        let p =
            Plan::parse("tasks = [\"shooting\"]\nalgos = []\nablations = [\"no-eq4\"]\n").unwrap();
        let names: Vec<String> = p.runs.iter().map(SweepRun::name).collect();
        assert_eq!(names, ["shooting/isa-no-eq4/seed-0"]);
        let e = |t: &str| format!("{:#}", Plan::parse(t).unwrap_err());
        assert!(e("algos = []").contains("`algos` is empty"));
        assert!(e("algos = []\nablations = []").contains("is empty"));
    }

    #[test]
    fn an_unknown_key_or_value_is_named() {
        let e = |t: &str| format!("{:#}", Plan::parse(t).unwrap_err());
        assert!(e("task = [\"navigation\"]").contains("unknown key `task`"));
        assert!(e("tasks = [\"navigatoin\"]").contains("unknown task `navigatoin`"));
        assert!(e("algos = [\"coma\"]").contains("`algos`: unknown value `coma`"));
        assert!(e("ablations = [\"no-eq6\"]").contains("`ablations`: unknown value `no-eq6`"));
        assert!(e("seeds = [0, -1]").contains("`seeds`: -1 is not a seed"));
        assert!(e("seeds = [1, 1]").contains("seed 1 appears twice"));
        assert!(e("steps = 0").contains("`steps` must be a positive"));
        assert!(e("[config]\nhiden = 3").contains("unknown key `hiden`"));
        assert!(e("[config]\ntotal_steps = 3").contains("`config.total_steps`"));
        assert!(e("[config]\nhidden = 0").contains("`hidden` = 0 is outside its range [1, 1024]"));
        assert!(e("tasks = []").contains("`tasks` is empty"));
        assert!(e("steps = 1000").contains("does not cover the influence-scope phase"));
    }
}
