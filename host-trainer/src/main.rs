//! `isa`: the command-line front end of the ISA implementation.

use std::io::{self, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use host_trainer::config::{self, Ablation, Algo};
use host_trainer::export;
use host_trainer::scenario_file::{TaskArgs, TaskArgsExt};
use host_trainer::scope::{self, ScopeConfig, Scoring};
use host_trainer::task::make_task;
use host_trainer::train::{self, TrainOptions};
use host_trainer::{heatmap, replay};
use isa_core::task::TaskId;

/// mimalloc keeps the trainer's many short-lived tensor buffers in process: with glibc's
/// allocator each buffer above the mmap threshold costs fresh pages (about 15% of an update's
/// time in page faults and zeroing, measured with perf).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// ISA (Influence Scope of Agents) for sparse-reward multi-agent reinforcement learning.
/// `println!` that returns the write error instead of panicking on it (so that a closed
/// pipe ends the program quietly, see [`is_broken_pipe`]).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)?;
    }};
}

#[derive(Parser, Debug)]
#[command(name = "isa", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Estimate and show each agent's influence scope from random interaction.
    Scope(ScopeArgs),
    /// Step a task from JSON lines of joint actions on stdin; one JSON object per step on stdout.
    Replay(ReplayArgs),
    /// Train ISA (influence scope, focused exploration, goal-conditioned credit) on a task.
    Train(TrainArgs),
    /// Time one rollout batch and one PPO update with a task's training settings.
    Bench(BenchArgs),
    /// Write a trained run's policy as a checked `.isa` file for decentralised execution.
    Export(ExportArgs),
    /// Greedy episodes of a finished run's saved policy: success rate, return and length.
    Eval(EvalArgs),
    /// Learning curves: success rate against env steps, mean and min-max band over seeds.
    Plot(PlotArgs),
    /// One greedy episode as a per-step credit log, and the goal's decomposition as a picture.
    Explain(ExplainArgs),
    /// Draw one skirmish episode (random or a trained run's policy) as a GIF or a PNG strip.
    Render(RenderArgs),
    /// Built-in scripted team policies: win rate (95% Wilson interval), length, time-outs.
    Scripted(host_trainer::scripted::ScriptedArgs),
    /// A sweep of tasks x methods x seeds from a TOML file, here or on Slurm; its status.
    Sweep(sweep_cli::SweepArgs),
    /// A sweep's report: tables, curves, rliable's aggregate metrics, marl-eval JSON,
    /// TensorBoard event files.
    Report(sweep_cli::ReportArgs),
}

mod sweep_cli;

/// The parser of a count flag such as `--jobs`: 1 or more, so `--jobs 0` is an error that
/// names the flag rather than a silent 1.
fn at_least_one() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(1..=65_536)
}

/// The parser of an env-step budget (`--steps`): 1 to [`config::MAX_TOTAL_STEPS`], the range
/// of `total_steps`, so that a budget out of it is an error naming the flag.
fn steps_range() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(1..=config::MAX_TOTAL_STEPS as u64)
}

#[derive(clap::Args, Debug)]
struct RenderArgs {
    /// The skirmish scenario: `--task` (a built-in one) or `--scenario FILE` [default: the
    /// run's; without --run, 3m]. Given with --run, it must be the run's.
    #[command(flatten)]
    task: TaskArgs,
    /// A trained run whose saved policy plays (default: uniformly random available actions).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Which of the run's policies [default: goal; a baseline run's (IPPO, MAPPO, QMIX) only
    /// policy, explore]; the `-best` ones as they were at their best greedy test.
    #[arg(long, value_enum)]
    policy: Option<export::Which>,
    /// Seed of the episode (reset, goal draw, random actions).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output: FILE.gif (one frame per step) or FILE.png (a strip of --strip frames).
    #[arg(long, default_value = "episode.gif")]
    out: PathBuf,
    /// Milliseconds per GIF frame, 10 to 655,350 (a GIF's delay is whole centiseconds, at
    /// most 65,535; one agent step is 0.5 s of game time).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u32).range(
        *host_trainer::render::FRAME_MS.start() as i64..=*host_trainer::render::FRAME_MS.end() as i64))]
    frame_ms: u32,
    /// Frames of the PNG strip, evenly spaced (1 to 64).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u8).range(1..=64))]
    strip: u8,
}

