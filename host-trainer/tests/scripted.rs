//! `isa scripted` end to end (its text and JSON against the core's scripted teams played here
//! directly, its `--scenario FILE`, `--auto-acquire`, `--all` and its refusals), the Wilson
//! interval against statsmodels, and `isa replay --seed` against the task stepped by hand.

use std::process::Output;

use host_trainer::scripted::{wilson_interval, Z_95};
use isa_core::env::MultiAgentEnv;
use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};
use serde_json::Value;

mod common;
use common::isa;

/// [`common::lines`], after checking the run succeeded.
fn lines(out: &Output) -> Vec<Value> {
    ok(out);
    common::lines(out)
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn failure(args: &[&str]) -> String {
    let out = isa(args, "");
    assert!(!out.status.success(), "{args:?} was accepted");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "{err}");
    err
}

// ---------------------------------------------------------------------------------------
// The Wilson interval
// ---------------------------------------------------------------------------------------

/// Reference values from statsmodels 0.15.0 (scipy 1.17.1):
///
/// ```python
/// from statsmodels.stats.proportion import proportion_confint
/// for c, n in [(61, 200), (0, 200), (200, 200), (7, 10), (1, 1)]:
///     print(c, n, *proportion_confint(c, n, alpha=0.05, method="wilson"))
/// ```
#[test]
fn wilson_interval_matches_statsmodels() {
    let cases = [
        (61, 200, 0.2453641563073503, 0.37198552097978366),
        (0, 200, 0.0, 0.01884532637726658),
        (200, 200, 0.9811546736227335, 1.0),
        (7, 10, 0.39677814746114537, 0.8922087325936989),
        (1, 1, 0.2065493143772374, 1.0),
    ];
    for (k, n, lo, hi) in cases {
        let [a, b] = wilson_interval(k, n, Z_95);
        assert!(
            (a - lo).abs() < 1e-12 && (b - hi).abs() < 1e-12,
            "{k}/{n}: [{a}, {b}], statsmodels [{lo}, {hi}]"
        );
    }
    assert_eq!(wilson_interval(0, 0, Z_95), [0.0, 1.0]);
    assert_eq!(wilson_interval(0, 200, Z_95)[0], 0.0);
    assert_eq!(wilson_interval(200, 200, Z_95)[1], 1.0);
}

// ---------------------------------------------------------------------------------------
// isa scripted
// ---------------------------------------------------------------------------------------

/// What the core's scripted team does on `task` in `episodes` episodes from `seed`: (wins,
/// total steps, total allies alive, time-outs).
fn reference(mut env: Task, policy: ScriptedPolicy, episodes: u64, seed: u64) -> [u64; 4] {
    let layout = Layout::of_task(&env);
    let mut team: Vec<_> = (0..env.n_agents())
        .map(|i| ScriptedAgent::new(policy, layout, i).unwrap())
        .collect();
    let mut r = [0u64; 4];
    for k in 0..episodes {
        let o = play_episode(&mut env, &mut team, seed + k).unwrap();
        r[0] += o.won as u64;
        r[1] += o.steps as u64;
        r[2] += o.allies_alive.unwrap_or(0) as u64;
        r[3] += o.timed_out as u64;
    }
    r
}

fn json(args: &[&str]) -> Value {
    serde_json::from_str(&ok(&isa(args, ""))).expect("--json prints one JSON object")
}

fn close(v: &Value, x: f64) -> bool {
    (v.as_f64().unwrap() - x).abs() < 1e-12
}

#[test]
fn scripted_json_reports_the_core_teams_figures() {
    let j = json(&[
        "scripted",
        "--task",
        "3m",
        "--policy",
        "attack-nearest",
        "--episodes",
        "40",
        "--seed",
        "3",
        "--json",
    ]);
    let [wins, steps, alive, timeouts] = reference(
        TaskId::M3.build(3).unwrap(),
        ScriptedPolicy::AttackNearest,
        40,
        3,
    );
    assert_eq!(
        (
            &j["task"],
            &j["policy"],
            &j["episodes"],
            &j["seed"],
            &j["wins"]
        ),
        (
            &Value::from("3m"),
            &Value::from("attack-nearest"),
            &Value::from(40),
            &Value::from(3),
            &Value::from(wins)
        )
    );
    assert!(close(&j["win_rate"], wins as f64 / 40.0));
    let [lo, hi] = wilson_interval(wins, 40, Z_95);
    assert!(close(&j["win_rate_ci95"][0], lo) && close(&j["win_rate_ci95"][1], hi));
    assert!(close(&j["mean_length"], steps as f64 / 40.0));
    assert!(close(&j["allies_alive"], alive as f64 / 40.0));
    assert!(close(&j["timeouts"], timeouts as f64 / 40.0));
    assert_eq!(j["auto_acquire"], false);
}

