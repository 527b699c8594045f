//! A run directory as `isa train` leaves it, built quickly for tests.

use std::path::PathBuf;

use host_trainer::ppo::Learner;
use host_trainer::scope::{self, ScopeConfig, Scoring};
use host_trainer::task::{make_task, TaskPresets};
use host_trainer::train::{EXPLORE_POLICY, GOAL_POLICY};
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::task::TaskId;

/// A run directory as `isa train` leaves it: scopes, goals, and (random) networks of hidden
/// size 12 (the grid presets') for both policies.
#[allow(dead_code)] // not every test file that includes this module uses each helper
pub fn run_dir(task: TaskId, n: usize, tag: &str) -> (PathBuf, usize) {
    run_dir_hidden(task, n, 12, tag)
}

/// [`run_dir`] with networks of `hidden` units (64: the skirmish presets').
pub fn run_dir_hidden(task: TaskId, n: usize, hidden: usize, tag: &str) -> (PathBuf, usize) {
    let dir = std::env::temp_dir().join(format!("isa-export-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = ScopeConfig {
        task: task.into(),
        agents: n,
        seed: 0,
        delta: 0.3,
        transitions: 2000,
        episodes_per_draw: 8,
        scoring: Scoring::Conditioned,
        w_bin: 0.05,
        windows: 1,
    };
    let mut env = make_task(task, Some(n)).unwrap();
    let report = scope::analyse(&scope::collect(&mut env, &cfg).unwrap(), &cfg).unwrap();
    serde_json::to_writer(
        std::fs::File::create(dir.join("scope.json")).unwrap(),
        &report,
    )
    .unwrap();
    // Goals: states reached by random play.
    let mut rng = Rng::new(4);
    let mut goals = Vec::new();
    env.reset(0);
    for _ in 0..5 {
        for _ in 0..7 {
            let acts: Vec<u8> = (0..n)
                .map(|_| rng.below(env.n_actions() as u32) as u8)
                .collect();
            if env.step(&acts).unwrap().done {
                env.reset(0);
            }
        }
        let mut s = vec![0.0; env.state_dim()];
        env.write_state(&mut s).unwrap();
        goals.push(s);
    }
    std::fs::write(
        dir.join("goals.json"),
        serde_json::to_string(&goals).unwrap(),
    )
    .unwrap();
    let mut config = host_trainer::config::TrainConfig::preset(task);
    config.agents = n;
    std::fs::write(
        dir.join("config.toml"),
        toml::to_string_pretty(&config).unwrap(),
    )
    .unwrap();
    let g = report.scopes.goal_len();
    let base = env.obs_dim() + env.n_actions() + n;
    for (file, width) in [(EXPLORE_POLICY, base), (GOAL_POLICY, base + g)] {
        let learner = Learner::new(width, hidden, env.n_actions(), 5e-4, 1e-5, &mut rng).unwrap();
        // The actor's head at gain 1 rather than 0.01, so that logits are of order 1 and the
        // greedy actions differ from step to step.
        let head = learner.actor_vars.data().lock().unwrap()["actor.head.weight"].clone();
        head.set(&(head.as_tensor() * 100.0).unwrap()).unwrap();
        learner.save(&dir.join(file)).unwrap();
    }
    (dir, g)
}

/// A run directory written by `isa train` itself on `task` with a tiny configuration: the
/// task's preset with `hidden` units, a 300-transition scope phase and a budget of `steps`
/// env steps (seconds of one core); each episode's first goal, once phase B has found one,
/// starts phase C. Returns the directory.
/// A run of `steps` env steps that takes seconds: `agents` agents, 2 environments, updates
/// of 4 episodes in 1 epoch, hidden size 4, 300 scope transitions, a 2-episode test every 300
/// steps.
#[allow(dead_code)]
pub fn tiny(task: TaskId, agents: usize, steps: usize) -> host_trainer::config::TrainConfig {
    let mut cfg = host_trainer::config::TrainConfig::preset(task);
    cfg.agents = agents;
    cfg.scope_transitions = 300;
    cfg.scope_episodes_per_draw = 1;
    cfg.num_envs = 2;
    cfg.buffer_episodes = 4;
    cfg.episodes_per_update = 2;
    cfg.update_epochs = 1;
    cfg.hidden = 4;
    cfg.test_interval = 300;
    cfg.test_episodes = 2;
    cfg.total_steps = steps;
    cfg
}

/// [`tiny`] as a QMIX run (`--algo qmix`): hidden size 8, a replay buffer of 8 episodes,
/// learner steps on 4, epsilon annealed over 500 env steps, one greedy test at the start and
/// one at the end.
#[allow(dead_code)]
pub fn tiny_qmix(task: TaskId, agents: usize, steps: usize) -> host_trainer::config::TrainConfig {
    let mut cfg = tiny(task, agents, steps);
    cfg.algo = host_trainer::config::Algo::Qmix;
    cfg.hidden = 8;
    cfg.test_interval = steps;
    cfg.qmix.buffer_episodes = 8;
    cfg.qmix.batch_episodes = 4;
    cfg.qmix.epsilon_anneal_steps = 500;
    cfg
}

#[allow(dead_code)]
pub fn trained_run(task: TaskId, hidden: usize, steps: usize, tag: &str) -> PathBuf {
    let mut cfg = tiny(task, task.default_agents(), steps);
    cfg.hidden = hidden;
    cfg.test_interval = steps;
    train_into(task, cfg, tag)
}

/// A run of `task` under `cfg` (seed 0) trained by `isa train`'s library call into a fresh
/// temporary folder named by `tag`.
#[allow(dead_code)]
pub fn train_into(task: TaskId, cfg: host_trainer::config::TrainConfig, tag: &str) -> PathBuf {
    use host_trainer::train::{train, TrainOptions};
    let dir = std::env::temp_dir().join(format!("isa-trained-{tag}-{}", std::process::id()));
    let opts = TrainOptions {
        task: task.into(),
        seed: 0,
        config: cfg.try_into().unwrap(),
        out: dir.clone(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
    };
    train(&opts).unwrap();
    dir
}

/// Runs the `isa` binary with `args`, `stdin` as its standard input.
#[allow(dead_code)]
pub fn isa(args: &[&str], stdin: &str) -> std::process::Output {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_isa"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the isa binary starts");
    child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(stdin.as_bytes())
        .expect("stdin accepts the input");
    child.wait_with_output().expect("isa exits")
}

/// Each line of the standard output, parsed as JSON.
#[allow(dead_code)]
pub fn lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each output line is JSON"))
        .collect()
}

/// The CSV metrics rows of the run in `run` (header included) without the wall-clock column
/// (`sps`).
#[allow(dead_code)]
pub fn csv_rows_without_sps(run: &std::path::Path) -> Vec<String> {
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let sps = header.iter().position(|&h| h == "sps").unwrap();
    csv.lines()
        .map(|l| {
            let mut cells: Vec<&str> = l.split(',').collect();
            cells.remove(sps);
            cells.join(",")
        })
        .collect()
}
