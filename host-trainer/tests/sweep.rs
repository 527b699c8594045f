//! `isa sweep` through the binary: a tiny local sweep, its status, continuing it, the
//! folders it refuses, the Slurm script and a missing or failing `sbatch`. (The real Slurm
//! cluster test is `.ci/slurm-test.sh`, run by `ci.sh`.)

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Two navigation seeds with two agents and tiny networks: seconds in a debug build.
const SWEEP: &str = r#"
tasks = ["navigation"]
seeds = [0, 1]
steps = 1500
[config]
agents = 2
scope_transitions = 300
scope_episodes_per_draw = 1
num_envs = 2
buffer_episodes = 4
episodes_per_update = 2
update_epochs = 1
hidden = 4
test_interval = 300
test_episodes = 2
"#;

fn folder(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("isa-sweep-{tag}-{}", std::process::id()));
    fs::remove_dir_all(&d).ok();
    fs::create_dir_all(&d).unwrap();
    d
}

/// A fresh folder for the test `tag` holding `sweep.toml` with `text`: (folder, file).
fn with_sweep(tag: &str, text: &str) -> (PathBuf, PathBuf) {
    let d = folder(tag);
    let file = d.join("sweep.toml");
    fs::write(&file, text).unwrap();
    (d, file)
}

fn isa(args: &[&str], path_env: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_isa"));
    c.args(args).env("RAYON_NUM_THREADS", "1");
    if let Some(p) = path_env {
        c.env("PATH", p);
    }
    c.output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The rows of a run's `metrics.csv` without the wall-clock column `sps`.
fn metrics_but_sps(p: &Path) -> Vec<String> {
    let t = fs::read_to_string(p).unwrap();
    let header: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let k = header.iter().position(|c| *c == "sps").unwrap();
    t.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(k);
            f.join(",")
        })
        .collect()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `isa sweep FILE --local --out OUT --no-progress`.
fn sweep_local(file: &Path, out: &Path) -> Output {
    isa(
        &[
            "sweep",
            s(file),
            "--local",
            "--out",
            s(out),
            "--no-progress",
        ],
        None,
    )
}

