//! Mutation fuzzing of the text inputs: the configuration loader (`TrainConfig::overlay`,
//! what `--config FILE` goes through), the replay line parser (`isa replay`) and the skirmish
//! scenario parser (`--scenario FILE`). The `.isa` parsers have their own harness,
//! `isa-core/tests/fuzz.rs`.
//!
//! Each target starts from its corpus (`tests/fuzz-corpus/<target>/`, and for the scenarios
//! `isa-core/scenarios/` too), plays every file as it is, then mutated copies drawn from a
//! fixed seed: bit flips, random bytes, a token of the target's dictionary (its keys, and
//! values at and beyond every edge: `-1`, `1e400`, `nan`, `2^64`, a string, an array) put in
//! or replacing a word, a line duplicated or dropped, a cut. No coverage feedback: a fixed,
//! reproducible walk. Nothing may panic (each input runs under `catch_unwind`; a panicking or
//! a slow one, over 2 s, is written to the temporary folder and named in the failure), and
//! what is accepted must hold up: an accepted configuration passes `validate` and survives a
//! TOML round trip (and `isa train`'s memory estimate, or a clean refusal by it); an accepted scenario plays 60 steps.
//!
//! `FUZZ_SECONDS` sets each test's time after the corpus and the first 300 mutations (the
//! replay test's two tasks half each; default 0: those only, as `cargo test --workspace` runs
//! it); CI's fuzz step gives each test 10 s and prints the inputs per second (`--nocapture`).

use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use host_trainer::config::{TrainConfig, RANGES};
use host_trainer::replay;
use host_trainer::task::make_task;
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::TaskId;

/// Values at and beyond the edges of every type a text input holds.
const VALUES: &[&str] = &[
    "0",
    "1",
    "-1",
    "-0",
    "2",
    "0.5",
    "-0.5",
    "1e400",
    "-1e400",
    "1e-400",
    "nan",
    "inf",
    "-inf",
    "NaN",
    "65535",
    "65536",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551616",
    "340282366920938463463374607431768211456",
    "\"\"",
    "\"x\"",
    "[]",
    "[1, 2]",
    "{}",
    "{ a = 1 }",
    "true",
    "false",
    "null",
    "1_000",
    "0x10",
    "1.",
    ".5",
    "+1",
];

/// Punctuation that makes or breaks a line.
const PUNCT: &[&str] = &[
    "=", "[", "]", ",", "\"", "'", "#", "\n", " ", "{", "}", "\\", "\t",
];

/// What a target does with one input; an `Err` is a clean refusal, a panic a failure.
type Exercise = fn(&[u8]) -> Result<(), String>;

/// One mutation of `base` with `dict`'s tokens (several steps, 1 to 4).
fn mutate(base: &[u8], dict: &[&str], rng: &mut Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    let pick = |rng: &mut Rng, n: usize| rng.below(n.max(1) as u32) as usize;
    for _ in 0..1 + rng.below(4) {
        match rng.below(8) {
            0 => {
                let at = pick(rng, b.len());
                if let Some(x) = b.get_mut(at) {
                    *x ^= 1 << rng.below(8);
                }
            }
            1 => {
                let at = pick(rng, b.len());
                if let Some(x) = b.get_mut(at) {
                    *x = rng.below(256) as u8;
                }
            }
            2 | 3 => {
                // A token in place of a word, or put in.
                let tokens = [dict, VALUES, PUNCT];
                let set = tokens[pick(rng, 3)];
                let token = set[pick(rng, set.len())].as_bytes();
                let at = pick(rng, b.len() + 1);
                let end = if rng.below(2) == 0 {
                    let word = b[at..]
                        .iter()
                        .position(|c| c.is_ascii_whitespace() || *c == b',' || *c == b']')
                        .unwrap_or(b.len() - at);
                    at + word
                } else {
                    at
                };
                b.splice(at..end, token.iter().copied());
            }
            4 => {
                // A line duplicated or dropped.
                let lines: Vec<&[u8]> = b.split_inclusive(|&c| c == b'\n').collect();
                if !lines.is_empty() {
                    let k = pick(rng, lines.len());
                    let mut out: Vec<u8> = Vec::with_capacity(b.len() * 2);
                    for (i, l) in lines.iter().enumerate() {
                        if i != k || rng.below(2) == 0 {
                            out.extend_from_slice(l);
                        }
                        if i == k {
                            out.extend_from_slice(l);
                        }
                    }
                    b = out;
                }
            }
            5 => {
                let keep = pick(rng, b.len() + 1);
                b.truncate(keep);
            }
            6 => {
                // A long run: a value or a key of thousands of characters.
                let at = pick(rng, b.len() + 1);
                let c = [b'9', b'x', b' ', b'['][pick(rng, 4)];
                let n = 1 + rng.below(5000) as usize;
                b.splice(at..at, std::iter::repeat_n(c, n));
            }
            _ => {
                for _ in 0..1 + rng.below(16) {
                    let at = pick(rng, b.len() + 1);
                    b.insert(at, rng.below(128) as u8);
                }
            }
        }
    }
    b
}

