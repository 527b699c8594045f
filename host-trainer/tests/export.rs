//! `isa export` and the core's forward pass against the candle network: on recorded episodes
//! of the real task, the core agent (its own input, its own goal from the file) and the
//! trainer's network agree on every logit within 1e-5 and on every greedy action. The grid
//! tasks at their presets' hidden size 12 (the core's fixed-size path), the skirmish 3m at
//! 64 (its general path) and on a run `isa train` wrote.

mod common;

use candle_core::Tensor;
use common::{run_dir, run_dir_hidden, trained_run};
use host_trainer::export::{export, RunScopes, Which};
use host_trainer::ppo::Learner;
use host_trainer::task::make_task;
use host_trainer::train::{agent_input, GOAL_POLICY};
use isa_core::env::MultiAgentEnv;
use isa_core::policy::{param_count, AgentState, Policy, PolicyError, PolicyFile, PolicyKind};
use isa_core::rng::Rng;
use isa_core::task::TaskId;

/// Up to 64 hidden units and 128 inputs (3m's goal-conditioned input is 42 + G, G <= 48).
type CorePolicy = Policy<{ param_count(128, 64, 32) }, 64, 128>;

/// Plays three greedy episodes of a random-network run of `task` with the core agents and
/// checks the candle network on the same inputs at every step.
fn check_parity(task: TaskId, n: usize, which: Which) {
    let (dir, _) = run_dir(task, n, &format!("{task:?}-{which:?}"));
    check_parity_of(&dir, task, n, which);
    std::fs::remove_dir_all(&dir).ok();
}

/// [`check_parity`] on the run in `dir`.
fn check_parity_of(dir: &std::path::Path, task: TaskId, n: usize, which: Which) {
    let (header, bytes) = export(dir, which).unwrap();
    let file = PolicyFile::parse(&bytes).unwrap();
    assert_eq!(*file.header(), header);
    assert_eq!((header.task, file.version()), (task.into(), 2));
    let core = Box::new(CorePolicy::load(&file).unwrap());
    // The trainer's network, loaded from the same safetensors.
    let width = header.input;
    let mut learner = Learner::new(
        width,
        header.hidden,
        header.n_actions,
        5e-4,
        1e-5,
        &mut Rng::new(99),
    )
    .unwrap();
    learner.actor_vars.load(dir.join(which.file())).unwrap();
    let mut env = make_task(task, Some(n)).unwrap();
    let a_n = env.n_actions();
    let (mut steps, mut worst) = (0usize, 0.0f32);
    let mut distinct = std::collections::BTreeSet::new();
    for episode in 0..3 {
        env.reset(episode);
        let mut states = vec![AgentState::<64>::default(); n];
        let mut prevs = vec![None; n];
        let goals: Vec<Vec<f32>> = (0..n)
            .map(|i| {
                let mut g = vec![0.0; header.goal_len];
                if header.kind == PolicyKind::GoalConditioned {
                    let mut s = vec![0.0; header.state_dim];
                    file.goal(episode as usize % header.n_goals, &mut s)
                        .unwrap();
                    file.individual_goal(i, &s, &mut g).unwrap();
                }
                g
            })
            .collect();
        let mut h = learner.actor.zero_hidden(n).unwrap();
        while !env.is_done() {
            let mut trainer_x = Vec::new();
            let mut acts = Vec::with_capacity(n);
            let mut core_logits = Vec::new();
            for i in 0..n {
                let goal = (header.kind == PolicyKind::GoalConditioned).then_some(&goals[i][..]);
                // The trainer and the core say "no previous action yet" alike.
                assert_eq!(
                    prevs[i], states[i].prev_action,
                    "agent {i}'s previous action"
                );
                agent_input(&env, i, prevs[i], goal, &mut trainer_x).unwrap();
                let mut obs = vec![0.0; env.obs_dim()];
                env.write_obs(i, &mut obs).unwrap();
                let mut x = vec![0.0; width];
                let g = goal.unwrap_or(&[]);
                core.write_input(i, &states[i], &obs, g, &mut x).unwrap();
                assert_eq!(
                    x,
                    trainer_x[i * width..(i + 1) * width],
                    "agent {i}'s input"
                );
                let mut logits = vec![0.0; a_n];
                let mut probe = states[i];
                core.forward(&mut probe, &x, &mut logits).unwrap();
                let a = core
                    .act(&mut states[i], &x, env.avail_actions(i), None)
                    .unwrap();
                assert_eq!(probe.hidden, states[i].hidden);
                core_logits.push(logits);
                acts.push(a);
            }
            let xt = Tensor::from_vec(trainer_x, (n, width), learner.device()).unwrap();
            let (logits, h_new) = learner.actor.step(&xt, &h).unwrap();
            h = h_new;
            let logits = logits.to_vec2::<f32>().unwrap();
            for i in 0..n {
                for (a, (&c, &t)) in core_logits[i].iter().zip(&logits[i]).enumerate() {
                    worst = worst.max((c - t).abs());
                    assert!((c - t).abs() < 1e-5, "agent {i} action {a}: {c} vs {t}");
                }
                // The trainer's greedy choice: highest available logit, lowest index on ties.
                let mask = env.avail_actions(i);
                let greedy = (0..a_n)
                    .filter(|&a| mask.contains(a as u8))
                    .max_by(|&x, &y| logits[i][x].total_cmp(&logits[i][y]).then(y.cmp(&x)))
                    .unwrap_or(0);
                assert_eq!(acts[i] as usize, greedy, "agent {i}'s greedy action");
                prevs[i] = Some(acts[i]);
                distinct.insert(acts[i]);
            }
            env.step(&acts).unwrap();
            steps += 1;
        }
    }
    assert!(steps >= 20, "{steps} steps checked");
    assert!(
        distinct.len() >= 2,
        "the greedy agents use more than one action"
    );
    assert!(worst < 1e-5);
}

