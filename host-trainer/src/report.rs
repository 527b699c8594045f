//! `isa report`: a sweep's results as the field reports them.
//!
//! A sweep folder (`isa sweep --out DIR`) holds one run per task, method and seed in
//! `DIR/{task}/{method}/seed-{s}`. The report reads every run's `metrics.csv`, `config.toml`
//! and `summary.json` and writes, into its output folder:
//! - `report.md` (also printed): per task, a table of the methods (finished runs, the mean
//!   final greedy test success rate with its 95% stratified-bootstrap interval over seeds,
//!   each seed's final rate), then rliable's aggregate metrics over the tasks (median, IQM,
//!   mean, optimality gap, each with its 95% interval) and the probability of improvement of
//!   every pair of methods;
//! - `{task}.png`: per method the mean success rate over seeds against env steps, with the
//!   95% bootstrap interval of the mean as a band;
//! - `report.json`: the same figures as JSON;
//! - `marl-eval.json`: every finished run in marl-eval's layout (environment -> task ->
//!   algorithm -> run -> `step_k`, with `absolute_metrics`);
//! - `tensorboard/{task}/{method}/seed-{s}/events.out.tfevents.isa`: each run's metrics as
//!   TensorBoard scalars (`tensorboard --logdir OUT/tensorboard`).
//!
//! Only finished runs (a `summary.json` without an error) enter the figures; the others are
//! listed with the step they stand at. Figures are not averaged over runs that are not
//! alike, and the report says so: seeds of one method with different budgets, methods of
//! one task with different budgets, a run whose own records name another task than its
//! folder, and aggregates over methods that do not have the same tasks and the same number
//! of finished runs on each task.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use crate::config::TrainConfig;
use crate::efficiency::{Efficiency, Milestones};
use crate::error::{bail, Context, Result};
use crate::plot::{self, Curve};
use crate::rliable::{self, Estimate, Scores, AGGREGATES};
use crate::tensorboard;
use isa_core::task::TaskId;

/// What `isa report` is asked.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// The sweep folder.
    pub dir: PathBuf,
    /// The output folder (created).
    pub out: PathBuf,
    /// Bootstrap resamples of the aggregate metrics and the table's intervals.
    pub reps: usize,
    /// Bootstrap resamples at each point of a curve.
    pub curve_reps: usize,
    /// Seed of the bootstrap generator (numpy's `np.random.seed`, see [`rliable`]).
    pub seed: u32,
    /// Running mean over this many tests per run, for the curves only.
    pub smooth: usize,
}

/// One run of the sweep, as read.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// Its task (its folder's).
    pub task: TaskId,
    /// Its method (its folder's: `isa`, `ippo`, `mappo`, `isa-no-eq4`, ...).
    pub method: String,
    /// Its seed.
    pub seed: u64,
    /// Its directory.
    pub dir: PathBuf,
    /// Its env-step budget (`total_steps` of its `config.toml`).
    pub budget: Option<usize>,
    /// It wrote a `summary.json` without an error.
    pub finished: bool,
    /// The env step its phase C started (`goal_phase_step` of its `summary.json`).
    pub goal_phase_step: Option<u64>,
    /// Each test row of `metrics.csv`.
    pub rows: Vec<tensorboard::Step>,
}

impl RunRecord {
    /// The value of `column` in each row that has it, as (env step, value).
    pub fn column(&self, column: &str) -> Curve {
        self.rows
            .iter()
            .filter_map(|(step, _, cells)| {
                cells
                    .iter()
                    .find(|(n, _)| n == column)
                    .map(|(_, v)| (*step as f64, f64::from(*v)))
            })
            .collect()
    }

    /// The last test's success rate.
    pub fn final_rate(&self) -> Option<f64> {
        self.column("test_success_rate").last().map(|p| p.1)
    }

    /// The env step of its last test.
    pub fn last_step(&self) -> u64 {
        self.rows.last().map_or(0, |r| r.0)
    }
}

