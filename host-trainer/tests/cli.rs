//! The `isa` binary end to end: replay, scope output files and error messages.

use std::path::PathBuf;

use serde_json::Value;

mod common;
use common::{isa, lines};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("isa-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn replay_steps_the_task_by_its_rules() {
    // Navigation, 2 agents at (0,0). Agent 1's y-1 is unavailable at y = 0 and becomes stay.
    let out = isa(
        &["replay", "--task", "navigation", "--agents", "2"],
        "[4, 1]\n\n[2, 4]\n",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = lines(&out);
    assert_eq!(v.len(), 2);
    assert_eq!(
        v[0]["state"],
        serde_json::json!([1.0, 0.0, 0.0, 0.0, 12.0, 5.0, 12.0, 14.0])
    );
    assert_eq!(
        v[0]["obs"][1],
        serde_json::json!([0.0, 0.0, 12.0, 5.0, 12.0, 14.0])
    );
    // At (1,0) agent 0 may stay, y+1, x-1, x+1; at (0,0) agent 1 may stay, y+1, x+1.
    assert_eq!(
        v[0]["avail"],
        serde_json::json!([[1, 0, 1, 1, 1], [1, 0, 1, 0, 1]])
    );
    assert_eq!(
        v[1]["state"],
        serde_json::json!([1.0, 1.0, 1.0, 0.0, 12.0, 5.0, 12.0, 14.0])
    );
    assert_eq!(v[1]["step"], 2);
    assert_eq!(v[1]["reward"], 0.0);
    assert_eq!(v[1]["done"], false);
    assert_eq!(v[1]["success"], false);
}

#[test]
fn replay_starts_a_new_episode_after_the_end() {
    // Unlock with 1 agent: its lock is at (12,5): 12 x+1 then 5 y+1 unlocks it.
    let mut input = String::new();
    for _ in 0..12 {
        input.push_str("[4]\n");
    }
    for _ in 0..5 {
        input.push_str("[2]\n");
    }
    input.push_str("[4]\n");
    let out = isa(&["replay", "--task", "unlock", "--agents", "1"], &input);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = lines(&out);
    assert_eq!(v.len(), 18);
    assert_eq!(v[16]["reward"], 1.0);
    assert_eq!(v[16]["done"], true);
    assert_eq!(v[16]["success"], true);
    assert_eq!(v[17]["episode"], 1);
    assert_eq!(v[17]["step"], 1);
    assert_eq!(v[17]["state"], serde_json::json!([1.0, 0.0, 12.0, 5.0]));
}

#[test]
fn replay_errors_name_the_line() {
    for (input, needle) in [
        ("[0, 0, 0]\n[0, 0\n", "line 2"),
        (
            "[0, 0, 0]\n[0, 0]\n",
            "line 2: 2 actions given, the task has 3 agents",
        ),
        (
            "[0, 9, 0]\n",
            "line 1: agent 1's action 9 is out of range 0..6",
        ),
        (
            "[0, -1, 0]\n",
            "line 1: agent 1's action -1 is out of range",
        ),
        ("\"stay\"\n", "line 1"),
    ] {
        let out = isa(&["replay", "--task", "shooting"], input);
        assert!(!out.status.success(), "{input:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{input:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // Records before the bad line are written.
    let out = isa(&["replay", "--task", "shooting"], "[0, 0, 0]\nnope\n");
    assert_eq!(lines(&out).len(), 1);
}

#[test]
fn bad_flags_are_clear_errors() {
    for (args, needle) in [
        (vec!["scope", "--task", "chess"], "invalid value 'chess'"),
        (
            vec!["scope", "--task", "shooting", "--agents", "6"],
            "--agents 6: the shooting task takes at most 5 agents, got 6",
        ),
        (
            vec!["scope", "--task", "navigation", "--agents", "51"],
            "the navigation task takes at most 50 agents",
        ),
        (
            vec!["scope", "--agents", "0"],
            "--agents 0: a grid task needs at least one agent",
        ),
        (vec!["scope", "--delta=-0.5"], "--delta -0.5"),
        (vec!["scope", "--delta", "-1"], "--delta -1"),
        (vec!["scope", "--delta", "NaN"], "--delta NaN"),
        (vec!["scope", "--transitions", "0"], "--transitions 0"),
        (
            vec!["scope", "--transitions", "1000001"],
            "at most 1000000 transitions",
        ),
        (
            vec!["replay", "--task", "unlock", "--agents", "99"],
            "the unlock task takes at most 50 agents",
        ),
        (
            vec!["eval", "--run", "/nonexistent/run"],
            "/nonexistent/run is not a run directory",
        ),
        (
            vec!["eval", "--run", "/tmp", "--episodes", "0"],
            "0 is not in 1..=100000000",
        ),
        (
            vec!["render", "--task", "3m", "--strip", "0"],
            "0 is not in 1..=64",
        ),
        (
            vec!["render", "--task", "3m", "--out", "/nonexistent/dir/e.gif"],
            "creating /nonexistent/dir/e.gif: No such file or directory",
        ),
        (vec!["train", "--threads", "0"], "0 is not in 1..=65536"),
        (
            vec!["train", "--steps", "9223372036854775808"],
            "invalid value '9223372036854775808' for '--steps <STEPS>'",
        ),
        (
            vec!["train", "--steps", "0"],
            "invalid value '0' for '--steps <STEPS>'",
        ),
        (
            vec!["train", "--seeds", "0..2", "--jobs", "0"],
            "invalid value '0' for '--jobs <JOBS>'",
        ),
        (
            vec!["scope", "--episodes-per-draw", "1000000000"],
            "--episodes-per-draw 1000000000: at most 1024",
        ),
        (vec!["bench", "--threads", "1,0"], "0 is not in 1..=65536"),
        // A GIF's delay is a u16 of centiseconds: 655,360 ms had wrapped to 0.
        (
            vec!["render", "--task", "3m", "--frame-ms", "655360"],
            "invalid value '655360' for '--frame-ms <FRAME_MS>': 655360 is not in 10..=655350",
        ),
        (
            vec!["render", "--task", "3m", "--frame-ms", "5"],
            "5 is not in 10..=655350",
        ),
        (
            vec!["scope", "--seed", "18446744073709551616"],
            "invalid value '18446744073709551616' for '--seed <SEED>'",
        ),
        (
            vec!["train", "--resume", "/nonexistent/run"],
            "no checkpoint to resume: /nonexistent/run/checkpoint.safetensors does not exist",
        ),
    ] {
        let out = isa(&args, "");
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// Echoed bad input is cut to an excerpt with its length: a 10 MB configuration value and
/// 1 MB ones (a number, a key, an unclosed string), a 1 MB replay line and a 100 kB flag value
/// each give an error of a few hundred bytes that still names what is wrong.
#[test]
fn echoed_input_is_cut_to_an_excerpt() {
    let dir = scratch("excerpt");
    let big = "x".repeat(10_000_000);
    let (mb, nines) = ("x".repeat(1_000_000), "9".repeat(1_000_000));
    for (name, text, needle) in [
        (
            "string",
            format!("hidden = \"{big}\"\n"),
            "(10000003 bytes)",
        ),
        ("number", format!("hidden = {nines}\n"), "(1000000 bytes)"),
        ("key", format!("{mb} = 1\n"), "unknown key `xxxx"),
        ("open", format!("task = 3\nhidden = \"{mb}\n"), "line 2"),
    ] {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, &text).unwrap();
        let out = isa(
            &[
                "bench",
                "--task",
                "navigation",
                "--config",
                path.to_str().unwrap(),
            ],
            "",
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name} was accepted");
        assert!(err.len() < 800, "{name}: {} bytes of error", err.len());
        assert!(
            err.contains(needle) && err.contains(&format!("{name}.toml")),
            "{name}: {err}"
        );
    }
    let line = format!("[{}]\n", "1".repeat(1_000_000));
    let out = isa(&["replay", "--task", "navigation"], &line);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.len() < 800, "{} bytes of error", err.len());
    assert!(
        err.contains("line 1: expected a JSON array") && err.contains("(1000002 bytes)"),
        "{err}"
    );
    let value = "y".repeat(100_000);
    let out = isa(&["train", "--task", &value], "");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.len() < 800, "{} bytes of error", err.len());
    assert!(
        err.contains("for '--task <TASK>'") && err.contains("(100002 bytes)"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `isa bench` times the PPO learners: a QMIX configuration is refused, saying where a QMIX
/// run's speed is; `isa train --algo qmix --ablation` is refused as IPPO's is.
#[test]
fn bench_refuses_qmix_and_qmix_takes_no_ablation() {
    let dir = scratch("bench-qmix");
    let cfg = dir.join("qmix.toml");
    std::fs::write(&cfg, "algo = \"qmix\"\n").unwrap();
    let out = isa(
        &[
            "bench",
            "--task",
            "shooting",
            "--config",
            cfg.to_str().unwrap(),
        ],
        "",
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("a QMIX run reports"),
        "{err}"
    );
    let run = dir.join("run");
    let out = isa(
        &[
            "train",
            "--task",
            "shooting",
            "--algo",
            "qmix",
            "--ablation",
            "no-eq4",
            "--out",
            run.to_str().unwrap(),
        ],
        "",
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("the `qmix` baseline has none"),
        "{err}"
    );
    assert!(!run.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// A configuration key out of its range is refused before anything runs, by `isa train` and
/// `isa bench` alike, with the file, the key, the value and the range.
#[test]
fn a_config_key_out_of_its_range_is_named() {
    let dir = scratch("bad-config");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "clip_coef = -0.2\n").unwrap();
    let out_dir = dir.join("run");
    let cases = [
        vec![
            "train",
            "--task",
            "shooting",
            "--no-progress",
            "--config",
            bad.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ],
        vec![
            "bench",
            "--task",
            "shooting",
            "--config",
            bad.to_str().unwrap(),
        ],
    ];
    for args in cases {
        let out = isa(&args, "");
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("bad.toml")
                && err.contains("`clip_coef` = -0.2 is outside its range (0, 1)"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(
        !out_dir.exists(),
        "a refused run wrote {}",
        out_dir.display()
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scope_writes_json_and_heat_maps() {
    let dir = scratch("scope");
    let json = dir.join("scope.json");
    let png = dir.join("scope.png");
    let out = isa(
        &[
            "scope",
            "--task",
            "shooting",
            "--seed",
            "3",
            "--json",
            json.to_str().unwrap(),
            "--heatmap",
            png.to_str().unwrap(),
        ],
        "",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("D^c = {shots}"), "{text}");
    assert!(text.contains("D(shoot) = {shots}"), "{text}");

    let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["d_c"], serde_json::json!([6]));
    assert_eq!(report["d_i"][1], serde_json::json!([2, 3, 6]));
    assert_eq!(report["d_special"][2], serde_json::json!([4, 5]));
    assert_eq!(report["d_action"][0][5], serde_json::json!([6]));
    for key in ["scores_conditioned", "scores_pooled"] {
        let t = report[key].as_array().unwrap();
        assert_eq!(t.len(), 3, "{key}: agents");
        assert_eq!(t[0].as_array().unwrap().len(), 6, "{key}: actions");
        assert_eq!(t[0][0].as_array().unwrap().len(), 7, "{key}: dims");
    }
    assert_eq!(report["config"]["seed"], 3);

    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert!(width > 400 && height > 300, "{width}x{height}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scope_refuses_an_unwritable_output() {
    let out = isa(
        &[
            "scope",
            "--task",
            "shooting",
            "--json",
            "/nonexistent-dir/x.json",
        ],
        "",
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent-dir/x.json"), "{err}");
}

/// `isa scope --json FILE` writes FILE.tmp and renames it: a write that fails (here FILE.tmp
/// cannot be created, a folder of that name is in the way) names FILE and leaves the good
/// FILE of an earlier run whole, where it used to be truncated first.
#[test]
fn scope_json_never_replaces_a_good_file_by_a_partial_one() {
    let dir = scratch("atomic-scope");
    let json = dir.join("scope.json");
    let json_s = json.to_str().unwrap();
    let ok = isa(&["scope", "--task", "shooting", "--json", json_s], "");
    assert!(ok.status.success());
    let good = std::fs::read(&json).unwrap();
    assert!(!dir.join("scope.json.tmp").exists());
    std::fs::create_dir_all(dir.join("scope.json.tmp")).unwrap();
    let out = isa(&["scope", "--task", "unlock", "--json", json_s], "");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("writing {json_s}")), "{err}");
    assert_eq!(std::fs::read(&json).unwrap(), good);
    std::fs::remove_dir_all(&dir).ok();
}

/// A reader that goes away (`isa scope | head -1`) ends the program quietly, not in a panic.
#[test]
fn a_closed_pipe_is_not_a_panic() {
    use std::io::Read;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_isa"))
        .args(["scope", "--task", "navigation"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end at once.
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A baseline run (`isa train --algo ALGO` on 3m, a tiny configuration) writes its metrics and
/// its only policy, which is taken without `--policy`: `eval`, `export` and `render` play it
/// (it is stored as the exploration policy's file); its goal-conditioned policy is refused,
/// naming the baseline (`article` and its name: "an IPPO").
fn a_baseline_run_is_evaluated_exported_and_drawn_by_default(algo: &str, article: &str) {
    use isa_core::task::TaskId;
    let dir = scratch(&format!("{algo}-run"));
    let mut config = toml::Table::try_from(common::tiny(TaskId::M3, 3, 600)).unwrap();
    config.remove("algo");
    config.insert("test_interval".into(), 500.into());
    let config_file = dir.with_extension("toml");
    std::fs::write(&config_file, toml::to_string(&config).unwrap()).unwrap();
    let run = dir.to_str().unwrap();
    let train = [
        "train",
        "--task",
        "3m",
        "--algo",
        algo,
        "--config",
        config_file.to_str().unwrap(),
        "--threads",
        "1",
        "--no-progress",
        "--out",
        run,
    ];
    let out = isa(&train, "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.split(',').nth(1) == Some("team")),
        "{csv}"
    );
    assert_eq!(
        csv.lines().count(),
        4,
        "a header, tests at steps 0, 500 and 600: {csv}"
    );
    let written = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(written.contains(&format!("algo = \"{algo}\"")), "{written}");
    let policy = dir.join("p.isa");
    let picture = dir.join("e.png");
    for (args, needle) in [
        (
            vec!["eval", "--run", run, "--episodes", "2"],
            "explore policy, 2 greedy episodes",
        ),
        (
            vec!["export", "--run", run, "--out", policy.to_str().unwrap()],
            "Exploration policy of 3m",
        ),
        (
            vec![
                "eval",
                "--run",
                run,
                "--policy",
                "explore-best",
                "--episodes",
                "2",
            ],
            "explore-best policy, 2 greedy episodes",
        ),
        (
            vec![
                "export",
                "--run",
                run,
                "--policy",
                "explore-best",
                "--out",
                policy.to_str().unwrap(),
            ],
            "Exploration policy of 3m",
        ),
        (
            vec![
                "render",
                "--task",
                "3m",
                "--run",
                run,
                "--strip",
                "2",
                "--out",
                picture.to_str().unwrap(),
            ],
            "played by explore.safetensors policy",
        ),
    ] {
        let out = isa(&args, "");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(text.contains(needle), "{args:?}: {text}");
    }
    let out = isa(&["eval", "--run", run, "--policy", "goal-best"], "");
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        text.contains(&format!(
            "is {article} baseline run: it has no goal-conditioned policy"
        )),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_file(&config_file).ok();
}

#[test]
fn an_ippo_run_is_evaluated_exported_and_drawn_by_default() {
    a_baseline_run_is_evaluated_exported_and_drawn_by_default("ippo", "an IPPO");
}

/// MAPPO's actor is decentralised (its centralised critic is for training only): it is
/// exported and played as IPPO's is.
#[test]
fn a_mappo_run_is_evaluated_exported_and_drawn_by_default() {
    a_baseline_run_is_evaluated_exported_and_drawn_by_default("mappo", "a MAPPO");
}

/// `--algo mappo` with one of ISA's ablations is refused before anything is written.
#[test]
fn mappo_with_an_ablation_is_refused() {
    let dir = scratch("mappo-ablation");
    let out = isa(
        &[
            "train",
            "--task",
            "3m",
            "--algo",
            "mappo",
            "--ablation",
            "no-eq4",
            "--out",
            dir.to_str().unwrap(),
        ],
        "",
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("the ablation `no-eq4` is one of ISA; the `mappo` baseline has none"),
        "{err}"
    );
    assert!(!dir.join("metrics.csv").exists(), "nothing is written");
}

/// Two `isa train --out D` at once: the second fails at once, naming the first (its pid),
/// and leaves D's files alone; once the first is killed (its lock dies with it), the folder's
/// stale `running.json` is taken over by the next run.
#[test]
fn a_run_folder_has_one_writer() {
    use std::process::{Command, Stdio};
    let dir = scratch("one-writer");
    let out = dir.join("run");
    let train = |steps: &str| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_isa"));
        cmd.args([
            "train",
            "--task",
            "shooting",
            "--algo",
            "ippo",
            "--no-progress",
        ])
        .args(["--steps", steps])
        .arg("--out")
        .arg(&out)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        cmd
    };
    let mut first = train("100000000").spawn().unwrap();
    let marker = out.join("running.json");
    let pid = first.id().to_string();
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(&marker).is_ok_and(|t| t.contains(&pid)) {
        assert!(
            t0.elapsed().as_secs() < 120,
            "the first run never took the folder"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let second = train("2000").output().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second writer ran: {err}");
    assert!(
        err.contains("is in use") && err.contains(&format!("pid {pid}")),
        "{err}"
    );
    assert!(first.try_wait().unwrap().is_none(), "the first run stopped");
    first.kill().unwrap();
    first.wait().unwrap();
    // Killed: its file stays, stale; the next run takes the folder over and finishes.
    assert!(marker.exists());
    let third = train("3000").output().unwrap();
    assert!(
        third.status.success(),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );
    assert!(!marker.exists(), "the lock outlived its run");
    assert!(out.join("summary.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// A configuration inside every range but beyond the machine's memory (or `--max-memory`) is
/// refused before anything runs or is written, with its estimate.
#[test]
fn a_configuration_beyond_the_memory_is_refused_at_once() {
    let dir = scratch("memory");
    let big = dir.join("big.toml");
    std::fs::write(&big, "hidden = 1024\nbuffer_episodes = 4096\n").unwrap();
    let out_dir = dir.join("run");
    let out = out_dir.to_str().unwrap();
    let big = big.to_str().unwrap();
    for (args, needle) in [
        (
            vec![
                "train",
                "--task",
                "10m_vs_11m",
                "--config",
                big,
                "--out",
                out,
            ],
            "more than this machine's memory",
        ),
        (
            vec!["bench", "--task", "10m_vs_11m", "--config", big],
            "more than this machine's memory",
        ),
        (
            vec![
                "train",
                "--task",
                "shooting",
                "--max-memory",
                "1M",
                "--out",
                out,
            ],
            "more than the --max-memory (1.0 MiB)",
        ),
        (
            vec!["train", "--max-memory", "lots", "--out", out],
            "invalid value 'lots' for '--max-memory <SIZE>'",
        ),
    ] {
        let t = std::time::Instant::now();
        let run = isa(&args, "");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle)
                && (needle.starts_with("invalid") || err.contains("needs an estimated")),
            "{args:?}: {err}"
        );
        assert!(
            t.elapsed().as_secs() < 30,
            "{args:?} took {:?}",
            t.elapsed()
        );
        assert!(!out_dir.exists(), "a refused run wrote {out}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
