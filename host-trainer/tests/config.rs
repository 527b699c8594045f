//! Presets and TOML overrides.

use host_trainer::config::TrainConfig;
use isa_core::task::TaskId;

#[test]
fn presets_follow_hyperparameters_md() {
    let nav = TrainConfig::preset(TaskId::Navigation);
    assert_eq!((nav.agents, nav.alpha_1, nav.hidden), (7, 0.5, 12));
    assert_eq!(
        (nav.gamma, nav.learning_rate, nav.total_steps),
        (0.9, 5e-4, 2_100_000)
    );
    assert_eq!(
        (nav.buffer_episodes, nav.update_epochs, nav.num_envs),
        (32, 8, 8)
    );
    let shoot = TrainConfig::preset(TaskId::Shooting);
    assert_eq!((shoot.agents, shoot.alpha_1, shoot.beta_1), (3, 0.2, 0.2));
    assert_eq!(TrainConfig::preset(TaskId::Unlock).alpha_1, 0.2);
}

#[test]
fn overrides_replace_only_their_keys() {
    let base = TrainConfig::preset(TaskId::Shooting);
    let cfg = base.overlay("hidden = 16\nlearning_rate = 1e-3\n").unwrap();
    assert_eq!(cfg.hidden, 16);
    assert_eq!(cfg.learning_rate, 1e-3);
    assert_eq!(cfg.gamma, base.gamma);
}

#[test]
fn unknown_keys_and_wrong_types_are_named() {
    let base = TrainConfig::preset(TaskId::Navigation);
    let err = base.overlay("hiden = 16\n").unwrap_err();
    assert!(
        format!("{err:#}").contains("unknown key `hiden`"),
        "{err:#}"
    );
    let err = base.overlay("hidden = \"big\"\n").unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("hidden") || msg.contains("invalid type"),
        "{msg}"
    );
    let err = base.overlay("gamma = 1.5\n").unwrap_err();
    assert!(format!("{err:#}").contains("gamma"));
    let err = base.overlay("update_epochs = 0\n").unwrap_err();
    assert!(format!("{err:#}").contains("update_epochs"));
    let err = base.overlay("update_chunk = 0\n").unwrap_err();
    assert!(
        format!("{err:#}").contains("`update_chunk` = 0 is outside its range [1, 4096]"),
        "{err:#}"
    );
    assert_eq!(base.overlay("update_chunk = 8\n").unwrap().update_chunk, 8);
    assert!(base.overlay("this is not toml").is_err());
}

/// The `[qmix]` table is laid over key by key; its unknown keys and out-of-range values are
/// named; QMIX takes no ablation.
#[test]
fn the_qmix_table_overrides_its_keys_alone() {
    use host_trainer::config::{Ablation, Algo};
    let base = TrainConfig::preset(TaskId::M3);
    // pymarl2's qmix.yaml.
    let q = &base.qmix;
    assert_eq!(
        (q.epsilon_start, q.epsilon_finish, q.epsilon_anneal_steps),
        (1.0, 0.05, 100_000)
    );
    assert_eq!(
        (
            q.buffer_episodes,
            q.batch_episodes,
            q.target_update_episodes
        ),
        (5_000, 128, 200)
    );
    assert_eq!(
        (
            q.learning_rate,
            q.td_lambda,
            q.mixing_embed,
            q.hypernet_embed
        ),
        (1e-3, 0.6, 32, 64)
    );
    let cfg = base
        .overlay("algo = \"qmix\"\n[qmix]\ntd_lambda = 0.3\n")
        .unwrap();
    assert_eq!((cfg.algo, cfg.qmix.td_lambda), (Algo::Qmix, 0.3));
    assert_eq!(cfg.qmix.batch_episodes, 128);
    assert_eq!(cfg.method(), "qmix");
    let err = base.overlay("[qmix]\nlambda = 0.3\n").unwrap_err();
    assert!(
        format!("{err:#}").contains("unknown key `qmix.lambda`"),
        "{err:#}"
    );
    let err = base
        .overlay("[qmix]\nbatch_episodes = 256\nbuffer_episodes = 200\n")
        .unwrap_err();
    assert!(
        format!("{err:#}")
            .contains("`qmix.batch_episodes` (256) exceeds `qmix.buffer_episodes` (200)"),
        "{err:#}"
    );
    let err = base.overlay("[qmix]\nepsilon_finish = 1.5\n").unwrap_err();
    assert!(
        format!("{err:#}").contains("`qmix.epsilon_finish` = 1.5"),
        "{err:#}"
    );
    let err = TrainConfig {
        algo: Algo::Qmix,
        ablation: Ablation::NoEq4,
        ..base.clone()
    }
    .validate()
    .unwrap_err();
    assert!(
        format!("{err:#}").contains("the `qmix` baseline has none"),
        "{err:#}"
    );
    // A configuration written before the table existed reads pymarl2's values.
    let mut old = toml::Table::try_from(base.clone()).unwrap();
    old.remove("qmix");
    let read: TrainConfig = toml::Value::Table(old).try_into().unwrap();
    assert_eq!(read.qmix, base.qmix);
}

