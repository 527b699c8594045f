//! `isa train`: Algorithm 1 of the paper on a grid task.
//!
//! A) the influence scope ([`crate::scope`]); B) the exploration policy pi^e, rewarded by the
//! focused count bonus of Equation (5), until the goal buffer holds `goals_to_start` success
//! states; C) the goal-conditioned policy pi, rewarded by the credit of Equation (4) on goals
//! drawn from the buffer, which successes keep filling. Both policies are IPPO learners
//! ([`crate::ppo::Learner`]). Every environment step of every phase counts in the budget;
//! greedy test episodes do not.
//!
//! The loop is [`train_with`] over a `Run`'s methods; the run's parts each live in a module
//! of their own, beside the part of a checkpoint they save and restore:
//!
//! - `isa`: the visit counters, the goal buffer and the rewards they give;
//! - `counts`: the exact, growing visit counters;
//! - `collector`: the parallel environments and their episodes in flight, the greedy tests;
//! - `trainee`: a policy being trained and its buffer of finished episodes;
//! - `summary`: the summary, the best tests, the wall-time shares;
//! - [`files`]: the run directory's files;
//! - [`checkpoint`]: the checkpoint format (tensors, CRC, atomic write) and resuming;
//! - `bench`: `isa bench`;
//! - `qmix_loop`: the QMIX baseline's loop (`--algo qmix`), on the same files, tests and
//!   checkpoints.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, GoalInit, TrainConfig, ValidConfig};
use crate::error::{bail, Context, Result};
use crate::input::Features;
use crate::ppo::PpoParams;
use crate::scope::{self, ScopeReport, TeamScopes};
use crate::task::{make_task, ScenarioRecord, TaskSpec};

mod bench;
pub mod checkpoint;
mod collector;
mod counts;
pub mod files;
mod isa;
mod phase;
mod qmix_loop;
mod summary;
mod trainee;
pub mod update_log;

pub use crate::config::{GOAL_CAPACITY, GOAL_DIMS};
pub use crate::input::agent_input;
pub use bench::{bench, BenchReport};
pub use checkpoint::{Checkpoints, CHECKPOINT, DEFAULT_CHECKPOINT_EVERY};
pub use counts::{COUNTER_SLOTS, MAX_COUNTER_SHARDS};
pub use files::{
    default_run_dir, MetricsRow, EXPLORE_BEST_POLICY, EXPLORE_POLICY, GOALS, GOALS_BEST,
    GOAL_BEST_POLICY, GOAL_POLICY, SUMMARY,
};
pub use phase::Phase;
pub use summary::{BestTest, Summary, TimeShares};

use checkpoint::{Checkpointer, Saved, Tensors};
use collector::{Collector, SlotRecord};
use files::RunFiles;
use isa::Isa;
use summary::{Rolling, SummaryRecord};
use trainee::{Trainee, TraineeRecord};

/// What a user asks of `isa train`.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The task (a built-in one or a scenario file, which the run records).
    pub task: TaskSpec,
    /// The seed of everything random.
    pub seed: u64,
    /// The resolved configuration ([`crate::config::resolve`]).
    pub config: ValidConfig,
    /// The run directory.
    pub out: PathBuf,
    /// Whether to draw a progress bar.
    pub progress: bool,
    /// Several runs at once ([`crate::seeds`]): their bars share the terminal, each labelled.
    pub shared_bars: Option<(MultiProgress, String)>,
    /// Threads of each PPO update ([`crate::ppo::PpoParams::threads`]): the run's results are
    /// the same, bit for bit, for any number.
    pub threads: usize,
    /// Whether to write `RUN/updates.jsonl`, one line per PPO update with what it computed
    /// before its epochs ([`update_log`]); the run's results are the same either way.
    pub update_log: bool,
}

/// The threads each of `jobs` runs at a time gets by default: this machine's cores shared
/// out (at least 1).
pub fn default_threads(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / jobs.max(1)).max(1)
}