/// The runs of the sweep folder `dir` (`{task}/{method}/seed-{s}`), in task, method and
/// seed order. A folder that holds no such layout is an error; run folders without a
/// `metrics.csv` yet are left out.
pub fn read_sweep(dir: &Path) -> Result<Vec<RunRecord>> {
    let mut runs = Vec::new();
    let mut tasks_seen = 0;
    for task_dir in sorted_dirs(dir)? {
        let Some(task) = file_name(&task_dir).and_then(|n| TaskId::from_name(&n)) else {
            continue;
        };
        tasks_seen += 1;
        for method_dir in sorted_dirs(&task_dir)? {
            let method = file_name(&method_dir).unwrap_or_default();
            for run_dir in sorted_dirs(&method_dir)? {
                let Some(seed) = file_name(&run_dir)
                    .and_then(|n| n.strip_prefix("seed-").and_then(|s| s.parse().ok()))
                else {
                    continue;
                };
                if !run_dir.join("metrics.csv").exists() {
                    continue;
                }
                runs.push(read_run(task, &method, seed, &run_dir)?);
            }
        }
    }
    if tasks_seen == 0 {
        bail!(
            "{} holds no sweep: no folder named after a task ({}), each of METHOD/seed-S runs",
            dir.display(),
            TaskId::ALL.map(|t| t.name()).join(", ")
        );
    }
    runs.sort_by(|a, b| {
        (a.task.name(), &a.method, a.seed).cmp(&(b.task.name(), &b.method, b.seed))
    });
    Ok(runs)
}

fn read_run(task: TaskId, method: &str, seed: u64, dir: &Path) -> Result<RunRecord> {
    let rows = tensorboard::read_metrics(dir)?;
    let config = dir.join("config.toml");
    let budget = match fs::read_to_string(&config) {
        Ok(text) => Some(
            toml::from_str::<TrainConfig>(&text)
                .with_context(|| format!("reading {}", config.display()))?
                .total_steps,
        ),
        Err(_) => None,
    };
    let summary = fs::read_to_string(dir.join(crate::train::SUMMARY))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok());
    let finished = summary
        .as_ref()
        .is_some_and(|v| v.get("error").is_none_or(Value::is_null));
    let goal_phase_step = summary
        .as_ref()
        .and_then(|v| v.get("goal_phase_step"))
        .and_then(Value::as_u64);
    Ok(RunRecord {
        task,
        method: method.to_string(),
        seed,
        dir: dir.to_path_buf(),
        budget,
        finished,
        goal_phase_step,
        rows,
    })
}

/// The task a run's own `scope.json` names, if it has one.
fn recorded_task(dir: &Path) -> Option<String> {
    let text = fs::read_to_string(dir.join("scope.json")).ok()?;
    let v: Value = serde_json::from_str(&text).ok()?;
    v.pointer("/config/task")?.as_str().map(str::to_string)
}

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

fn file_name(p: &Path) -> Option<String> {
    p.file_name().map(|n| n.to_string_lossy().into_owned())
}

/// A task's finished runs of one method that may be averaged, or why not.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The method.
    pub method: String,
    /// Finished runs: (seed, final success rate).
    pub finals: Vec<(u64, f64)>,
    /// Runs not finished: (seed, env step of the last test).
    pub unfinished: Vec<(u64, u64)>,
    /// The budget every finished run shares, if they share one.
    pub budget: Option<usize>,
    /// The mean final rate over seeds and its interval (none when not averaged).
    pub estimate: Option<Estimate>,
    /// Why the runs are not averaged.
    pub not_averaged: Option<String>,
    /// The finished runs' sample efficiency (none when they are not averaged).
    pub efficiency: Option<Efficiency>,
}

/// Everything the report says, before it is written.
#[derive(Debug, Clone)]
pub struct Report {
    /// Per task (in name order), its methods' cells.
    pub tasks: Vec<(TaskId, Vec<Cell>)>,
    /// Per method, the aggregate metrics over the tasks (rliable's order: median, IQM,
    /// mean, optimality gap), if they could be computed.
    pub aggregates: Vec<(String, Vec<Estimate>)>,
    /// Per pair of methods (x, y): P(x > y) with its interval.
    pub improvements: Vec<(String, String, Estimate)>,
    /// What was not averaged, and why.
    pub notes: Vec<String>,
}

