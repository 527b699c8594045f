//! `firmware-sim`: run an exported policy decentralised, one node per agent.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use firmware_sim::cli::{cut_echoes, policy_parser, TaskArgs, TaskArgsError};
use firmware_sim::link::Faults;
use firmware_sim::node::AnyFile;
use firmware_sim::quantize::{agreement, quantize, HELD_OUT};
use firmware_sim::world::{centralised, run, run_scripted, Report, RunConfig, RunError};
use isa_core::policy::{PolicyError, PolicyFile};
use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
use isa_core::task::TaskId;

#[derive(Parser, Debug)]
#[command(name = "firmware-sim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Play episodes with one node per agent over faulty links; report success and costs.
    Run(RunArgs),
    /// The success rate against the message drop rate (a table).
    Sweep(SweepArgs),
    /// Record one agent's decisions in centralised episodes (for the target's parity check).
    Trace(TraceArgs),
    /// Play a built-in scripted team policy (isa-core's) with one node per agent.
    Scripted(ScriptedArgs),
    /// Quantise an f32 policy file to int8 (format version 3), calibrated on its own
    /// greedy episodes.
    Quantize(QuantizeArgs),
    /// How often two files of the same policy (f32 and int8) choose the same greedy action,
    /// along the first one's episodes.
    Agree(AgreeArgs),
}

#[derive(clap::Args, Debug)]
struct ScriptedArgs {
    /// The task: `--task` (a grid task or a built-in skirmish scenario) or `--scenario FILE`
    /// [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// The policy: random, stand, attack-nearest, focus-fire (skirmish), greedy (grid).
    #[arg(long, value_parser = policy_parser())]
    policy: ScriptedPolicy,
    /// Episodes (at least 1).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    episodes: u64,
    /// Seed of episode 0 (episode k: seed + k, as `isa scripted`) and of the faults.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    faults: FaultArgs,
}

#[derive(clap::Args, Debug)]
struct QuantizeArgs {
    /// The f32 policy file (`isa export`).
    #[arg(long)]
    policy: PathBuf,
    /// The task (must be the policy's): `--task` or `--scenario FILE` [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// Calibration episodes (seeds 0, 1, ...).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    calibration: u64,
    /// Seed of the calibration's goal draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args, Debug)]
struct AgreeArgs {
    /// The reference policy file (f32), whose greedy actions the episodes follow.
    #[arg(long)]
    policy: PathBuf,
    /// The other file of the same policy (int8).
    #[arg(long)]
    quantized: PathBuf,
    /// The task (must be the policies'): `--task` or `--scenario FILE` [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// Episodes (at least 1).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    episodes: u64,
    /// Seed of the first episode (the default is far from the calibration's).
    #[arg(long, default_value_t = HELD_OUT)]
    first: u64,
    /// Seed of the goal draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args, Debug)]
struct TraceArgs {
    #[command(flatten)]
    common: Common,
    /// The agent.
    #[arg(long, default_value_t = 0)]
    agent: usize,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args, Debug)]
struct Common {
    /// The policy file (`isa export`).
    #[arg(long)]
    policy: PathBuf,
    /// The task (must be the policy's): `--task` (a grid task or a built-in skirmish
    /// scenario) or `--scenario FILE` (a policy of another file, or of another version of it,
    /// is refused naming both) [default: navigation].
    #[command(flatten)]
    task: TaskArgs,
    /// Episodes (at least 1).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    episodes: u64,
    /// Seed of the goal draws and of the faults.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args, Debug)]
struct FaultArgs {
    /// Chance that a message is lost.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    drop: f32,
    /// Chance that a message is delayed by 1 to --max-delay steps.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    delay: f32,
    /// Longest delay, in steps.
    #[arg(long, default_value_t = 0)]
    max_delay: u32,
    /// Chance that a message is delivered twice.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    duplicate: f32,
    /// Chance per node and step of a restart (recurrent state lost).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    restart: f32,
}

impl FaultArgs {
    fn faults(&self) -> Faults {
        Faults {
            drop: self.drop,
            delay: self.delay,
            max_delay: self.max_delay,
            duplicate: self.duplicate,
            restart: self.restart,
        }
    }
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    faults: FaultArgs,
}

#[derive(clap::Args, Debug)]
struct SweepArgs {
    #[command(flatten)]
    common: Common,
    /// Drop rates to try, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,0.05,0.1,0.2,0.3,0.5",
        allow_negative_numbers = true
    )]
    drops: Vec<f32>,
}

/// `writeln!` into the output string (written to stdout at the end, so that a closed pipe
/// is not a panic).
macro_rules! say {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}

