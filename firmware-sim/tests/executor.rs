//! The decentralised executor: a fault-free run equals the centralised reference, faults are
//! reproducible and cost success, the link and the node follow their documented rules, and
//! bad policy files are refused by name; scripted nodes play the core's scripted teams.
//!
//! The fixture `navigation-goal.isa` is the goal-conditioned policy of a full 2.1M-step
//! navigation run (`isa train --task navigation --seed 0`, then `isa export`).

use firmware_sim::link::{FaultError, Faults, Link};
use firmware_sim::node::{Down, Node};
use firmware_sim::world::{centralised, run, run_scripted, RunConfig, RunError};
use isa_core::env::MultiAgentEnv;
use isa_core::policy::{PolicyError, PolicyFile};
use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
use isa_core::task::{TaskDef, TaskId};

const NAV: &[u8] = include_bytes!("fixtures/navigation-goal.isa");

fn cfg(episodes: u64, seed: u64, faults: Faults) -> RunConfig {
    RunConfig {
        episodes,
        seed,
        faults,
    }
}

#[test]
fn a_fault_free_run_equals_the_centralised_one() {
    let file = PolicyFile::parse(NAV).unwrap();
    for seed in [0, 1] {
        let r = run(&file, TaskId::Navigation, &cfg(24, seed, Faults::NONE)).unwrap();
        let (s, ret, len) = centralised(&file, TaskId::Navigation, 24, seed).unwrap();
        assert_eq!(r.successes, s);
        assert_eq!(r.mean_return, ret);
        assert_eq!(r.mean_steps, len);
        assert_eq!(r.stays, 0);
        assert_eq!(r.down.dropped + r.up.dropped, 0);
        // The trained policy solves navigation.
        assert!(r.success_rate() > 0.9, "{}", r.success_rate());
        assert_eq!(r.nodes.len(), 7);
        for n in &r.nodes {
            assert_eq!(n.decisions as f64, r.mean_steps * 24.0);
            assert!(n.needed_state_bytes < 1024 && n.state_bytes >= n.needed_state_bytes);
        }
    }
}

#[test]
fn faults_are_reproducible_and_cost_success() {
    let file = PolicyFile::parse(NAV).unwrap();
    let faults = Faults {
        drop: 0.1,
        delay: 0.1,
        max_delay: 3,
        duplicate: 0.1,
        restart: 0.01,
    };
    let a = run(&file, TaskId::Navigation, &cfg(16, 5, faults)).unwrap();
    let b = run(&file, TaskId::Navigation, &cfg(16, 5, faults)).unwrap();
    assert_eq!(
        (a.successes, a.mean_return, a.stays, a.down, a.up),
        (b.successes, b.mean_return, b.stays, b.down, b.up)
    );
    assert!(a.down.dropped > 0 && a.down.delayed > 0 && a.down.duplicated > 0);
    assert!(a.stays > 0);
    assert!(a.nodes.iter().map(|n| n.restarts).sum::<u64>() > 0);
    assert!(
        a.nodes.iter().map(|n| n.stale).sum::<u64>() > 0,
        "duplicates are ignored"
    );
    let heavy = Faults {
        drop: 0.5,
        ..Faults::NONE
    };
    let c = run(&file, TaskId::Navigation, &cfg(16, 5, heavy)).unwrap();
    let clean = run(&file, TaskId::Navigation, &cfg(16, 5, Faults::NONE)).unwrap();
    assert!(
        c.successes < clean.successes,
        "{} vs {}",
        c.successes,
        clean.successes
    );
}

