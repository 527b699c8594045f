//! `isa scripted`: the core's scripted team policies (`isa_core::scripted`) played for many
//! episodes, reported as a win (success) rate with its 95% Wilson interval, the mean episode
//! length, the allies alive at the end (a skirmish) and the share of time-outs; and
//! [`table`], every built-in task against every policy that plays it, the yardstick table
//! of isa-core's README.
//!
//! Episode `k` of a run of seed `S` is [`isa_core::scripted::play_episode`] with seed
//! `S + k`: the task is reset with it (as `isa eval` and `firmware-sim` reset episode `k`
//! with `k`, so seed 0 plays their episodes) and so is every agent's random stream.

use std::fmt::Write as _;

use isa_core::env::MultiAgentEnv;
use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
use isa_core::skirmish::Skirmish;
use isa_core::task::{Task, TaskId};
use serde::Serialize;

use crate::error::{bail, Result};
use crate::scenario_file::TaskArgsExt as _;
use crate::task::make_task;

/// The standard normal quantile of 0.975 (`scipy.stats.norm.ppf(0.975)`), the z of a
/// two-sided 95% interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// What `isa scripted` measured (`--json` prints it as is).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScriptedReport {
    /// The task's name (a built-in task's, or the scenario file's `name`).
    pub task: String,
    /// The policy.
    pub policy: String,
    /// A skirmish's `auto_acquire` setting as played; `None` on a grid task.
    pub auto_acquire: Option<bool>,
    /// Episodes played.
    pub episodes: u64,
    /// The seed of episode 0 (episode `k` has seed + k).
    pub seed: u64,
    /// Episodes won (succeeded).
    pub wins: u64,
    /// Wins / episodes.
    pub win_rate: f64,
    /// The 95% Wilson score interval of the win rate, `[low, high]` ([`wilson_interval`]).
    pub win_rate_ci95: [f64; 2],
    /// Mean episode length, in steps.
    pub mean_length: f64,
    /// Mean allies alive at the end of an episode (a skirmish; `None` on a grid task).
    pub allies_alive: Option<f64>,
    /// Share of episodes that ended at the step limit rather than in a win or a defeat.
    pub timeouts: f64,
}

/// The Wilson score interval of `successes` in `n` trials at the normal quantile `z`:
/// `(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)` with `p = successes / n`; the
/// lower bound of 0 successes is exactly 0 and the upper of n exactly 1 (as statsmodels
/// gives them; the formula leaves a rounding hair). Unlike the normal (Wald) interval it
/// stays inside [0, 1] and is not empty at 0 or n successes. `n = 0` gives `[0, 1]`.
pub fn wilson_interval(successes: u64, n: u64, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = p + z2 / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    let d = 1.0 + z2 / n;
    // At 0 (n) successes the lower (upper) bound is exactly 0 (1); rounding leaves a hair.
    let lo = if k == 0.0 { 0.0 } else { (centre - half) / d };
    let hi = if k == n { 1.0 } else { (centre + half) / d };
    [lo.clamp(0.0, 1.0), hi.clamp(0.0, 1.0)]
}

/// Plays `episodes` episodes of `env` with every agent on `policy` (episode `k` of seed
/// `seed + k`) and reports them. Fails if the policy does not play the task or `episodes`
/// is 0.
pub fn evaluate(
    env: &mut Task,
    policy: ScriptedPolicy,
    episodes: u64,
    seed: u64,
) -> Result<ScriptedReport> {
    if episodes == 0 {
        bail!("a scripted run needs at least one episode");
    }
    let layout = Layout::of_task(env);
    let mut team = (0..env.n_agents())
        .map(|i| ScriptedAgent::new(policy, layout, i))
        .collect::<Result<Vec<_>, _>>()?;
    let (mut wins, mut steps, mut alive, mut timeouts) = (0u64, 0u64, 0u64, 0u64);
    for k in 0..episodes {
        let out = play_episode(env, &mut team, seed.wrapping_add(k))?;
        wins += out.won as u64;
        steps += out.steps as u64;
        alive += out.allies_alive.unwrap_or(0) as u64;
        timeouts += out.timed_out as u64;
    }
    let (task, auto_acquire) = match env {
        Task::Grid(g) => (g.kind().name().to_string(), None),
        Task::Skirmish(s) => (
            s.scenario().name().to_string(),
            Some(s.scenario().auto_acquire()),
        ),
    };
    let n = episodes as f64;
    Ok(ScriptedReport {
        task,
        policy: policy.name().to_string(),
        auto_acquire,
        episodes,
        seed,
        wins,
        win_rate: wins as f64 / n,
        win_rate_ci95: wilson_interval(wins, episodes, Z_95),
        mean_length: steps as f64 / n,
        allies_alive: auto_acquire.map(|_| alive as f64 / n),
        timeouts: timeouts as f64 / n,
    })
}

/// `task` (a skirmish with `auto_acquire` as given, `None` keeping the scenario's) as
/// `isa scripted` plays it.
pub fn with_auto_acquire(task: Task, auto_acquire: Option<bool>) -> Result<Task> {
    match (task, auto_acquire) {
        (Task::Skirmish(s), Some(on)) => Ok(Task::Skirmish(Skirmish::new(
            &s.scenario().with_auto_acquire(on),
            s.options(),
        ))),
        (Task::Grid(_), Some(_)) => {
            bail!("--auto-acquire is a skirmish option; a grid task has no such setting")
        }
        (task, None) => Ok(task),
    }
}

