//! Checkpoints and `--resume`: a run stopped after a checkpoint and resumed ends as the
//! uninterrupted run (metrics rows, networks, goals), and checkpoints that do not fit are
//! refused with a message saying why.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use host_trainer::config::{Algo, TrainConfig};
use host_trainer::train::{
    train_with, Checkpoints, TrainOptions, CHECKPOINT, EXPLORE_BEST_POLICY, EXPLORE_POLICY,
    GOALS_BEST, GOAL_BEST_POLICY, GOAL_POLICY,
};
use isa_core::task::TaskId;

mod common;

/// A small run's settings: `common::tiny` with 4 environments, updates of 8 episodes in 2
/// epochs, hidden size 8, a test every 500 env steps.
fn small(task: TaskId, agents: usize, steps: usize) -> TrainConfig {
    let mut cfg = common::tiny(task, agents, steps);
    cfg.num_envs = 4;
    cfg.buffer_episodes = 8;
    cfg.episodes_per_update = 4;
    cfg.update_epochs = 2;
    cfg.hidden = 8;
    cfg.test_interval = 500;
    cfg
}

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("isa-ckpt-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

/// Navigation with one agent, seed 5: phase C starts after about 2,300 env steps, so that a
/// 4,000-step budget holds both phases and the switch.
fn navigation(out: &Path, steps: usize) -> TrainOptions {
    TrainOptions {
        task: TaskId::Navigation.into(),
        seed: 5,
        config: small(TaskId::Navigation, 1, steps).try_into().unwrap(),
        out: out.to_path_buf(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
    }
}

/// Shooting with its 3 agents (a common scope, the shot counter), seed 0: phase B only in a
/// few thousand env steps.
fn shooting(out: &Path, steps: usize) -> TrainOptions {
    TrainOptions {
        task: TaskId::Shooting.into(),
        seed: 0,
        config: small(TaskId::Shooting, 3, steps).try_into().unwrap(),
        out: out.to_path_buf(),
        progress: false,
        shared_bars: None,
        update_log: false,
        threads: 1,
    }
}

/// `o` with its configuration changed by `f` (and checked again).
fn with(mut o: TrainOptions, f: impl FnOnce(&mut TrainConfig)) -> TrainOptions {
    let mut cfg = o.config.into_inner();
    f(&mut cfg);
    o.config = cfg.try_into().unwrap();
    o
}

fn every(steps: usize) -> Checkpoints {
    Checkpoints {
        every: steps,
        ..Checkpoints::default()
    }
}

/// The metrics rows of a run without the wall-clock column (`sps`): CSV lines and JSON lines.
fn rows(run: &Path) -> (Vec<String>, Vec<String>) {
    let csv = common::csv_rows_without_sps(run);
    let jsonl = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let jsonl = jsonl
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("sps").unwrap();
            v.to_string()
        })
        .collect();
    (csv, jsonl)
}

/// Rows the checkpoint of `run` counts, from its header.
fn checkpoint_rows(run: &Path) -> usize {
    let bytes = std::fs::read(run.join(CHECKPOINT)).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["state"]).unwrap();
    state["metrics_rows"].as_u64().unwrap() as usize
}

/// A checkpoint's tensors (name and bytes) and its state without the wall-clock fields.
fn checkpoint_contents(run: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value) {
    let bytes = std::fs::read(run.join(CHECKPOINT)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(name, t)| (name, t.data().to_vec()))
        .collect();
    tensors.sort();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut state: serde_json::Value =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["state"]).unwrap();
    let o = state.as_object_mut().unwrap();
    o.remove("time").unwrap();
    o.remove("wall_seconds").unwrap();
    (tensors, state)
}

/// Everything a finished run leaves that the seed decides: metrics rows, final networks,
/// goals, the summary without its wall times, and the last checkpoint (every generator,
/// counter and buffer at the end, so that state the metrics do not show yet is compared
/// too).
fn assert_same_run(a: &Path, b: &Path) {
    assert_eq!(rows(a), rows(b), "metrics rows");
    let (ta, sa) = checkpoint_contents(a);
    let (tb, sb) = checkpoint_contents(b);
    assert_eq!(sa, sb, "the last checkpoints' states");
    assert_eq!(ta.len(), tb.len());
    for ((na, da), (nb, db)) in ta.iter().zip(&tb) {
        assert_eq!(na, nb);
        assert!(da == db, "the last checkpoints' `{na}` differ");
    }
    for f in [
        GOAL_POLICY,
        EXPLORE_POLICY,
        GOAL_BEST_POLICY,
        EXPLORE_BEST_POLICY,
        "goals.json",
    ] {
        let (x, y) = (std::fs::read(a.join(f)).ok(), std::fs::read(b.join(f)).ok());
        assert!(
            x.is_some() || f == GOAL_POLICY || f == GOAL_BEST_POLICY,
            "{f} is written"
        );
        assert!(x == y, "{f} differs");
    }
    let summary = |d: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap())
                .unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("wall_seconds");
        o.remove("time");
        v
    };
    assert_eq!(summary(a), summary(b));
}

