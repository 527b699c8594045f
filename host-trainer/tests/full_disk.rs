//! A full disk, made without root: the `isa` binary run under a file-size limit
//! (`ulimit -f`, with SIGXFSZ ignored, so that a write beyond it fails with EFBIG as a write
//! to a full disk fails with ENOSPC). The error names the file and the operation, a good file
//! is never replaced by a partial one, nothing is left at 0 bytes and no `.tmp` file stays.
//! (The concurrent-writer case is `tests/cli.rs`'s `a_run_folder_has_one_writer`, the NaN
//! case `tests/weights.rs`.)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const ISA: &str = env!("CARGO_BIN_EXE_isa");

/// The tiny run's settings (seconds of one core).
const TINY: &str = "scope_transitions = 300\nscope_episodes_per_draw = 1\nnum_envs = 2\n\
                    buffer_episodes = 4\nepisodes_per_update = 2\nupdate_epochs = 1\nhidden = 4\n\
                    test_interval = 300\ntest_episodes = 2\n";

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("isa-full-disk-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `isa args` with files limited to `kib` KiB (bash's `ulimit -f` counts 1024-byte blocks;
/// in POSIX mode 512, which only makes the limit tighter).
fn isa_limited(kib: u64, args: &[&str]) -> Output {
    Command::new("bash")
        .arg("-c")
        .arg(format!("trap '' XFSZ; ulimit -f {kib}; exec \"$0\" \"$@\""))
        .arg(ISA)
        .args(args)
        .output()
        .expect("bash runs")
}

/// Every file of `dir` and its bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect()
}

/// No temporary file and no empty file in `dir`.
fn no_debris(dir: &Path) {
    for (name, bytes) in files(dir) {
        assert!(!name.contains(".tmp"), "{name} was left behind");
        assert!(!bytes.is_empty(), "{name} is 0 bytes");
    }
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_full_disk_names_the_file_and_keeps_good_outputs() {
    let dir = scratch("run");
    let config = dir.join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let (cfg, run) = (config.to_str().unwrap(), dir.join("run"));
    let run_s = run.to_str().unwrap();
    let train = [
        "train",
        "--task",
        "shooting",
        "--steps",
        "1500",
        "--no-progress",
    ];

    // A fresh run whose checkpoint (about 80 KB) does not fit in 40 KiB: its other files do.
    let mut args = train.to_vec();
    args.extend(["--config", cfg, "--out", run_s]);
    let out = isa_limited(40, &args);
    assert!(!out.status.success(), "it succeeded on a full disk");
    let err = stderr(&out);
    let ck = run.join("checkpoint.safetensors");
    assert!(
        err.contains(&format!("writing {}: File too large", ck.display())),
        "{err}"
    );
    no_debris(&run);
    assert!(!ck.exists(), "a partial checkpoint");
    let summary = std::fs::read_to_string(run.join("summary.json")).unwrap();
    assert!(summary.contains("checkpoint.safetensors"), "{summary}");

    // No room at all: the owner file (running.json) is the first write, and is not left
    // empty; nor is the folder the run made.
    std::fs::remove_dir_all(&run).unwrap();
    let out = isa_limited(0, &args);
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(err.contains("running.json: File too large"), "{err}");
    assert!(!run.exists(), "the run folder was left behind");

    // The same run with room: a good run folder.
    let out = Command::new(ISA).args(&args).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let good = files(&run);
    assert!(good["checkpoint.safetensors"].len() > 40 * 1024);

    // Resumed on a full disk: the checkpoint write fails, the good one stays, byte for byte,
    // and so does every file of the run but the rewritten summary (naming the failure).
    let out = isa_limited(40, &["train", "--resume", run_s, "--no-progress"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains(&format!("writing {}: File too large", ck.display())),
        "{err}"
    );
    no_debris(&run);
    let after = files(&run);
    for (name, bytes) in &good {
        if name != "summary.json" {
            assert!(after[name] == *bytes, "{name} changed");
        }
    }
    assert!(String::from_utf8_lossy(&after["summary.json"]).contains("checkpoint.safetensors"));

    // `isa scope --json` over a good file, with room for 4 KiB (the report is about 10 KB).
    let json = run.join("scope.json");
    let before = std::fs::read(&json).unwrap();
    assert!(before.len() > 4 * 1024);
    let out = isa_limited(
        4,
        &[
            "scope",
            "--task",
            "shooting",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("scope.json") && err.contains("File too large"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&json).unwrap(),
        before,
        "scope.json was replaced"
    );
    no_debris(&run);

    // An exported policy (a few hundred bytes) on a disk with no room at all: named, and no
    // partial .isa.
    let isa_out = run.join("explore.isa");
    let out = isa_limited(
        0,
        &[
            "export",
            "--run",
            run_s,
            "--policy",
            "explore",
            "--out",
            isa_out.to_str().unwrap(),
        ],
    );
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("explore.isa") && err.contains("File too large"),
        "{err}"
    );
    assert!(!isa_out.exists(), "a partial policy file");
    no_debris(&run);
    // A picture (drawn by plotters) over a good one: kept whole, no temporary left.
    let gif = run.join("episode.gif");
    let render = ["render", "--task", "3m", "--out", gif.to_str().unwrap()];
    let out = Command::new(ISA).args(render).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let before = std::fs::read(&gif).unwrap();
    assert!(before.len() > 8 * 1024, "{} bytes", before.len());
    let out = isa_limited(8, &render);
    assert!(
        !out.status.success(),
        "a GIF of {} bytes fit in 8 KiB",
        before.len()
    );
    let err = stderr(&out);
    assert!(err.contains("episode.gif"), "{err}");
    assert_eq!(
        std::fs::read(&gif).unwrap(),
        before,
        "episode.gif was replaced"
    );
    no_debris(&run);
    std::fs::remove_dir_all(&dir).ok();
}