#[derive(clap::Args, Debug)]
struct ExplainArgs {
    /// The run directory (`isa train --out`).
    #[arg(long)]
    run: PathBuf,
    /// Seed of the goal draw (as `isa eval`'s first episode).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the log as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// The picture of the goal's decomposition (default RUN/goal-segments.png).
    #[arg(long)]
    picture: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct PlotArgs {
    /// Groups: each a run directory or a folder of run directories (seeds), one colour each.
    #[arg(required = true)]
    groups: Vec<PathBuf>,
    /// Output PNG.
    #[arg(long, default_value = "curves.png")]
    out: PathBuf,
    /// Chart title.
    #[arg(long, default_value = "ISA: greedy test success rate")]
    title: String,
    /// Running mean over this many tests per run (1: raw).
    #[arg(long, default_value_t = 10)]
    smooth: usize,
}

#[derive(clap::Args, Debug)]
struct EvalArgs {
    /// The run directory (`isa train --out`).
    #[arg(long)]
    run: PathBuf,
    /// Which policy [default: goal; a baseline run's (IPPO, MAPPO, QMIX) only policy,
    /// explore]; the `-best` ones as they were at their best greedy test.
    #[arg(long, value_enum)]
    policy: Option<export::Which>,
    /// Episodes (at least 1).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    episodes: u64,
    /// Seed of the goal draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct ExportArgs {
    /// The run directory (`isa train --out`).
    #[arg(long)]
    run: PathBuf,
    /// Which policy: the goal-conditioned one (phase C) or the exploration one (phase B),
    /// at the end or (`-best`) at its best greedy test [default: goal; a baseline run's
    /// (IPPO, MAPPO, QMIX) only policy, explore].
    #[arg(long, value_enum)]
    policy: Option<export::Which>,
    /// Output file (default: RUN/policy-NAME.isa, NAME the policy's, e.g. policy-goal.isa;
    /// with --quantize, RUN/policy-NAME-int8.isa).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Quantise: `int8` writes format version 3 (int8 weights, integer forward pass),
    /// calibrated on the policy's own greedy episodes.
    #[arg(long, value_enum)]
    quantize: Option<Quantize>,
    /// With --quantize: calibration episodes (seeds 0, 1, ...).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    calibration_episodes: u64,
}

/// `isa export --quantize`'s number formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Quantize {
    /// int8 weights per output row, int16 activations, int32 accumulators.
    Int8,
}

#[derive(clap::Args, Debug)]
struct BenchArgs {
    /// The task: `--task` or `--scenario FILE` [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Rounds to measure (the figures are medians).
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// TOML file whose keys override the task's preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
    /// Threads of the PPO update [default: this machine's cores]; several (`1,2`) time the
    /// update with each, side by side in every round, and give the speed-up.
    #[arg(long, value_delimiter = ',', value_parser = at_least_one())]
    threads: Vec<usize>,
}

