//! `isa train` end to end on a tiny configuration: every phase runs and every file is written.

use host_trainer::config::TrainConfig;
use host_trainer::task::TaskPresets;
use host_trainer::train::{train, TrainOptions};
use isa_core::task::TaskId;

mod common;

use common::tiny;

#[test]
fn a_short_run_writes_its_directory() {
    let dir = std::env::temp_dir().join(format!("isa-train-{}", std::process::id()));
    let opts = TrainOptions {
        task: TaskId::Navigation.into(),
        seed: 1,
        config: tiny(TaskId::Navigation, 2, 1_200).try_into().unwrap(),
        out: dir.clone(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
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
    assert_eq!(back, *opts.config);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_budget_below_the_scope_phase_is_refused() {
    let dir = std::env::temp_dir().join(format!("isa-train-small-{}", std::process::id()));
    let opts = TrainOptions {
        task: TaskId::Shooting.into(),
        seed: 0,
        config: tiny(TaskId::Shooting, 3, 500).try_into().unwrap(),
        out: dir.clone(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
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
    // The run fails in phase B, after its first greedy test (a count scale that overflowed
    // the counters' i32 quantisation did this before `count_scale` had a range; the test hook
    // `stop_at` fails it through the same path).
    let config = tiny(TaskId::Navigation, 2, 1_500);
    let opts = TrainOptions {
        task: TaskId::Navigation.into(),
        seed: 0,
        config: config.try_into().unwrap(),
        out: dir.clone(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
    };
    let ck = host_trainer::train::Checkpoints {
        every: 0,
        resume: false,
        stop_at: Some(1_000),
    };
    let err = format!(
        "{:#}",
        host_trainer::train::train_with(&opts, &ck).unwrap_err()
    );
    assert!(err.contains("stopped at env step"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["error"]
        .as_str()
        .unwrap()
        .contains("stopped at env step"));
    assert!(dir.join("goals.json").exists());
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert!(csv.lines().count() >= 2, "the first test row stays: {csv}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_times_a_rollout_batch_and_an_update() {
    let cfg = host_trainer::config::ValidConfig::new(tiny(TaskId::Navigation, 2, 100_000)).unwrap();
    let r = host_trainer::train::bench(TaskId::Navigation, 0, &cfg, 3, &[1, 2]).unwrap();
    assert_eq!((r.task.as_str(), r.agents, r.repeats), ("navigation", 2, 3));
    assert_eq!(r.threads, [1, 2]);
    assert_eq!(r.update_ms_by_threads.len(), 2);
    assert_eq!(r.speedup_by_threads[0], 1.0);
    assert_eq!(r.update_ms, r.update_ms_by_threads[0]);
    assert!(r.update_cells >= 2 && r.update_gflops > 0.0, "{r:?}");
    // A rollout batch is episodes_per_update (2) episodes, stepped 2 environments at a time:
    // at least 2 steps, at most 2 episodes beyond, each at most 60 steps.
    assert!(
        (2..=4 * 60).contains(&r.rollout_batch_steps),
        "{}",
        r.rollout_batch_steps
    );
    assert!(r.rollout_batch_seconds > 0.0 && r.update_seconds > 0.0);
    assert!(r.steps_per_second.is_finite() && r.steps_per_second > 0.0);
    let err = host_trainer::train::bench(TaskId::Navigation, 0, &cfg, 0, &[1]).unwrap_err();
    assert!(err.to_string().contains("--repeats"), "{err}");
    let err = host_trainer::train::bench(TaskId::Navigation, 0, &cfg, 1, &[0]).unwrap_err();
    assert!(err.to_string().contains("thread"), "{err}");
}

#[test]
fn the_baselines_and_the_unscoped_ablation_skip_the_scope_phase() {
    use host_trainer::config::{Ablation, Algo};
    for (algo, ablation) in [
        (Algo::Ippo, Ablation::None),
        (Algo::Mappo, Ablation::None),
        (Algo::Isa, Ablation::NoScope),
    ] {
        let dir = std::env::temp_dir().join(format!(
            "isa-train-{}-{}-{}",
            algo.name(),
            ablation.name(),
            std::process::id()
        ));
        let mut config = tiny(TaskId::Navigation, 2, 900);
        config.algo = algo;
        config.ablation = ablation;
        let opts = TrainOptions {
            task: TaskId::Navigation.into(),
            seed: 3,
            config: config.try_into().unwrap(),
            out: dir.clone(),
            progress: false,
            shared_bars: None,
            update_log: false,
            threads: 1,
        };
        let summary = train(&opts).unwrap();
        assert!(summary.env_steps >= 900);
        let scope: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("scope.json")).unwrap())
                .unwrap();
        assert_eq!(
            scope["transitions"],
            serde_json::json!([0, 0]),
            "no scope steps"
        );
        let dims = scope["state_dims"].as_u64().unwrap() as usize;
        assert_eq!(
            scope["d_c"].as_array().unwrap().len(),
            dims,
            "D^c = the whole state"
        );
        let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let first = csv.lines().nth(1).unwrap();
        assert!(
            first.starts_with("0,"),
            "the first test is at step 0: {first}"
        );
        if algo.is_baseline() {
            assert!(
                csv.lines()
                    .skip(1)
                    .all(|l| l.split(',').nth(1) == Some("team")),
                "{csv}"
            );
            assert!(!dir.join(host_trainer::train::GOAL_POLICY).exists());
            let err = host_trainer::export::policy_path(&dir, host_trainer::export::Which::Goal)
                .unwrap_err()
                .to_string();
            let name = algo.name().to_uppercase();
            assert!(err.contains(&format!(" {name} baseline run")), "{err}");
            // MAPPO's critic reads the global state, the agent's observation and its id,
            // IPPO's the actor's input (the observation, the previous action and the id).
            let explore = dir.join(host_trainer::train::EXPLORE_POLICY);
            let saved =
                candle_core::safetensors::load(&explore, &candle_core::Device::Cpu).unwrap();
            let critic = saved["critic.fc.weight"].dims()[1];
            let actor = saved["actor.fc.weight"].dims()[1];
            let env = host_trainer::task::make_task(TaskId::Navigation, Some(2)).unwrap();
            let obs = isa_core::env::MultiAgentEnv::obs_dim(&env);
            let central = if algo == Algo::Mappo {
                dims + obs + 2
            } else {
                actor
            };
            assert_eq!(critic, central, "{}", algo.name());
        } else {
            assert!(csv
                .lines()
                .skip(1)
                .all(|l| l.split(',').nth(1) != Some("team")));
        }
        let back: TrainConfig =
            toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
        assert_eq!((back.algo, back.ablation), (algo, ablation));
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn an_ablation_of_a_baseline_is_refused() {
    use host_trainer::config::{Ablation, Algo};
    for algo in [Algo::Ippo, Algo::Mappo] {
        let mut config = tiny(TaskId::Navigation, 2, 900);
        config.algo = algo;
        config.ablation = Ablation::NoEq4;
        let err = config.validate().unwrap_err().to_string();
        let want = format!(
            "`no-eq4` is one of ISA; the `{}` baseline has none",
            algo.name()
        );
        assert!(err.contains(&want), "{err}");
    }
}

#[test]
fn several_seeds_go_into_one_folder() {
    let dir = std::env::temp_dir().join(format!("isa-train-seeds-{}", std::process::id()));
    let opts = TrainOptions {
        task: TaskId::Shooting.into(),
        seed: 0,
        config: tiny(TaskId::Shooting, 3, 1_200).try_into().unwrap(),
        out: dir.clone(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
    };
    let outcomes = host_trainer::seeds::run(
        &opts,
        &host_trainer::train::Checkpoints::default(),
        &dir,
        &[4, 5],
        2,
    );
    assert_eq!(outcomes.iter().map(|o| o.0).collect::<Vec<_>>(), [4, 5]);
    for (seed, outcome) in &outcomes {
        outcome.as_ref().unwrap();
        assert!(dir.join(format!("seed-{seed}/metrics.csv")).exists());
    }
    // Two at a time is the same as one after another: each run is deterministic.
    let alone = TrainOptions {
        seed: 5,
        out: dir.join("alone-5"),
        ..opts.clone()
    };
    train(&alone).unwrap();
    let metrics = |p: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(p.join("metrics.csv"))
            .unwrap()
            .lines()
            // every column but `sps` (wall-clock)
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(9);
                f.join(",")
            })
            .collect()
    };
    assert_eq!(metrics(&dir.join("seed-5")), metrics(&dir.join("alone-5")));
    assert_eq!(
        host_trainer::plot::group_runs(&dir).unwrap().len(),
        3,
        "the folder reads as a group of runs"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Every built-in task trains end to end at its preset's shapes (tiny budgets): the scope
/// phase, exploration and the summary, with no capacity or dimension error (8m once failed
/// in its scope phase, and its visit counters filled later on).
#[test]
fn every_builtin_task_trains() {
    for task in TaskId::ALL {
        let dir = std::env::temp_dir().join(format!(
            "isa-train-every-{}-{}",
            task.name(),
            std::process::id()
        ));
        let mut config = tiny(task, task.default_agents(), 0);
        config.total_steps = config.scope_transitions * config.agents + 1_000;
        let opts = TrainOptions {
            task: task.into(),
            seed: 0,
            config: config.try_into().unwrap(),
            out: dir.clone(),
            progress: false,
            shared_bars: None,
            update_log: false,
            threads: 1,
        };
        let s = train(&opts).unwrap_or_else(|e| panic!("{}: {e:#}", task.name()));
        assert!(s.env_steps >= opts.config.total_steps, "{}", task.name());
        assert!(dir.join("summary.json").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// A run's metrics (without the wall-clock `sps` column), goals and policies, the same bit for
/// bit on 1, 2 and 3 update threads, with update batches of several chunks.
#[test]
fn a_run_is_the_same_on_any_number_of_update_threads() {
    same_on_any_number_of_update_threads(host_trainer::config::Algo::Isa);
}

/// The same of a MAPPO run: its centralised critic's inputs are chunked as the actor's.
#[test]
fn a_mappo_run_is_the_same_on_any_number_of_update_threads() {
    same_on_any_number_of_update_threads(host_trainer::config::Algo::Mappo);
}

fn same_on_any_number_of_update_threads(algo: host_trainer::config::Algo) {
    let mut cfg = tiny(TaskId::Navigation, 4, 1_500);
    cfg.algo = algo;
    // 24 episodes of 4 agents: 96 sequences, three chunks of the update's partition.
    cfg.buffer_episodes = 24;
    cfg.episodes_per_update = 8;
    cfg.num_envs = 4;
    // (threads, metrics rows, the exploration policy's file, goals.json)
    type Outputs = (usize, Vec<String>, Vec<u8>, Vec<u8>);
    let mut seen: Vec<Outputs> = Vec::new();
    for threads in [1, 2, 3] {
        let dir = std::env::temp_dir().join(format!(
            "isa-train-threads-{}-{threads}-{}",
            algo.name(),
            std::process::id()
        ));
        let opts = TrainOptions {
            task: TaskId::Navigation.into(),
            seed: 4,
            config: cfg.clone().try_into().unwrap(),
            out: dir.clone(),
            progress: false,
            shared_bars: None,
            update_log: false,
            threads,
        };
        train(&opts).unwrap();
        let rows = common::csv_rows_without_sps(&dir);
        assert!(rows.len() >= 3, "{rows:?}");
        let policy = std::fs::read(dir.join(host_trainer::train::EXPLORE_POLICY)).unwrap();
        let goals = std::fs::read(dir.join("goals.json")).unwrap();
        seen.push((threads, rows, policy, goals));
        std::fs::remove_dir_all(&dir).ok();
    }
    let (_, rows, policy, goals) = &seen[0];
    for (threads, r, p, g) in &seen[1..] {
        assert_eq!(r, rows, "{threads} threads: other metrics than 1");
        assert!(p == policy, "{threads} threads: another policy than 1");
        assert!(g == goals, "{threads} threads: other goals than 1");
    }
}