/// What a command failed on: a file, or the run (whose errors hold the core's).
#[derive(Debug)]
enum CliError {
    /// Reading (`action` "reading") or writing a file.
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    /// A policy file does not parse.
    Parse {
        path: PathBuf,
        error: Box<PolicyError>,
    },
    /// The run, the calibration, the trace or the agreement check.
    Run(Box<RunError>),
    /// The `--scenario` file could not be read or does not parse.
    Task(TaskArgsError),
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::Io {
                action,
                path,
                error,
            } => write!(f, "{action} {}: {error}", path.display()),
            CliError::Parse { path, error } => write!(f, "{}: {error}", path.display()),
            CliError::Run(e) => write!(f, "{e}"),
            CliError::Task(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for CliError {}

impl<E> From<E> for CliError
where
    RunError: From<E>,
{
    fn from(e: E) -> Self {
        CliError::Run(Box::new(RunError::from(e)))
    }
}

/// The task `args` name, navigation when they name none.
fn task_of(args: &TaskArgs) -> Result<isa_core::task::TaskDef, CliError> {
    args.def(TaskId::Navigation).map_err(CliError::Task)
}

fn read(path: &Path) -> Result<Vec<u8>, CliError> {
    std::fs::read(path).map_err(|error| CliError::Io {
        action: "reading",
        path: path.to_path_buf(),
        error,
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    std::fs::write(path, bytes).map_err(|error| CliError::Io {
        action: "writing",
        path: path.to_path_buf(),
        error,
    })
}

/// `parse` of the file at `path`, an error naming the file.
fn parse<'a, T>(
    path: &Path,
    bytes: &'a [u8],
    parse: impl FnOnce(&'a [u8]) -> Result<T, PolicyError>,
) -> Result<T, CliError> {
    parse(bytes).map_err(|error| CliError::Parse {
        path: path.to_path_buf(),
        error: Box::new(error),
    })
}

fn print_report(out: &mut String, r: &Report) {
    say!(
        out,
        "  success rate {:.3} ({} of {} episodes), mean return {:.2}, mean length {:.1} steps",
        r.success_rate(),
        r.successes,
        r.episodes,
        r.mean_return,
        r.mean_steps
    );
    say!(
        out,
        "  links: {} observations sent, {} dropped, {} delayed, {} duplicated; {} actions \
         sent, {} dropped; stay applied for {} of {} agent-steps",
        r.down.sent,
        r.down.dropped,
        r.down.delayed,
        r.down.duplicated,
        r.up.sent,
        r.up.dropped,
        r.stays,
        r.agent_steps
    );
    say!(out, "  node | state bytes (held / needed) | decisions | median ns per decision | stale | no goal | restarts");
    for n in &r.nodes {
        say!(
            out,
            "  {:>4} | {:>6} / {:<6} | {:>9} | {:>22} | {:>5} | {:>7} | {:>8}",
            n.agent,
            n.state_bytes,
            n.needed_state_bytes,
            n.decisions,
            n.median_decision_ns,
            n.stale,
            n.no_goal,
            n.restarts
        );
    }
}

/// `firmware-sim scripted`: a scripted team over the links, and the same episodes decided
/// directly.
fn scripted(out: &mut String, a: ScriptedArgs) -> Result<(), CliError> {
    let faults = a.faults.faults();
    let cfg = RunConfig {
        episodes: a.episodes,
        seed: a.seed,
        faults,
    };
    let task = task_of(&a.task)?;
    let r = run_scripted(task, a.policy, &cfg)?;
    say!(
        out,
        "scripted {} team on {}, {} nodes, faults: {}:",
        a.policy,
        task,
        r.nodes.len(),
        faults
    );
    print_report(out, &r);
    // The same episodes with every decision made directly.
    let mut env = task.build(r.nodes.len())?;
    let layout = Layout::of_task(&env);
    let mut team = (0..r.nodes.len())
        .map(|i| ScriptedAgent::new(a.policy, layout, i))
        .collect::<Result<Vec<_>, _>>()?;
    let (mut wins, mut ret, mut len) = (0u64, 0.0f64, 0u64);
    for k in 0..a.episodes {
        let o = play_episode(&mut env, &mut team, a.seed.wrapping_add(k))?;
        wins += o.won as u64;
        ret += o.team_return as f64;
        len += o.steps as u64;
    }
    let k = a.episodes as f64;
    say!(
        out,
        "  centralised reference: success rate {:.3}, mean return {:.2}, mean length {:.1}",
        wins as f64 / k,
        ret / k,
        len as f64 / k
    );
    Ok(())
}

/// `firmware-sim sweep`: the success rate against the message drop rate, as a table.
fn sweep(out: &mut String, a: SweepArgs) -> Result<(), CliError> {
    let task = task_of(&a.common.task)?;
    let bytes = read(&a.common.policy)?;
    let file = parse(&a.common.policy, &bytes, AnyFile::parse)?;
    // Every rate is checked before the table starts.
    for &drop in &a.drops {
        Faults {
            drop,
            ..Faults::NONE
        }
        .validate()?;
    }
    say!(
        out,
        "| drop rate | success rate | mean return | mean length | stays |"
    );
    say!(out, "| --- | --- | --- | --- | --- |");
    for &drop in &a.drops {
        let cfg = RunConfig {
            episodes: a.common.episodes,
            seed: a.common.seed,
            faults: Faults {
                drop,
                ..Faults::NONE
            },
        };
        let r = run(file, task, &cfg)?;
        say!(
            out,
            "| {drop:.2} | {:.3} | {:.2} | {:.1} | {:.1}% |",
            r.success_rate(),
            r.mean_return,
            r.mean_steps,
            100.0 * r.stays as f64 / r.agent_steps.max(1) as f64
        );
    }
    Ok(())
}

fn main_inner(out: &mut String, cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Scripted(a) => scripted(out, a)?,
        Command::Run(a) => {
            let task = task_of(&a.common.task)?;
            let bytes = read(&a.common.policy)?;
            let file = parse(&a.common.policy, &bytes, AnyFile::parse)?;
            let faults = a.faults.faults();
            let cfg = RunConfig {
                episodes: a.common.episodes,
                seed: a.common.seed,
                faults,
            };
            let r = run(file, task, &cfg)?;
            let h = file.header();
            say!(
                out,
                "{:?} policy of {}, {} nodes, faults: {}:",
                h.kind,
                h.task,
                h.n_agents,
                faults
            );
            print_report(out, &r);
            let (s, ret, len) = centralised(file, task, cfg.episodes, cfg.seed)?;
            say!(out,
                "  centralised reference: success rate {:.3}, mean return {ret:.2}, mean length {len:.1}",
                s as f64 / cfg.episodes.max(1) as f64
            );
        }
        Command::Trace(a) => {
            let task = task_of(&a.common.task)?;
            let bytes = read(&a.common.policy)?;
            let file = parse(&a.common.policy, &bytes, AnyFile::parse)?;
            let trace =
                firmware_sim::trace::record(file, task, a.agent, a.common.episodes, a.common.seed)?;
            write(&a.out, &trace)?;
            say!(out, "{}: {} bytes", a.out.display(), trace.len());
        }
        Command::Sweep(a) => sweep(out, a)?,
        Command::Quantize(a) => {
            let bytes = read(&a.policy)?;
            let file = parse(&a.policy, &bytes, PolicyFile::parse)?;
            let task = task_of(&a.task)?;
            let q = quantize(&file, task, a.calibration, a.seed)?;
            write(&a.out, &q)?;
            say!(
                out,
                "{}: int8 policy (format version {}), {} bytes (the f32 file: {}), calibrated on {} episodes",
                a.out.display(),
                u16::from_le_bytes([q[8], q[9]]),
                q.len(),
                bytes.len(),
                a.calibration
            );
        }
        Command::Agree(a) => {
            let (pb, qb) = (read(&a.policy)?, read(&a.quantized)?);
            let p = parse(&a.policy, &pb, AnyFile::parse)?;
            let q = parse(&a.quantized, &qb, AnyFile::parse)?;
            let task = task_of(&a.task)?;
            let r = agreement(p, q, task, a.first, a.episodes, a.seed)?;
            say!(
                out,
                "greedy actions agree on {} of {} decisions ({:.2}%), {} episodes from seed {}",
                r.agreed,
                r.decisions,
                100.0 * r.rate(),
                r.episodes,
                a.first
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print to stdout and succeed.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            // clap quotes the bad value whole: cut it to an excerpt with its length.
            eprint!("{}", cut_echoes(&e.render().to_string()));
            return ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    };
    let mut out = String::new();
    let result = main_inner(&mut out, cli);
    // A reader that went away (`| head`) is not an error of ours; any other write error is.
    if let Err(e) = std::io::Write::write_all(&mut std::io::stdout(), out.as_bytes()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("error: writing the report: {e}");
            return ExitCode::FAILURE;
        }
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", cut_echoes(&e.to_string()));
            ExitCode::FAILURE
        }
    }
}