/// A QMIX run on shooting: replay buffer of 16 episodes, batches of 4, targets updated every
/// 8 episodes, epsilon annealed over 1,000 env steps; one batch of 4 episodes is 240 env steps.
fn qmix(out: &Path, steps: usize) -> TrainOptions {
    with(shooting(out, steps), |c| {
        c.algo = Algo::Qmix;
        c.qmix.buffer_episodes = 16;
        c.qmix.batch_episodes = 4;
        c.qmix.target_update_episodes = 8;
        c.qmix.epsilon_anneal_steps = 1_000;
    })
}

/// The checkpoint holds the replay buffer, the targets, Adam and the generator: a QMIX run
/// stopped after the buffer has wrapped and resumed ends as the uninterrupted one.
#[test]
fn a_stopped_and_resumed_qmix_run_ends_as_the_uninterrupted_one() {
    let steps = 6_000;
    let full = dir("qmix-full");
    train_with(&qmix(&full, steps), &every(1_000)).unwrap();
    let cut = dir("qmix-cut");
    let stop = Checkpoints {
        stop_at: Some(4_400),
        ..every(1_000)
    };
    let err = train_with(&qmix(&cut, steps), &stop).unwrap_err();
    assert!(
        format!("{err:#}").contains("stopped at env step"),
        "{err:#}"
    );
    assert!(rows(&cut).1.len() > checkpoint_rows(&cut));
    let resume = Checkpoints {
        resume: true,
        ..every(1_000)
    };
    train_with(&qmix(&cut, steps), &resume).unwrap();
    assert_same_run(&full, &cut);
    let (csv, _) = rows(&full);
    assert!(csv[1..].iter().all(|l| l.contains(",team,")), "{csv:?}");
    // A learner step ran: the TD loss (value_loss) is logged.
    assert!(
        csv.last().unwrap().split(',').nth(7).unwrap() != "0",
        "{csv:?}"
    );
    for d in [full, cut] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn a_stopped_and_resumed_run_ends_as_the_uninterrupted_one() {
    let steps = 4_000;
    let full = dir("full");
    train_with(&navigation(&full, steps), &every(700)).unwrap();
    let (csv, _) = rows(&full);
    let phase = |step: &str| csv.iter().find(|l| l.starts_with(step)).unwrap().clone();
    assert!(phase("1800,").contains(",explore,"), "{csv:?}");
    assert!(phase("2800,").contains(",goal,"), "{csv:?}");

    // Stopped twice, each time a test after the last checkpoint: at 1,800 env steps (phase
    // B, checkpoint at 1,400), then at 3,300 (phase C, checkpoint at 2,800); the run
    // switches phase in between.
    let cut = dir("cut");
    let resume = Checkpoints {
        resume: true,
        ..every(700)
    };
    for (k, stop) in [1_800, 3_300].into_iter().enumerate() {
        let ck = Checkpoints {
            stop_at: Some(stop),
            resume: k > 0,
            ..every(700)
        };
        let err = train_with(&navigation(&cut, steps), &ck).unwrap_err();
        assert!(
            format!("{err:#}").contains("stopped at env step"),
            "{err:#}"
        );
        assert!(
            rows(&cut).1.len() > checkpoint_rows(&cut),
            "a row after the checkpoint is written, and must be cut on resume"
        );
    }
    train_with(&navigation(&cut, steps), &resume).unwrap();
    assert_same_run(&full, &cut);
    // Resuming the finished run from its last checkpoint redoes the last test only.
    train_with(&navigation(&cut, steps), &resume).unwrap();
    assert_same_run(&full, &cut);
    for d in [full, cut] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// The tensors of a safetensors file whose names start with `prefix`, sorted.
fn tensors(path: &Path, prefix: &str) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .map(|(name, t)| (name, t.data().to_vec()))
        .collect();
    out.sort();
    out
}

#[test]
fn each_policy_is_kept_as_it_was_at_its_best_test() {
    let steps = 4_000;
    let full = dir("best-full");
    train_with(&navigation(&full, steps), &every(0)).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("summary.json")).unwrap()).unwrap();
    // The first test of the highest rate of each phase, from the metrics.
    let (csv, _) = rows(&full);
    let best_of = |phase: &str| {
        let mut best: Option<(f64, u64)> = None;
        for line in &csv[1..] {
            let cells: Vec<&str> = line.split(',').collect();
            let (step, rate) = (cells[0].parse().unwrap(), cells[2].parse().unwrap());
            if cells[1] == phase && best.is_none_or(|(r, _)| rate > r) {
                best = Some((rate, step));
            }
        }
        best.unwrap()
    };
    // Phase C's start falls after the last test of phase B and no later than the first of C.
    let phase_steps = |phase: &str| -> Vec<u64> {
        csv[1..]
            .iter()
            .map(|line| line.split(',').collect::<Vec<_>>())
            .filter(|cells| cells[1] == phase)
            .map(|cells| cells[0].parse().unwrap())
            .collect()
    };
    let start = summary["goal_phase_step"]
        .as_u64()
        .expect("phase C started");
    assert!(
        phase_steps("explore").iter().all(|&e| e < start),
        "{summary}"
    );
    assert!(start <= phase_steps("goal")[0], "{summary}");
    for (key, phase) in [("best_explore", "explore"), ("best_goal", "goal")] {
        let (rate, step) = best_of(phase);
        assert_eq!(summary[key]["env_step"].as_u64(), Some(step), "{summary}");
        assert_eq!(
            summary[key]["success_rate"].as_f64(),
            Some(rate),
            "{summary}"
        );
    }

    // The goal-conditioned policy's best file holds the networks of its best test: those of
    // a checkpoint taken at that test's loop boundary by the same run stopped there. (In so
    // short a run every test reads 0, so each best is its phase's first test, not the last: a
    // best file rewritten at every test, or never written, fails; which rate beats which is
    // the unit test's.)
    let step = summary["best_goal"]["env_step"].as_u64().unwrap() as usize;
    let cut = dir("best-cut");
    let ck = Checkpoints {
        stop_at: Some(step),
        ..every(step)
    };
    train_with(&navigation(&cut, steps), &ck).unwrap_err();
    for prefix in ["actor.", "critic."] {
        let kept = tensors(&full.join(GOAL_BEST_POLICY), prefix);
        assert!(!kept.is_empty());
        assert!(kept == tensors(&cut.join(CHECKPOINT), prefix), "{prefix}");
    }
    // The exploration policy's best is its first test, at the run's first loop boundary
    // (where no checkpoint falls): the untrained networks, not those phase B ended with.
    assert_eq!(summary["best_explore"]["env_step"], 300);
    assert!(
        tensors(&full.join(EXPLORE_BEST_POLICY), "actor.")
            != tensors(&full.join(EXPLORE_POLICY), "actor.")
    );
    // Its goals are the buffer at that test (the metrics row's `goals` count).
    let kept: Vec<Vec<f32>> =
        serde_json::from_str(&std::fs::read_to_string(full.join(GOALS_BEST)).unwrap()).unwrap();
    let row = csv
        .iter()
        .find(|l| l.starts_with(&format!("{step},")))
        .unwrap();
    assert_eq!(
        row.rsplit(',').next(),
        Some(kept.len().to_string().as_str())
    );
    // A fresh run in the same directory starts with none of the earlier run's files.
    let short = with(navigation(&full, 1_000), |c| c.test_interval = 10_000);
    train_with(&short, &every(0)).unwrap();
    for f in [GOAL_POLICY, GOAL_BEST_POLICY, GOALS_BEST] {
        assert!(!full.join(f).exists(), "{f} of the earlier run is left");
    }
    for d in [full, cut] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// A binary's run to stop and resume: the uninterrupted run (`tag`-full, written by the