/// The files of `dir` (sorted), read.
fn corpus(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("the corpus {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect()
}

/// Plays the corpus, then mutations for at least 300 inputs and `share` of `FUZZ_SECONDS`;
/// prints the figures and returns (inputs, accepted).
fn fuzz(
    target: &str,
    seeds: Vec<(PathBuf, Vec<u8>)>,
    dict: &[&str],
    run: Exercise,
    share: f64,
) -> (u64, u64) {
    assert!(!seeds.is_empty(), "{target}: an empty corpus");
    let seconds: f64 = std::env::var("FUZZ_SECONDS")
        .ok()
        .map(|s| s.parse().expect("FUZZ_SECONDS is a number of seconds"))
        .unwrap_or(0.0);
    let budget = Duration::from_secs_f64(seconds * share);
    let mut rng = Rng::new(0x15A_F022);
    let start = Instant::now();
    let (mut inputs, mut accepted) = (0u64, 0u64);
    let play = |input: &[u8], inputs: &mut u64, accepted: &mut u64| {
        let t = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| run(input)));
        let took = t.elapsed();
        *inputs += 1;
        let keep = |why: &str| {
            let path = std::env::temp_dir().join(format!("isa-fuzz-{target}-{}.bin", *inputs));
            std::fs::write(&path, input).unwrap();
            panic!(
                "{target}: input {} {why}; written to {}",
                *inputs,
                path.display()
            );
        };
        match outcome {
            Err(_) => keep("panicked"),
            Ok(_) if took > Duration::from_secs(2) => keep(&format!("took {took:?}")),
            Ok(Ok(())) => *accepted += 1,
            Ok(Err(_)) => {}
        }
    };
    for (path, bytes) in &seeds {
        let before = accepted;
        play(bytes, &mut inputs, &mut accepted);
        assert!(
            accepted > before,
            "{target}: the corpus file {} is refused",
            path.display()
        );
    }
    while inputs < 300 + seeds.len() as u64 || start.elapsed() < budget {
        let base = &seeds[rng.below(seeds.len() as u32) as usize].1;
        let input = mutate(base, dict, &mut rng);
        play(&input, &mut inputs, &mut accepted);
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "fuzz {target}: {inputs} inputs in {secs:.1} s ({:.0}/s), {accepted} accepted, corpus {} files",
        inputs as f64 / secs,
        seeds.len()
    );
    (inputs, accepted)
}

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz-corpus")
        .join(target)
}

/// The configuration loader: a text laid over the navigation and the 3m preset, as
/// `--config` is; what it accepts must validate, round-trip and be estimated (or refused by
/// the estimate). Accepted when either task takes it.
fn config(input: &[u8]) -> Result<(), String> {
    let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
    let mut outcome = Err(String::new());
    for task in [TaskId::Navigation, TaskId::M3] {
        let one = config_on(task, text);
        outcome = outcome.or(one);
    }
    outcome
}