/// Runs Algorithm 1 and writes the run directory, with a checkpoint every
/// [`DEFAULT_CHECKPOINT_EVERY`] env steps; returns the summary.
pub fn train(opts: &TrainOptions) -> Result<Summary> {
    train_with(opts, &Checkpoints::default())
}

/// [`train`] with checkpoints as `ck` says: written every `ck.every` env steps and when the
/// budget is spent, and, with `ck.resume`, the run in `opts.out` continued from its
/// checkpoint (see [`checkpoint`]).
pub fn train_with(opts: &TrainOptions, ck: &Checkpoints) -> Result<Summary> {
    if opts.config.algo == Algo::Qmix {
        if opts.update_log {
            bail!("--update-log writes PPO updates; a QMIX run has none");
        }
        return qmix_loop::train(opts, ck);
    }
    let Opened {
        resumed,
        _owner,
        start,
        bar,
        report,
        files,
        scope_seconds,
    } = open_run::<RunRecord>(opts, ck, |r| (r.metrics_rows, r.summary.wall_seconds))?;

    // ---- B) and C) --------------------------------------------------------------------------
    let mut run = Run::new(opts, &report, files, start, scope_seconds)?;
    if let Some((saved, record)) = &resumed {
        run.restore(saved, record)
            .with_context(|| format!("resuming from {}", saved.path().display()))?;
    }
    if opts.update_log {
        let resumed_at = resumed.is_some().then_some(run.steps);
        run.update_log = Some(update_log::UpdateLog::open(&opts.out, resumed_at)?);
    }
    bar.set_prefix(run.phase.name());
    bar.set_position(run.steps as u64);
    let mut checkpoints = Checkpointer::new(ck, run.steps);
    // A failure still leaves the goal buffer and a summary naming the error beside the
    // metrics already written.
    let outcome = run.algorithm_1(&mut checkpoints, &bar);
    bar.finish_and_clear();
    run.finish(outcome)
}

/// A run directory made ready for a run's loop (ISA's and the PPO baselines', or QMIX's): the checkpoint
/// being resumed with its state `R`, the folder's lock (held until the run ends), the clock
/// (moved back by the resumed run's wall time), the progress bar, and phase A's report with
/// the run's files written beside it.
struct Opened<R> {
    resumed: Option<(Saved, R)>,
    _owner: crate::lock::RunLock,
    start: Instant,
    bar: ProgressBar,
    report: ScopeReport,
    files: RunFiles,
    scope_seconds: f64,
}

/// Opens the run `opts` asks for ([`Opened`]); `progress` gives a checkpoint's state's metrics
/// rows and wall seconds.
fn open_run<R: serde::de::DeserializeOwned>(
    opts: &TrainOptions,
    ck: &Checkpoints,
    progress: impl Fn(&R) -> (usize, f64),
) -> Result<Opened<R>> {
    let cfg = &opts.config;
    // A checkpoint that does not fit this run is refused before anything is written.
    let resumed = ck
        .resume
        .then(|| Saved::read(&opts.out, &opts.task, opts.seed, cfg))
        .transpose()?
        .map(|saved| saved.state::<R>().map(|r| (saved, r)))
        .transpose()?;
    let rows_and_wall = resumed.as_ref().map(|(_, r)| progress(r));
    // The folder is this process's until the run ends (a second writer fails here, at once).
    let owner = crate::lock::RunLock::take(&opts.out)?;
    let start = rows_and_wall.map_or_else(Instant::now, |(_, wall)| {
        let before = Duration::try_from_secs_f64(wall).unwrap_or_default();
        Instant::now()
            .checked_sub(before)
            .unwrap_or_else(Instant::now)
    });
    let bar = progress_bar(opts);

    // ---- A) influence scope (none for the baselines and the w/o-scope ablation) -------------
    bar.set_prefix(Phase::Scope.name());
    let t_scope = Instant::now();
    let report = influence_scope(opts)?;
    // Nothing is written for a run refused above.
    let files = RunFiles::prepare(&opts.out, cfg, &report, rows_and_wall.map(|(rows, _)| rows))?;
    let scope_seconds = t_scope.elapsed().as_secs_f64();
    if !report.dummy_agents.is_empty() {
        bar.println(format!(
            "warning: dummy agents (empty influence scope, no goal reward): {:?}",
            report.dummy_agents
        ));
    }
    Ok(Opened {
        resumed,
        _owner: owner,
        start,
        bar,
        report,
        files,
        scope_seconds,
    })
}

