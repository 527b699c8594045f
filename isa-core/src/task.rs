//! Every built-in task behind one type: a grid task or a skirmish.
//!
//! [`Task`] implements [`MultiAgentEnv`] by delegating to the task it holds, so code that
//! runs "any task" (the trainer's parallel environments, the decentralised executor) holds one
//! concrete type without generics or boxing. No allocation; the size is the larger variant's.
//!
//! ```
//! use isa_core::env::MultiAgentEnv;
//! use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
//! use isa_core::task::Task;
//!
//! let scenario = Scenario::builtin("3m").unwrap();
//! let mut env = Task::Skirmish(Skirmish::new(&scenario, SkirmishOptions::default()));
//! env.reset(7);
//! assert_eq!((env.n_agents(), env.state_dim()), (3, 48));
//! ```

use crate::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use crate::grid::GridTask;
use crate::skirmish::Skirmish;
use crate::LenMismatch;

/// A grid task or a skirmish.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // held in place by design: no allocation
pub enum Task {
    /// Navigation, Shooting or Unlock.
    Grid(GridTask),
    /// A combat scenario.
    Skirmish(Skirmish),
}

impl From<GridTask> for Task {
    fn from(t: GridTask) -> Self {
        Task::Grid(t)
    }
}

impl From<Skirmish> for Task {
    fn from(t: Skirmish) -> Self {
        Task::Skirmish(t)
    }
}

/// Calls `$body` with `$env` bound to the task inside `$self`.
macro_rules! delegate {
    ($self:expr, $env:ident => $body:expr) => {
        match $self {
            Task::Grid($env) => $body,
            Task::Skirmish($env) => $body,
        }
    };
}

impl MultiAgentEnv for Task {
    fn n_agents(&self) -> usize {
        delegate!(self, e => e.n_agents())
    }
    fn n_actions(&self) -> usize {
        delegate!(self, e => e.n_actions())
    }
    fn obs_dim(&self) -> usize {
        delegate!(self, e => e.obs_dim())
    }
    fn state_dim(&self) -> usize {
        delegate!(self, e => e.state_dim())
    }
    fn episode_limit(&self) -> usize {
        delegate!(self, e => e.episode_limit())
    }
    fn reset(&mut self, seed: u64) {
        delegate!(self, e => e.reset(seed))
    }
    fn step(&mut self, actions: &[u8]) -> Result<StepOutcome, StepError> {
        delegate!(self, e => e.step(actions))
    }
    fn avail_actions(&self, agent: usize) -> ActionMask {
        delegate!(self, e => e.avail_actions(agent))
    }
    fn write_obs(&self, agent: usize, out: &mut [f32]) -> Result<(), LenMismatch> {
        delegate!(self, e => e.write_obs(agent, out))
    }
    fn write_state(&self, out: &mut [f32]) -> Result<(), LenMismatch> {
        delegate!(self, e => e.write_state(out))
    }
    fn steps(&self) -> usize {
        delegate!(self, e => e.steps())
    }
    fn is_done(&self) -> bool {
        delegate!(self, e => e.is_done())
    }
    fn is_success(&self) -> bool {
        delegate!(self, e => e.is_success())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::GridTaskKind;
    use crate::rng::Rng;
    use crate::skirmish::{Scenario, SkirmishOptions};

    /// A random episode of `a` and of `b` wrapped in a [`Task`]: the same trajectory.
    fn same_episode<E: MultiAgentEnv + Clone>(a: E, b: Task, seed: u64) {
        let (mut a, mut b) = (a, b);
        a.reset(seed);
        b.reset(seed);
        let mut rng = Rng::new(seed);
        let (mut sa, mut sb) = ([0.0f32; 256], [0.0f32; 256]);
        let n = a.n_agents();
        assert_eq!(
            (
                n,
                a.n_actions(),
                a.obs_dim(),
                a.state_dim(),
                a.episode_limit()
            ),
            (
                b.n_agents(),
                b.n_actions(),
                b.obs_dim(),
                b.state_dim(),
                b.episode_limit()
            )
        );
        let mut acts = [0u8; 16];
        while !a.is_done() {
            for (i, x) in acts.iter_mut().enumerate().take(n) {
                assert_eq!(a.avail_actions(i), b.avail_actions(i));
                *x = a.avail_actions(i).sample(&mut rng);
            }
            assert_eq!(a.step(&acts[..n]), b.step(&acts[..n]));
            a.write_state(&mut sa[..a.state_dim()]).unwrap();
            b.write_state(&mut sb[..b.state_dim()]).unwrap();
            assert_eq!(sa, sb);
            a.write_obs(n - 1, &mut sa[..a.obs_dim()]).unwrap();
            b.write_obs(n - 1, &mut sb[..b.obs_dim()]).unwrap();
            assert_eq!(sa, sb);
            assert_eq!((a.steps(), a.is_success()), (b.steps(), b.is_success()));
        }
        assert!(b.is_done());
    }

    #[test]
    fn delegates_every_method() {
        let grid = GridTask::new(GridTaskKind::Shooting, 3).unwrap();
        same_episode(grid.clone(), Task::from(grid), 3);
        let sk = Skirmish::new(
            &Scenario::builtin("2s_vs_1sc").unwrap(),
            SkirmishOptions::default(),
        );
        same_episode(sk.clone(), Task::from(sk), 4);
    }
}