#[test]
fn a_run_configuration_is_laid_from_its_layers_and_checked_once() {
    use host_trainer::config::{resolve, Algo, Overrides};
    let dir = std::env::temp_dir().join(format!("isa-resolve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("over.toml");
    std::fs::write(&file, "hidden = 16\ntotal_steps = 0\n").unwrap();
    let none = Overrides::default();
    // Preset, then file: the file's `total_steps = 0` is refused, naming the file and the key.
    let err = resolve(&TaskId::Shooting.into(), None, Some(&file), &none).unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("over.toml") && msg.contains("total_steps"),
        "{msg}"
    );
    // The flags lie over the file: the run as a whole is what is checked.
    let flags = Overrides {
        total_steps: Some(5_000),
        algo: Some(Algo::Ippo),
        ..Overrides::default()
    };
    let cfg = resolve(&TaskId::Shooting.into(), None, Some(&file), &flags).unwrap();
    let preset = TrainConfig::preset(TaskId::Shooting);
    assert_eq!(
        (cfg.hidden, cfg.total_steps, cfg.algo),
        (16, 5_000, Algo::Ippo)
    );
    assert_eq!(cfg.gamma, preset.gamma);
    // A checkpoint's configuration replaces the preset of its own task only.
    let saved = TrainConfig {
        gamma: 0.5,
        ..preset.clone()
    };
    let ours = resolve(
        &TaskId::Shooting.into(),
        Some((&TaskId::Shooting.into(), &saved)),
        None,
        &none,
    );
    assert_eq!(ours.unwrap().gamma, 0.5);
    let other = resolve(
        &TaskId::Unlock.into(),
        Some((&TaskId::Shooting.into(), &saved)),
        None,
        &none,
    );
    assert_eq!(*other.unwrap(), TrainConfig::preset(TaskId::Unlock));
    // A configuration is valid only once checked.
    let bad = TrainConfig {
        update_epochs: 0,
        ..preset
    };
    assert!(host_trainer::config::ValidConfig::new(bad).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

/// A configuration written before `update_chunk` existed (every recorded run's) reads with
/// the default partition, 32 sequences a chunk.
#[test]
fn a_configuration_without_update_chunk_reads_as_the_default() {
    let preset = TrainConfig::preset(TaskId::M3);
    let text = toml::to_string(&preset).unwrap();
    let old: String = text
        .lines()
        .filter(|l| !l.starts_with("update_chunk"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(old, text);
    let back: TrainConfig = toml::from_str(&old).unwrap();
    assert_eq!(back, preset);
    assert_eq!(back.update_chunk, 32);
}

/// Every key of `TrainConfig` but the enums (written as strings: `algo`, `ablation`,
/// `goal_init`, ...) and the `[qmix]` table (checked by `QmixConfig::validate`) has a row in
/// `RANGES`, and no row names a key it does not have.
#[test]
fn every_key_has_a_range() {
    use host_trainer::config::RANGES;
    let table = toml::Table::try_from(TrainConfig::preset(TaskId::M3)).unwrap();
    let mut keys: Vec<&str> = table
        .iter()
        .filter(|(_, v)| !v.is_str() && !v.is_table())
        .map(|(k, _)| k.as_str())
        .collect();
    let mut ranged: Vec<&str> = RANGES.iter().map(|r| r.key).collect();
    keys.sort_unstable();
    ranged.sort_unstable();
    assert_eq!(keys, ranged);
}

/// Every preset lies inside every range.
#[test]
fn every_preset_is_valid() {
    for task in &TaskId::ALL {
        TrainConfig::preset(*task).validate().unwrap();
    }
}

/// Both ends of every range, through the TOML layer as a user writes them: an allowed end
/// passes, a refused end and a value just beyond either end fail naming the key, the value and
/// the range.
#[test]
fn each_range_is_checked_at_both_ends() {
    use host_trainer::config::{End, Value, RANGES};
    // Room for `episodes_per_update` and `buffer_episodes` to reach either end alone.
    let base = TrainConfig {
        episodes_per_update: 1,
        buffer_episodes: 4_096,
        ..TrainConfig::preset(TaskId::Shooting)
    };
    let is_int = |r: &host_trainer::config::KeyRange| matches!((r.get)(&base), Value::Int(_));
    for r in RANGES {
        let int = is_int(r);
        let lit = |x: f64| {
            if int {
                format!("{}", x as i64)
            } else {
                format!("{x:?}")
            }
        };
        let step = |x: f64| if int { 1.0 } else { (x.abs() * 0.01).max(0.01) };
        let mut cases = Vec::new();
        for (end, down) in [(r.min, true), (r.max, false)] {
            let (x, allowed) = match end {
                End::Closed(x) => (x, true),
                End::Open(x) => (x, false),
            };
            let beyond = if down { x - step(x) } else { x + step(x) };
            cases.push((x, allowed));
            cases.push((beyond, false));
        }
        for (x, allowed) in cases {
            if int && x < 0.0 {
                continue; // a negative count is refused by its type already
            }
            let text = format!("{} = {}\n", r.key, lit(x));
            let got = base.overlay(&text);
            match (allowed, got) {
                (true, Ok(cfg)) => assert!(r.contains((r.get)(&cfg)), "{text}"),
                (true, Err(e)) => panic!("{text} refused: {e:#}"),
                (false, Ok(_)) => panic!("{text} accepted, range {}", r.describe()),
                (false, Err(e)) => {
                    let msg = format!("{e:#}");
                    assert!(
                        msg.contains(&format!("`{}` = ", r.key))
                            && msg.contains(&format!("is outside its range {}", r.describe())),
                        "{text}: {msg}"
                    );
                }
            }
        }
    }
}

/// The message of the case, and the same refusal when the value comes from a
/// checkpoint's configuration (the base layer of a resumed run).
#[test]
fn a_negative_clip_coef_is_a_clean_error_from_any_layer() {
    use host_trainer::config::{resolve, Overrides};
    let base = TrainConfig::preset(TaskId::Shooting);
    let err = base.overlay("clip_coef = -0.2\n").unwrap_err();
    assert!(
        format!("{err:#}").contains("`clip_coef` = -0.2 is outside its range (0, 1)"),
        "{err:#}"
    );
    let saved = TrainConfig {
        clip_coef: -0.2,
        ..base
    };
    let err = resolve(
        &TaskId::Shooting.into(),
        Some((&TaskId::Shooting.into(), &saved)),
        None,
        &Overrides::default(),
    )
    .unwrap_err();
    assert!(
        format!("{err:#}").contains("`clip_coef` = -0.2 is outside its range (0, 1)"),
        "{err:#}"
    );
    for text in [
        "delta = -0.1\n",
        "adam_eps = -1e-5\n",
        "vf_coef = -0.5\n",
        "count_scale = -1.0\n",
        "hamming_lambda = -10.0\n",
        "hidden = 100000\n",
        "scope_episodes_per_draw = 1000000000\n",
        "gamma = nan\n",
    ] {
        let key = text.split(' ').next().unwrap();
        let err = base.overlay(text).unwrap_err();
        assert!(
            format!("{err:#}").contains(&format!("`{key}` = ")),
            "{text}: {err:#}"
        );
    }
}

/// The estimate's networks are four of the parameter count a real network of the
/// goal-conditioned input width has, four copies each (weights, gradient, Adam's moments).
#[test]
fn the_memory_estimate_counts_the_networks_parameters() {
    use host_trainer::memory::estimate;
    use host_trainer::net::{NetShape, RecurrentNet};
    use isa_core::env::MultiAgentEnv;
    let cfg = TrainConfig::preset(TaskId::Shooting);
    let env = host_trainer::task::make_task(TaskId::Shooting, Some(cfg.agents)).unwrap();
    let input = env.obs_dim() + env.n_actions() + env.n_agents() + env.state_dim();
    let mut varmap = candle_nn::VarMap::new();
    let shape = NetShape {
        input,
        hidden: cfg.hidden,
        output: env.n_actions(),
    };
    let rng = &mut isa_core::rng::Rng::new(1);
    RecurrentNet::new(&mut varmap, "a", shape, 1.0, rng, &candle_core::Device::Cpu).unwrap();
    let params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
    let est = estimate(TaskId::Shooting, &cfg).unwrap();
    assert_eq!(est.networks, (4 * 4 * params * 4) as u64);
    // The buffer and the tapes grow with the episodes held, the tapes with H.
    let twice = TrainConfig {
        buffer_episodes: 2 * cfg.buffer_episodes,
        ..cfg.clone()
    };
    let est2 = estimate(TaskId::Shooting, &twice).unwrap();
    assert_eq!(
        (est2.buffer, est2.tapes, est2.networks),
        (2 * est.buffer, 2 * est.tapes, est.networks)
    );
}

/// Every preset fits in 2 GiB and on this machine; a configuration inside every range but
/// beyond the memory given is refused at once, with the estimate in the message.
#[test]
fn a_configuration_beyond_the_memory_is_refused_with_its_estimate() {
    use host_trainer::memory::check;
    for task in &TaskId::ALL {
        let cfg = TrainConfig::preset(*task);
        let est = check(*task, &cfg, 1, Some(2 << 30)).unwrap();
        assert!(est.total() > 32 << 20, "{task:?}: {est:?}"); // the histogram at least
        check(*task, &cfg, 1, None).unwrap();
    }
    let huge = TrainConfig {
        hidden: 1024,
        buffer_episodes: 4096,
        ..TrainConfig::preset(TaskId::M10Vs11M)
    };
    huge.validate().unwrap();
    let t = std::time::Instant::now();
    let err = check(TaskId::M10Vs11M, &huge, 1, None).unwrap_err();
    assert!(t.elapsed().as_secs() < 5);
    let msg = format!("{err:#}");
    assert!(
        msg.contains("needs an estimated")
            && msg.contains("GiB")
            && msg.contains("update tapes")
            && msg.contains("more than this machine's memory"),
        "{msg}"
    );
    let shooting = TrainConfig::preset(TaskId::Shooting);
    let one = check(TaskId::Shooting, &shooting, 1, None).unwrap().total();
    // Runs side by side add up.
    let err = check(TaskId::Shooting, &shooting, 4, Some(3 * one)).unwrap_err();
    assert!(format!("{err:#}").contains("x 4 runs at once"), "{err:#}");
    let err = check(TaskId::Shooting, &shooting, 1, Some(1 << 20));
    assert!(
        format!("{:#}", err.unwrap_err()).contains("more than the --max-memory (1.0 MiB)"),
        "too small a --max-memory passed"
    );
}

#[test]
fn memory_sizes_parse_with_binary_units() {
    use host_trainer::memory::parse_size;
    assert_eq!(parse_size("1000"), Ok(1000));
    assert_eq!(parse_size("8G"), Ok(8 << 30));
    assert_eq!(parse_size("512MiB"), Ok(512 << 20));
    assert_eq!(parse_size("1.5k"), Ok(1536));
    assert!(parse_size("0").is_err());
    assert!(parse_size("8Q").is_err());
    assert!(parse_size("lots").is_err());
}

/// A QMIX run's estimate counts its agent network and mixer (six copies), its replay buffer
/// and a learner step's graph, and no scope phase.
#[test]
fn the_qmix_memory_estimate_counts_the_networks_and_the_replay_buffer() {
    use host_trainer::config::Algo;
    use host_trainer::memory::estimate;
    use host_trainer::ppo::named_tensors;
    use host_trainer::qmix::learner::{LearnerParams, QLearner};
    let cfg = TrainConfig {
        algo: Algo::Qmix,
        ..TrainConfig::preset(TaskId::M3)
    };
    let env = host_trainer::task::make_task(TaskId::M3, None).unwrap();
    let features = host_trainer::input::Features::new(&env, 0);
    let params = LearnerParams {
        gamma: cfg.gamma,
        max_grad_norm: cfg.max_grad_norm,
        qmix: cfg.qmix,
    };
    let learner = QLearner::new(
        &features,
        48,
        cfg.hidden,
        params,
        &mut isa_core::rng::Rng::new(1),
    )
    .unwrap();
    let count: usize = named_tensors(&learner.vars)
        .unwrap()
        .iter()
        .map(|(_, t)| t.elem_count())
        .sum();
    let est = estimate(TaskId::M3, &cfg).unwrap();
    assert_eq!(est.networks, (6 * count * 4) as u64);
    assert_eq!(est.scope, 0);
    let mut twice = cfg.clone();
    twice.qmix.buffer_episodes *= 2;
    let est2 = estimate(TaskId::M3, &twice).unwrap();
    assert_eq!((est2.buffer, est2.tapes), (2 * est.buffer, est.tapes));
    let err = host_trainer::memory::check(TaskId::M3, &cfg, 1, Some(1024)).unwrap_err();
    assert!(
        format!("{err:#}")
            .contains("lower `hidden`, `qmix.buffer_episodes` or `qmix.batch_episodes`"),
        "{err:#}"
    );
    // 3m's preset: about 0.8 GiB (a 200,000-step run, its buffer not full, peaked at 662 MiB).
    let gib = est.total() as f64 / (1u64 << 30) as f64;
    assert!((0.4..0.9).contains(&gib), "{}", est.describe());
}

/// A configuration file's keys that the run's method does not read are named for a
/// warning: the `[qmix]` table in a PPO run, the PPO methods' keys in a QMIX run; a file
/// whose every key is read gives none. Every key QMIX's loop reads is a field of the config.
#[test]
fn keys_a_method_does_not_read_are_named() {
    use host_trainer::config::{unread_keys, Algo};
    let dir = std::env::temp_dir().join(format!("isa-unread-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let qmix_table = file("q.toml", "hidden = 32\n[qmix]\ntd_lambda = 0.3\n");
    let w = unread_keys(&qmix_table, Algo::Isa).unwrap();
    assert!(
        w.ends_with("q.toml: the [qmix] table is read by QMIX runs only, not by this isa run"),
        "{w}"
    );
    assert!(unread_keys(&qmix_table, Algo::Ippo)
        .unwrap()
        .contains("this ippo run"));
    assert_eq!(unread_keys(&qmix_table, Algo::Qmix), None);
    let ppo = file(
        "p.toml",
        "algo = \"qmix\"\nlearning_rate = 1e-3\nclip_coef = 0.1\ngamma = 0.9\n",
    );
    let w = unread_keys(&ppo, Algo::Qmix).unwrap();
    assert!(w.contains("`clip_coef`, `learning_rate` are keys of the PPO methods, which a QMIX run does not read"), "{w}");
    assert_eq!(unread_keys(&ppo, Algo::Isa), None);
    let one = file("o.toml", "ent_coef = 0.01\n");
    assert!(unread_keys(&one, Algo::Qmix)
        .unwrap()
        .contains("`ent_coef` is a key of the PPO methods"));
    // What the QMIX loop reads, all keys of the configuration.
    let cfg = toml::Table::try_from(TrainConfig::preset(TaskId::M3)).unwrap();
    for k in host_trainer::config::QMIX_READS {
        assert!(cfg.contains_key(k), "{k}");
        let f = file("k.toml", &format!("{k} = {}\n", cfg[k]));
        assert_eq!(unread_keys(&f, Algo::Qmix), None, "{k}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