#[test]
fn scripted_on_a_grid_task_has_no_allies_alive_nor_auto_acquire() {
    let j = json(&[
        "scripted",
        "--task",
        "shooting",
        "--policy",
        "greedy",
        "--episodes",
        "3",
        "--json",
    ]);
    // Deterministic: every episode the convoy of `isa-core/tests/scripted.rs` (27 steps).
    assert_eq!(
        (j["wins"].as_u64(), j["mean_length"].as_f64()),
        (Some(3), Some(27.0))
    );
    assert!(j["allies_alive"].is_null() && j["auto_acquire"].is_null());
    assert_eq!(j["timeouts"], 0.0);
}

#[test]
fn scripted_text_names_every_figure() {
    let text = ok(&isa(
        &[
            "scripted",
            "--task",
            "8m",
            "--policy",
            "stand",
            "--episodes",
            "5",
        ],
        "",
    ));
    // Standing without auto_acquire, the team never fires: every episode a defeat, whose
    // length the core's team gives. Wilson's upper bound for 0 of 5 is
    // 2 z^2/5 / (1 + z^2/5) = 0.434.
    let [wins, steps, alive, timeouts] =
        reference(TaskId::M8.build(8).unwrap(), ScriptedPolicy::Stand, 5, 0);
    assert_eq!((wins, alive, timeouts), (0, 0, 0));
    assert_eq!(
        text.trim(),
        format!(
            "8m stand (auto_acquire off), 5 episodes from seed 0: win rate 0.000 (0 of 5; 95% \
             Wilson interval [0.000, 0.434]), mean length {:.1} steps, allies alive at the end \
             0.00, time-outs 0.0%",
            steps as f64 / 5.0
        )
    );
}

#[test]
fn scripted_auto_acquire_changes_a_standing_team_only_when_asked() {
    let args = |auto: Option<&'static str>| {
        let mut a = vec![
            "scripted",
            "--task",
            "3m",
            "--policy",
            "stand",
            "--episodes",
            "10",
            "--json",
        ];
        if let Some(s) = auto {
            a.extend(["--auto-acquire", s]);
        }
        a
    };
    let default = json(&args(None));
    let off = json(&args(Some("off")));
    let on = json(&args(Some("on")));
    assert_eq!(default, off);
    assert_eq!(on["auto_acquire"], true);
    let s = Scenario::builtin("3m").unwrap().with_auto_acquire(true);
    let [wins, steps, ..] = reference(
        Task::Skirmish(Skirmish::new(&s, SkirmishOptions::default())),
        ScriptedPolicy::Stand,
        10,
        0,
    );
    assert_eq!(on["wins"], wins);
    assert!(close(&on["mean_length"], steps as f64 / 10.0));
    assert_ne!(on["mean_length"], off["mean_length"]);
}

