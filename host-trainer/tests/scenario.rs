//! `--scenario FILE` end to end: every command that plays a task takes it (one of it and
//! `--task`), names a broken file's line, and a run of a scenario file records the file so
//! that `--resume`, `eval`, `export` and `render --run` play it without it, refusing a named
//! file that differs.

use std::path::{Path, PathBuf};

mod common;
use common::isa;

/// The shipped example, `isa-core/scenarios/examples/5m_vs_6m.scn`.
fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../isa-core/scenarios/examples/5m_vs_6m.scn")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("isa-scenario-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A run of a few thousand steps that takes seconds on one core: the example's preset
/// (8m's) with small networks, a short scope phase and rare greedy tests.
const TINY: &str = "scope_transitions = 200\nscope_episodes_per_draw = 1\nnum_envs = 2\n\
                    buffer_episodes = 4\nepisodes_per_update = 2\nupdate_epochs = 1\n\
                    hidden = 8\ntest_interval = 1000\ntest_episodes = 2\n";

fn write_config(dir: &Path) -> PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(&path, TINY).unwrap();
    path
}

/// Every command that takes `--task` takes `--scenario`, never both, and a broken file's
/// error names the file and its line (a capacity limit of the core too) on each.
#[test]
fn every_task_command_takes_a_scenario_file_and_names_its_bad_line() {
    let dir = scratch("bad");
    let bad = dir.join("bad.scn");
    // 17 allies: more than the core's 16 (line 4).
    std::fs::write(
        &bad,
        "name = big\nlimit = 5\nattack = 9 16\nally = 17 marine at 9 16\nenemy = 1 marine at 23 16\n",
    )
    .unwrap();
    let typo = dir.join("typo.scn");
    std::fs::write(&typo, "name = t\nlimit = 5\n\nenemy = 2 zergling at 3 3\n").unwrap();
    // 12 against 12: a state of 12 x 4 + 12 x 18 + 12 x 3 = 300 dimensions, over the core's
    // 256, on the enemies' line.
    let wide = dir.join("wide.scn");
    std::fs::write(
        &wide,
        "name = wide\nlimit = 5\nattack = 9 16\nally = 12 marine at 9 16\nenemy = 12 marine at 23 16\n",
    )
    .unwrap();
    let (bad_s, typo_s) = (bad.to_str().unwrap(), typo.to_str().unwrap());
    let wide_s = wide.to_str().unwrap();
    let out_gif = dir.join("e.gif");
    let run = dir.join("run");
    let commands: [&[&str]; 6] = [
        &["scope"],
        &["train", "--no-progress", "--out", run.to_str().unwrap()],
        &["bench", "--repeats", "1"],
        &["render", "--out", out_gif.to_str().unwrap()],
        &["replay"],
        &["scripted", "--policy", "random", "--episodes", "1"],
    ];
    for args in commands {
        for (file, needle) in [
            (
                bad_s,
                "line 4: more than 16 units on the ally side".to_string(),
            ),
            (typo_s, "line 4: unknown unit kind `zergling`".to_string()),
            (
                wide_s,
                "line 5: the state would have 300 dimensions, more than 256".to_string(),
            ),
        ] {
            let mut a = args.to_vec();
            a.extend(["--scenario", file]);
            let out = isa(&a, "");
            let err = stderr(&out);
            assert!(!out.status.success(), "{a:?}");
            assert!(err.contains(&format!("{file}: {needle}")), "{a:?}: {err}");
        }
        let mut a = args.to_vec();
        a.extend(["--task", "3m", "--scenario", bad_s]);
        let out = isa(&a, "");
        let err = stderr(&out);
        assert!(!out.status.success(), "{a:?}");
        assert!(
            err.contains("the argument '--task <TASK>' cannot be used with '--scenario <FILE>'"),
            "{a:?}: {err}"
        );
    }
    // A file that is missing is named.
    let out = isa(&["scope", "--scenario", "/nonexistent/x.scn"], "");
    assert!(
        stderr(&out).contains("reading /nonexistent/x.scn"),
        "{}",
        stderr(&out)
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `isa replay --scenario` steps the file's battle (5 agents, a state of 98 dimensions: 5 x 4
/// + 5 x 12 + 6 x 3) and `isa scope` measures it.
#[test]
fn replay_and_scope_play_the_file() {
    let file = example();
    let f = file.to_str().unwrap();
    let out = isa(&["replay", "--scenario", f], "[1,1,1,1,1]\n");
    assert!(out.status.success(), "{}", stderr(&out));
    let lines = common::lines(&out);
    assert_eq!(lines.len(), 1, "{}", stdout(&out));
    assert_eq!(lines[0]["obs"].as_array().unwrap().len(), 5);
    assert_eq!(lines[0]["state"].as_array().unwrap().len(), 98);
    // The scope's file in a scratch folder (never /dev/null: see atomic.rs).
    let dir = scratch("scope");
    let json = dir.join("scope.json");
    let out = isa(
        &[
            "scope",
            "--scenario",
            f,
            "--transitions",
            "100",
            "--json",
            json.to_str().unwrap(),
        ],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).starts_with("Influence scopes of 5m_vs_6m (5 agents, 98 state dims)"),
        "{}",
        stdout(&out)
    );
    let scope: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(scope.is_object(), "{scope}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The example trains through the CLI; its run records the file (name, hash, text) so that
/// a resume, `eval`, `render --run` and `export` need no file, and a resume or a render
/// given another file (or another task) is refused naming both; the exported policy (f32
/// and int8) records the file's name and hash, and the executor refuses it on another file.
#[test]
fn a_scenario_run_records_its_file_and_is_played_without_it() {
    let dir = scratch("run");
    let config = write_config(&dir);
    let cfg = config.to_str().unwrap();
    // A copy of the example the run is started from (and then changed): the run must not
    // need it again.
    let file = dir.join("5m.scn");
    std::fs::copy(example(), &file).unwrap();
    let f = file.to_str().unwrap();
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    let train = |extra: &[&str]| {
        let mut a = vec!["train", "--no-progress", "--checkpoint-every", "500"];
        a.extend(extra);
        isa(&a, "")
    };
    let stopped = train(&[
        "--scenario",
        f,
        "--config",
        cfg,
        "--steps",
        "3000",
        "--stop-at",
        "2000",
        "--out",
        r,
    ]);
    assert!(!stopped.status.success(), "stopped early on purpose");
    // The recorded scenario: its name, hash and text in scope.json.
    let scope: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("scope.json")).unwrap()).unwrap();
    let rec = &scope["config"]["scenario"];
    let text = std::fs::read_to_string(example()).unwrap();
    assert_eq!(scope["config"]["task"], "5m_vs_6m");
    assert_eq!(rec["name"], "5m_vs_6m");
    assert_eq!(rec["text"], text.as_str());
    let hash = format!(
        "{:016x}",
        isa_core::skirmish::scenario::fnv1a64(text.as_bytes())
    );
    assert_eq!(rec["fnv1a64"], hash.as_str());

    // Another file of the same name is refused on resume, naming both hashes.
    std::fs::write(&file, text.replace("limit = 70", "limit = 71")).unwrap();
    let other = train(&["--resume", r, "--scenario", f]);
    let err = stderr(&other);
    assert!(!other.status.success());
    assert!(
        err.contains(&format!(
            "is a run of the scenario 5m_vs_6m (fnv1a64 {hash}"
        )),
        "{err}"
    );
    assert!(
        err.contains(", not of the scenario 5m_vs_6m (fnv1a64"),
        "{err}"
    );
    let builtin = train(&["--resume", r, "--task", "3m"]);
    assert!(!builtin.status.success());
    assert!(
        stderr(&builtin).contains("not of 3m"),
        "{}",
        stderr(&builtin)
    );
    // Without the file (now changed) the run resumes from its record, to the end.
    std::fs::remove_file(&file).unwrap();
    let resumed = train(&["--resume", r]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["env_steps"].as_u64(), Some(3000), "{summary}");

    let out = isa(
        &["eval", "--run", r, "--policy", "explore", "--episodes", "3"],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("3 greedy episodes"),
        "{}",
        stdout(&out)
    );
    let gif = dir.join("e.png");
    let g = gif.to_str().unwrap();
    let out = isa(
        &[
            "render", "--run", r, "--policy", "explore", "--strip", "2", "--out", g,
        ],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).starts_with("5m_vs_6m: "), "{}", stdout(&out));
    // Named again: the same bytes pass, wherever they are; another task is refused.
    let out = isa(
        &[
            "render",
            "--run",
            r,
            "--policy",
            "explore",
            "--scenario",
            example().to_str().unwrap(),
            "--strip",
            "2",
            "--out",
            g,
        ],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let out = isa(&["render", "--run", r, "--task", "3m", "--out", g], "");
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains(&format!(
            "is a run of the scenario 5m_vs_6m (fnv1a64 {hash}"
        )),
        "{}",
        stderr(&out)
    );

    // The exported policy records the scenario (format version 4; int8: 5), and the
    // executor runs it on the example's bytes only.
    let policy = dir.join("p.isa");
    let p = policy.to_str().unwrap();
    let out = isa(
        &["export", "--run", r, "--policy", "explore", "--out", p],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains(&format!(
            "Exploration policy of scenario 5m_vs_6m (fnv1a64 {hash}), 5 agents"
        )),
        "{}",
        stdout(&out)
    );
    let bytes = std::fs::read(&policy).unwrap();
    let file = isa_core::policy::PolicyFile::parse(&bytes).unwrap();
    let def = isa_core::task::TaskDef::from_scenario_text(&text).unwrap();
    assert_eq!((file.version(), file.header().task), (4, def.policy_task()));
    let cfg = firmware_sim::world::RunConfig {
        episodes: 2,
        seed: 0,
        faults: firmware_sim::link::Faults::NONE,
    };
    firmware_sim::world::run(&file, def, &cfg).unwrap();
    let changed =
        isa_core::task::TaskDef::from_scenario_text(&text.replace("limit = 70", "limit = 71"))
            .unwrap();
    let err = firmware_sim::world::run(&file, changed, &cfg).unwrap_err();
    assert!(
        err.to_string().contains(&format!(
            "policy was trained on scenario 5m_vs_6m (fnv1a64 {hash}), not scenario 5m_vs_6m"
        )),
        "{err}"
    );
    let q = dir.join("q.isa");
    let args = [
        "export",
        "--run",
        r,
        "--policy",
        "explore",
        "--quantize",
        "int8",
        "--calibration-episodes",
        "2",
        "--out",
        q.to_str().unwrap(),
    ];
    let out = isa(&args, "");
    assert!(out.status.success(), "{}", stderr(&out));
    let qb = std::fs::read(&q).unwrap();
    let qf = isa_core::policy::quant::QuantFile::parse(&qb).unwrap();
    assert_eq!(u16::from_le_bytes([qb[8], qb[9]]), 5);
    assert_eq!(qf.header().task, def.policy_task());
    std::fs::remove_dir_all(&dir).ok();
}

/// The hash of the shipped example is fixed by its bytes: two runs of it (and this pinned
/// value, which changes only when the file does) agree.
#[test]
fn the_example_hash_is_stable() {
    let text = std::fs::read(example()).unwrap();
    let a = host_trainer::task::ScenarioFile::read(&example()).unwrap();
    let b = host_trainer::task::ScenarioFile::read(&example()).unwrap();
    assert_eq!(a.hash, b.hash);
    assert_eq!(a.hash, isa_core::skirmish::scenario::fnv1a64(&text));
    assert_eq!(format!("{:016x}", a.hash), EXAMPLE_HASH);
    assert_eq!(a.preset(), isa_core::task::TaskId::M8);
    assert_eq!(a.scenario.episode_limit(), 70);
    assert_eq!((a.scenario.n_agents(), a.scenario.n_enemies()), (5, 6));
}

/// fnv1a64 of `isa-core/scenarios/examples/5m_vs_6m.scn` as committed (Python's
/// `h = 0xcbf29ce484222325; for b in data: h = ((h ^ b) * 0x100000001b3) % 2**64` gives it).
const EXAMPLE_HASH: &str = "5564c488c26f2e94";
