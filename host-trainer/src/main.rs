//! `isa`: the command-line front end of the ISA implementation.

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use host_trainer::scope::{self, ScopeConfig, Scoring};
use host_trainer::task::{make_task, TaskName};
use host_trainer::{heatmap, replay};

/// ISA (Influence Scope of Agents) for sparse-reward multi-agent reinforcement learning.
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
}

#[derive(clap::Args, Debug)]
struct ScopeArgs {
    /// The task.
    #[arg(long, value_enum, default_value_t = TaskName::Navigation)]
    task: TaskName,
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
    /// The task.
    #[arg(long, value_enum)]
    task: TaskName,
    /// Number of agents (default: the paper's).
    #[arg(long)]
    agents: Option<usize>,
}

fn run_scope(args: ScopeArgs) -> Result<()> {
    let preset = args.task.scope_preset();
    let env = make_task(args.task, args.agents)?;
    let cfg = ScopeConfig {
        task: args.task,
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
        let file =
            fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = BufWriter::new(file);
        serde_json::to_writer_pretty(&mut w, &report)?;
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        writeln!(out, "report written to {}", path.display())?;
    }
    if let Some(path) = &args.heatmap {
        heatmap::draw(&report, path)?;
        writeln!(out, "heat maps drawn to {}", path.display())?;
    }
    Ok(())
}

fn run_replay(args: ReplayArgs) -> Result<()> {
    let mut env = make_task(args.task, args.agents)?;
    let stdin = io::stdin();
    let stdout = io::stdout();
    replay::run(&mut env, stdin.lock(), stdout.lock())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Scope(args) => run_scope(args),
        Command::Replay(args) => run_replay(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