#[test]
fn the_link_drops_delays_duplicates_and_reorders() {
    let mut lost: Link<u32> = Link::new(
        Faults {
            drop: 1.0,
            ..Faults::NONE
        },
        1,
        0,
    );
    lost.send(0, 7);
    assert!(lost.deliver(10).is_empty());
    assert_eq!((lost.stats.sent, lost.stats.dropped), (1, 1));

    let mut twice: Link<u32> = Link::new(
        Faults {
            duplicate: 1.0,
            ..Faults::NONE
        },
        1,
        0,
    );
    twice.send(3, 9);
    assert_eq!(twice.deliver(3), vec![9, 9]);

    let mut late: Link<u32> = Link::new(
        Faults {
            delay: 1.0,
            max_delay: 4,
            ..Faults::NONE
        },
        2,
        0,
    );
    let mut arrivals = Vec::new();
    for t in 0..50u64 {
        late.send(t, t as u32);
        for m in late.deliver(t) {
            assert!((m as u64) < t && t - m as u64 <= 4, "sent {m}, arrived {t}");
            arrivals.push(m);
        }
    }
    assert!(
        arrivals.windows(2).any(|w| w[0] > w[1]),
        "variable delays reorder"
    );
    assert_eq!(
        Faults {
            drop: 1.5,
            ..Faults::NONE
        }
        .validate(),
        Err(FaultError::NotAProbability {
            name: "drop",
            value: 1.5
        })
    );
    assert_eq!(
        Faults {
            delay: 0.5,
            ..Faults::NONE
        }
        .validate(),
        Err(FaultError::DelayWithoutMaxDelay)
    );
}

fn obs(episode: u64, step: u64) -> Down {
    Down::Obs {
        episode,
        step,
        obs: vec![0.5; 16],
        avail: 0b11111,
    }
}

#[test]
fn a_node_acts_only_on_new_observations_with_a_goal() {
    let file = PolicyFile::parse(NAV).unwrap();
    let g = file.header().goal_len;
    let mut node = Node::new(3, &file).unwrap();
    // No goal yet: nothing.
    assert_eq!(node.handle(obs(0, 0)).unwrap(), None);
    assert_eq!(node.no_goal, 1);
    node.handle(Down::Goal {
        episode: 0,
        goal: vec![1.0; g],
    })
    .unwrap();
    let a = node.handle(obs(0, 0)).unwrap().expect("an action");
    assert_eq!((a.agent, a.episode, a.step), (3, 0, 0));
    // The same step again, and an older one after a newer: ignored.
    assert_eq!(node.handle(obs(0, 0)).unwrap(), None);
    node.handle(obs(0, 2)).unwrap().expect("an action");
    assert_eq!(node.handle(obs(0, 1)).unwrap(), None);
    assert_eq!(node.stale, 2);
    // A restart keeps the goal: the node goes on acting.
    node.restart();
    assert!(node.handle(obs(0, 3)).unwrap().is_some());
    // A wrong-sized goal is an error, not a silent pad.
    assert!(matches!(
        node.handle(Down::Goal {
            episode: 1,
            goal: vec![0.0; g + 1]
        }),
        Err(PolicyError::Len { .. })
    ));
}

#[test]
fn bad_policy_files_are_refused_by_name() {
    assert!(matches!(
        PolicyFile::parse(&NAV[..NAV.len() - 3]),
        Err(PolicyError::Truncated { .. })
    ));
    let mut damaged = NAV.to_vec();
    damaged[100] ^= 4;
    let err = PolicyFile::parse(&damaged).unwrap_err();
    assert!(err.to_string().contains("damaged"), "{err}");
    let file = PolicyFile::parse(NAV).unwrap();
    let err = run(&file, TaskId::Unlock, &cfg(1, 0, Faults::NONE)).unwrap_err();
    assert!(matches!(
        err,
        RunError::Policy(PolicyError::WrongTask { .. })
    ));
    assert!(err.to_string().contains("navigation"), "{err}");
}

