//! `isa sweep` and `isa report`: their arguments and output.

use std::path::PathBuf;

use anyhow::{Context, Result};
use host_trainer::report::{self, ReportOptions};
use host_trainer::rliable;
use host_trainer::sweep::slurm::{self, SlurmOptions, Submission};
use host_trainer::sweep::{self, RunState};
use host_trainer::train;

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    action: Option<SweepAction>,
    /// The sweep file (TOML: `tasks`, `algos`, `ablations`, `seeds`, `steps`, `[config]`).
    file: Option<PathBuf>,
    /// The sweep folder: one run per task, method and seed in OUT/{task}/{method}/seed-{s}.
    /// An existing sweep folder of the same file is continued.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run here, `--jobs` runs at a time.
    #[arg(long, conflicts_with = "slurm")]
    local: bool,
    /// Runs at a time with `--local`.
    #[arg(long, default_value_t = 1, requires = "local", value_parser = crate::at_least_one())]
    jobs: usize,
    /// Threads of each run's PPO update [default: with `--local`, this machine's cores shared
    /// out among the --jobs; with `--slurm`, --cpus-per-task]. Results do not depend on it.
    #[arg(long, value_parser = crate::at_least_one())]
    threads: Option<usize>,
    /// Submit one Slurm job array (`sbatch`), one element per run still to train.
    #[arg(long)]
    slurm: bool,
    /// With `--slurm`: print the batch script instead of submitting it.
    #[arg(long, requires = "slurm")]
    dry_run: bool,
    /// With `--slurm`: CPUs per array element.
    #[arg(long, default_value_t = 1, requires = "slurm", value_parser = crate::at_least_one())]
    cpus_per_task: usize,
    /// With `--slurm`: another `#SBATCH` option for the script, as given (repeatable):
    /// `--sbatch-arg=--partition=debug --sbatch-arg=--time=4:00:00`.
    #[arg(long, requires = "slurm", allow_hyphen_values = true)]
    sbatch_arg: Vec<String>,
    /// Env steps between each run's checkpoints.
    #[arg(long, value_name = "STEPS", default_value_t = train::DEFAULT_CHECKPOINT_EVERY)]
    checkpoint_every: usize,
    /// No progress bars (for logs and CI).
    #[arg(long)]
    no_progress: bool,
}

#[derive(clap::Subcommand, Debug)]
enum SweepAction {
    /// What each run of a sweep folder is: done, running, queued, failed or pending.
    Status {
        /// The sweep folder.
        dir: PathBuf,
    },
    /// Train one run of a sweep folder by its index (what each Slurm array element runs),
    /// resuming from its checkpoint when it has one.
    #[command(hide = true)]
    Element {
        /// The sweep folder.
        dir: PathBuf,
        /// The run's index (its Slurm array index).
        #[arg(long)]
        index: usize,
        /// Env steps between checkpoints.
        #[arg(long, default_value_t = train::DEFAULT_CHECKPOINT_EVERY)]
        checkpoint_every: usize,
        /// Threads of the PPO update [default: this machine's cores].
        #[arg(long, value_parser = crate::at_least_one())]
        threads: Option<usize>,
    },
}

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// The sweep folder (`isa sweep --out`).
    dir: PathBuf,
    /// The output folder [default: DIR/report].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Bootstrap resamples of the intervals (rliable's default).
    #[arg(long, default_value_t = rliable::DEFAULT_REPS as u64, value_parser = clap::value_parser!(u64).range(2..=10_000_000))]
    reps: u64,
    /// Bootstrap resamples at each point of the curves.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(2..=1_000_000))]
    curve_reps: u64,
    /// Seed of the bootstrap (numpy's `np.random.seed`: the intervals are rliable's with it).
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Running mean over this many tests per run, for the curves (1: raw).
    #[arg(long, default_value_t = 10)]
    smooth: usize,
}

fn describe(state: &RunState) -> (&'static str, String) {
    match state {
        RunState::Pending => ("pending", String::new()),
        RunState::Queued(by) => ("queued", by.clone()),
        RunState::Running { by, at } => ("running", format!("at env step {at} ({by})")),
        RunState::Done {
            final_rate,
            env_steps,
        } => (
            "done",
            format!("final success rate {final_rate:.2} after {env_steps} env steps"),
        ),
        RunState::Failed { why, resumable } => (
            "failed",
            format!(
                "{why}{}",
                if *resumable {
                    " (has a checkpoint: running the sweep again continues it)"
                } else {
                    ""
                }
            ),
        ),
    }
}

fn print_status(dir: &std::path::Path) -> Result<bool> {
    let runs = sweep::status(dir)?;
    let width = runs.iter().map(|r| r.0.len()).max().unwrap_or(0);
    let mut counts = std::collections::BTreeMap::new();
    for (name, state) in &runs {
        let (word, detail) = describe(state);
        *counts.entry(word).or_insert(0usize) += 1;
        say!("{name:<width$}  {word:<8} {detail}");
    }
    let parts: Vec<String> = counts.iter().map(|(w, n)| format!("{n} {w}")).collect();
    say!("{} runs: {}", runs.len(), parts.join(", "));
    Ok(counts.get("done") == Some(&runs.len()))
}