#[test]
fn a_local_sweep_runs_every_combination_and_is_continued_not_redone() {
    let (d, file) = with_sweep("local", SWEEP);
    let out = d.join("out");
    let o = isa(
        &[
            "sweep",
            s(&file),
            "--local",
            "--jobs",
            "2",
            "--out",
            s(&out),
            "--no-progress",
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    for seed in [0, 1] {
        let run = out.join(format!("navigation/isa/seed-{seed}"));
        assert!(run.join("summary.json").exists(), "{}", text(&o));
        assert!(!run.join("running.json").exists());
    }
    let status = isa(&["sweep", "status", s(&out)], None);
    assert!(
        text(&status).contains("2 runs: 2 done"),
        "{}",
        text(&status)
    );
    // Run again: nothing is trained anew (the metrics stay as they were, byte for byte).
    let metrics = out.join("navigation/isa/seed-0/metrics.csv");
    let before = fs::read(&metrics).unwrap();
    let stamp = fs::metadata(&metrics).unwrap().modified().unwrap();
    let o = sweep_local(&file, &out);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(fs::read(&metrics).unwrap(), before);
    assert_eq!(fs::metadata(&metrics).unwrap().modified().unwrap(), stamp);
    // A seed's run is what `isa train` makes of the same configuration and seed.
    let run1 = out.join("navigation/isa/seed-1");
    let cfg: host_trainer::config::TrainConfig =
        toml::from_str(&fs::read_to_string(run1.join("config.toml")).unwrap()).unwrap();
    assert_eq!((cfg.agents, cfg.hidden, cfg.total_steps), (2, 4, 1500));
    let overrides = d.join("config.toml");
    fs::write(&overrides, SWEEP.split("[config]").nth(1).unwrap()).unwrap();
    let alone = d.join("alone");
    let o = isa(
        &[
            "train",
            "--task",
            "navigation",
            "--seed",
            "1",
            "--steps",
            "1500",
            "--config",
            s(&overrides),
            "--out",
            s(&alone),
            "--no-progress",
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        metrics_but_sps(&run1.join("metrics.csv")),
        metrics_but_sps(&alone.join("metrics.csv"))
    );
}

#[test]
fn a_stopped_run_is_failed_in_the_status_and_continued_from_its_checkpoint() {
    let (d, file) = with_sweep("resume", &SWEEP.replace("seeds = [0, 1]", "seeds = [3]"));
    let out = d.join("out");
    // The uninterrupted run, for comparison.
    let full = d.join("full");
    let o = isa(
        &[
            "sweep",
            s(&file),
            "--local",
            "--out",
            s(&full),
            "--no-progress",
            "--checkpoint-every",
            "300",
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    // The same sweep stopped after 1,000 env steps: run 0 trained by `isa train --stop-at`
    // into the sweep's folder, as an element killed there would leave it.
    fs::create_dir_all(&out).unwrap();
    fs::copy(&file, out.join("sweep.toml")).unwrap();
    let run = out.join("navigation/isa/seed-3");
    let cfg = d.join("cfg.toml");
    fs::write(
        &cfg,
        fs::read_to_string(full.join("navigation/isa/seed-3/config.toml")).unwrap(),
    )
    .unwrap();
    let o = isa(
        &[
            "train",
            "--task",
            "navigation",
            "--seed",
            "3",
            "--config",
            s(&cfg),
            "--out",
            s(&run),
            "--no-progress",
            "--checkpoint-every",
            "300",
            "--stop-at",
            "1000",
        ],
        None,
    );
    assert!(!o.status.success());
    let status = isa(&["sweep", "status", s(&out)], None);
    assert!(text(&status).contains("failed"), "{}", text(&status));
    assert!(
        text(&status).contains("has a checkpoint"),
        "{}",
        text(&status)
    );
    // One element by its index, as Slurm runs it: it resumes and finishes.
    let o = isa(
        &[
            "sweep",
            "element",
            s(&out),
            "--index",
            "0",
            "--checkpoint-every",
            "300",
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("resuming from"), "{}", text(&o));
    assert_eq!(
        metrics_but_sps(&run.join("metrics.csv")),
        metrics_but_sps(&full.join("navigation/isa/seed-3/metrics.csv"))
    );
    let o = isa(&["sweep", "element", s(&out), "--index", "1"], None);
    assert!(
        text(&o).contains("has 1 runs (indices 0 to 0), not an index 1"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_folder_of_another_sweep_or_of_something_else_is_not_overwritten() {
    let (d, file) = with_sweep("refuse", SWEEP);
    let out = d.join("out");
    fs::create_dir_all(&out).unwrap();
    fs::write(
        out.join("sweep.toml"),
        SWEEP.replace("hidden = 4", "hidden = 5"),
    )
    .unwrap();
    let o = isa(&["sweep", s(&file), "--local", "--out", s(&out)], None);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("holds another sweep (navigation/isa/seed-0 is configured differently)"),
        "{}",
        text(&o)
    );
    let other = d.join("other");
    fs::create_dir_all(&other).unwrap();
    fs::write(other.join("notes.txt"), "mine").unwrap();
    let o = isa(&["sweep", s(&file), "--local", "--out", s(&other)], None);
    assert!(
        text(&o).contains("holds no sweep.toml: it is not a sweep folder"),
        "{}",
        text(&o)
    );
    assert_eq!(fs::read_to_string(other.join("notes.txt")).unwrap(), "mine");
    // An unknown key is named.
    fs::write(&file, "taks = [\"navigation\"]").unwrap();
    let o = isa(
        &["sweep", s(&file), "--local", "--out", s(&d.join("new"))],
        None,
    );
    assert!(text(&o).contains("unknown key `taks`"), "{}", text(&o));
}

#[test]
fn the_slurm_script_is_one_array_of_resuming_elements() {
    let (d, file) = with_sweep("script", SWEEP);
    let out = d.join("out");
    let o = isa(
        &[
            "sweep",
            s(&file),
            "--slurm",
            "--dry-run",
            "--out",
            s(&out),
            "--sbatch-arg=--partition=debug",
            "--checkpoint-every",
            "500",
            "--cpus-per-task",
            "4",
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("#SBATCH --array=0-1\n"), "{t}");
    // Each element's update runs on the CPUs it asks for.
    assert!(t.contains("#SBATCH --cpus-per-task=4\n"), "{t}");
    assert!(t.contains("--threads 4\n"), "{t}");
    assert!(
        t.contains("#SBATCH --requeue\n#SBATCH --partition=debug\n")
            || t.contains("#SBATCH --partition=debug\n"),
        "{t}"
    );
    assert!(t.contains("#SBATCH --open-mode=append"), "{t}");
    assert!(t.contains("sweep element"), "{t}");
    assert!(
        t.contains("--index \"$SLURM_ARRAY_TASK_ID\" --checkpoint-every 500"),
        "{t}"
    );
    // A dry run writes nothing.
    assert!(!out.exists());
}

#[test]
fn the_slurm_script_refuses_what_it_cannot_hold() {
    let (d, file) = with_sweep("script-bad", SWEEP);
    let o = isa(
        &[
            "sweep",
            s(&file),
            "--slurm",
            "--dry-run",
            "--out",
            s(&d.join("out")),
            "--sbatch-arg=--time=1:00:00\necho injected",
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("holds a line break"), "{}", text(&o));
    assert!(!text(&o).contains("#!/bin/bash"), "{}", text(&o));
    let o = isa(
        &[
            "sweep",
            s(&file),
            "--slurm",
            "--dry-run",
            "--out",
            s(&d.join("with blank")),
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("holds whitespace"), "{}", text(&o));
}

#[test]
fn a_missing_or_failing_sbatch_is_a_clear_error() {
    let (d, file) = with_sweep("sbatch", SWEEP);
    // No sbatch on PATH.
    let empty = d.join("bin-empty");
    fs::create_dir_all(&empty).unwrap();
    let o = isa(
        &["sweep", s(&file), "--slurm", "--out", s(&d.join("a"))],
        Some(s(&empty)),
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("`sbatch` is not on PATH"), "{}", text(&o));
    // An sbatch that refuses the job: its message is shown.
    let bin = d.join("bin");
    fs::create_dir_all(&bin).unwrap();
    let fake = bin.join("sbatch");
    fs::write(&fake, "#!/bin/sh\necho 'sbatch: error: Batch job submission failed: Invalid partition name specified' >&2\nexit 1\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    fs::set_permissions(&fake, fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:/usr/bin:/bin", bin.display());
    let o = isa(
        &["sweep", s(&file), "--slurm", "--out", s(&d.join("b"))],
        Some(&path),
    );
    assert!(!o.status.success());
    assert!(
        text(&o).contains("sbatch failed (exit status: 1)"),
        "{}",
        text(&o)
    );
    assert!(
        text(&o).contains("Invalid partition name specified"),
        "{}",
        text(&o)
    );
}

/// A sweep of the baselines (`algos = ["ippo", "mappo"]`) on 3m: each trains into
/// `3m/{algo}/seed-0` with its algorithm, `isa report` gives each method its row, and `isa
/// plot` draws the MAPPO group.
#[test]
fn a_sweep_of_mappo_is_reported_and_plotted() {
    let text_of = SWEEP
        .replace(
            "tasks = [\"navigation\"]",
            "tasks = [\"3m\"]\nalgos = [\"ippo\", \"mappo\"]",
        )
        .replace("seeds = [0, 1]", "seeds = [0]")
        .replace("steps = 1500", "steps = 600")
        .replace("agents = 2\n", "");
    let (d, file) = with_sweep("mappo", &text_of);
    let out = d.join("out");
    let o = sweep_local(&file, &out);
    assert!(o.status.success(), "{}", text(&o));
    for algo in ["ippo", "mappo"] {
        let cfg = fs::read_to_string(out.join(format!("3m/{algo}/seed-0/config.toml"))).unwrap();
        assert!(cfg.contains(&format!("algo = \"{algo}\"")), "{cfg}");
    }
    let o = isa(
        &["report", s(&out), "--reps", "200", "--curve-reps", "50"],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    let md = fs::read_to_string(out.join("report/report.md")).unwrap();
    for method in ["| ippo | 600 | 1 of 1 |", "| mappo | 600 | 1 of 1 |"] {
        assert!(md.contains(method), "{md}");
    }
    assert!(md.contains("| 3m | mappo | 1 |"), "{md}");
    assert!(
        md.contains("| ippo | mappo | "),
        "the probability of improvement: {md}"
    );
    let picture = d.join("mappo.png");
    let o = isa(
        &["plot", s(&out.join("3m/mappo")), "--out", s(&picture)],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("| mappo |"), "{}", text(&o));
    assert!(picture.exists());
}

/// `algos = ["qmix"]` with a `[config.qmix]` table: the sweep trains QMIX runs with the
/// table's keys, `isa report` gives the method its row and `isa plot` draws its group.
#[test]
fn a_qmix_sweep_is_run_reported_and_plotted() {
    let sweep = SWEEP.replace("seeds = [0, 1]", "algos = [\"qmix\"]\nseeds = [0, 1]")
        + "[config.qmix]\nbuffer_episodes = 8\nbatch_episodes = 2\n";
    let (d, file) = with_sweep("qmix", &sweep);
    let out = d.join("out");
    let o = sweep_local(&file, &out);
    assert!(o.status.success(), "{}", text(&o));
    let config = fs::read_to_string(out.join("navigation/qmix/seed-0/config.toml")).unwrap();
    assert!(config.contains("algo = \"qmix\""), "{config}");
    assert!(config.contains("batch_episodes = 2"), "{config}");
    let o = isa(
        &["report", s(&out), "--reps", "200", "--curve-reps", "50"],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    let md = fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("| qmix | 1500 | 2 of 2 |"), "{md}");
    let picture = d.join("qmix.png");
    let o = isa(
        &[
            "plot",
            s(&out.join("navigation/qmix")),
            "--out",
            s(&picture),
        ],
        None,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("| qmix |"), "{}", text(&o));
    assert!(picture.exists());
    fs::remove_dir_all(&d).ok();
}