/// library), an empty directory for the binary's run, and the TOML of their configuration.
/// Long enough to be stopped mid-run in an optimised build too.
fn binary_case(tag: &str) -> (usize, PathBuf, PathBuf, PathBuf) {
    let steps = if cfg!(debug_assertions) {
        3_000
    } else {
        40_000
    };
    let full = dir(&format!("{tag}-full"));
    train_with(&shooting(&full, steps), &every(1_000)).unwrap();
    let run = dir(tag);
    std::fs::create_dir_all(&run).unwrap();
    let config = run.with_extension("toml");
    std::fs::write(
        &config,
        toml::to_string(&shooting(&run, steps).config).unwrap(),
    )
    .unwrap();
    (steps, full, run, config)
}

#[test]
fn a_killed_binary_resumes_to_the_uninterrupted_run() {
    let (_, full, run, config) = binary_case("bin-kill");
    let isa = |extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_isa"));
        c.args([
            "train",
            "--task",
            "shooting",
            "--seed",
            "0",
            "--no-progress",
        ])
        .args(["--checkpoint-every", "1000", "--config"])
        .arg(&config)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        c
    };
    let mut child = isa(&["--out"]).arg(&run).spawn().unwrap();
    // kill -9 once a checkpoint exists.
    let t = Instant::now();
    while !run.join(CHECKPOINT).exists() && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run is still going"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!run.join("summary.json").exists(), "killed before its end");
    // The checkpoint says which run it is: no flag repeated.
    resumes_to_the_uninterrupted_run(&full, &run, &config, "1000");
}

