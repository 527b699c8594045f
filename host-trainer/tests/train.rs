//! `isa train` end to end on a tiny configuration: every phase runs and every file is written.

use host_trainer::config::TrainConfig;
use host_trainer::task::TaskName;
use host_trainer::train::{train, TrainOptions};

fn tiny(task: TaskName, agents: usize, steps: usize) -> TrainConfig {
    let mut cfg = TrainConfig::preset(task);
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

#[test]
fn a_short_run_writes_its_directory() {
    let dir = std::env::temp_dir().join(format!("isa-train-{}", std::process::id()));
    let opts = TrainOptions {
        task: TaskName::Navigation,
        seed: 1,
        config: tiny(TaskName::Navigation, 2, 1_200),
        out: dir.clone(),
        progress: false,
    };
    let summary = train(&opts).unwrap();
    assert!(summary.env_steps >= 1_200);
    for f in [
        "config.toml",
        "scope.json",
        "metrics.csv",
        "metrics.jsonl",
        "goals.json",
        "summary.json",
    ] {
        assert!(dir.join(f).exists(), "{f} is written");
    }
    // The final policy's networks, under their registered names; the exploration policy's too
    // once phase C has started.
    let goal = dir.join(host_trainer::train::GOAL_POLICY);
    let explore = dir.join(host_trainer::train::EXPLORE_POLICY);
    assert!(explore.exists(), "the exploration policy is written");
    let last = if goal.exists() { goal } else { explore };
    let saved = candle_core::safetensors::load(&last, &candle_core::Device::Cpu).unwrap();
    assert_eq!(saved.len(), 20, "10 actor and 10 critic parameters");
    assert_eq!(saved["actor.gru.weight_hh_l0"].dims(), [12, 4]);
    assert_eq!(saved["critic.head.weight"].dims(), [1, 4]);
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert!(csv.starts_with("env_step,phase,test_success_rate"));
    assert!(csv.lines().count() >= 3, "{csv}");
    // The resolved configuration reads back as the one the run used.
    let back: TrainConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(back, opts.config);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_budget_below_the_scope_phase_is_refused() {
    let dir = std::env::temp_dir().join(format!("isa-train-small-{}", std::process::id()));
    let opts = TrainOptions {
        task: TaskName::Shooting,
        seed: 0,
        config: tiny(TaskName::Shooting, 3, 500),
        out: dir.clone(),
        progress: false,
    };
    let err = train(&opts).unwrap_err().to_string();
    assert!(
        err.contains("smaller than the influence-scope phase"),
        "{err}"
    );
    assert!(!dir.exists(), "nothing is written for a refused run");
}

#[test]
fn a_failing_run_leaves_its_metrics_goals_and_a_summary_naming_the_error() {
    let dir = std::env::temp_dir().join(format!("isa-train-fail-{}", std::process::id()));
    // A count scale this large overflows the counters' i32 quantisation at the first
    // exploration step.
    let mut config = tiny(TaskName::Navigation, 2, 1_200);
    config.count_scale = 1e12;
    let opts = TrainOptions {
        task: TaskName::Navigation,
        seed: 0,
        config,
        out: dir.clone(),
        progress: false,
    };
    let err = format!("{:#}", train(&opts).unwrap_err());
    assert!(err.contains("visit counter"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["error"].as_str().unwrap().contains("visit counter"));
    assert!(dir.join("goals.json").exists());
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert!(csv.lines().count() >= 2, "the first test row stays: {csv}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_times_a_rollout_batch_and_an_update() {
    let cfg = tiny(TaskName::Navigation, 2, 100_000);
    let r = host_trainer::train::bench(TaskName::Navigation, 0, &cfg, 3).unwrap();
    assert_eq!((r.task.as_str(), r.agents, r.repeats), ("navigation", 2, 3));
    // A rollout batch is episodes_per_update (2) episodes, stepped 2 environments at a time:
    // at least 2 steps, at most 2 episodes beyond, each at most 60 steps.
    assert!(
        (2..=4 * 60).contains(&r.rollout_batch_steps),
        "{}",
        r.rollout_batch_steps
    );
    assert!(r.rollout_batch_seconds > 0.0 && r.update_seconds > 0.0);
    assert!(r.steps_per_second.is_finite() && r.steps_per_second > 0.0);
    let err = host_trainer::train::bench(TaskName::Navigation, 0, &cfg, 0).unwrap_err();
    assert!(err.to_string().contains("--repeats"), "{err}");
}