fn config_on(task: TaskId, text: &str) -> Result<(), String> {
    let cfg = TrainConfig::preset(task)
        .overlay(text)
        .map_err(|e| e.to_string())?;
    cfg.validate().expect("an accepted configuration validates");
    let again = TrainConfig::preset(task)
        .overlay(&toml::to_string(&cfg).expect("it serialises"))
        .expect("an accepted configuration, written out, is accepted again");
    assert_eq!(
        toml::to_string(&again).unwrap(),
        toml::to_string(&cfg).unwrap()
    );
    // A count of agents the task does not take passes `validate` (which knows no task) and is
    // refused here, as `isa train` refuses it before it allocates.
    host_trainer::memory::estimate(task, &cfg).map_err(|e| e.to_string())?;
    Ok(())
}

#[test]
fn fuzz_the_configuration_loader() {
    let mut dict: Vec<&str> = RANGES.iter().map(|r| r.key).collect();
    dict.extend([
        "algo",
        "ablation",
        "goal_init",
        "special_bonus",
        "ippo",
        "mappo",
        "isa",
        "no-eq4",
    ]);
    let mut seeds = corpus(&corpus_dir("config"));
    // Every preset written out whole, as a run's config.toml is.
    for task in [TaskId::Navigation, TaskId::M3] {
        let text = toml::to_string(&TrainConfig::preset(task)).unwrap();
        seeds.push((
            PathBuf::from(format!("preset-{}", task.name())),
            text.into_bytes(),
        ));
    }
    let (inputs, accepted) = fuzz("config", seeds, &dict, config, 1.0);
    assert!(accepted < inputs, "every mutation was accepted");
}

/// The replay line parser: the input's lines stepped on the task its corpus file names.
fn replay_on(task: TaskId, agents: Option<usize>, input: &[u8]) -> Result<(), String> {
    let mut env = make_task(task, agents).map_err(|e| e.to_string())?;
    replay::run(&mut env, 3, Cursor::new(input), std::io::sink()).map_err(|e| e.to_string())
}

fn replay_navigation(input: &[u8]) -> Result<(), String> {
    replay_on(TaskId::Navigation, Some(2), input)
}

fn replay_3m(input: &[u8]) -> Result<(), String> {
    replay_on(TaskId::M3, None, input)
}

#[test]
fn fuzz_the_replay_line_parser() {
    let dict = [
        "[",
        "]",
        ",",
        "0",
        "1",
        "5",
        "6",
        "-1",
        "256",
        "4294967296",
        "1e3",
        "[[0]]",
    ];
    let dir = corpus_dir("replay");
    for (file, run) in [
        ("navigation.jsonl", replay_navigation as Exercise),
        ("3m.jsonl", replay_3m as Exercise),
    ] {
        let seed = std::fs::read(dir.join(file)).unwrap();
        fuzz(
            &format!("replay-{file}"),
            vec![(dir.join(file), seed)],
            &dict,
            run,
            0.5,
        );
    }
}

/// The scenario parser: what it accepts is built and played for 60 steps of random
/// available actions.
fn scenario(input: &[u8]) -> Result<(), String> {
    let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
    let s = Scenario::parse(text).map_err(|e| e.to_string())?;
    let mut env = Skirmish::new(&s, SkirmishOptions::default());
    env.reset(1);
    let mut rng = Rng::new(7);
    let n = env.n_agents();
    for _ in 0..60 {
        if env.is_done() {
            break;
        }
        let acts: Vec<u8> = (0..n)
            .map(|i| {
                let m = env.avail_actions(i);
                let avail: Vec<u8> = (0..env.n_actions() as u8)
                    .filter(|&a| m.contains(a))
                    .collect();
                avail[rng.below(avail.len() as u32) as usize]
            })
            .collect();
        env.step(&acts).expect("an accepted scenario steps");
    }
    Ok(())
}

#[test]
fn fuzz_the_scenario_parser() {
    let mut seeds = corpus(&corpus_dir("scenario"));
    seeds.extend(corpus(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../isa-core/scenarios"),
    ));
    let dict = [
        "name",
        "limit",
        "attack",
        "ally",
        "enemy",
        "auto_acquire",
        "marine",
        "stalker",
        "spine_crawler",
        "at",
        "on",
        "off",
        "31",
        "32",
        "31.5",
        "-0.5",
        "1e9",
    ];
    fuzz("scenario", seeds, &dict, scenario, 1.0);
}