/// `isa train --resume RUN` with nothing else but `--checkpoint-every EVERY` succeeds and ends
/// as the uninterrupted run `full`; then the case's files are removed.
fn resumes_to_the_uninterrupted_run(full: &Path, run: &Path, config: &Path, every: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_isa"))
        .args(["train", "--no-progress", "--checkpoint-every", every])
        .arg("--resume")
        .arg(run)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_same_run(full, run);
    std::fs::remove_dir_all(full).ok();
    std::fs::remove_dir_all(run).ok();
    std::fs::remove_file(config).ok();
}

/// A finished tiny run with a checkpoint, copied into a fresh directory per case.
fn finished_run(tag: &str) -> PathBuf {
    let d = dir(tag);
    train_with(&shooting(&d, 1_500), &every(500)).unwrap();
    d
}

fn resume_error(o: &TrainOptions) -> String {
    let ck = Checkpoints {
        resume: true,
        ..Checkpoints::default()
    };
    format!("{:#}", train_with(o, &ck).unwrap_err())
}

#[test]
fn checkpoints_that_do_not_fit_are_refused() {
    let run = finished_run("refuse");
    let csv = std::fs::read(run.join("metrics.csv")).unwrap();
    let check = |o: TrainOptions, expected: &str| {
        let err = resume_error(&o);
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
        assert_eq!(
            std::fs::read(run.join("metrics.csv")).unwrap(),
            csv,
            "a refusal changes nothing"
        );
    };

    // Another task.
    let mut o = shooting(&run, 1_500);
    o.task = TaskId::Navigation.into();
    check(
        o,
        "it is a checkpoint of task shooting (seed 0), this run is task navigation",
    );
    // Another seed.
    let mut o = shooting(&run, 1_500);
    o.seed = 1;
    check(o, "this run is task shooting (seed 1)");
    // Another network shape, a smaller budget (a larger one extends the run).
    let o = with(shooting(&run, 1_500), |c| c.hidden = 16);
    check(o, "`hidden` is 8 in the checkpoint, 16 here");
    check(
        shooting(&run, 1_000),
        "`total_steps` is 1500 in the checkpoint, 1000 here",
    );

    let path = run.join(CHECKPOINT);
    let good = std::fs::read(&path).unwrap();
    // Truncated (as a copy cut short would be).
    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    check(
        shooting(&run, 1_500),
        "damaged or truncated: not a valid safetensors file",
    );
    std::fs::write(&path, &good[..5]).unwrap();
    check(
        shooting(&run, 1_500),
        "damaged or truncated: not a valid safetensors file",
    );
    // One flipped bit in the tensor data.
    let mut bad = good.clone();
    *bad.last_mut().unwrap() ^= 0x10;
    std::fs::write(&path, &bad).unwrap();
    check(shooting(&run, 1_500), "checksum mismatch");
    // Another safetensors file (a policy) in its place.
    std::fs::copy(run.join(EXPLORE_POLICY), &path).unwrap();
    check(shooting(&run, 1_500), "not an `isa train` checkpoint");
    // None at all.
    std::fs::remove_file(&path).unwrap();
    check(shooting(&run, 1_500), "no checkpoint to resume");

    // A crash while writing leaves a temporary file beside the checkpoint: it is ignored.
    std::fs::write(&path, &good).unwrap();
    std::fs::write(run.join(format!("{CHECKPOINT}.tmp")), &good[..100]).unwrap();
    let ck = Checkpoints {
        resume: true,
        ..Checkpoints::default()
    };
    train_with(&shooting(&run, 1_500), &ck).unwrap();
    std::fs::remove_dir_all(&run).ok();
}