#[derive(clap::Args, Debug)]
struct TrainArgs {
    /// The task: `--task` or `--scenario FILE` (whose text and hash the run records) [default:
    /// navigation; with --resume, the checkpoint's, which a given one must match].
    #[command(flatten)]
    task: TaskArgs,
    /// Seed of everything random in the run [default: 0; with --resume, the checkpoint's].
    #[arg(long, conflicts_with = "seeds")]
    seed: Option<u64>,
    /// Several seeds, one run each into OUT/seed-{s}: `0..5` (0 to 4), `0..=4`, or `0,3,7`.
    #[arg(long)]
    seeds: Option<String>,
    /// With `--seeds`: runs at a time.
    #[arg(long, default_value_t = 1, requires = "seeds", value_parser = at_least_one())]
    jobs: usize,
    /// Threads of each run's PPO update [default: this machine's cores, shared out among
    /// the --jobs]. The results are the same, bit for bit, for any number.
    #[arg(long, value_parser = at_least_one())]
    threads: Option<usize>,
    /// The algorithm: ISA, or a baseline on the team reward alone: IPPO (ISA's learner),
    /// MAPPO (the same learner with a centralised critic on the global state, the agent's
    /// observation and its id) or QMIX (pymarl2's: GRU Q-networks, the monotonic mixer, a
    /// replay buffer; its keys are the `[qmix]` table of `--config`).
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// An ablation of ISA (the spec's section 6).
    #[arg(long, value_enum)]
    ablation: Option<Ablation>,
    /// Env-step budget (default: the preset's 2,100,000), every phase counted; 1 to 10^12.
    #[arg(long, value_parser = steps_range())]
    steps: Option<usize>,
    /// TOML file whose keys override the task's preset (an unknown key is an error).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run directory (default: runs/{task}__{method}__{seed}__{unix time}); with `--seeds`, the
    /// folder of the seeds' runs.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar (for logs and CI).
    #[arg(long)]
    no_progress: bool,
    /// Also write RUN/updates.jsonl: one JSON line per PPO update with what it computed
    /// before its epochs (the value normaliser, each buffered episode's rewards, values,
    /// returns and advantages per agent, the update's losses). The results are the same.
    #[arg(long)]
    update_log: bool,
    /// Env steps between checkpoints (RUN/checkpoint.safetensors, also written when the budget
    /// is spent); 0: none.
    #[arg(long, value_name = "STEPS", default_value_t = train::DEFAULT_CHECKPOINT_EVERY)]
    checkpoint_every: usize,
    /// Continue the stopped run in DIR from its checkpoint. Its task, seed and configuration
    /// come from the checkpoint; a flag that says otherwise is refused. It ends with the
    /// metrics of the uninterrupted run.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// The memory the run may take: a configuration whose estimate (networks, episode
    /// buffer, update tapes, scope phase) is larger is refused before it starts [default: this
    /// machine's memory]. Bytes, or with K, M, G or T (binary): `8G`, `512M`.
    #[arg(long, value_name = "SIZE", value_parser = host_trainer::memory::parse_size)]
    max_memory: Option<u64>,
    /// For tests: stop with an error at the first loop boundary at or after this env step.
    #[arg(long, hide = true)]
    stop_at: Option<usize>,
}