/// Phase A: the influence scopes measured from the seed, or (IPPO, MAPPO, QMIX, "w/o
/// influence scope") every dimension for every agent; refused when it leaves nothing of the
/// budget.
fn influence_scope(opts: &TrainOptions) -> Result<ScopeReport> {
    let cfg = &opts.config;
    let mut env = make_task(&opts.task, Some(cfg.agents))?;
    let n = env.n_agents();
    if cfg.measures_scope() && cfg.total_steps <= n * cfg.scope_transitions {
        bail!(
            "the budget of {} env steps is smaller than the influence-scope phase \
             ({} agents x {} transitions)",
            cfg.total_steps,
            n,
            cfg.scope_transitions
        );
    }
    let scope_cfg = cfg.scope_config(&opts.task, n, opts.seed);
    let report = if cfg.measures_scope() {
        let data = scope::collect(&mut env, &scope_cfg)?;
        scope::analyse(&data, &scope_cfg)?
    } else {
        scope::unscoped(&scope_cfg, env.state_dim(), env.n_actions())?
    };
    let steps: usize = report.transitions.iter().sum();
    if steps >= cfg.total_steps {
        bail!(
            "the budget of {} env steps is used up by the influence-scope phase ({steps} steps)",
            cfg.total_steps
        );
    }
    Ok(report)
}

/// The progress bar of a run (hidden without `opts.progress`).
fn progress_bar(opts: &TrainOptions) -> ProgressBar {
    if !opts.progress {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(opts.config.total_steps as u64);
    let bar = match &opts.shared_bars {
        Some((multi, _)) => multi.add(bar),
        None => bar,
    };
    let label = opts
        .shared_bars
        .as_ref()
        .map_or("", |(_, label)| label.as_str());
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{label}{{prefix:>7}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} steps \
             {{per_sec}} ETA {{eta}} {{msg}}"
        ))
        .expect("a valid progress template")
        .progress_chars("=> "),
    );
    bar
}

/// A run of phases B and C: everything the loop changes, and what it reads.
struct Run<'a> {
    opts: &'a TrainOptions,
    cfg: &'a TrainConfig,
    scopes: &'a TeamScopes,
    features: Features,
    ppo: PpoParams,
    /// The wall clock's start (moved back by the time before a resumed checkpoint).
    start: Instant,
    /// Env steps so far, every phase counted.
    steps: usize,
    phase: Phase,
    /// Rollouts, fresh learners and goal draws.
    rng: Rng,
    /// Greedy tests.
    test_rng: Rng,
    trainee: Trainee,
    isa: Isa<'a>,
    collector: Collector,
    train_success: Rolling,
    /// The env step of the next greedy test, and of the last one.
    next_test: usize,
    last_test: Option<usize>,
    summary: Summary,
    files: RunFiles,
    /// `RUN/updates.jsonl` with `--update-log`.
    update_log: Option<update_log::UpdateLog>,
}