/// The policies that play `task`, in [`ScriptedPolicy::ALL`]'s order.
pub fn policies_for(task: TaskId) -> Vec<ScriptedPolicy> {
    ScriptedPolicy::ALL
        .into_iter()
        .filter(|p| {
            if task.is_skirmish() {
                p.plays_skirmish()
            } else {
                p.plays_grid()
            }
        })
        .collect()
}

/// One line of [`table`]: `| task | policy | auto_acquire | win rate [interval] | length |
/// allies alive | time-outs |`.
fn row(r: &ScriptedReport) -> String {
    let opt = |x: Option<String>| x.unwrap_or_else(|| "-".to_string());
    format!(
        "| {} | {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} | {} | {:.1}% |",
        r.task,
        r.policy,
        opt(r
            .auto_acquire
            .map(|on| if on { "on" } else { "off" }.to_string())),
        r.win_rate,
        r.win_rate_ci95[0],
        r.win_rate_ci95[1],
        r.mean_length,
        opt(r.allies_alive.map(|a| format!("{a:.2}"))),
        100.0 * r.timeouts
    )
}

/// The yardstick table (markdown): every built-in task, in [`TaskId::ALL`]'s order,
/// against every policy that plays it, `episodes` episodes each from seed `seed`; a skirmish
/// both with `auto_acquire` off (the presets') and on. What `isa scripted --all` prints.
pub fn table(episodes: u64, seed: u64) -> Result<(String, Vec<ScriptedReport>)> {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| task | policy | auto_acquire | win rate [95% Wilson] | mean length | allies alive | time-outs |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- |");
    let mut reports = Vec::new();
    for task in TaskId::ALL {
        let settings: &[Option<bool>] = if task.is_skirmish() {
            &[Some(false), Some(true)]
        } else {
            &[None]
        };
        for &auto in settings {
            for policy in policies_for(task) {
                let mut env = with_auto_acquire(make_task(task, None)?, auto)?;
                let r = evaluate(&mut env, policy, episodes, seed)?;
                let _ = writeln!(out, "{}", row(&r));
                reports.push(r);
            }
        }
    }
    Ok((out, reports))
}

/// On or off (`--auto-acquire`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    /// On.
    On,
    /// Off.
    Off,
}

/// A scripted policy by its command-line name (`random`, `stand`, `attack-nearest`,
/// `focus-fire`, `greedy`).
fn parse_policy(name: &str) -> std::result::Result<ScriptedPolicy, String> {
    ScriptedPolicy::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = ScriptedPolicy::ALL.map(ScriptedPolicy::name).to_vec();
        format!("unknown policy `{name}` (known: {})", known.join(", "))
    })
}

/// `isa scripted`'s arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct ScriptedArgs {
    #[command(flatten)]
    pub task: crate::scenario_file::TaskArgs,
    /// The team policy: random, stand, attack-nearest, focus-fire (skirmish), greedy (grid:
    /// walk to the nearest free target).
    #[arg(long, value_parser = parse_policy, required_unless_present = "all")]
    pub policy: Option<ScriptedPolicy>,
    /// Episodes (at least 1).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub episodes: u64,
    /// Seed of episode 0; episode k has seed + k (task reset and the agents' random draws).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A skirmish's auto_acquire (an ally on stop fires at enemies in its reach, as in
    /// StarCraft) [default: the scenario's; every built-in scenario's is off].
    #[arg(long, value_enum)]
    pub auto_acquire: Option<Switch>,
    /// Every built-in task against every policy that plays it (a skirmish with
    /// auto_acquire off and on), as a markdown table: isa-core's README table.
    #[arg(long, conflicts_with_all = ["task", "scenario", "policy", "auto_acquire"])]
    pub all: bool,
    /// Print the figures as JSON (with --all, an array of them).
    #[arg(long)]
    pub json: bool,
}

/// Runs `isa scripted` with `args`, printing to `out`.
pub fn run_cli(args: &ScriptedArgs, out: &mut impl std::io::Write) -> Result<()> {
    if args.all {
        let (text, reports) = table(args.episodes, args.seed)?;
        if args.json {
            writeln!(out, "{}", serde_json::to_string_pretty(&reports)?)?;
        } else {
            write!(out, "{text}")?;
        }
        return Ok(());
    }
    let Some(policy) = args.policy else {
        bail!("name the policy: --policy random|stand|attack-nearest|focus-fire|greedy");
    };
    let auto = args.auto_acquire.map(|s| s == Switch::On);
    let mut env = with_auto_acquire(args.task.build(None)?, auto)?;
    let r = evaluate(&mut env, policy, args.episodes, args.seed)?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
        return Ok(());
    }
    let setting = match r.auto_acquire {
        Some(on) => format!(" (auto_acquire {})", if on { "on" } else { "off" }),
        None => String::new(),
    };
    let alive = match r.allies_alive {
        Some(a) => format!(", allies alive at the end {a:.2}"),
        None => String::new(),
    };
    writeln!(
        out,
        "{} {}{setting}, {} episodes from seed {}: win rate {:.3} ({} of {}; 95% Wilson \
         interval [{:.3}, {:.3}]), mean length {:.1} steps{alive}, time-outs {:.1}%",
        r.task,
        r.policy,
        r.episodes,
        r.seed,
        r.win_rate,
        r.wins,
        r.episodes,
        r.win_rate_ci95[0],
        r.win_rate_ci95[1],
        r.mean_length,
        100.0 * r.timeouts
    )?;
    Ok(())
}