/// `--resume` checks the metrics rows it keeps: random bytes, another header, a row with a
/// field missing or a word for a number, a JSON line that is not a row, the two files out of
/// step, and a 10 MB line are each refused naming the file and the line (the long line cut
/// to an excerpt), and the files are left as they were.
#[test]
fn damaged_metrics_are_refused_on_resume() {
    let run = finished_run("metrics");
    let (csv_path, jsonl_path) = (run.join("metrics.csv"), run.join("metrics.jsonl"));
    let (csv, jsonl) = (
        std::fs::read_to_string(&csv_path).unwrap(),
        std::fs::read_to_string(&jsonl_path).unwrap(),
    );
    let rows = checkpoint_rows(&run);
    assert!(rows >= 2, "{rows} rows");
    // Line `k` (1-based) of `text` replaced by `with`.
    let edit = |text: &str, k: usize, with: &str| -> String {
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        lines[k - 1] = with.to_string();
        lines.join("\n") + "\n"
    };
    let csv_row = csv.lines().nth(2).unwrap();
    // `csv_row` with its cell `k` set to `v`.
    let with_cell = |k: usize, v: &str| -> String {
        let mut cells: Vec<&str> = csv_row.split(',').collect();
        cells[k] = v;
        cells.join(",")
    };
    let mut rng = isa_core::rng::Rng::new(18);
    // Random bytes with a newline every 16 bytes or so: enough lines, none of them rows.
    let random: Vec<u8> = (0..4096)
        .map(|_| match rng.below(16) {
            0 => b'\n',
            _ => rng.below(256) as u8,
        })
        .collect();
    let long = "9".repeat(10_000_000);
    let cases: Vec<(&Path, Vec<u8>, String)> = vec![
        (&csv_path, random, "metrics.csv line 1".into()),
        (
            &csv_path,
            edit(&csv, 1, "env_step,phase").into_bytes(),
            "metrics.csv line 1 is not the metrics header".into(),
        ),
        (
            &csv_path,
            edit(&csv, 3, &csv_row[..csv_row.rfind(',').unwrap()]).into_bytes(),
            "metrics.csv line 3: 10 fields, a row has 11".into(),
        ),
        (
            &csv_path,
            edit(&csv, 2, &with_cell(1, "warp")).into_bytes(),
            "metrics.csv line 2: `phase` is \"warp\"".into(),
        ),
        (
            &csv_path,
            edit(&csv, 2, &with_cell(0, &long)).into_bytes(),
            "metrics.csv line 2: `env_step` is \"9999".into(),
        ),
        (
            &jsonl_path,
            edit(&jsonl, 2, "{\"env_step\": 5}").into_bytes(),
            "metrics.jsonl line 2: its keys are not env_step,phase,".into(),
        ),
        (
            &jsonl_path,
            edit(&jsonl, 1, jsonl.lines().nth(1).unwrap()).into_bytes(),
            "metrics.csv line 2 is of env_step".into(),
        ),
    ];
    for (path, bytes, needle) in cases {
        std::fs::write(path, &bytes).unwrap();
        let err = resume_error(&shooting(&run, 1_500));
        assert!(
            err.contains(&needle),
            "expected `{needle}` in: {}",
            &err[..err.len().min(2000)]
        );
        assert!(err.len() < 1_000, "an error of {} bytes", err.len());
        assert_eq!(
            std::fs::read(path).unwrap(),
            bytes,
            "the refusal cut {}",
            path.display()
        );
        std::fs::write(&csv_path, &csv).unwrap();
        std::fs::write(&jsonl_path, &jsonl).unwrap();
    }
    // A word for a number in a column of floats.
    std::fs::write(&csv_path, edit(&csv, 3, &with_cell(3, "lots"))).unwrap();
    let err = resume_error(&shooting(&run, 1_500));
    assert!(
        err.contains("metrics.csv line 3: `test_return` is \"lots\""),
        "{err}"
    );
    // Whole again: it resumes.
    std::fs::write(&csv_path, &csv).unwrap();
    let ck = Checkpoints {
        resume: true,
        ..Checkpoints::default()
    };
    train_with(&shooting(&run, 1_500), &ck).unwrap();
    std::fs::remove_dir_all(&run).ok();
}

