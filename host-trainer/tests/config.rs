//! Presets and TOML overrides.

use host_trainer::config::TrainConfig;
use host_trainer::task::TaskName;

#[test]
fn presets_follow_hyperparameters_md() {
    let nav = TrainConfig::preset(TaskName::Navigation);
    assert_eq!((nav.agents, nav.alpha_1, nav.hidden), (7, 0.5, 12));
    assert_eq!(
        (nav.gamma, nav.learning_rate, nav.total_steps),
        (0.9, 5e-4, 2_100_000)
    );
    assert_eq!(
        (nav.buffer_episodes, nav.update_epochs, nav.num_envs),
        (32, 8, 8)
    );
    let shoot = TrainConfig::preset(TaskName::Shooting);
    assert_eq!((shoot.agents, shoot.alpha_1, shoot.beta_1), (3, 0.2, 0.2));
    assert_eq!(TrainConfig::preset(TaskName::Unlock).alpha_1, 0.2);
}

#[test]
fn overrides_replace_only_their_keys() {
    let base = TrainConfig::preset(TaskName::Shooting);
    let cfg = base.overlay("hidden = 16\nlearning_rate = 1e-3\n").unwrap();
    assert_eq!(cfg.hidden, 16);
    assert_eq!(cfg.learning_rate, 1e-3);
    assert_eq!(cfg.gamma, base.gamma);
}

#[test]
fn unknown_keys_and_wrong_types_are_named() {
    let base = TrainConfig::preset(TaskName::Navigation);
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
    assert!(base.overlay("this is not toml").is_err());
}