/// Computes the report of `runs` (see the module's docs).
pub fn analyse(runs: &[RunRecord], reps: usize, seed: u32) -> Result<Report> {
    let mut notes = Vec::new();
    let mut by_task: BTreeMap<&str, (TaskId, BTreeMap<String, Vec<&RunRecord>>)> = BTreeMap::new();
    for r in runs {
        if let Some(t) = recorded_task(&r.dir).filter(|t| t != r.task.name()) {
            notes.push(format!(
                "{} is a run of {t} (its scope.json) in the folder of {}: left out",
                r.dir.display(),
                r.task.name()
            ));
            continue;
        }
        by_task
            .entry(r.task.name())
            .or_insert_with(|| (r.task, BTreeMap::new()))
            .1
            .entry(r.method.clone())
            .or_default()
            .push(r);
    }
    let mut tasks = Vec::new();
    for (name, (task, methods)) in &by_task {
        let mut cells = Vec::new();
        for (method, rs) in methods {
            let done: Vec<&&RunRecord> = rs.iter().filter(|r| r.finished).collect();
            let finals: Vec<(u64, f64)> = done
                .iter()
                .filter_map(|r| r.final_rate().map(|f| (r.seed, f)))
                .collect();
            let unfinished = rs
                .iter()
                .filter(|r| !r.finished)
                .map(|r| (r.seed, r.last_step()))
                .collect();
            let budgets: Vec<(u64, Option<usize>)> =
                done.iter().map(|r| (r.seed, r.budget)).collect();
            let mut cell = Cell {
                method: method.clone(),
                finals,
                unfinished,
                budget: None,
                estimate: None,
                not_averaged: None,
                efficiency: None,
            };
            let first = budgets.first().map(|b| b.1);
            if budgets.iter().any(|b| Some(b.1) != first) {
                let list: Vec<String> = budgets
                    .iter()
                    .map(|(s, b)| format!("seed {s}: {}", b.map_or("?".into(), |b| b.to_string())))
                    .collect();
                let why = format!("budgets differ ({})", list.join(", "));
                notes.push(format!("{name} / {method}: {why}: not averaged"));
                cell.not_averaged = Some(why);
            } else if cell.finals.is_empty() {
                cell.not_averaged = Some("no finished run".into());
            } else {
                cell.budget = first.flatten();
                let v: Vec<f64> = cell.finals.iter().map(|f| f.1).collect();
                let s = Scores::one_task(&v)?;
                cell.estimate = Some(rliable::bootstrap(&s, &[rliable::mean], reps, seed)?[0]);
                let milestones: Vec<Milestones> = done
                    .iter()
                    .map(|r| Milestones::of(&r.column("test_success_rate"), r.goal_phase_step))
                    .collect();
                cell.efficiency = Some(Efficiency::of(&milestones, &v));
            }
            cells.push(cell);
        }
        // Methods of one task are compared only on one budget.
        let budgets: Vec<(String, usize)> = cells
            .iter()
            .filter(|c| c.estimate.is_some())
            .filter_map(|c| c.budget.map(|b| (c.method.clone(), b)))
            .collect();
        if budgets.windows(2).any(|w| w[0].1 != w[1].1) {
            let list: Vec<String> = budgets.iter().map(|(m, b)| format!("{m}: {b}")).collect();
            notes.push(format!(
                "{name}: the methods ran on different budgets ({}): their figures are not \
                 comparable, and {name} is left out of the aggregates",
                list.join(", ")
            ));
        }
        tasks.push((*task, cells));
    }
    let (aggregates, improvements) = aggregate(&tasks, reps, seed, &mut notes)?;
    Ok(Report {
        tasks,
        aggregates,
        improvements,
        notes,
    })
}

type Aggregates = (
    Vec<(String, Vec<Estimate>)>,
    Vec<(String, String, Estimate)>,
);