#[test]
fn scripted_plays_a_scenario_file() {
    let dir = std::env::temp_dir().join(format!("isa-scripted-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = "name = duel\nlimit = 30\nattack = 10 16\nauto_acquire = on\n\
                ally = 2 marine at 10 16\nenemy = 1 marine at 16 16\n";
    let path = dir.join("duel.scn");
    std::fs::write(&path, text).unwrap();
    let p = path.to_str().unwrap();
    let j = json(&[
        "scripted",
        "--scenario",
        p,
        "--policy",
        "focus-fire",
        "--episodes",
        "6",
        "--json",
    ]);
    let s = Scenario::parse(text).unwrap();
    let [wins, steps, alive, _] = reference(
        Task::Skirmish(Skirmish::new(&s, SkirmishOptions::default())),
        ScriptedPolicy::FocusFire,
        6,
        0,
    );
    assert_eq!(
        (&j["task"], &j["auto_acquire"]),
        (&Value::from("duel"), &Value::from(true))
    );
    assert_eq!(j["wins"], wins);
    assert!(close(&j["mean_length"], steps as f64 / 6.0));
    assert!(close(&j["allies_alive"], alive as f64 / 6.0));
    // --auto-acquire overrides the file's setting.
    let off = json(&[
        "scripted",
        "--scenario",
        p,
        "--policy",
        "stand",
        "--auto-acquire",
        "off",
        "--json",
    ]);
    assert_eq!(off["auto_acquire"], false);

    // A bad file names itself and the line.
    let bad = dir.join("bad.scn");
    std::fs::write(&bad, "name = x\nlimit = 5\nally = 2 zergling at 3 3\n").unwrap();
    let err = failure(&[
        "scripted",
        "--scenario",
        bad.to_str().unwrap(),
        "--policy",
        "random",
    ]);
    assert!(
        err.contains(&format!(
            "{}: line 3: unknown unit kind `zergling`",
            bad.display()
        )),
        "{err}"
    );
    let err = failure(&[
        "scripted",
        "--scenario",
        "/nonexistent.scn",
        "--policy",
        "random",
    ]);
    assert!(err.contains("reading /nonexistent.scn"), "{err}");
    let err = failure(&[
        "scripted",
        "--scenario",
        p,
        "--task",
        "3m",
        "--policy",
        "random",
    ]);
    assert!(err.contains("cannot be used with"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scripted_refuses_what_it_cannot_play() {
    let err = failure(&["scripted", "--task", "navigation", "--policy", "focus-fire"]);
    assert!(
        err.contains("the scripted policy `focus-fire` does not play a grid task"),
        "{err}"
    );
    let err = failure(&["scripted", "--task", "3m", "--policy", "greedy"]);
    assert!(err.contains("`greedy` does not play a skirmish"), "{err}");
    let err = failure(&[
        "scripted",
        "--task",
        "unlock",
        "--policy",
        "greedy",
        "--auto-acquire",
        "on",
    ]);
    assert!(err.contains("--auto-acquire is a skirmish option"), "{err}");
    let err = failure(&["scripted", "--task", "3m", "--policy", "hold"]);
    assert!(err.contains("unknown policy `hold`"), "{err}");
    let err = failure(&["scripted", "--task", "3m"]);
    assert!(err.contains("--policy"), "{err}");
    let err = failure(&["scripted", "--policy", "random"]);
    assert!(
        err.contains("name the task: --task T or --scenario FILE"),
        "{err}"
    );
    let err = failure(&[
        "scripted",
        "--task",
        "3m",
        "--policy",
        "random",
        "--episodes",
        "0",
    ]);
    assert!(err.contains("--episodes"), "{err}");
}

#[test]
fn scripted_all_prints_every_task_and_policy() {
    let text = ok(&isa(&["scripted", "--all", "--episodes", "2"], ""));
    let rows: Vec<&str> = text.lines().skip(2).collect();
    // 3 grid tasks x 2 policies, 5 scenarios x 2 settings x 4 policies.
    assert_eq!(rows.len(), 3 * 2 + 5 * 2 * 4, "{text}");
    assert!(text.starts_with("| task | policy | auto_acquire | win rate [95% Wilson]"));
    assert!(rows.contains(&"| unlock | greedy | - | 1.000 [0.342, 1.000] | 26.0 | - | 0.0% |"));
    for name in TaskId::ALL.map(TaskId::name) {
        assert!(
            rows.iter().any(|r| r.starts_with(&format!("| {name} |"))),
            "{name}"
        );
    }
    let j = json(&["scripted", "--all", "--episodes", "2", "--json"]);
    assert_eq!(j.as_array().map(Vec::len), Some(rows.len()));
    let err = failure(&["scripted", "--all", "--task", "3m"]);
    assert!(err.contains("cannot be used with"), "{err}");
}

// ---------------------------------------------------------------------------------------
// isa replay --seed
// ---------------------------------------------------------------------------------------

#[test]
fn replay_seeds_episode_k_with_seed_plus_k_and_says_so_on_its_first_line() {
    // 3m, every ally on stop: the enemies walk over and win; only the seeded tick order
    // differs between episodes.
    let input = "[1, 1, 1]\n".repeat(150);
    let v = lines(&isa(&["replay", "--task", "3m", "--seed", "5"], &input));
    assert_eq!(v.len(), 150);
    // The same actions stepped by hand, episode k reset with 5 + k.
    let s = Scenario::builtin("3m").unwrap();
    let mut env = Skirmish::new(&s, SkirmishOptions::default());
    let mut state = vec![0.0; env.state_dim()];
    let mut episode = 0;
    env.reset(5);
    let mut firsts = Vec::new();
    for (i, line) in v.iter().enumerate() {
        if env.is_done() {
            episode += 1;
            env.reset(5 + episode);
        }
        let first = env.steps() == 0;
        env.step(&[1, 1, 1]).unwrap();
        env.write_state(&mut state).unwrap();
        assert_eq!(line["episode"], episode, "line {i}");
        let got: Vec<f32> = serde_json::from_value(line["state"].clone()).unwrap();
        assert_eq!(got, state, "line {i}");
        if first {
            assert_eq!(line["seed"], 5 + episode, "line {i}");
            firsts.push(i);
        } else {
            assert!(line.get("seed").is_none(), "line {i}: {line}");
        }
    }
    assert!(firsts.len() >= 3, "{firsts:?}");
    // Episodes of different seeds differ (before the fix every episode was seed 0's).
    let a = &v[firsts[0]..firsts[1]];
    let b = &v[firsts[1]..firsts[2]];
    assert!(
        a.len() != b.len() || a.iter().zip(b).any(|(x, y)| x["state"] != y["state"]),
        "episodes 0 and 1 replayed the same trajectory"
    );
    // The default seed is 0.
    let v = lines(&isa(&["replay", "--task", "3m"], "[1, 1, 1]\n"));
    assert_eq!(v[0]["seed"], 0);
}
