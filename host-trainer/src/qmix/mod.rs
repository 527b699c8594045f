//! QMIX (Rashid et al. 2018) as pymarl2 runs it on SMAC (Hu et al. 2021, "Rethinking the
//! implementation tricks and monotonicity constraint in cooperative MARL",
//! github.com/hijkzzz/pymarl2): the classical value-decomposition baseline of the paper's
//! combat table (`isa train --algo qmix`).
//!
//! - [`maths`]: the epsilon schedule, epsilon-greedy, double-Q selection with unavailable
//!   actions masked, the batch masks and the TD(lambda) targets, on plain arrays;
//! - [`mixer`]: the monotonic mixing hypernetwork on the global state;
//! - [`buffer`]: the episode replay buffer;
//! - [`learner`]: the agent network (shared by all agents), the mixer, their target copies,
//!   Adam and one learner step on a batch of episodes.
//!
//! Settings are pymarl2's `src/config/algs/qmix.yaml` and `src/config/default.yaml` (the
//! defaults [`QmixConfig`] holds; `host-trainer/README.md` lists each with its source).

use serde::{Deserialize, Serialize};

use crate::error::{bail, Result};

pub mod buffer;
pub mod learner;
pub mod maths;
pub mod mixer;

/// QMIX's own keys of a run's configuration (the `[qmix]` table of `config.toml`); the keys
/// it shares with the PPO learners (gamma, hidden size, parallel envs, gradient-norm clip,
/// test interval and episodes, budget) are the task preset's. Defaults are pymarl2's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QmixConfig {
    /// epsilon at the start (`epsilon_start`, qmix.yaml: 1.0).
    pub epsilon_start: f32,
    /// epsilon after the anneal (`epsilon_finish`, qmix.yaml: 0.05).
    pub epsilon_finish: f32,
    /// Env steps of the linear anneal (`epsilon_anneal_time`, qmix.yaml: 100,000).
    pub epsilon_anneal_steps: usize,
    /// Episodes the replay buffer holds (`buffer_size`, qmix.yaml: 5,000).
    pub buffer_episodes: usize,
    /// Episodes per learner step (`batch_size`, qmix.yaml: 128).
    pub batch_episodes: usize,
    /// Episodes between target-network updates (`target_update_interval`, qmix.yaml: 200).
    pub target_update_episodes: usize,
    /// Adam's learning rate (`lr`, qmix.yaml: 0.001; `optimizer: 'adam'`, PyTorch's
    /// defaults otherwise: betas 0.9 / 0.999, eps 1e-8, no weight decay).
    pub learning_rate: f64,
    /// TD(lambda)'s lambda (`td_lambda`, qmix.yaml: 0.6).
    pub td_lambda: f32,
    /// The mixing network's width E (`mixing_embed_dim`, qmix.yaml: 32).
    pub mixing_embed: usize,
    /// The hypernetworks' hidden width (`hypernet_embed`, qmix.yaml: 64).
    pub hypernet_embed: usize,
}

/// PyTorch's Adam epsilon (pymarl2 builds `Adam(params, lr)` with the defaults).
pub const ADAM_EPS: f64 = 1e-8;

impl Default for QmixConfig {
    fn default() -> Self {
        QmixConfig {
            epsilon_start: 1.0,
            epsilon_finish: 0.05,
            epsilon_anneal_steps: 100_000,
            buffer_episodes: 5_000,
            batch_episodes: 128,
            target_update_episodes: 200,
            learning_rate: 1e-3,
            td_lambda: 0.6,
            mixing_embed: 32,
            hypernet_embed: 64,
        }
    }
}

impl QmixConfig {
    /// Checks each key's range, and that a batch fits in the buffer.
    pub fn validate(&self) -> Result<()> {
        let unit = |key: &str, v: f32| -> Result<()> {
            if !(0.0..=1.0).contains(&v) {
                bail!("`qmix.{key}` = {v} is outside its range [0, 1] (a probability)");
            }
            Ok(())
        };
        unit("epsilon_start", self.epsilon_start)?;
        unit("epsilon_finish", self.epsilon_finish)?;
        unit("td_lambda", self.td_lambda)?;
        let counts = [
            (
                "epsilon_anneal_steps",
                self.epsilon_anneal_steps,
                crate::config::MAX_TOTAL_STEPS,
            ),
            ("buffer_episodes", self.buffer_episodes, 1_000_000),
            ("batch_episodes", self.batch_episodes, 4_096),
            (
                "target_update_episodes",
                self.target_update_episodes,
                1_000_000_000,
            ),
            ("mixing_embed", self.mixing_embed, crate::config::MAX_HIDDEN),
            (
                "hypernet_embed",
                self.hypernet_embed,
                crate::config::MAX_HIDDEN,
            ),
        ];
        for (key, v, max) in counts {
            if !(1..=max).contains(&v) {
                bail!("`qmix.{key}` = {v} is outside its range [1, {max}]");
            }
        }
        if !(self.learning_rate > 0.0 && self.learning_rate <= 1.0) {
            bail!(
                "`qmix.learning_rate` = {} is outside its range (0, 1] (Adam's step size)",
                self.learning_rate
            );
        }
        if self.batch_episodes > self.buffer_episodes {
            bail!(
                "`qmix.batch_episodes` ({}) exceeds `qmix.buffer_episodes` ({})",
                self.batch_episodes,
                self.buffer_episodes
            );
        }
        Ok(())
    }
}