impl<'a> Run<'a> {
    /// Phase B's start, after the scope phase of `report` (which took `scope_seconds`).
    fn new(
        opts: &'a TrainOptions,
        report: &'a ScopeReport,
        files: RunFiles,
        start: Instant,
        scope_seconds: f64,
    ) -> Result<Self> {
        let cfg = &opts.config;
        let env = make_task(&opts.task, Some(cfg.agents))?;
        let (n, n_actions) = (env.n_agents(), env.n_actions());
        let scopes = &*report.scopes;
        let steps = report.transitions.iter().sum();
        let mut rng = Rng::with_stream(opts.seed, 1_000);
        let features = Features::new(&env, scopes.goal_len());
        let trainee = Trainee::new(&features, cfg, false, &mut rng)?;
        let isa = Isa::new(cfg, scopes, env.state_dim(), n)?;
        let collector = Collector::new(&opts.task, n, n_actions, cfg.num_envs, &trainee, &mut rng)?;
        Ok(Run {
            opts,
            cfg,
            scopes,
            features,
            ppo: PpoParams {
                threads: opts.threads.max(1),
                ..cfg.ppo_params()
            },
            start,
            steps,
            phase: if cfg.algo.is_baseline() {
                Phase::Team
            } else {
                Phase::Explore
            },
            rng,
            test_rng: Rng::with_stream(opts.seed, 1_001),
            trainee,
            isa,
            collector,
            train_success: Rolling::default(),
            next_test: steps,
            last_test: None,
            summary: Summary::new(TimeShares {
                influence_scope: scope_seconds,
                ..TimeShares::default()
            }),
            files,
            update_log: None,
        })
    }

    /// Phases B and C until the budget is spent: a greedy test every `test_interval` env
    /// steps, a checkpoint at the loop boundaries `checkpoints` asks for, one rollout and
    /// update per iteration, the switch to phase C once the goal buffer holds enough goals;
    /// and a last greedy test at the end of the budget.
    fn algorithm_1(&mut self, checkpoints: &mut Checkpointer, bar: &ProgressBar) -> Result<()> {
        loop {
            if self.steps >= self.next_test {
                let row = self.greedy_test()?;
                self.last_test = Some(self.steps);
                bar.set_message(format!(
                    "test success {:.2}, goals {}",
                    row.test_success_rate,
                    self.isa.goals.len()
                ));
                self.next_test += self.cfg.test_interval;
            }
            // A loop boundary: the place of checkpoints, and where a resumed run continues.
            let (steps, budget, dir) = (self.steps, self.cfg.total_steps, &self.opts.out);
            checkpoints.at_boundary(steps, budget, dir, || self.save_checkpoint())?;
            if self.steps >= self.cfg.total_steps {
                break;
            }
            self.rollout_and_update()?;
            if self.phase == Phase::Explore && self.isa.goals.len() >= self.cfg.goals_to_start {
                self.enter_goal_phase()?;
                bar.set_prefix(Phase::Goal.name());
            }
            bar.set_position(self.steps as u64);
        }
        // A last greedy test at the end of the budget, if the grid did not just hold one.
        if self.last_test != Some(self.steps) {
            self.greedy_test()?;
        }
        Ok(())
    }

    /// A greedy test of the current policy (not counted in the budget): its metrics row
    /// written, folded into the summary, the policy kept if it is the best so far.
    fn greedy_test(&mut self) -> Result<MetricsRow> {
        let t = Instant::now();
        let (success, ret, len) = collector::evaluate(
            &self.trainee,
            &self.isa,
            &self.features,
            &self.opts.task,
            self.cfg,
            &mut self.test_rng,
        )?;
        self.summary.time.evaluation += t.elapsed().as_secs_f64();
        let row = MetricsRow {
            env_step: self.steps,
            phase: self.phase,
            test_success_rate: success,
            test_return: ret,
            test_length: len,
            train_success_rate: self.train_success.rate(),
            policy_loss: self.trainee.last.policy_loss,
            value_loss: self.trainee.last.value_loss,
            entropy: self.trainee.last.entropy,
            sps: self.steps as f32 / self.start.elapsed().as_secs_f32().max(1e-6),
            goals: self.isa.goals.len(),
        };
        self.files.write(&row)?;
        self.summary.record(&row);
        self.summary
            .keep_best(&row, &self.trainee, &self.isa, &self.opts.out)?;
        Ok(row)
    }

