//! The influence-scope phase against the table at the end of `grid-tasks.md`.

use host_trainer::scope::{estimate, ScopeConfig, ScopeReport, Scoring};
use host_trainer::task::TaskName;

fn config(task: TaskName, agents: usize, seed: u64, scoring: Scoring) -> ScopeConfig {
    ScopeConfig {
        task,
        agents,
        seed,
        delta: scoring.default_delta(),
        transitions: 2_000,
        scoring,
        w_bin: 0.05,
        windows: 1,
    }
}

/// D(a) of the spec's table for agent `i` of `n`.
fn expected_d_action(task: TaskName, n: usize, i: usize, a: usize) -> Vec<usize> {
    match a {
        1 | 2 => vec![2 * i + 1],
        3 | 4 => vec![2 * i],
        5 if task == TaskName::Shooting => vec![2 * n],
        _ => vec![],
    }
}

fn assert_table(report: &ScopeReport, task: TaskName, n: usize) {
    let seed = report.config.seed;
    for i in 0..n {
        for a in 0..report.n_actions {
            assert_eq!(
                report.d_action[i][a],
                expected_d_action(task, n, i, a),
                "{} seed {seed}: D(a={a}) of agent {i}",
                task.name()
            );
        }
        let mut d_i = vec![2 * i, 2 * i + 1];
        if task == TaskName::Shooting {
            d_i.push(2 * n);
        }
        assert_eq!(report.d_i[i], d_i, "{} seed {seed}: D_{i}", task.name());
        assert_eq!(report.d_special[i], vec![2 * i, 2 * i + 1]);
    }
    let d_c = if task == TaskName::Shooting {
        vec![2 * n]
    } else {
        vec![]
    };
    assert_eq!(report.d_c, d_c, "{} seed {seed}: D^c", task.name());
    assert!(report.dummy_agents.is_empty());
}

/// Smallest score inside the sets and largest outside, over the report.
fn margins(report: &ScopeReport, task: TaskName, n: usize) -> (f32, f32) {
    let mut inside = f32::INFINITY;
    let mut outside = f32::NEG_INFINITY;
    for i in 0..n {
        for a in 0..report.n_actions {
            let expected = expected_d_action(task, n, i, a);
            for (k, &v) in report.scores_conditioned[i][a].iter().enumerate() {
                if expected.contains(&k) {
                    inside = inside.min(v);
                } else {
                    outside = outside.max(v);
                }
            }
        }
    }
    (inside, outside)
}

#[test]
fn conditioned_scores_find_the_table_for_every_seed() {
    for (task, n) in [
        (TaskName::Navigation, 7),
        (TaskName::Unlock, 7),
        (TaskName::Shooting, 3),
    ] {
        let (mut inside, mut outside) = (f32::INFINITY, f32::NEG_INFINITY);
        for seed in 0..16 {
            let report = estimate(&config(task, n, seed, Scoring::Conditioned)).unwrap();
            assert_table(&report, task, n);
            let (i, o) = margins(&report, task, n);
            inside = inside.min(i);
            outside = outside.max(o);
        }
        // The spec reports margins of 0.3 or more around delta = 0.3.
        assert!(
            inside - outside >= 0.3,
            "{}: included >= {inside}, excluded <= {outside}",
            task.name()
        );
    }
}

#[test]
fn other_team_sizes_find_the_table() {
    for (task, n) in [
        (TaskName::Navigation, 2),
        (TaskName::Navigation, 3),
        (TaskName::Unlock, 12),
        (TaskName::Shooting, 2),
        (TaskName::Shooting, 5),
    ] {
        let report = estimate(&config(task, n, 7, Scoring::Conditioned)).unwrap();
        assert_table(&report, task, n);
    }
}

#[test]
fn a_single_agent_has_its_whole_scope_in_common() {
    // With one agent D^c = D_0 (the intersection of one set), so D^(0-c) is empty.
    for (task, d_0) in [
        (TaskName::Navigation, vec![0, 1]),
        (TaskName::Shooting, vec![0, 1, 2]),
    ] {
        let report = estimate(&config(task, 1, 7, Scoring::Conditioned)).unwrap();
        assert_eq!(report.d_i[0], d_0);
        assert_eq!(report.d_c, d_0);
        assert!(report.d_special[0].is_empty());
    }
}

#[test]
fn pooled_and_mi_scorings_find_the_table() {
    // Raw MI is not normalised and separates nothing on shooting (see DEFAULT_MI_DELTA).
    for (task, n, scoring) in [
        (TaskName::Navigation, 7, Scoring::Pooled),
        (TaskName::Shooting, 3, Scoring::Pooled),
        (TaskName::Navigation, 7, Scoring::Mi),
        (TaskName::Unlock, 7, Scoring::Mi),
    ] {
        for seed in 0..4 {
            let report = estimate(&config(task, n, seed, scoring)).unwrap();
            assert_table(&report, task, n);
        }
    }
}

#[test]
fn collection_protocol() {
    let report = estimate(&config(TaskName::Navigation, 7, 0, Scoring::Conditioned)).unwrap();
    // Whole 60-step episodes until at least 2,000 transitions: 34 episodes.
    assert!(report.transitions.iter().all(|&t| t == 2_040));
    // One fresh context a episode; with 5^6 tuples a repeat is rare.
    assert!(report.contexts.iter().all(|&c| (30..=34).contains(&c)));
    // Same seed, same report; another seed, other data.
    let again = estimate(&config(TaskName::Navigation, 7, 0, Scoring::Conditioned)).unwrap();
    assert_eq!(report.scores_conditioned, again.scores_conditioned);
    let other = estimate(&config(TaskName::Navigation, 7, 1, Scoring::Conditioned)).unwrap();
    assert_ne!(report.scores_conditioned, other.scores_conditioned);
}

#[test]
fn bad_settings_are_errors() {
    let mut cfg = config(TaskName::Navigation, 7, 0, Scoring::Conditioned);
    cfg.delta = -0.1;
    assert!(estimate(&cfg).unwrap_err().to_string().contains("--delta"));
    cfg.delta = f32::NAN;
    assert!(estimate(&cfg).is_err());
    let mut cfg = config(TaskName::Navigation, 7, 0, Scoring::Conditioned);
    cfg.transitions = 0;
    assert!(estimate(&cfg)
        .unwrap_err()
        .to_string()
        .contains("--transitions"));
    let cfg = config(TaskName::Shooting, 6, 0, Scoring::Conditioned);
    let msg = estimate(&cfg).unwrap_err().to_string();
    assert!(msg.contains("1 to 5 agents"), "{msg}");
}