pub fn run_sweep(args: SweepArgs) -> Result<()> {
    match args.action {
        Some(SweepAction::Status { dir }) => {
            print_status(&dir)?;
            return Ok(());
        }
        Some(SweepAction::Element {
            dir,
            index,
            checkpoint_every,
            threads,
        }) => {
            crate::on_interrupt_checkpoint()?;
            let threads = threads.unwrap_or_else(|| train::default_threads(1));
            let (name, state) = sweep::run_element(&dir, index, checkpoint_every, threads)?;
            let (word, detail) = describe(&state);
            say!("{name}: {word} {detail}");
            return Ok(());
        }
        None => {}
    }
    let file = args.file.clone().context(
        "give the sweep file (`isa sweep FILE.toml --out DIR --local`), or `isa sweep status DIR`",
    )?;
    let out = args
        .out
        .clone()
        .context("give the sweep folder: --out DIR")?;
    if !args.local && !args.slurm {
        anyhow::bail!("say where the sweep runs: --local [--jobs J] or --slurm");
    }
    if args.dry_run {
        // Nothing is written for a dry run.
        let plan = sweep::Plan::read(&file)?;
        let dir = std::path::absolute(&out)?;
        let o = slurm_options(&args)?;
        let runs: Vec<usize> = (0..plan.runs.len()).collect();
        let text = if dir.join(sweep::SWEEP_FILE).exists() {
            match slurm::submit(&plan, &dir, &o, true)?.0 {
                Submission::DryRun(t) => t,
                _ => "# every run is done or in Slurm's hands: nothing to submit\n".into(),
            }
        } else {
            slurm::script(&dir, &runs, &o)?
        };
        say!("{}", text.trim_end());
        return Ok(());
    }
    let plan = sweep::prepare(&file, &out)?;
    let dir = std::path::absolute(&out)?;
    if args.slurm {
        let o = slurm_options(&args)?;
        let (submission, notes) = slurm::submit(&plan, &dir, &o, false)?;
        for n in notes {
            say!("{n}");
        }
        match submission {
            Submission::Job(s) => say!(
                "submitted job {} ({} runs, array {}): {}; `isa sweep status {}` tells what is done",
                s.job,
                s.indices.len(),
                slurm::array_spec(&s.indices),
                s.script.display(),
                out.display()
            ),
            Submission::Nothing => say!("every run is done or in Slurm's hands: nothing submitted"),
            Submission::DryRun(_) => unreachable!("a dry run returned above"),
        }
        return Ok(());
    }
    crate::on_interrupt_checkpoint()?;
    say!(
        "sweep of {} runs into {}, {} at a time",
        plan.runs.len(),
        out.display(),
        args.jobs.max(1)
    );
    let (outcomes, notes) = sweep::run_local(
        &plan,
        &dir,
        args.jobs,
        args.threads,
        args.checkpoint_every,
        !args.no_progress,
    )?;
    for n in notes {
        say!("{n}");
    }
    // After Ctrl-C the runs that did not finish stopped (checkpointed, or not started).
    let how = host_trainer::train::checkpoint::unfinished_word();
    let mut failed = Vec::new();
    for (name, outcome) in &outcomes {
        if let Err(e) = outcome {
            say!("{name} {how}: {e:#}");
            failed.push(name.clone());
        }
    }
    let all_done = print_status(&out)?;
    if !failed.is_empty() {
        anyhow::bail!("{} of {} runs {how}", failed.len(), outcomes.len());
    }
    if !all_done {
        say!("(some runs are left to other processes)");
    }
    Ok(())
}

fn slurm_options(args: &SweepArgs) -> Result<SlurmOptions> {
    Ok(SlurmOptions {
        cpus_per_task: args.cpus_per_task,
        threads: args.threads.unwrap_or(args.cpus_per_task),
        sbatch_args: args.sbatch_arg.clone(),
        checkpoint_every: args.checkpoint_every,
        isa: std::env::current_exe().context("finding the isa binary")?,
    })
}

pub fn run_report(args: ReportArgs) -> Result<()> {
    let o = ReportOptions {
        out: args.out.unwrap_or_else(|| args.dir.join("report")),
        dir: args.dir,
        reps: args.reps as usize,
        curve_reps: args.curve_reps as usize,
        seed: args.seed,
        smooth: args.smooth,
    };
    let r = report::report(&o)?;
    say!("{}", r.markdown(o.reps).trim_end());
    say!(
        "\nwritten to {}: report.md, report.json, marl-eval.json, one PNG per task, tensorboard/",
        o.out.display()
    );
    Ok(())
}