/// A NaN weight under a valid checksum (a file `isa export` no longer writes, but a hand-made
/// one) is refused by the binary, naming the file and the weight, before any episode.
#[test]
fn the_binary_refuses_a_policy_whose_weight_is_nan() {
    let dir = std::env::temp_dir().join(format!("fw-nan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut bytes = NAV.to_vec();
    let n = bytes.len();
    // The last weight (the head's last bias), then the checksum made right again.
    bytes[n - 8..n - 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let crc = isa_core::policy::crc32(&bytes[..n - 4]);
    bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
    assert!(matches!(
        PolicyFile::parse(&bytes),
        Err(PolicyError::NotFinite { what: "weight", .. })
    ));
    let policy = dir.join("nan.isa");
    std::fs::write(&policy, &bytes).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["run", "--episodes", "1", "--policy"])
        .arg(&policy)
        .output()
        .unwrap();
    assert!(!out.status.success(), "a NaN policy ran");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nan.isa") && err.contains("is not a finite number"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "it printed results");
    std::fs::remove_dir_all(&dir).ok();
}

/// A 100 kB flag value is echoed as an excerpt with its length, not whole.
#[test]
fn the_binary_cuts_an_echoed_value() {
    let value = "y".repeat(100_000);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["run", "--policy", "p.isa", "--task", &value])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.len() < 800, "{} bytes of error", err.len());
    assert!(
        err.contains("for '--task <TASK>'") && err.contains("(100002 bytes)"),
        "{err}"
    );
}

/// The committed trace is what the host records today: the target's parity case
/// (`isa-tests`, `policy_decisions_match_the_host`) checks against current behaviour.
#[test]
fn the_committed_trace_is_what_the_host_records() {
    let file = PolicyFile::parse(NAV).unwrap();
    let trace = firmware_sim::trace::record(&file, TaskId::Navigation, 0, 2, 0).unwrap();
    assert_eq!(
        trace,
        include_bytes!("fixtures/navigation-goal-agent0.trace").to_vec(),
        "regenerate with: firmware-sim trace --policy firmware-sim/tests/fixtures/navigation-goal.isa \
         --task navigation --agent 0 --episodes 2 --out firmware-sim/tests/fixtures/navigation-goal-agent0.trace"
    );
}

/// A goal-conditioned policy of the skirmish `task` (built in, or a scenario file) of hidden
/// size `hidden` and the largest goal there is, every state dimension (random weights,
/// stored states drawn from random play).
fn skirmish_policy(task: impl Into<TaskDef>, hidden: usize) -> Vec<u8> {
    use isa_core::env::MultiAgentEnv;
    use isa_core::policy::{encode, PolicyHeader, PolicyKind};
    use isa_core::rng::Rng;
    let task = task.into();
    let scenario = match task {
        TaskDef::Builtin(t) => t.scenario().unwrap().unwrap(),
        TaskDef::Scenario(s, _) => s,
    };
    let mut env = task.build(scenario.n_agents()).unwrap();
    let (n, a, o, s) = (
        env.n_agents(),
        env.n_actions(),
        env.obs_dim(),
        env.state_dim(),
    );
    let header = PolicyHeader {
        task: task.policy_task(),
        kind: PolicyKind::GoalConditioned,
        n_agents: n,
        n_actions: a,
        obs_dim: o,
        input: o + a + n + s,
        hidden,
        goal_len: s,
        state_dim: s,
        n_goals: 3,
    };
    let mut rng = Rng::new(11);
    let indices: Vec<u16> = (0..n).flat_map(|_| 0..s as u16).collect();
    let mut goals = Vec::new();
    env.reset(1);
    for _ in 0..3 {
        for _ in 0..5 {
            let acts: Vec<u8> = (0..n)
                .map(|i| env.avail_actions(i).sample(&mut rng))
                .collect();
            if env.step(&acts).unwrap().done {
                env.reset(2);
            }
        }
        let mut state = vec![0.0; s];
        env.write_state(&mut state).unwrap();
        goals.extend(state);
    }
    let weights: Vec<f32> = (0..header.param_count())
        .map(|_| (rng.next_f32() - 0.5) * 0.6)
        .collect();
    let mut out = vec![0u8; header.file_len()];
    encode(&header, &indices, &goals, &weights, &mut out).unwrap();
    out
}