/// rliable's aggregates over the tasks whose methods may be compared, when every method has
/// the same tasks, the same number of finished runs on each, and one budget.
fn aggregate(
    tasks: &[(TaskId, Vec<Cell>)],
    reps: usize,
    seed: u32,
    notes: &mut Vec<String>,
) -> Result<Aggregates> {
    // Tasks whose averaged cells share a budget.
    let usable: Vec<&(TaskId, Vec<Cell>)> = tasks
        .iter()
        .filter(|(_, cells)| {
            let b: Vec<Option<usize>> = cells
                .iter()
                .filter(|c| c.estimate.is_some())
                .map(|c| c.budget)
                .collect();
            b.windows(2).all(|w| w[0] == w[1])
        })
        .collect();
    let mut methods: Vec<String> = usable
        .iter()
        .flat_map(|(_, cells)| cells.iter().map(|c| c.method.clone()))
        .collect();
    methods.sort();
    methods.dedup();
    if usable.is_empty() || methods.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let mut matrices = Vec::new();
    let mut budgets = Vec::new();
    for m in &methods {
        let mut columns = Vec::new();
        for (task, cells) in &usable {
            let cell = cells
                .iter()
                .find(|c| &c.method == m && c.estimate.is_some());
            let Some(cell) = cell else {
                notes.push(format!(
                    "no aggregate metrics: {m} has no averaged runs on {} (every method \
                     needs the same tasks)",
                    task.name()
                ));
                return Ok((Vec::new(), Vec::new()));
            };
            budgets.push((m.clone(), task.name(), cell.budget));
            columns.push((
                task.name(),
                cell.finals.iter().map(|f| f.1).collect::<Vec<f64>>(),
            ));
        }
        let n = columns[0].1.len();
        if let Some((t, c)) = columns.iter().find(|c| c.1.len() != n) {
            notes.push(format!(
                "no aggregate metrics for {m}: {n} finished runs on {}, {} on {t} (the \
                 stratified bootstrap needs as many runs on every task)",
                columns[0].0,
                c.len()
            ));
            continue;
        }
        let rows: Vec<Vec<f64>> = (0..n)
            .map(|k| columns.iter().map(|c| c.1[k]).collect())
            .collect();
        matrices.push((m.clone(), Scores::new(&rows)?));
    }
    let first = budgets.first().map(|b| b.2);
    if budgets.iter().any(|b| Some(b.2) != first) {
        let list: Vec<String> = budgets
            .iter()
            .map(|(m, t, b)| format!("{t}/{m}: {}", b.map_or("?".into(), |b| b.to_string())))
            .collect();
        notes.push(format!(
            "no aggregate metrics: the runs have different budgets ({})",
            list.join(", ")
        ));
        return Ok((Vec::new(), Vec::new()));
    }
    let stats: Vec<fn(&Scores) -> f64> = AGGREGATES.iter().map(|a| a.1).collect();
    let mut aggregates = Vec::new();
    for (m, s) in &matrices {
        aggregates.push((m.clone(), rliable::bootstrap(s, &stats, reps, seed)?));
    }
    let mut improvements = Vec::new();
    for (i, (x, sx)) in matrices.iter().enumerate() {
        for (y, sy) in matrices.iter().skip(i + 1) {
            improvements.push((
                x.clone(),
                y.clone(),
                rliable::bootstrap_poi(sx, sy, reps, seed)?,
            ));
        }
    }
    Ok((aggregates, improvements))
}

fn ci(e: &Estimate) -> String {
    format!("{:.3} [{:.3}, {:.3}]", e.point, e.lo, e.hi)
}

