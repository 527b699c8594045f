//! The phases of Algorithm 1.

use serde::{Deserialize, Serialize};

/// The phases of Algorithm 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// A: estimating the influence scopes.
    Scope,
    /// B: exploring with the count bonus.
    Explore,
    /// C: goal-conditioned learning.
    Goal,
    /// The baselines' (IPPO's, MAPPO's) only phase: learning on the team reward alone.
    Team,
}

impl Phase {
    /// The phase's name in the metrics, the progress bar and checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Scope => "scope",
            Phase::Explore => "explore",
            Phase::Goal => "goal",
            Phase::Team => "team",
        }
    }
}