/// Every built-in scenario's policy, at hidden size 64 and with a goal of its whole state,
/// fits a node and runs decentralised; with no faults it equals the centralised run.
#[test]
fn every_builtin_scenario_runs_at_the_presets_size() {
    for task in TaskId::ALL.into_iter().filter(|t| t.is_skirmish()) {
        let bytes = skirmish_policy(task, 64);
        let file = PolicyFile::parse(&bytes).unwrap();
        assert_eq!(file.header().task, task);
        let r = run(&file, task, &cfg(2, 3, Faults::NONE)).unwrap();
        let (s, ret, len) = centralised(&file, task, 2, 3).unwrap();
        assert_eq!(
            (r.successes, r.mean_return, r.mean_steps),
            (s, ret, len),
            "{task}"
        );
        assert_eq!(r.stays, 0);
        let n = file.header().n_agents;
        assert_eq!(r.nodes.len(), n);
        for node in &r.nodes {
            assert_eq!(node.decisions as f64, 2.0 * r.mean_steps, "{task}");
            assert!(node.state_bytes >= node.needed_state_bytes, "{task}");
        }
        // Asked for another task: refused by name.
        let err = run(&file, TaskId::Navigation, &cfg(1, 0, Faults::NONE)).unwrap_err();
        assert!(
            matches!(err, RunError::Policy(PolicyError::WrongTask { .. })),
            "{err}"
        );
        assert!(err.to_string().contains(task.name()), "{err}");
    }
}

/// The shipped example scenario file, `isa-core/scenarios/examples/5m_vs_6m.scn`.
const EXAMPLE: &str = include_str!("../../isa-core/scenarios/examples/5m_vs_6m.scn");

/// A policy of a scenario file (format version 4, its name and hash recorded; quantised,
/// version 5) runs on that file only: another file of the same name (one byte changed) or a
/// built-in task is refused, the message naming both.
#[test]
fn a_scenario_files_policy_runs_on_that_file_only() {
    use isa_core::policy::quant::{QuantFile, QUANT_SCENARIO_VERSION};
    let def = TaskDef::from_scenario_text(EXAMPLE).unwrap();
    let bytes = skirmish_policy(def, 64);
    let file = PolicyFile::parse(&bytes).unwrap();
    assert_eq!((file.version(), file.header().task), (4, def.policy_task()));
    let r = run(&file, def, &cfg(2, 3, Faults::NONE)).unwrap();
    let (s, ret, len) = centralised(&file, def, 2, 3).unwrap();
    assert_eq!((r.successes, r.mean_return, r.mean_steps), (s, ret, len));
    assert_eq!(r.nodes.len(), 5);
    let changed =
        TaskDef::from_scenario_text(&EXAMPLE.replace("limit = 70", "limit = 71")).unwrap();
    for other in [changed, TaskDef::Builtin(TaskId::M8)] {
        let err = run(&file, other, &cfg(1, 0, Faults::NONE)).unwrap_err();
        assert!(
            matches!(err, RunError::Policy(PolicyError::WrongTask { expected, found })
                if expected == other.policy_task() && found == def.policy_task()),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains(&format!(
                "trained on {}, not {}",
                def.policy_task(),
                other.policy_task()
            )),
            "{msg}"
        );
    }
    assert!(
        run(&file, changed, &cfg(1, 0, Faults::NONE))
            .unwrap_err()
            .to_string()
            .contains("trained on scenario 5m_vs_6m (fnv1a64 5564c488c26f2e94), not scenario 5m_vs_6m (fnv1a64 "),
    );
    // Its int8 file keeps the record (version 5) and the same refusals.
    let q = firmware_sim::quantize::quantize(&file, def, 4, 0).unwrap();
    let qf = QuantFile::parse(&q).unwrap();
    assert_eq!(u16::from_le_bytes([q[8], q[9]]), QUANT_SCENARIO_VERSION);
    assert_eq!(qf.header().task, def.policy_task());
    assert_eq!(q[28..68], bytes[28..68]);
    run(&qf, def, &cfg(1, 0, Faults::NONE)).unwrap();
    let err = run(&qf, changed, &cfg(1, 0, Faults::NONE)).unwrap_err();
    assert!(
        matches!(err, RunError::Policy(PolicyError::WrongTask { .. })),
        "{err}"
    );
}