#[test]
fn no_checkpoint_is_written_with_every_0() {
    let d = dir("none");
    train_with(&shooting(&d, 1_500), &every(0)).unwrap();
    assert!(!d.join(CHECKPOINT).exists());
    assert!(d.join("metrics.csv").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_baselines_and_the_unscoped_ablation_resume_too() {
    use host_trainer::config::{Ablation, Algo};
    // IPPO (no scope phase, team reward), MAPPO (the same with the critic's own inputs in
    // the episode buffer and the episodes in flight) and w/o influence scope (whole-state
    // counts); each stopped once and resumed. (A counter grown to several shards restores
    // through the same entries; `train.rs`'s `growing_counts_stay_exact` checks that.)
    for (algo, ablation, steps, stop_at) in [
        (Algo::Ippo, Ablation::None, 3_000, 1_800),
        (Algo::Mappo, Ablation::None, 3_000, 1_800),
        (Algo::Isa, Ablation::NoScope, 11_000, 5_800),
    ] {
        let options = |out: &Path| {
            with(navigation(out, steps), |c| {
                c.algo = algo;
                c.ablation = ablation;
            })
        };
        let tag = format!("{}-{}", algo.name(), ablation.name());
        let (full, cut) = (dir(&format!("full-{tag}")), dir(&format!("cut-{tag}")));
        train_with(&options(&full), &every(1_000)).unwrap();
        let stop = Checkpoints {
            stop_at: Some(stop_at),
            ..every(1_000)
        };
        train_with(&options(&cut), &stop).unwrap_err();
        let resume = Checkpoints {
            resume: true,
            ..every(1_000)
        };
        train_with(&options(&cut), &resume).unwrap();
        assert_same_run(&full, &cut);
        for d in [full, cut] {
            std::fs::remove_dir_all(d).ok();
        }
    }
}

#[test]
fn the_binary_resumes_from_the_checkpoint_alone_and_refuses_a_contrary_flag() {
    let run = finished_run("cli-flags");
    let isa = |extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_isa"))
            .args(["train", "--no-progress", "--checkpoint-every", "500"])
            .args(extra)
            .arg("--resume")
            .arg(&run)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let refused = |extra: &[&str], expected: &str| {
        let (ok, err) = isa(extra);
        assert!(!ok, "{extra:?} must be refused");
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
    };
    refused(
        &["--steps", "1000"],
        "`total_steps` is 1500 in the checkpoint, 1000 here",
    );
    refused(
        &["--task", "navigation"],
        "this run is task navigation (seed 0)",
    );
    refused(&["--seed", "3"], "this run is task shooting (seed 3)");
    refused(
        &["--algo", "ippo"],
        "`algo` is \"isa\" in the checkpoint, \"ippo\" here",
    );
    // A --config whose keys agree with the checkpoint passes (it is laid over the
    // checkpoint's configuration); one that changes a key is refused.
    let agreeing = run.with_extension("agree.toml");
    std::fs::write(&agreeing, "total_steps = 1500\n").unwrap();
    let (ok, err) = isa(&["--config", agreeing.to_str().unwrap()]);
    assert!(ok, "{err}");
    std::fs::write(&agreeing, "hidden = 16\n").unwrap();
    refused(
        &["--config", agreeing.to_str().unwrap()],
        "`hidden` is 8 in the checkpoint, 16 here",
    );
    std::fs::remove_file(&agreeing).ok();
    // The finished run resumed with no flag: it ends as it ended (the last test, after the
    // last checkpoint, is run again).
    let before = rows(&run);
    let (ok, err) = isa(&[]);
    assert!(ok, "{err}");
    assert_eq!(rows(&run), before);
    std::fs::remove_dir_all(&run).ok();
}

#[test]
fn a_stopped_sweep_resumes_from_its_seeds_checkpoints() {
    let full = finished_run("sweep-full");
    let sweep = dir("sweep");
    let config = sweep.with_extension("toml");
    std::fs::write(
        &config,
        toml::to_string(&shooting(&sweep, 1_500).config).unwrap(),
    )
    .unwrap();
    let isa = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_isa"))
            .args(["train", "--no-progress", "--checkpoint-every", "500"])
            .args(["--seeds", "0..2"])
            .args(args)
            .arg(&sweep)
            .output()
            .unwrap()
    };
    let cfg = config.to_str().unwrap();
    // Before any seed has a checkpoint, nothing says which run the sweep is.
    std::fs::create_dir_all(&sweep).unwrap();
    let early = isa(&["--resume"]);
    assert!(!early.status.success());
    let err = String::from_utf8_lossy(&early.stderr);
    assert!(err.contains("holds a readable checkpoint"), "{err}");
    let stopped = isa(&[
        "--task",
        "shooting",
        "--config",
        cfg,
        "--stop-at",
        "1000",
        "--out",
    ]);
    assert!(!stopped.status.success(), "both seeds were stopped");
    let resumed = isa(&["--resume"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert_same_run(&full, &sweep.join("seed-0"));
    assert!(sweep.join("seed-1").join("summary.json").exists());
    std::fs::remove_dir_all(full).ok();
    std::fs::remove_dir_all(&sweep).ok();
    std::fs::remove_file(config).ok();
}

/// Sends Ctrl-C (SIGINT) to `child` once `metrics` holds 3 lines (a header and two rows; at
/// most 120 s), and waits for it to end.
fn interrupt_after_two_rows(child: std::process::Child, metrics: &Path) -> std::process::Output {
    let t = Instant::now();
    let rows = || std::fs::read_to_string(metrics).map_or(0, |s| s.lines().count());
    while rows() < 3 && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    child.wait_with_output().unwrap()
}

#[test]
fn an_interrupted_binary_checkpoints_where_it_stops_and_resumes() {
    let (steps, full, run, config) = binary_case("int");
    // No periodic checkpoint: the one the run leaves is written where Ctrl-C stopped it.
    let child = Command::new(env!("CARGO_BIN_EXE_isa"))
        .args(["train", "--task", "shooting", "--no-progress"])
        .args(["--checkpoint-every", "1000000000", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = interrupt_after_two_rows(child, &run.join("metrics.csv"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("interrupted at env step"), "{err}");
    assert!(err.contains("continue with `isa train --resume"), "{err}");
    assert!(run.join(CHECKPOINT).exists(), "{err}");
    let (_, state) = checkpoint_contents(&run);
    let at = state["steps"].as_u64().unwrap() as usize;
    assert!(at < steps, "stopped at {at}, before the end");

    resumes_to_the_uninterrupted_run(&full, &run, &config, "1000000000");
}

/// Ctrl-C during `isa train --seeds 0,1 --jobs 1` (in seed 0): seed 0 checkpoints, seed 1 is
/// not started, and both are named stopped, not failed.
#[test]
fn an_interrupted_seed_list_names_its_runs_stopped() {
    let (_, full, run, config) = binary_case("int-seeds");
    std::fs::remove_dir_all(&full).ok();
    let child = Command::new(env!("CARGO_BIN_EXE_isa"))
        .args([
            "train",
            "--task",
            "shooting",
            "--no-progress",
            "--seeds",
            "0,1",
        ])
        .args([
            "--jobs",
            "1",
            "--checkpoint-every",
            "1000000000",
            "--config",
        ])
        .arg(&config)
        .arg("--out")
        .arg(&run)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = interrupt_after_two_rows(child, &run.join("seed-0").join("metrics.csv"));
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("seed 0 stopped (interrupted): "), "{text}");
    assert!(text.contains("interrupted at env step"), "{text}");
    assert!(
        text.contains("seed 1 stopped (interrupted): seed 1 not started"),
        "{text}"
    );
    assert!(
        text.contains("2 of 2 seeds stopped (interrupted)"),
        "{text}"
    );
    assert!(!text.contains("failed"), "{text}");
    assert!(run.join("seed-0").join(CHECKPOINT).exists(), "{text}");
    std::fs::remove_dir_all(&run).ok();
    std::fs::remove_file(config).ok();
}

#[test]
fn a_warm_started_phase_c_changes_phase_c_only() {
    use host_trainer::config::GoalInit;
    let steps = 4_000;
    let (fresh, warm) = (dir("init-fresh"), dir("init-warm"));
    train_with(&navigation(&fresh, steps), &every(0)).unwrap();
    let mut opts = navigation(&warm, steps);
    let mut cfg = opts.config.clone().into_inner();
    cfg.goal_init = GoalInit::Exploration;
    opts.config = cfg.try_into().unwrap();
    train_with(&opts, &every(0)).unwrap();
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let start = summary(&fresh)["goal_phase_step"].clone();
    assert!(start.is_u64(), "phase C started");
    assert_eq!(summary(&warm)["goal_phase_step"], start);
    let (a, b) = (rows(&fresh).0, rows(&warm).0);
    let phase = |rows: &[String], p: &str| -> Vec<String> {
        rows.iter()
            .filter(|l| l.contains(&format!(",{p},")))
            .cloned()
            .collect()
    };
    // Phase B is the same run; phase C's policy is another from its first update on.
    assert_eq!(phase(&a, "explore"), phase(&b, "explore"));
    assert!(!phase(&a, "goal").is_empty());
    assert_ne!(phase(&a, "goal"), phase(&b, "goal"));
    let policy = |d: &Path| std::fs::read(d.join(EXPLORE_POLICY)).unwrap();
    assert!(
        policy(&fresh) == policy(&warm),
        "the exploration policies differ"
    );
}

#[test]
fn a_finished_run_resumed_with_a_larger_budget_is_the_run_of_that_budget() {
    let full = dir("budget-full");
    train_with(&navigation(&full, 4_000), &every(700)).unwrap();
    // The same run on 2,500 steps (it ends with a last test at its budget), then extended.
    let grown = dir("budget-grown");
    train_with(&navigation(&grown, 2_500), &every(700)).unwrap();
    let resume = Checkpoints {
        resume: true,
        ..every(700)
    };
    train_with(&navigation(&grown, 4_000), &resume).unwrap();
    assert_same_run(&full, &grown);
    let budget = |d: &Path| -> TrainConfig {
        toml::from_str(&std::fs::read_to_string(d.join("config.toml")).unwrap()).unwrap()
    };
    assert_eq!(budget(&grown).total_steps, 4_000);
    // A smaller budget than the checkpoint's is another run: refused.
    let err = train_with(&navigation(&grown, 3_000), &resume).unwrap_err();
    assert!(
        format!("{err:#}").contains("`total_steps` is 4000 in the checkpoint"),
        "{err:#}"
    );
    for d in [full, grown] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// `--update-log` changes nothing of the run; a stopped and resumed run's `updates.jsonl` is
/// the uninterrupted run's; its lines say what each update computed (navigation: both
/// phases; shooting: 3 agents per episode).
#[test]
fn the_update_log_changes_nothing_and_resumes_to_the_uninterrupted_one() {
    let logged = |o: TrainOptions| TrainOptions {
        update_log: true,
        ..o
    };
    let steps = 4_000;
    let (full, plain, cut) = (dir("log-full"), dir("log-plain"), dir("log-cut"));
    train_with(&logged(navigation(&full, steps)), &every(700)).unwrap();
    train_with(&navigation(&plain, steps), &every(700)).unwrap();
    assert_same_run(&full, &plain);
    assert!(!plain.join("updates.jsonl").exists());
    let stop = Checkpoints {
        stop_at: Some(3_300),
        ..every(700)
    };
    train_with(&logged(navigation(&cut, steps)), &stop).unwrap_err();
    let resume = Checkpoints {
        resume: true,
        ..every(700)
    };
    train_with(&logged(navigation(&cut, steps)), &resume).unwrap();
    let log = |d: &Path| std::fs::read_to_string(d.join("updates.jsonl")).unwrap();
    assert_eq!(log(&full), log(&cut), "the resumed run's update log");
    let phases: Vec<String> = log(&full)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["phase"].to_string())
        .collect();
    assert!(phases.contains(&"\"explore\"".into()) && phases.contains(&"\"goal\"".into()));

    let shoot = dir("log-shooting");
    train_with(&logged(shooting(&shoot, 3_000)), &every(0)).unwrap();
    let mut last_step = 0;
    let text = log(&shoot);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let step = v["env_step"].as_u64().unwrap();
        assert!(step > last_step, "env steps grow: {line}");
        last_step = step;
        assert_eq!(v["phase"], "explore");
        assert!(v["new_episodes"].as_u64().unwrap() >= 4, "{line}");
        let episodes = v["episodes"].as_array().unwrap();
        assert!(!episodes.is_empty() && episodes.len() <= 8, "{line}");
        // The advantages are normalised over every step of the update: their mean is 0.
        let (mut sum, mut cells) = (0.0f64, 0.0f64);
        for agents in episodes {
            let agents = agents.as_array().unwrap();
            assert_eq!(agents.len(), 3, "one report per agent");
            for a in agents {
                let len = a["len"].as_f64().unwrap();
                assert!(len >= 1.0 && a["value_first"].as_f64().unwrap().is_finite());
                sum += len * a["advantage_mean"].as_f64().unwrap();
                cells += len;
            }
        }
        assert!((sum / cells).abs() < 1e-4, "mean advantage {}", sum / cells);
        assert!(v["value_norm"][1].as_f64().unwrap() > 0.0);
    }
    assert!(text.lines().count() >= 3, "{text}");
    let q = dir("log-qmix");
    let err = train_with(&logged(qmix(&q, 1_000)), &every(0)).unwrap_err();
    assert!(format!("{err:#}").contains("--update-log"), "{err:#}");
    for d in [full, plain, cut, shoot, q] {
        std::fs::remove_dir_all(d).ok();
    }
}