impl Report {
    /// The report as Markdown.
    pub fn markdown(&self, reps: usize) -> String {
        let mut out = String::new();
        for (task, cells) in &self.tasks {
            let _ = writeln!(out, "## {}\n", task.name());
            let _ = writeln!(
                out,
                "| method | budget | finished runs | final success rate, mean [95% CI] | per seed |"
            );
            let _ = writeln!(out, "|---|---|---|---|---|");
            for c in cells {
                let per_seed: Vec<String> = c
                    .finals
                    .iter()
                    .map(|(s, f)| format!("{s}: {f:.2}"))
                    .chain(
                        c.unfinished
                            .iter()
                            .map(|(s, at)| format!("{s}: running, at {at}")),
                    )
                    .collect();
                let _ = writeln!(
                    out,
                    "| {} | {} | {} of {} | {} | {} |",
                    c.method,
                    c.budget.map_or("-".into(), |b| b.to_string()),
                    c.finals.len(),
                    c.finals.len() + c.unfinished.len(),
                    c.estimate.as_ref().map_or_else(
                        || format!(
                            "not averaged: {}",
                            c.not_averaged.clone().unwrap_or_default()
                        ),
                        ci
                    ),
                    per_seed.join(", ")
                );
            }
            out.push('\n');
        }
        if self
            .tasks
            .iter()
            .any(|(_, cells)| cells.iter().any(|c| c.efficiency.is_some()))
        {
            let _ = writeln!(
                out,
                "## Sample efficiency\n\nEnv steps, median [first quartile, third quartile] over \
                 the finished runs; `never`: the quartile falls on runs that did not get there \
                 within the budget. Phase C: the goal-conditioned phase's start (the first \
                 success states in the goal buffer); 0.5 and 0.9: the first greedy test at that \
                 rate; C to 0.9: the steps between the two.\n"
            );
            let _ = writeln!(
                out,
                "| task | method | runs | phase C starts | test >= 0.5 | test >= 0.9 | C to 0.9 | reached 0.9 | final rate |"
            );
            let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
            for (task, cells) in &self.tasks {
                for c in cells {
                    if let Some(e) = &c.efficiency {
                        let _ = writeln!(out, "| {} {}", task.name(), e.markdown_row(&c.method));
                    }
                }
            }
            out.push('\n');
        }
        if !self.aggregates.is_empty() {
            let _ = writeln!(
                out,
                "## Aggregate metrics over {} task{} (rliable; 95% stratified-bootstrap CIs, {reps} resamples)\n",
                self.tasks.len(),
                if self.tasks.len() == 1 { "" } else { "s" }
            );
            let _ = writeln!(out, "| method | median | IQM | mean | optimality gap |");
            let _ = writeln!(out, "|---|---|---|---|---|");
            for (m, es) in &self.aggregates {
                let cells: Vec<String> = es.iter().map(ci).collect();
                let _ = writeln!(out, "| {m} | {} |", cells.join(" | "));
            }
            out.push('\n');
        }
        if !self.improvements.is_empty() {
            let _ = writeln!(out, "## Probability of improvement\n");
            let _ = writeln!(out, "| X | Y | P(X > Y) [95% CI] |");
            let _ = writeln!(out, "|---|---|---|");
            for (x, y, e) in &self.improvements {
                let _ = writeln!(out, "| {x} | {y} | {} |", ci(e));
            }
            out.push('\n');
        }
        if !self.notes.is_empty() {
            let _ = writeln!(out, "## Not averaged\n");
            for n in &self.notes {
                let _ = writeln!(out, "- {n}");
            }
        }
        out
    }

    /// The report's figures as JSON.
    pub fn json(&self) -> Value {
        let est = |e: &Estimate| json!({"point": e.point, "lo": e.lo, "hi": e.hi});
        let tasks: serde_json::Map<String, Value> = self
            .tasks
            .iter()
            .map(|(t, cells)| {
                let methods: serde_json::Map<String, Value> = cells
                    .iter()
                    .map(|c| {
                        (
                            c.method.clone(),
                            json!({
                                "budget": c.budget,
                                "finals": c.finals.iter().map(|(s, f)| json!({"seed": s, "final_success_rate": f})).collect::<Vec<_>>(),
                                "unfinished": c.unfinished.iter().map(|(s, at)| json!({"seed": s, "env_step": at})).collect::<Vec<_>>(),
                                "mean_final_success_rate": c.estimate.as_ref().map(est),
                                "not_averaged": c.not_averaged,
                                "sample_efficiency": c.efficiency.as_ref().map(Efficiency::json),
                            }),
                        )
                    })
                    .collect();
                (t.name().to_string(), Value::Object(methods))
            })
            .collect();
        let aggregates: serde_json::Map<String, Value> = self
            .aggregates
            .iter()
            .map(|(m, es)| {
                let o: serde_json::Map<String, Value> = AGGREGATES
                    .iter()
                    .zip(es)
                    .map(|((name, _), e)| (name.to_string(), est(e)))
                    .collect();
                (m.clone(), Value::Object(o))
            })
            .collect();
        json!({
            "tasks": tasks,
            "aggregates": aggregates,
            "probability_of_improvement": self.improvements.iter().map(|(x, y, e)| json!({"x": x, "y": y, "p": est(e)})).collect::<Vec<_>>(),
            "notes": self.notes,
        })
    }
}