/// `firmware-sim run --scenario FILE` plays a policy of that file and refuses one of another
/// file or task, naming both; a broken file names its line; `--task` and `--scenario` are
/// one or the other.
#[test]
fn the_binary_takes_a_scenario_file() {
    let dir = std::env::temp_dir().join(format!("fw-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let def = TaskDef::from_scenario_text(EXAMPLE).unwrap();
    let policy = dir.join("p.isa");
    std::fs::write(&policy, skirmish_policy(def, 16)).unwrap();
    let same = dir.join("same.scn");
    std::fs::write(&same, EXAMPLE).unwrap();
    let changed = dir.join("changed.scn");
    std::fs::write(&changed, format!("{EXAMPLE}# one more line\n")).unwrap();
    let broken = dir.join("broken.scn");
    std::fs::write(
        &broken,
        EXAMPLE.replace("enemy = 6 marine", "enemy = 17 marine"),
    )
    .unwrap();
    let fw = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .args([
                "run",
                "--episodes",
                "1",
                "--policy",
                policy.to_str().unwrap(),
            ])
            .args(args)
            .output()
            .unwrap()
    };
    let out = fw(&["--scenario", same.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(
            "GoalConditioned policy of scenario 5m_vs_6m (fnv1a64 5564c488c26f2e94), 5 nodes"
        ),
        "{text}"
    );
    for (args, needle) in [
        (
            vec!["--scenario", changed.to_str().unwrap()],
            "error: policy was trained on scenario 5m_vs_6m (fnv1a64 5564c488c26f2e94), \
             not scenario 5m_vs_6m (fnv1a64 "
                .to_string(),
        ),
        (
            vec!["--task", "8m"],
            "policy was trained on scenario 5m_vs_6m (fnv1a64 5564c488c26f2e94), not 8m"
                .to_string(),
        ),
        (
            vec!["--scenario", broken.to_str().unwrap()],
            format!(
                "{}: line 9: more than 16 units on the enemy side",
                broken.display()
            ),
        ),
        (
            vec!["--task", "8m", "--scenario", same.to_str().unwrap()],
            "the argument '--task <TASK>' cannot be used with '--scenario <FILE>'".to_string(),
        ),
    ] {
        let out = fw(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(&needle), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A hidden size beyond the node's capacity is a capacity error naming it.
#[test]
fn a_policy_beyond_the_nodes_capacity_is_refused() {
    for hidden in [firmware_sim::node::MAX_HIDDEN + 1, 128] {
        let bytes = skirmish_policy(TaskId::M3, hidden);
        let file = PolicyFile::parse(&bytes).unwrap();
        let err = run(&file, TaskId::M3, &cfg(1, 0, Faults::NONE)).unwrap_err();
        assert_eq!(
            err,
            RunError::Policy(PolicyError::Capacity {
                what: "hidden size",
                got: hidden,
                max: 64
            })
        );
        assert_eq!(
            err.to_string(),
            format!("policy hidden size is {hidden}, this build holds at most 64")
        );
    }
}

/// The binary: a bad rate is refused with the range (a negative one too, not taken for a
/// flag), before any table row; zero episodes are refused; the faults print readably.
#[test]
fn the_binary_refuses_bad_settings_and_prints_its_faults() {
    let dir = std::env::temp_dir().join(format!("fw-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let policy = dir.join("nav.isa");
    std::fs::write(&policy, NAV).unwrap();
    let fw = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .args(args)
            .arg("--policy")
            .arg(&policy)
            .output()
            .unwrap()
    };
    for (args, needle) in [
        (
            &["run", "--drop", "-0.5"][..],
            "fault probability drop = -0.5 is not in [0, 1]",
        ),
        (
            &["sweep", "--drops", "0,1.5"][..],
            "fault probability drop = 1.5 is not in [0, 1]",
        ),
        (&["run", "--episodes", "0"][..], "0 is not in 1..="),
    ] {
        let out = fw(args);
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?} printed a table first");
    }
    let out = fw(&["run", "--episodes", "1", "--drop", "0.1"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("faults: drop 0.1:"), "{text}");
    let out = fw(&["run", "--episodes", "1"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("faults: none:"));
    std::fs::remove_dir_all(&dir).ok();
}

/// `(wins, mean return, mean length)` of the core's scripted team played centrally, episode
/// k of seed `seed + k` (what `isa scripted` plays).
fn scripted_reference(
    task: TaskId,
    policy: ScriptedPolicy,
    episodes: u64,
    seed: u64,
) -> (u64, f64, f64) {
    let n = match task.grid_kind() {
        Some(kind) => kind.default_agents(),
        None => task.scenario().unwrap().unwrap().n_agents(),
    };
    let mut env = task.build(n).unwrap();
    let layout = Layout::of_task(&env);
    let mut team: Vec<_> = (0..n)
        .map(|i| ScriptedAgent::new(policy, layout, i).unwrap())
        .collect();
    let (mut wins, mut ret, mut len) = (0, 0.0, 0);
    for k in 0..episodes {
        let o = play_episode(&mut env, &mut team, seed + k).unwrap();
        wins += o.won as u64;
        ret += o.team_return as f64;
        len += o.steps as u64;
    }
    (wins, ret / episodes as f64, len as f64 / episodes as f64)
}

#[test]
fn scripted_nodes_play_the_core_scripted_team_exactly() {
    for (task, policy) in [
        (TaskId::Navigation, ScriptedPolicy::Greedy),
        (TaskId::Shooting, ScriptedPolicy::Random),
        (TaskId::M3, ScriptedPolicy::AttackNearest),
        (TaskId::M3, ScriptedPolicy::Random),
        (TaskId::M8, ScriptedPolicy::FocusFire),
        (TaskId::S2Vs1Sc, ScriptedPolicy::Stand),
    ] {
        let r = run_scripted(task, policy, &cfg(6, 9, Faults::NONE)).unwrap();
        let (wins, ret, len) = scripted_reference(task, policy, 6, 9);
        assert_eq!(
            (r.successes, r.mean_return, r.mean_steps, r.stays),
            (wins, ret, len, 0),
            "{task} {policy}"
        );
        assert_eq!(r.nodes.len(), task.build(r.nodes.len()).unwrap().n_agents());
    }
}

#[test]
fn scripted_nodes_under_faults_are_reproducible_and_refuse_a_wrong_task() {
    let faults = Faults {
        drop: 0.2,
        delay: 0.1,
        max_delay: 2,
        duplicate: 0.1,
        restart: 0.0,
    };
    let a = run_scripted(TaskId::M3, ScriptedPolicy::FocusFire, &cfg(8, 4, faults)).unwrap();
    let b = run_scripted(TaskId::M3, ScriptedPolicy::FocusFire, &cfg(8, 4, faults)).unwrap();
    let figures = |r: &firmware_sim::world::Report| {
        (
            r.successes,
            r.mean_return,
            r.mean_steps,
            r.stays,
            r.down,
            r.up,
        )
    };
    assert_eq!(figures(&a), figures(&b));
    assert!(a.stays > 0);
    let err = run_scripted(
        TaskId::Unlock,
        ScriptedPolicy::FocusFire,
        &cfg(1, 0, Faults::NONE),
    )
    .unwrap_err();
    assert!(matches!(err, RunError::Scripted(_)), "{err:?}");
    assert!(
        err.to_string().contains("does not play a grid task"),
        "{err}"
    );
}
