//! `isa eval` (the candle network, centrally) against the decentralised executor
//! (`firmware-sim`, the exported policy, one node per agent, no faults): the same episodes,
//! the same successes, returns and lengths, on a trained navigation run (random networks would
//! not do there: they fail every episode in 60 steps on both sides, whatever they decide;
//! their step-by-step decisions are compared in `export.rs`), and on the skirmish 3m, where
//! episode `k` is reset with seed `k` on both sides (a skirmish shuffles its units' order by
//! it): a run `isa train` wrote and the preset's hidden size 64.

mod common;

use common::{run_dir, run_dir_hidden, trained_run};
use firmware_sim::link::Faults;
use firmware_sim::world::{run, RunConfig};
use host_trainer::eval::eval;
use host_trainer::export::{export, Which};
use isa_core::policy::PolicyFile;
use isa_core::task::TaskId;

#[test]
fn eval_refuses_a_missing_policy() {
    let (dir, _) = run_dir(TaskId::Shooting, 3, "eval-missing");
    std::fs::remove_file(dir.join(host_trainer::train::GOAL_POLICY)).unwrap();
    let err = eval(&dir, Which::Goal, 1, 0).unwrap_err().to_string();
    assert!(err.contains("does not exist"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The committed run: a full 2.1M-step navigation run (`isa train --task navigation --seed 0`,
/// its networks, scopes and goals). Its export is the policy file the executor's and the
/// firmware's tests use, in format version 2 where the committed file is version 1: byte for
/// byte the same but for the version field and the checksum. Its greedy episodes are the
/// executor's.
#[test]
fn a_trained_run_evaluates_as_its_exported_policy_executes() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/navigation-run");
    let (_, bytes) = export(&dir, Which::Goal).unwrap();
    let committed = include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal.isa");
    let n = committed.len();
    assert_eq!(bytes.len(), n, "the export of the committed run");
    assert_eq!(
        (&bytes[8..10], &committed[8..10]),
        (&[2u8, 0][..], &[1u8, 0][..])
    );
    assert_eq!(bytes[..8], committed[..8]);
    assert_eq!(
        bytes[10..n - 4],
        committed[10..n - 4],
        "the export of the committed run"
    );
    assert_eq!(
        PolicyFile::parse(&bytes).unwrap().header(),
        PolicyFile::parse(committed).unwrap().header()
    );
    let central = eval(&dir, Which::Goal, 32, 0).unwrap();
    assert_eq!(
        central.success_rate(),
        1.0,
        "the trained policy solves navigation"
    );
    let file = PolicyFile::parse(&bytes).unwrap();
    let cfg = RunConfig {
        episodes: 32,
        seed: 0,
        faults: Faults::NONE,
    };
    let nodes = run(&file, TaskId::Navigation, &cfg).unwrap();
    assert_eq!(
        (central.successes, central.mean_return, central.mean_steps),
        (nodes.successes, nodes.mean_return, nodes.mean_steps)
    );
    // The exploration policy of the same run, too.
    let explore = eval(&dir, Which::Explore, 8, 0).unwrap();
    let (_, bytes) = export(&dir, Which::Explore).unwrap();
    let file = PolicyFile::parse(&bytes).unwrap();
    let nodes = run(&file, TaskId::Navigation, &RunConfig { episodes: 8, ..cfg }).unwrap();
    assert_eq!(
        (explore.successes, explore.mean_return, explore.mean_steps),
        (nodes.successes, nodes.mean_return, nodes.mean_steps)
    );
}

/// `isa eval` and the fault-free executor on run `dir`'s `which` policy of `task`.
fn same_episodes(dir: &std::path::Path, task: TaskId, which: Which, episodes: u64, seed: u64) {
    let central = eval(dir, which, episodes, seed).unwrap();
    let (_, bytes) = export(dir, which).unwrap();
    let file = PolicyFile::parse(&bytes).unwrap();
    let cfg = RunConfig {
        episodes,
        seed,
        faults: Faults::NONE,
    };
    let nodes = run(&file, task, &cfg).unwrap();
    assert_eq!(
        (central.successes, central.mean_return, central.mean_steps),
        (nodes.successes, nodes.mean_return, nodes.mean_steps),
        "{task:?} {which:?}"
    );
    assert_eq!(nodes.stays, 0);
}

#[test]
fn a_trained_3m_run_evaluates_as_its_exported_policy_executes() {
    // Phase B of so short a run finds no win: the exploration policy is its only one.
    let dir = trained_run(TaskId::M3, 8, 2_000, "eval-3m");
    same_episodes(&dir, TaskId::M3, Which::Explore, 16, 0);
    std::fs::remove_dir_all(&dir).ok();
}

/// A MAPPO run's actor (its centralised critic stays behind): `isa eval` plays the episodes
/// its export plays in the decentralised executor.
#[test]
fn a_mappo_3m_run_evaluates_as_its_exported_policy_executes() {
    let mut cfg = common::tiny(TaskId::M3, 3, 2_000);
    cfg.algo = host_trainer::config::Algo::Mappo;
    cfg.hidden = 8;
    let dir = common::train_into(TaskId::M3, cfg, "eval-mappo");
    same_episodes(&dir, TaskId::M3, Which::Explore, 16, 0);
    std::fs::remove_dir_all(&dir).ok();
}

/// A QMIX run's greedy agent network: `isa eval` plays the episodes its export plays in
/// the decentralised executor.
#[test]
fn a_qmix_3m_run_evaluates_as_its_exported_policy_executes() {
    let dir = common::train_into(
        TaskId::M3,
        common::tiny_qmix(TaskId::M3, 3, 2_000),
        "eval-qmix",
    );
    same_episodes(&dir, TaskId::M3, Which::Explore, 16, 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_3m_run_at_hidden_64_evaluates_as_its_exported_policy_executes() {
    let (dir, _) = run_dir_hidden(TaskId::M3, 3, 64, "eval-3m-64");
    for seed in [0, 5] {
        same_episodes(&dir, TaskId::M3, Which::Goal, 12, seed);
    }
    same_episodes(&dir, TaskId::M3, Which::Explore, 12, 0);
    std::fs::remove_dir_all(&dir).ok();
}