    /// One step of every environment, rewarded as the phase says, then a PPO update on the
    /// latest episodes when enough new ones are in.
    fn rollout_and_update(&mut self) -> Result<()> {
        self.steps += self.collector.step(
            &mut self.trainee,
            &mut self.isa,
            &self.features,
            self.phase,
            &mut self.rng,
            &mut self.summary.time,
            &mut self.train_success,
        )?;
        let t = Instant::now();
        let updated = self
            .trainee
            .maybe_update(&self.ppo, self.cfg)
            .with_context(|| format!("PPO update at env step {}", self.steps))?;
        self.summary.time.training += t.elapsed().as_secs_f64();
        if let (true, Some(log)) = (updated, &mut self.update_log) {
            log.write(self.steps, self.phase.name(), &self.trainee)?;
        }
        Ok(())
    }

    /// B -> C: the exploration policy saved, a fresh goal-conditioned learner, and every
    /// environment restarted with a goal (their partial episodes are dropped; their steps stay
    /// counted).
    fn enter_goal_phase(&mut self) -> Result<()> {
        self.phase = Phase::Goal;
        self.summary.goal_phase_step = Some(self.steps);
        self.trainee
            .learner
            .save(&self.opts.out.join(EXPLORE_POLICY))
            .context("saving the exploration policy")?;
        let goal_trainee = Trainee::new(&self.features, self.cfg, true, &mut self.rng)?;
        let explore = std::mem::replace(&mut self.trainee, goal_trainee);
        if self.cfg.goal_init == GoalInit::Exploration {
            self.trainee
                .learner
                .warm_start_actor(&explore.learner)
                .context("starting phase C's actor from the exploration policy")?;
        }
        self.collector
            .restart(&self.trainee, &self.isa, &self.features, &mut self.rng)
    }

    /// The end of the run, whatever its `outcome`: the networks (the goal-conditioned policy,
    /// or the exploration policy when phase C never started), the goal buffer and the summary
    /// written; the summary, or the first error.
    fn finish(mut self, outcome: Result<()>) -> Result<Summary> {
        let out = &self.opts.out;
        let last = if self.trainee.with_goal {
            GOAL_POLICY
        } else {
            EXPLORE_POLICY
        };
        let saved = self.trainee.learner.save(&out.join(last));
        let goals = self.isa.write_goals(&out.join(GOALS));
        self.summary.env_steps = self.steps;
        self.summary.wall_seconds = self.start.elapsed().as_secs_f64();
        // The first failure is the one named (a checkpoint the disk could not hold, not the
        // goals written after it); the summary is written whatever failed before it.
        let outcome = outcome
            .and(saved.context("saving the final policy"))
            .and(goals);
        self.summary.error = outcome.as_ref().err().map(|e| format!("{e:#}"));
        crate::atomic::write_json(&out.join(SUMMARY), &self.summary)?;
        outcome?;
        Ok(self.summary)
    }

    /// Writes the run's checkpoint (the metrics rows it counts synced first).
    fn save_checkpoint(&self) -> Result<()> {
        let mut t = Tensors::default();
        let trainee = self.trainee.save(&mut t)?;
        let slots = self.collector.save(&mut t, &self.features)?;
        self.isa.save(&mut t);
        let record = RunRecord {
            task: self.opts.task.name().to_string(),
            scenario: self.opts.task.record(),
            seed: self.opts.seed,
            config: self.cfg.clone(),
            scopes: ScopesRecord::of(self.scopes),
            steps: self.steps,
            phase: self.phase,
            rng: self.rng.to_parts(),
            test_rng: self.test_rng.to_parts(),
            metrics_rows: self.files.rows,
            next_test: self.next_test,
            last_test: self.last_test,
            summary: self.summary.to_record(self.start.elapsed().as_secs_f64()),
            train_success: self.train_success.to_vec(),
            trainee,
            slots,
        };
        self.files.sync()?;
        checkpoint::write(&self.opts.out, &record, &t)
    }