#[test]
fn goal_policy_parity_on_navigation() {
    check_parity(TaskId::Navigation, 7, Which::Goal);
}

#[test]
fn exploration_policy_parity_on_shooting() {
    check_parity(TaskId::Shooting, 3, Which::Explore);
}

#[test]
fn goal_policy_parity_on_unlock() {
    check_parity(TaskId::Unlock, 7, Which::Goal);
}

/// The skirmish 3m at its preset's hidden size 64, both policies.
#[test]
fn goal_policy_parity_on_3m_at_hidden_64() {
    let (dir, _) = run_dir_hidden(TaskId::M3, 3, 64, "3m-64");
    let (header, _) = export(&dir, Which::Goal).unwrap();
    assert_eq!(
        (header.hidden, header.n_actions, header.obs_dim),
        (64, 9, 30)
    );
    check_parity_of(&dir, TaskId::M3, 3, Which::Goal);
    check_parity_of(&dir, TaskId::M3, 3, Which::Explore);
    std::fs::remove_dir_all(&dir).ok();
}

/// A 3m run that `isa train` wrote (a tiny budget: its exploration policy; phase B finds no
/// win in so few steps, so it has no goal-conditioned policy yet).
#[test]
fn exploration_policy_parity_on_a_trained_3m_run() {
    let dir = trained_run(TaskId::M3, 8, 2_000, "export-3m");
    check_parity_of(&dir, TaskId::M3, 3, Which::Explore);
    std::fs::remove_dir_all(&dir).ok();
}

/// A QMIX run (learner steps taken): its greedy agent network exported, the core's greedy
/// actions and Q-values equal the trained network's along recorded episodes.
#[test]
fn a_qmix_run_exports_its_greedy_agent_network() {
    let cfg = common::tiny_qmix(TaskId::M3, 3, 2_000);
    let dir = common::train_into(TaskId::M3, cfg, "qmix-export");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(
        summary["time"]["training"].as_f64().unwrap() > 0.0,
        "no learner step ran"
    );
    assert_eq!(host_trainer::export::default_policy(&dir), Which::Explore);
    check_parity_of(&dir, TaskId::M3, 3, Which::Explore);
    check_parity_of(&dir, TaskId::M3, 3, Which::ExploreBest);
    let err = export(&dir, Which::Goal).unwrap_err();
    assert!(
        format!("{err:#}").contains("is a QMIX baseline run"),
        "{err:#}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn goal_slots_follow_the_scopes() {
    let (dir, g) = run_dir(TaskId::Navigation, 3, "slots");
    let scopes = RunScopes::read(&dir).unwrap();
    assert_eq!(scopes.goal_len(), g);
    let idx = scopes.goal_indices();
    assert_eq!(idx.len(), 3 * g);
    for (i, slots) in idx.chunks(g).enumerate() {
        let want: Vec<u16> = scopes
            .d_c
            .iter()
            .chain(&scopes.d_special[i])
            .map(|&d| d as u16)
            .collect();
        assert_eq!(&slots[..want.len()], &want[..], "agent {i}");
        assert!(slots[want.len()..].iter().all(|&s| s == 0xFFFF));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn export_refuses_a_run_without_the_policy() {
    let (dir, _) = run_dir(TaskId::Shooting, 3, "missing");
    std::fs::remove_file(dir.join(GOAL_POLICY)).unwrap();
    let err = export(&dir, Which::Goal).unwrap_err().to_string();
    assert!(err.contains("never reached phase C"), "{err}");
    // A network of another shape.
    let mut rng = Rng::new(1);
    Learner::new(5, 12, 6, 5e-4, 1e-5, &mut rng)
        .unwrap()
        .save(&dir.join(GOAL_POLICY))
        .unwrap();
    let err = format!("{:#}", export(&dir, Which::Goal).unwrap_err());
    assert!(err.contains("does not fit shooting"), "{err}");
    // A damaged file is refused by the parser.
    let (_, mut bytes) = export(&dir, Which::Explore).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 1;
    assert!(matches!(
        PolicyFile::parse(&bytes),
        Err(PolicyError::Checksum { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}