#[derive(clap::Args, Debug)]
struct ScopeArgs {
    /// The task: `--task` or `--scenario FILE` [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// Number of agents (default: the paper's, 7 for navigation and unlock, 3 for shooting).
    #[arg(long)]
    agents: Option<usize>,
    /// Seed of the random interaction.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Threshold: a dimension is in D(a) when its score is above it (default 0.3 for the
    /// normalised scores, 0.25 nats for `mi`).
    #[arg(long, allow_negative_numbers = true)]
    delta: Option<f32>,
    /// Minimum transitions collected per agent (default: the task's preset, 2,000; at most
    /// 1,000,000, and at most 512 distinct contexts per agent).
    #[arg(long)]
    transitions: Option<usize>,
    /// Episodes that share one draw of the other agents' fixed actions (default 8, the
    /// reference's 8 parallel environments; 1 draws afresh every episode).
    #[arg(long)]
    episodes_per_draw: Option<usize>,
    /// The score thresholded into the sets.
    #[arg(long, value_enum, default_value_t = Scoring::Conditioned)]
    scoring: Scoring,
    /// Write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the score heat maps (conditioned beside pooled) into this PNG file.
    #[arg(long)]
    heatmap: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct ReplayArgs {
    /// The task: `--task` or `--scenario FILE` (one is needed).
    #[command(flatten)]
    task: TaskArgs,
    /// Number of agents (default: the paper's).
    #[arg(long)]
    agents: Option<usize>,
    /// Seed of episode 0; episode k is reset with seed + k (as `isa eval` draws episode k
    /// with k), printed in its first output line.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn run_scope(args: ScopeArgs) -> Result<()> {
    let task = args.task.spec(Some(TaskId::Navigation))?;
    let preset = task.scope_preset();
    let env = make_task(&task, args.agents)?;
    let cfg = ScopeConfig {
        task,
        agents: isa_core::env::MultiAgentEnv::n_agents(&env),
        seed: args.seed,
        delta: args.delta.unwrap_or(args.scoring.default_delta()),
        transitions: args.transitions.unwrap_or(preset.transitions),
        episodes_per_draw: args.episodes_per_draw.unwrap_or(preset.episodes_per_draw),
        scoring: args.scoring,
        w_bin: preset.w_bin,
        windows: preset.windows,
    };
    cfg.validate()?;
    let mut env = env;
    let t0 = Instant::now();
    let data = scope::collect(&mut env, &cfg)?;
    let t1 = Instant::now();
    let report = scope::analyse(&data, &cfg)?;
    let t2 = Instant::now();
    let stdout = io::stdout();
    let mut out = stdout.lock();
    report.print(&mut out)?;
    writeln!(
        out,
        "collected in {:.1} ms, scored in {:.2} ms",
        (t1 - t0).as_secs_f64() * 1e3,
        (t2 - t1).as_secs_f64() * 1e3
    )?;
    if let Some(path) = &args.json {
        host_trainer::atomic::write_json(path, &report)?;
        writeln!(out, "report written to {}", path.display())?;
    }
    if let Some(path) = &args.heatmap {
        heatmap::draw(&report, path)?;
        writeln!(out, "heat maps drawn to {}", path.display())?;
    }
    Ok(())
}

fn run_replay(args: ReplayArgs) -> Result<()> {
    let mut env = make_task(args.task.spec(None)?, args.agents)?;
    let stdin = io::stdin();
    let stdout = io::stdout();
    Ok(replay::run(
        &mut env,
        args.seed,
        stdin.lock(),
        stdout.lock(),
    )?)
}

/// Ctrl-C (or SIGTERM, SIGHUP): every run checkpoints at its next loop boundary and stops,
/// losing no work; a second one quits at once.
fn on_interrupt_checkpoint() -> Result<()> {
    ctrlc::set_handler(|| {
        if train::checkpoint::interrupted() {
            std::process::exit(130);
        }
        train::checkpoint::interrupt();
        eprintln!(
            "\ninterrupted: writing a checkpoint at the next loop boundary, then stopping \
             (interrupt again to quit at once)"
        );
    })
    .context("installing the Ctrl-C handler")
}

fn run_train(args: TrainArgs) -> Result<()> {
    on_interrupt_checkpoint()?;
    let given = args.task.spec_if_given()?;
    // A resumed run is what its checkpoint says it is, unless a flag says otherwise (and
    // then the checkpoint is refused, naming what differs).
    let seeds = args
        .seeds
        .as_deref()
        .map(host_trainer::seeds::parse_seeds)
        .transpose()?;
    let saved = match (&args.resume, &seeds) {
        (Some(dir), None) => Some(train::checkpoint::RunOf::read(dir)?),
        // A sweep: any seed's readable checkpoint gives the task and the configuration (a
        // damaged one fails its own seed only, when that seed resumes).
        (Some(dir), Some(seeds)) => {
            let found = seeds
                .iter()
                .map(|&s| host_trainer::seeds::seed_dir(dir, s))
                .filter(|d| d.join(train::CHECKPOINT).exists())
                .find_map(|d| train::checkpoint::RunOf::read(&d).ok());
            if found.is_none() && given.is_none() {
                anyhow::bail!(
                    "no seed folder of {} holds a readable checkpoint, so nothing says which \
                     run this sweep is: give its --task (and its other options) to start \
                     the seeds afresh",
                    dir.display()
                );
            }
            found
        }
        (None, _) => None,
    };
    // A task given with --resume that is not the checkpoint's is refused with the checkpoint
    // (`Saved::read`), naming both.
    let task = given
        .or(saved.as_ref().map(|s| s.task.clone()))
        .unwrap_or(TaskId::Navigation.into());
    let seed = args.seed.or(saved.as_ref().map(|s| s.seed)).unwrap_or(0);
    // A --config file is laid over the checkpoint's configuration when resuming (so that
    // keys agreeing with the checkpoint pass), else over the task's preset; the flags over
    // both.
    let flags = config::Overrides {
        total_steps: args.steps,
        algo: args.algo,
        ablation: args.ablation,
    };
    let checkpoint = saved.as_ref().map(|s| (&s.task, &s.config));
    let config = config::resolve(&task, checkpoint, args.config.as_deref(), &flags)?;
    if let Some(w) = args
        .config
        .as_deref()
        .and_then(|p| config::unread_keys(p, config.algo))
    {
        eprintln!("warning: {w}");
    }
    let at_once = seeds.as_ref().map_or(1, |s| args.jobs.clamp(1, s.len()));
    host_trainer::memory::check(&task, &config, at_once, args.max_memory)?;
    let method = config.method();
    let seed_name = match &args.seeds {
        Some(_) => "seeds".to_string(),
        None => seed.to_string(),
    };
    let out = args
        .resume
        .clone()
        .or(args.out.clone())
        .unwrap_or_else(|| train::default_run_dir(&task, &method, &seed_name));
    let opts = TrainOptions {
        task,
        seed,
        config,
        out: out.clone(),
        progress: !args.no_progress,
        shared_bars: None,
        update_log: args.update_log,
        threads: args.threads.unwrap_or_else(|| {
            let jobs = seeds.as_ref().map_or(1, |s| args.jobs.clamp(1, s.len()));
            train::default_threads(jobs)
        }),
    };
    let checkpoints = train::Checkpoints {
        every: args.checkpoint_every,
        resume: args.resume.is_some(),
        stop_at: args.stop_at,
    };
    let Some(seeds) = seeds else {
        let s = train::train_with(&opts, &checkpoints)?;
        say!("run {} ({method}):", out.display());
        return print_summary(&s, opts.config.algo);
    };
    say!(
        "{method} on {} seeds ({}), {} at a time, into {}",
        seeds.len(),
        args.seeds.as_deref().unwrap_or_default(),
        args.jobs.clamp(1, seeds.len()),
        out.display()
    );
    let outcomes = host_trainer::seeds::run(&opts, &checkpoints, &out, &seeds, args.jobs);
    report_seeds(&outcomes, &out, opts.config.algo)
}

/// Each seed's summary of a `--seeds` run into `out`, the final rates' mean and range, and an
/// error naming the seeds that failed.
fn report_seeds(
    outcomes: &[(u64, host_trainer::error::Result<train::Summary>)],
    out: &std::path::Path,
    algo: Algo,
) -> Result<()> {
    let mut failed = Vec::new();
    let mut finals = Vec::new();
    for (seed, outcome) in outcomes {
        match outcome {
            Ok(s) => {
                say!(
                    "seed {seed} ({}):",
                    host_trainer::seeds::seed_dir(out, *seed).display()
                );
                print_summary(s, algo)?;
                finals.push(s.final_success_rate);
            }
            Err(e) => {
                say!(
                    "seed {seed} {}: {e:#}",
                    host_trainer::train::checkpoint::unfinished_word()
                );
                failed.push(*seed);
            }
        }
    }
    if !finals.is_empty() {
        let mean = finals.iter().sum::<f32>() / finals.len() as f32;
        let lo = finals.iter().cloned().fold(f32::INFINITY, f32::min);
        let hi = finals.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        say!(
            "final greedy test success rate over {} seeds: mean {mean:.2}, min {lo:.2}, max {hi:.2}",
            finals.len()
        );
    }
    if !failed.is_empty() {
        anyhow::bail!(
            "{} of {} seeds {}: {failed:?}",
            failed.len(),
            outcomes.len(),
            host_trainer::train::checkpoint::unfinished_word()
        );
    }
    Ok(())
}

/// The end of one run, as `isa train` prints it.
fn print_summary(s: &train::Summary, algo: Algo) -> Result<()> {
    let share = |x: f64| 100.0 * x / s.wall_seconds.max(1e-9);
    say!(
        "  final greedy test success rate {:.2} after {} env steps in {:.1} s ({:.0} steps/s)",
        s.final_success_rate,
        s.env_steps,
        s.wall_seconds,
        s.env_steps as f64 / s.wall_seconds.max(1e-9)
    );
    let at = |x: Option<usize>| x.map_or("never".to_string(), |v| v.to_string());
    say!(
        "  first reached 0.5 at env step {}, 0.9 at {}",
        at(s.first_step_at_0_5),
        at(s.first_step_at_0_9)
    );
    if algo == Algo::Isa {
        say!(
            "  goal-conditioned phase (C) from env step {}",
            at(s.goal_phase_step)
        );
    }
    // A baseline's one policy is stored as the exploration policy's.
    let explore = if algo.is_baseline() {
        "team-reward"
    } else {
        "exploration"
    };
    for (name, best, file) in [
        (explore, s.best_explore, train::EXPLORE_BEST_POLICY),
        ("goal-conditioned", s.best_goal, train::GOAL_BEST_POLICY),
    ] {
        if let Some(b) = best {
            say!(
                "  best greedy test of the {name} policy: {:.2} at env step {} (kept as {file})",
                b.success_rate,
                b.env_step
            );
        }
    }
    say!(
        "  wall time: influence scope {:.1}%, data collection {:.1}%, credit assignment {:.1}%, \
         training {:.1}%, evaluation {:.1}%",
        share(s.time.influence_scope),
        share(s.time.data_collection),
        share(s.time.credit_assignment),
        share(s.time.training),
        share(s.time.evaluation)
    );
    Ok(())
}

fn run_bench(args: BenchArgs) -> Result<()> {
    let flags = config::Overrides::default();
    let task = args.task.spec(Some(TaskId::Navigation))?;
    let config = config::resolve(&task, None, args.config.as_deref(), &flags)?;
    host_trainer::memory::check(&task, &config, 1, None)?;
    let threads = match args.threads.is_empty() {
        true => vec![train::default_threads(1)],
        false => args.threads.clone(),
    };
    let r = train::bench(&task, args.seed, &config, args.repeats, &threads)?;
    if args.json {
        say!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    say!(
        "bench {} ({} agents, {} envs, hidden {}), medians of {} rounds:",
        r.task,
        r.agents,
        config.num_envs,
        config.hidden,
        r.repeats
    );
    say!(
        "  rollout batch: {} episodes, {} env steps in {:.1} ms",
        config.episodes_per_update,
        r.rollout_batch_steps,
        r.rollout_batch_seconds * 1e3
    );
    for (k, n) in r.threads.iter().enumerate() {
        say!(
            "  PPO update:    {} episodes ({} cells) x {} epochs on {n} thread{} in {:.1} ms: \
             {:.1} GFLOP/s{}",
            config.buffer_episodes,
            r.update_cells,
            config.update_epochs,
            if *n == 1 { "" } else { "s" },
            r.update_ms_by_threads[k],
            r.update_gflops * r.update_ms_by_threads[0] / r.update_ms_by_threads[k],
            match k {
                0 => String::new(),
                _ => format!(
                    ", {:.2}x the first (median of the rounds' ratios)",
                    r.speedup_by_threads[k]
                ),
            }
        );
    }
    say!(
        "  {} chunk{} of up to {} sequences ({} cells); {:.1}% of a one-thread update in their \
         passes: projected on 2 / 4 / 16 / 64 threads {}",
        r.chunk_cells.len(),
        if r.chunk_cells.len() == 1 { "" } else { "s" },
        config.update_chunk,
        r.update_cells,
        100.0 * r.parallel_fraction,
        r.projected_speedup
            .iter()
            .map(|(_, s)| format!("{s:.2}x"))
            .collect::<Vec<_>>()
            .join(" / ")
    );
    say!(
        "  => {:.0} env steps/s: {} steps in about {:.1} min",
        r.steps_per_second,
        config.total_steps,
        config.total_steps as f64 / r.steps_per_second / 60.0
    );
    say!(
        "     (acting and updating only, at the untrained policy's episode lengths: a run's greedy \
         tests and goal-conditioned input add to it, and so does other work on the machine)"
    );
    Ok(())
}

fn run_render(args: RenderArgs) -> Result<()> {
    let policy = match (&args.run, args.policy) {
        (_, Some(p)) => p,
        (Some(run), None) => export::default_policy(run),
        (None, None) => export::Which::Goal,
    };
    let r = host_trainer::render::render(&host_trainer::render::RenderOptions {
        task: args.task.spec_if_given()?,
        run: args.run,
        policy,
        seed: args.seed,
        out: args.out.clone(),
        frame_ms: args.frame_ms,
        strip: usize::from(args.strip),
    })?;
    let outcome = if r.won {
        "won"
    } else if r.alive.0 == 0 {
        "lost"
    } else {
        "time-out"
    };
    say!(
        "{}: {} steps played by {} ({outcome}, allies {} / enemies {} alive, team return {}); \
         {} frames drawn to {}",
        r.task,
        r.steps,
        r.player,
        r.alive.0,
        r.alive.1,
        r.team_return,
        r.frames,
        args.out.display()
    );
    Ok(())
}

fn run_explain(args: ExplainArgs) -> Result<()> {
    let e = host_trainer::explain::explain(&args.run, args.seed)?;
    say!(
        "{} episode, goal {:?}: {} after {} steps",
        e.task,
        e.goal,
        if e.success { "success" } else { "no success" },
        e.team_rewards.len()
    );
    let aw = e
        .steps
        .iter()
        .map(|s| s.action.len())
        .max()
        .unwrap_or(0)
        .max(6);
    say!(
        "step agent {:<aw$} D^c    R^c   a1*R^(i-c)    R_i",
        "action"
    );
    // A part that rounds to zero prints as +0.000, never -0.000 (alpha_1 = 0 times a
    // negative special part is a negative zero).
    let z = |x: f32| if x.abs() < 5e-4 { 0.0 } else { x };
    for s in &e.steps {
        say!(
            "{:>4} {:>5} {:<aw$} {:<4} {:>+7.3}{} {:>+10.3} {:>+7.3}",
            s.step,
            s.agent,
            s.action,
            if s.touches_common { "yes" } else { "no" },
            z(s.common),
            if s.gated { "*" } else { " " },
            z(s.special),
            z(s.credit)
        );
    }
    say!("(* the common part was withheld: the action cannot move D^c)");
    let picture = args
        .picture
        .unwrap_or_else(|| args.run.join("goal-segments.png"));
    host_trainer::explain::draw_goal(&e, &picture)?;
    say!("goal segments: {}", picture.display());
    if let Some(path) = args.json {
        host_trainer::atomic::write_json(&path, &e)?;
    }
    Ok(())
}

fn run_plot(args: PlotArgs) -> Result<()> {
    let groups = host_trainer::plot::draw(&args.groups, &args.title, args.smooth, &args.out)?;
    let what: Vec<String> = groups
        .iter()
        .map(|(label, n)| format!("{label} ({n} run{})", if *n == 1 { "" } else { "s" }))
        .collect();
    say!("{}: {}", args.out.display(), what.join(", "));
    say!("\n{}", host_trainer::plot::table(&args.groups)?);
    Ok(())
}

fn run_eval(args: EvalArgs) -> Result<()> {
    let policy = args
        .policy
        .unwrap_or_else(|| export::default_policy(&args.run));
    let r = host_trainer::eval::eval(&args.run, policy, args.episodes, args.seed)?;
    if args.json {
        say!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        say!(
            "{}: {} policy, {} greedy episodes (seed {}): success rate {:.3}, mean return \
             {:.2}, mean length {:.1}",
            args.run.display(),
            policy.name(),
            r.episodes,
            args.seed,
            r.success_rate(),
            r.mean_return,
            r.mean_steps
        );
    }
    Ok(())
}

/// The int8 file of the f32 policy file `bytes` of `task` (calibrated on `episodes` of its
/// episodes), and its agreement with the f32 policy on 256 held-out episodes.
fn quantize_int8(
    bytes: &[u8],
    task: &host_trainer::task::TaskSpec,
    episodes: u64,
) -> Result<(Vec<u8>, firmware_sim::quantize::Agreement)> {
    use firmware_sim::quantize::{agreement, quantize, HELD_OUT};
    let file = isa_core::policy::PolicyFile::parse(bytes).context("the exported file")?;
    let q = quantize(&file, task.def(), episodes, 0).context("quantising")?;
    let qf = isa_core::policy::quant::QuantFile::parse(&q).context("the quantised file")?;
    let a = agreement(&file, &qf, task.def(), HELD_OUT, 256, 0).context("the agreement check")?;
    Ok((q, a))
}

fn run_export(args: ExportArgs) -> Result<()> {
    let policy = args
        .policy
        .unwrap_or_else(|| export::default_policy(&args.run));
    let (h, mut bytes) = export::export(&args.run, policy)?;
    let default_out = args.out.is_none();
    let mut out = args
        .out
        .unwrap_or_else(|| export::default_out(&args.run, policy));
    if let Some(Quantize::Int8) = args.quantize {
        let task = export::RunScopes::read(&args.run)?.task;
        let (q, agree) = quantize_int8(&bytes, &task, args.calibration_episodes)?;
        say!(
            "int8: calibrated on {} episodes; greedy actions agree with f32 on {} of {} \
             decisions ({:.2}%) of {} held-out episodes (`firmware-sim agree`)",
            args.calibration_episodes,
            agree.agreed,
            agree.decisions,
            100.0 * agree.rate(),
            agree.episodes
        );
        bytes = q;
        if default_out {
            out = args.run.join(format!("policy-{}-int8.isa", policy.name()));
        }
    }
    host_trainer::atomic::write(&out, &bytes)?;
    say!(
        "{}: {:?} policy of {}, {} agents, input {}, hidden {}, {} actions, goal {}, \
         {} stored goals, {} parameters, {} bytes",
        out.display(),
        h.kind,
        h.task,
        h.n_agents,
        h.input,
        h.hidden,
        h.n_actions,
        h.goal_len,
        h.n_goals,
        h.param_count(),
        bytes.len()
    );
    Ok(())
}

/// Whether `e` comes from writing to a closed pipe (`isa scope | head`): not a failure. The
/// write failed here (an `io::Error` in the chain) or in the library (its `Error`'s own test).
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            || c.downcast_ref::<host_trainer::Error>()
                .is_some_and(host_trainer::Error::is_broken_pipe)
    })
}