    /// Puts a checkpoint's state into the run (freshly set up by [`Run::new`]).
    fn restore(&mut self, saved: &Saved, st: &RunRecord) -> Result<()> {
        if ScopesRecord::of(self.scopes) != st.scopes {
            bail!(
                "the influence scopes recomputed from the seed differ from the checkpoint's \
                 (was it written by another build?)"
            );
        }
        let r = saved.reader()?;
        self.steps = st.steps;
        self.phase = match st.phase {
            Phase::Explore | Phase::Goal => st.phase,
            Phase::Team if self.cfg.algo.is_baseline() => Phase::Team,
            other => bail!(
                "the checkpoint's phase `{}` is not one of this run's",
                other.name()
            ),
        };
        self.rng = Rng::from_parts(st.rng.0, st.rng.1);
        self.test_rng = Rng::from_parts(st.test_rng.0, st.test_rng.1);
        self.next_test = st.next_test;
        self.last_test = st.last_test;
        self.summary.restore(&st.summary);
        self.train_success = Rolling::from_slice(&st.train_success);
        self.trainee = Trainee::restore(&r, &st.trainee, &self.features, self.cfg)?;
        self.isa.restore(&r)?;
        self.collector.restore(
            &r,
            &st.slots,
            &self.opts.task,
            &self.features,
            &self.trainee.learner,
        )
    }
}

/// The state a checkpoint's header holds (its `state`, JSON; the tensors beside it are each
/// owner's: see [`checkpoint`]). The fields' order is the format's.
#[derive(Debug, Serialize, Deserialize)]
struct RunRecord {
    task: String,
    /// A scenario file's record (none for a built-in task).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scenario: Option<ScenarioRecord>,
    seed: u64,
    config: TrainConfig,
    scopes: ScopesRecord,
    steps: usize,
    phase: Phase,
    rng: (u64, u64),
    test_rng: (u64, u64),
    /// Rows of the metrics files the checkpoint counts.
    metrics_rows: usize,
    next_test: usize,
    last_test: Option<usize>,
    #[serde(flatten)]
    summary: SummaryRecord,
    train_success: Vec<bool>,
    trainee: TraineeRecord,
    slots: Vec<SlotRecord>,
}

/// The influence scopes a checkpoint records (phase A is recomputed on resume and must give
/// them).
#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct ScopesRecord {
    /// D(a) of every agent and action.
    d_action: Vec<Vec<Vec<usize>>>,
    d_c: Vec<usize>,
}

impl ScopesRecord {
    fn of(s: &TeamScopes) -> Self {
        let dims =
            |d: Option<&isa_core::scope::DimSet>| d.map_or(Vec::new(), |d| d.iter().collect());
        ScopesRecord {
            d_action: (0..s.n_agents())
                .map(|i| (0..s.n_actions()).map(|a| dims(s.d_action(i, a))).collect())
                .collect(),
            d_c: s.d_c().iter().collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Ablation;
    use isa_core::task::TaskId;

    #[test]
    fn unscoped_sets_cover_the_state() {
        let cfg = TrainConfig {
            ablation: Ablation::NoScope,
            ..TrainConfig::preset(TaskId::Navigation)
        };
        let scope_cfg = cfg.scope_config(TaskId::Navigation, 2, 0);
        let report = scope::unscoped(&scope_cfg, 3, 2).unwrap();
        let s = &report.scopes;
        assert_eq!(s.d_c().iter().collect::<Vec<_>>(), [0, 1, 2]);
        for i in 0..2 {
            assert!(s.d_special(i).unwrap().is_empty());
            assert!((0..2).all(|a| s.touches_common(i, a)));
        }
        assert_eq!(s.goal_len(), 3);
        assert_eq!(report.transitions, [0, 0]);
        assert!(report.dummy_agents.is_empty());
    }
}
