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
    assert!(format!("{err:#}").contains("`update_chunk` must be at least 1"));
    assert_eq!(base.overlay("update_chunk = 8\n").unwrap().update_chunk, 8);
    assert!(base.overlay("this is not toml").is_err());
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
    let err = resolve(TaskId::Shooting, None, Some(&file), &none).unwrap_err();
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
    let cfg = resolve(TaskId::Shooting, None, Some(&file), &flags).unwrap();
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
        TaskId::Shooting,
        Some((TaskId::Shooting, &saved)),
        None,
        &none,
    );
    assert_eq!(ours.unwrap().gamma, 0.5);
    let other = resolve(
        TaskId::Unlock,
        Some((TaskId::Shooting, &saved)),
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
