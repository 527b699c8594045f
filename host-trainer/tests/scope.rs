//! The influence-scope phase against the table at the end of `grid-tasks.md`.

use host_trainer::scope::{collect_agent, estimate, ScopeConfig, ScopeReport, Scoring};
use host_trainer::task::TaskPresets;
use isa_core::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use isa_core::mi::NO_ACTION;
use isa_core::rng::Rng;
use isa_core::task::TaskId;
use isa_core::LenMismatch;

fn config(task: TaskId, agents: usize, seed: u64, scoring: Scoring) -> ScopeConfig {
    ScopeConfig {
        task: task.into(),
        agents,
        seed,
        delta: scoring.default_delta(),
        transitions: 2_000,
        episodes_per_draw: 8,
        scoring,
        w_bin: 0.05,
        windows: 1,
    }
}

/// D(a) of the spec's table for agent `i` of `n`.
fn expected_d_action(task: TaskId, n: usize, i: usize, a: usize) -> Vec<usize> {
    match a {
        1 | 2 => vec![2 * i + 1],
        3 | 4 => vec![2 * i],
        5 if task == TaskId::Shooting => vec![2 * n],
        _ => vec![],
    }
}

fn assert_table(report: &ScopeReport, task: TaskId, n: usize) {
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
        if task == TaskId::Shooting {
            d_i.push(2 * n);
        }
        assert_eq!(report.d_i[i], d_i, "{} seed {seed}: D_{i}", task.name());
        assert_eq!(report.d_special[i], vec![2 * i, 2 * i + 1]);
    }
    let d_c = if task == TaskId::Shooting {
        vec![2 * n]
    } else {
        vec![]
    };
    assert_eq!(report.d_c, d_c, "{} seed {seed}: D^c", task.name());
    assert!(report.dummy_agents.is_empty());
}

/// Smallest score inside the sets and largest outside, over the report.
fn margins(report: &ScopeReport, task: TaskId, n: usize) -> (f32, f32) {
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
        (TaskId::Navigation, 7),
        (TaskId::Unlock, 7),
        (TaskId::Shooting, 3),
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
        (TaskId::Navigation, 2),
        (TaskId::Navigation, 3),
        (TaskId::Unlock, 12),
        (TaskId::Shooting, 2),
        (TaskId::Shooting, 5),
    ] {
        let report = estimate(&config(task, n, 7, Scoring::Conditioned)).unwrap();
        assert_table(&report, task, n);
    }
}