/// marl-eval's layout of the finished runs: environment (`grid` or `skirmish`) -> task ->
/// algorithm (the method) -> `run_{seed}` -> `step_{k}` (`step_count`, and `success_rate`,
/// `return`, `length`, each a one-element list: the greedy test's mean over its episodes,
/// which is what `metrics.csv` records), and `absolute_metrics` (the last test's).
pub fn marl_eval(runs: &[RunRecord]) -> Value {
    let mut root = serde_json::Map::new();
    for r in runs.iter().filter(|r| r.finished) {
        let env = if r.task.is_skirmish() {
            "skirmish"
        } else {
            "grid"
        };
        let mut run = serde_json::Map::new();
        let metrics = |cells: &[(String, f32)]| -> serde_json::Map<String, Value> {
            [
                ("test_success_rate", "success_rate"),
                ("test_return", "return"),
                ("test_length", "length"),
            ]
            .iter()
            .filter_map(|(col, key)| {
                cells
                    .iter()
                    .find(|(n, _)| n == col)
                    .map(|(_, v)| (key.to_string(), json!([f64::from(*v)])))
            })
            .collect()
        };
        for (k, (step, _, cells)) in r.rows.iter().enumerate() {
            let mut m = metrics(cells);
            m.insert("step_count".into(), json!(step));
            run.insert(format!("step_{k}"), Value::Object(m));
        }
        if let Some((_, _, cells)) = r.rows.last() {
            run.insert("absolute_metrics".into(), Value::Object(metrics(cells)));
        }
        let slot = root
            .entry(env)
            .or_insert_with(|| json!({}))
            .as_object_mut()
            .and_then(|o| {
                o.entry(r.task.name())
                    .or_insert_with(|| json!({}))
                    .as_object_mut()
                    .map(|t| t.entry(r.method.clone()).or_insert_with(|| json!({})))
            });
        if let Some(Value::Object(algo)) = slot {
            algo.insert(format!("run_{}", r.seed), Value::Object(run));
        }
    }
    Value::Object(root)
}

/// A task's curves: per averaged method, the mean success rate over its finished seeds at
/// each test step, with the 95% bootstrap interval of the mean.
fn curves(
    runs: &[RunRecord],
    task: TaskId,
    cells: &[Cell],
    o: &ReportOptions,
) -> Result<Vec<plot::Band>> {
    let mut series = Vec::new();
    for c in cells.iter().filter(|c| c.estimate.is_some()) {
        let seeds: Vec<u64> = c.finals.iter().map(|f| f.0).collect();
        let cs: Vec<Curve> = runs
            .iter()
            .filter(|r| {
                r.task == task && r.method == c.method && r.finished && seeds.contains(&r.seed)
            })
            .map(|r| plot::smooth(&r.column("test_success_rate"), o.smooth))
            .collect();
        let mut pts = Vec::new();
        for (step, vs) in plot::on_common_steps(&cs) {
            let s = Scores::one_task(&vs)?;
            let e = rliable::bootstrap(&s, &[rliable::mean], o.curve_reps, o.seed)?[0];
            pts.push((step, e.point, e.lo, e.hi));
        }
        series.push((c.method.clone(), cs.len(), pts));
    }
    Ok(series)
}

/// Reads the sweep, writes every output (see the module's docs) and returns the report.
pub fn report(o: &ReportOptions) -> Result<Report> {
    let runs = read_sweep(&o.dir)?;
    let report = analyse(&runs, o.reps, o.seed)?;
    fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let write = |name: &str, text: String| -> Result<()> {
        let p = o.out.join(name);
        crate::atomic::write(&p, text.as_bytes())
    };
    write("report.md", report.markdown(o.reps))?;
    write("report.json", serde_json::to_string_pretty(&report.json())?)?;
    write(
        "marl-eval.json",
        serde_json::to_string_pretty(&marl_eval(&runs))?,
    )?;
    for (task, cells) in &report.tasks {
        let series = curves(&runs, *task, cells, o)?;
        if series.is_empty() {
            continue;
        }
        let title = format!(
            "{}: greedy test success rate, mean and 95% CI over seeds",
            task.name()
        );
        plot::draw_bands(&series, &title, &o.out.join(format!("{}.png", task.name())))?;
    }
    for r in &runs {
        let dir = o
            .out
            .join("tensorboard")
            .join(r.task.name())
            .join(&r.method)
            .join(format!("seed-{}", r.seed));
        tensorboard::write_run(&r.dir, &dir)?;
    }
    Ok(report)
}