fn main() -> ExitCode {
    // candle on tensors this small is several times slower on two threads than on one (see
    // the README); make one thread the default. Set before any thread exists.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print to stdout and succeed.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            // clap quotes the bad value whole: cut it as every other echo is.
            eprint!(
                "{}",
                host_trainer::error::cut_echoes(&e.render().to_string())
            );
            return ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    };
    let result = match cli.command {
        Command::Scope(args) => run_scope(args),
        Command::Replay(args) => run_replay(args),
        Command::Train(args) => run_train(args),
        Command::Bench(args) => run_bench(args),
        Command::Export(args) => run_export(args),
        Command::Eval(args) => run_eval(args),
        Command::Plot(args) => run_plot(args),
        Command::Explain(args) => run_explain(args),
        Command::Render(args) => run_render(args),
        Command::Scripted(args) => {
            host_trainer::scripted::run_cli(&args, &mut io::stdout().lock()).map_err(Into::into)
        }
        Command::Sweep(args) => sweep_cli::run_sweep(args),
        Command::Report(args) => sweep_cli::run_report(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            // A quoted 10 MB value or line is cut to an excerpt with its length.
            eprintln!(
                "error: {}",
                host_trainer::error::cut_echoes(&format!("{e:#}"))
            );
            ExitCode::FAILURE
        }
    }
}