#[test]
fn a_single_agent_has_its_whole_scope_in_common() {
    // With one agent D^c = D_0 (the intersection of one set), so D^(0-c) is empty.
    for (task, d_0) in [
        (TaskId::Navigation, vec![0, 1]),
        (TaskId::Shooting, vec![0, 1, 2]),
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
    // Pooled NMI on navigation shares the thin "stay" margin of the README (2 of 200 seeds
    // fail at 2,000 transitions), so it is checked with 4,000.
    for (task, n, scoring, transitions) in [
        (TaskId::Navigation, 7, Scoring::Pooled, 4_000),
        (TaskId::Unlock, 7, Scoring::Pooled, 2_000),
        (TaskId::Shooting, 3, Scoring::Pooled, 2_000),
        (TaskId::Navigation, 7, Scoring::Mi, 2_000),
        (TaskId::Unlock, 7, Scoring::Mi, 2_000),
    ] {
        for seed in 0..4 {
            let mut cfg = config(task, n, seed, scoring);
            cfg.transitions = transitions;
            let report = estimate(&cfg).unwrap();
            assert_table(&report, task, n);
        }
    }
}

#[test]
fn collection_protocol() {
    let report = estimate(&config(TaskId::Navigation, 7, 0, Scoring::Conditioned)).unwrap();
    // Whole batches of 8 episodes of 60 steps until at least 2,000 transitions: 5 batches.
    assert!(report.transitions.iter().all(|&t| t == 2_400));
    // One draw a batch; at (0,0) each other agent has 3 available actions, so there are
    // 3^6 = 729 tuples and a repeat among 5 draws is rare.
    assert!(report.contexts.iter().all(|&c| (4..=5).contains(&c)));
    // Same seed, same report; another seed, other data.
    let again = estimate(&config(TaskId::Navigation, 7, 0, Scoring::Conditioned)).unwrap();
    assert_eq!(report.scores_conditioned, again.scores_conditioned);
    let other = estimate(&config(TaskId::Navigation, 7, 1, Scoring::Conditioned)).unwrap();
    assert_ne!(report.scores_conditioned, other.scores_conditioned);
}

#[test]
fn bad_settings_are_errors() {
    let mut cfg = config(TaskId::Navigation, 7, 0, Scoring::Conditioned);
    cfg.delta = -0.1;
    assert!(estimate(&cfg).unwrap_err().to_string().contains("--delta"));
    cfg.delta = f32::NAN;
    assert!(estimate(&cfg).is_err());
    let mut cfg = config(TaskId::Navigation, 7, 0, Scoring::Conditioned);
    cfg.transitions = 0;
    assert!(estimate(&cfg)
        .unwrap_err()
        .to_string()
        .contains("--transitions"));
    let cfg = config(TaskId::Shooting, 6, 0, Scoring::Conditioned);
    let msg = estimate(&cfg).unwrap_err().to_string();
    assert!(msg.contains("takes at most 5 agents"), "{msg}");
}

/// A task that records every joint action, with a mask that changes mid-episode.
struct Recorder {
    step: usize,
    episode: usize,
    /// (episode, step, masks before the step, joint action)
    log: Vec<(usize, usize, Vec<u32>, Vec<u8>)>,
}

impl Recorder {
    const AGENTS: usize = 3;
    const LIMIT: usize = 5;

    /// All 4 actions at steps 0 and 1; from step 2 on only actions 1 and 2, so a fixed 0 or 3
    /// must fall back to the first available action, 1.
    fn mask(&self) -> ActionMask {
        if self.step < 2 {
            ActionMask::all(4)
        } else {
            ActionMask(0b0110)
        }
    }
}

impl MultiAgentEnv for Recorder {
    fn n_agents(&self) -> usize {
        Self::AGENTS
    }
    fn n_actions(&self) -> usize {
        4
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn state_dim(&self) -> usize {
        2
    }
    fn episode_limit(&self) -> usize {
        Self::LIMIT
    }
    fn reset(&mut self, _seed: u64) {
        if !self.log.is_empty() {
            self.episode += 1;
        }
        self.step = 0;
    }
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError> {
        let masks = (0..Self::AGENTS).map(|i| self.avail_actions(i).0).collect();
        self.log
            .push((self.episode, self.step, masks, actions.to_vec()));
        self.step += 1;
        Ok(StepOutcome {
            reward: 0.0,
            done: self.is_done(),
            success: false,
            terminal: false,
        })
    }
    fn avail_actions(&self, _agent: usize) -> ActionMask {
        self.mask()
    }
    fn write_obs(&self, _agent: usize, out: &mut [f32]) -> Result<(), LenMismatch> {
        out.fill(self.step as f32);
        Ok(())
    }
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch> {
        out.fill(self.step as f32);
        Ok(())
    }
    fn steps(&self) -> usize {
        self.step
    }
    fn is_done(&self) -> bool {
        self.step >= Self::LIMIT
    }
    fn is_success(&self) -> bool {
        false
    }
}

#[test]
fn collection_follows_the_protocol_step_by_step() {
    for episodes_per_draw in [1, 3] {
        check_protocol(episodes_per_draw);
    }
    let mut env = Recorder {
        step: 0,
        episode: 0,
        log: Vec::new(),
    };
    let err = collect_agent(&mut env, 0, 10, 0, &mut Rng::new(0)).unwrap_err();
    assert!(err.to_string().contains("--episodes-per-draw 0"));
}

fn check_protocol(episodes_per_draw: usize) {
    let mut env = Recorder {
        step: 0,
        episode: 0,
        log: Vec::new(),
    };
    let agent = 1;
    let data = collect_agent(&mut env, agent, 300, episodes_per_draw, &mut Rng::new(11)).unwrap();
    assert_eq!(data.transitions, 300);
    // 60 episodes of 5 transitions, each with 6 rows (the last without an action).
    assert_eq!(data.actions.len(), 360);
    let episodes = env.log.last().unwrap().0 + 1;
    assert_eq!(episodes, 60);

    let mut context_of_tuple = std::collections::HashMap::new();
    let mut agent_counts = [0u32; 4];
    for e in 0..episodes {
        let steps: Vec<_> = env.log.iter().filter(|l| l.0 == e).collect();
        assert_eq!(steps.len(), Recorder::LIMIT);
        // The draw is made at the first state of the batch's first episode.
        let first_of_batch = e - e % episodes_per_draw;
        let fixed = env
            .log
            .iter()
            .find(|l| l.0 == first_of_batch)
            .unwrap()
            .3
            .clone();
        for (_, t, masks, actions) in &steps {
            for j in 0..Recorder::AGENTS {
                let mask = ActionMask(masks[j]);
                assert!(
                    mask.contains(actions[j]),
                    "episode {e} step {t}: unavailable action"
                );
                if j == agent {
                    agent_counts[actions[j] as usize] += 1;
                } else if mask.contains(fixed[j]) {
                    assert_eq!(
                        actions[j], fixed[j],
                        "episode {e} step {t}: agent {j} keeps its action"
                    );
                } else {
                    assert_eq!(
                        actions[j],
                        mask.first().unwrap(),
                        "falls back to the first available"
                    );
                }
            }
        }
        // The rows of this episode carry one context; equal tuples share it, others do not.
        let rows: Vec<usize> = (0..data.episodes.len())
            .filter(|&r| data.episodes[r] as usize == e)
            .collect();
        assert_eq!(rows.len(), Recorder::LIMIT + 1);
        let ctx = data.contexts[rows[0]];
        assert!(rows.iter().all(|&r| data.contexts[r] == ctx));
        let mut others = fixed.clone();
        others[agent] = 0;
        let known = *context_of_tuple.entry(others).or_insert(ctx);
        assert_eq!(known, ctx, "episode {e}: equal tuples share a context");
        // Recorded actions are agent 1's; the last row has none.
        for (k, (_, _, _, actions)) in steps.iter().enumerate() {
            assert_eq!(data.actions[rows[k]], actions[agent]);
        }
        assert_eq!(data.actions[*rows.last().unwrap()], NO_ACTION);
    }
    let distinct: std::collections::HashSet<_> = context_of_tuple.values().collect();
    assert_eq!(
        distinct.len(),
        context_of_tuple.len(),
        "distinct tuples, distinct contexts"
    );
    assert_eq!(data.n_contexts, context_of_tuple.len());
    // Agent 1 is uniform among the available actions: steps 0-1 over 4 actions, 2-4 over {1, 2}.
    // Expected counts: actions 0 and 3: 120 * 1/4 = 30 each; 1 and 2: 30 + 90 = 120 each.
    for (a, expected) in [(0, 30.0), (1, 120.0), (2, 120.0), (3, 30.0)] {
        let got = agent_counts[a] as f64;
        assert!(
            (got - expected).abs() < 4.0 * expected.sqrt() + 4.0,
            "action {a}: {got}"
        );
    }
}

/// Larger navigation teams: landmarks 12 and up lie near the start and agents freeze early on
/// them, where "stay" is their only action. Those forced steps enter no score, so D(stay)
/// stays empty (scored, it predicted "no change" and held the agent's own position).
#[test]
fn larger_navigation_teams_keep_their_own_scopes() {
    for seed in 0..3 {
        let report = estimate(&config(TaskId::Navigation, 12, seed, Scoring::Conditioned)).unwrap();
        for i in 0..12 {
            assert_eq!(report.d_i[i], vec![2 * i, 2 * i + 1], "seed {seed}: D_{i}");
            assert!(report.d_action[i][0].is_empty(), "seed {seed}: D_{i}(stay)");
        }
        assert!(report.d_c.is_empty());
    }
}

/// The skirmish scenarios as the paper's Fig. 4b shows SMAC: the enemies' health is the
/// team's common scope, each agent's own position is in its special scope, and a dead
/// unit's forced no-op is in no scope. Presets of `hyperparameters.md` (3m: w_bin 0.01;
/// 2s_vs_1sc: w_bin 0.05 and the 2-step window), three seeds each.
#[test]
fn skirmish_scopes_find_the_enemy_health_as_the_common_scope() {
    for (task, health) in [(TaskId::M3, vec![39, 42, 45]), (TaskId::S2Vs1Sc, vec![24])] {
        let preset = task.scope_preset();
        let n = task.default_agents();
        let ally = if task == TaskId::M3 { 4 } else { 5 };
        for seed in 0..3 {
            let cfg = ScopeConfig {
                w_bin: preset.w_bin,
                windows: preset.windows,
                transitions: preset.transitions,
                ..config(task, n, seed, Scoring::Conditioned)
            };
            let report = estimate(&cfg).unwrap();
            assert_eq!(report.d_c, health, "{} seed {seed}", task.name());
            for i in 0..n {
                let (x, y) = (ally * i + 2, ally * i + 3);
                assert_eq!(report.dim_names[x], format!("a{i}.x"));
                assert!(
                    report.d_special[i].contains(&x) && report.d_special[i].contains(&y),
                    "{} seed {seed}: agent {i}'s special scope {:?}",
                    task.name(),
                    report.d_special[i]
                );
                assert!(report.d_action[i][0].is_empty(), "D(no-op) of agent {i}");
            }
        }
    }
}

/// The large scenarios with their presets (10,000 transitions per agent, w_bin 0.01): a dead
/// unit's position jumps to 0, so a position's change takes many distinct bins (more than 32
/// on 8m, which once made the scope phase fail). 8m finds every enemy's health in common;
/// on 8m_vs_9m and 10m_vs_11m the common scope is enemy health (random play does not bring
/// every agent within range of every enemy, and D^c is an intersection).
#[test]
fn the_large_skirmish_scenarios_fit_the_histogram() {
    for task in [TaskId::M8, TaskId::M8Vs9M, TaskId::M10Vs11M] {
        let preset = task.scope_preset();
        let cfg = ScopeConfig {
            w_bin: preset.w_bin,
            windows: preset.windows,
            transitions: preset.transitions,
            ..config(task, task.default_agents(), 0, Scoring::Conditioned)
        };
        let report = estimate(&cfg).unwrap();
        let health: Vec<usize> = (0..report.state_dims)
            .filter(|&k| {
                report.dim_names[k].starts_with('e') && report.dim_names[k].ends_with(".health")
            })
            .collect();
        assert!(!report.d_c.is_empty(), "{}", task.name());
        assert!(
            report.d_c.iter().all(|k| health.contains(k)),
            "{}: D^c {:?}",
            task.name(),
            report.d_c
        );
        if task == TaskId::M8 {
            assert_eq!(report.d_c, health);
        }
    }
}
