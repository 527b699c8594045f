//! QMIX's arithmetic on plain arrays, as pymarl2 computes it: the epsilon schedule, the
//! epsilon-greedy choice, the double-Q target selection with unavailable actions masked, the
//! learner's mask of an episode batch and the TD(lambda) targets.
//!
//! Arrays are row-major: an episode batch of `b` episodes padded to `t` steps is `b * t`
//! values, episode-major (`[e * t + k]`); the Q-values of `rows` agents over `a` actions are
//! `rows * a` values.

use isa_core::env::ActionMask;
use isa_core::rng::Rng;

use crate::error::{bail, Result};

/// The value pymarl2's learner gives an unavailable action's Q before the double-Q argmax
/// (`mac_out_detach[avail_actions == 0] = -9999999`, `src/learners/nq_learner.py`).
pub const MASKED_Q: f32 = -9_999_999.0;

/// pymarl2's `DecayThenFlatSchedule` with `decay="linear"` (`src/components/epsilon_schedules.py`,
/// as `EpsilonGreedyActionSelector` builds it): `max(finish, start - (start - finish) / time *
/// t_env)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpsilonSchedule {
    /// epsilon at env step 0.
    pub start: f32,
    /// epsilon from `anneal_steps` on.
    pub finish: f32,
    /// Env steps of the linear decay.
    pub anneal_steps: usize,
}

impl EpsilonSchedule {
    /// epsilon after `t_env` env steps.
    pub fn at(&self, t_env: usize) -> f32 {
        let delta = (self.start as f64 - self.finish as f64) / self.anneal_steps.max(1) as f64;
        (self.start as f64 - delta * t_env as f64).max(self.finish as f64) as f32
    }
}

/// The available action of highest Q in `row` (the lowest index on ties; 0 when none is
/// available, as a dead agent's only action is 0).
pub fn greedy(row: &[f32], mask: ActionMask) -> u8 {
    let mut best: Option<usize> = None;
    for a in (0..row.len()).filter(|&a| mask.contains(a as u8)) {
        if best.is_none_or(|b| row[a] > row[b]) {
            best = Some(a);
        }
    }
    best.unwrap_or(0) as u8
}

/// pymarl2's `EpsilonGreedyActionSelector` for one agent: with probability `epsilon` an
/// available action drawn uniformly, else [`greedy`]. The coin and the uniform action are
/// drawn whichever is taken, so that the random stream does not depend on the Q-values.
pub fn epsilon_greedy(row: &[f32], mask: ActionMask, epsilon: f32, rng: &mut Rng) -> u8 {
    let explore = rng.next_f32() < epsilon;
    let random = mask.sample(rng);
    if explore {
        random
    } else {
        greedy(row, mask)
    }
}

/// Double Q: for each of the `rows` rows, the target network's Q (`target`) of the action the
/// online network (`online`) rates highest among the available ones (`avail`, 1.0 or 0.0),
/// unavailable actions set to [`MASKED_Q`] first (pymarl2's `cur_max_actions`, the first index
/// on ties as `torch.max` on the CPU).
pub fn double_q_max(online: &[f32], target: &[f32], avail: &[f32], a: usize) -> Result<Vec<f32>> {
    if a == 0
        || online.len() != target.len()
        || online.len() != avail.len()
        || !online.len().is_multiple_of(a)
    {
        bail!(
            "double Q: {} online, {} target and {} availability values for {a} actions",
            online.len(),
            target.len(),
            avail.len()
        );
    }
    Ok(online
        .chunks(a)
        .zip(target.chunks(a))
        .zip(avail.chunks(a))
        .map(|((q, qt), m)| {
            let masked = |k: usize| if m[k] == 0.0 { MASKED_Q } else { q[k] };
            let best = (1..a).fold(0, |b, k| if masked(k) > masked(b) { k } else { b });
            qt[best]
        })
        .collect())
}

/// The learner's per-step arrays of a batch of episodes padded to `t` steps (the longest
/// episode's): `terminated` (1 on the step that ends an episode on a true terminal state, not
/// a time-out) and `mask`, as pymarl2's learner builds them (`src/learners/nq_learner.py`):
/// `mask = filled[:, :-1]` (an episode of `len` steps fills `len + 1` entries, its final
/// observation included), then `mask[:, 1:] *= 1 - terminated[:, :-1]`.
/// `episodes` holds each episode's `(len, terminal)`.
pub fn batch_masks(episodes: &[(usize, bool)], t: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    if let Some(&(len, _)) = episodes.iter().find(|&&(len, _)| len == 0 || len > t) {
        bail!("an episode of {len} steps in a batch padded to {t} steps");
    }
    let mut terminated = vec![0.0f32; episodes.len() * t];
    let mut mask = vec![0.0f32; episodes.len() * t];
    for (e, &(len, terminal)) in episodes.iter().enumerate() {
        let row = e * t;
        if terminal {
            terminated[row + len - 1] = 1.0;
        }
        for k in 0..t {
            let filled = (k <= len) as u8 as f32;
            let after_terminal = k >= 1 && terminated[row + k - 1] == 1.0;
            mask[row + k] = if after_terminal { 0.0 } else { filled };
        }
    }
    Ok((terminated, mask))
}

/// pymarl2's `build_td_lambda_targets` (`src/utils/rl_utils.py`) for `b` episodes of `t`
/// steps: `target_qs` holds `t + 1` values per episode (the target mixer's Q_tot of every
/// step's state, the final one included), `rewards`, `terminated` and `mask` `t` each. The
/// backward recursion
///
/// ```text
/// ret[t]  = target_qs[t] * (1 - sum(terminated))
/// ret[k]  = lambda * gamma * ret[k + 1]
///           + mask[k] * (r[k] + (1 - lambda) * gamma * target_qs[k + 1] * (1 - terminated[k]))
/// ```
///
/// returns `ret[0..t]` of each episode.
pub fn td_lambda_targets(
    rewards: &[f32],
    terminated: &[f32],
    mask: &[f32],
    target_qs: &[f32],
    (b, t): (usize, usize),
    gamma: f32,
    lambda: f32,
) -> Result<Vec<f32>> {
    if [rewards.len(), terminated.len(), mask.len()] != [b * t; 3] || target_qs.len() != b * (t + 1)
    {
        bail!(
            "TD(lambda) targets of {b} episodes of {t} steps: {} rewards, {} terminated, {} mask \
             and {} target values",
            rewards.len(),
            terminated.len(),
            mask.len(),
            target_qs.len()
        );
    }
    let mut out = vec![0.0f32; b * t];
    for e in 0..b {
        let (r, d, m) = (
            e * t,
            &terminated[e * t..(e + 1) * t],
            &mask[e * t..(e + 1) * t],
        );
        let q = &target_qs[e * (t + 1)..(e + 1) * (t + 1)];
        let ended: f32 = d.iter().sum();
        let mut next = q[t] * (1.0 - ended);
        for k in (0..t).rev() {
            let step = rewards[r + k] + (1.0 - lambda) * gamma * q[k + 1] * (1.0 - d[k]);
            next = lambda * gamma * next + m[k] * step;
            out[r + k] = next;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_anneals_linearly_then_stays() {
        // qmix.yaml: epsilon_start 1.0, epsilon_finish 0.05, epsilon_anneal_time 100000.
        let s = EpsilonSchedule {
            start: 1.0,
            finish: 0.05,
            anneal_steps: 100_000,
        };
        assert_eq!(s.at(0), 1.0);
        assert!((s.at(50_000) - 0.525).abs() < 1e-6);
        assert!((s.at(100_000) - 0.05).abs() < 1e-6);
        assert_eq!(s.at(2_000_000), 0.05);
    }

    /// Worked by hand with gamma = lambda = 0.5 (so lambda * gamma = (1 - lambda) * gamma =
    /// 0.25), against the lambda-return's definition G_k = r_k + gamma ((1 - lambda)
    /// Q_{k+1} + lambda G_{k+1}), G = Q at a time-out's last state and G_k = r_k on a
    /// terminal step:
    ///
    /// - episode A, 3 steps, time-out: r = [0, 0, 1], Q_tot' = [1, 2, 4, 8]:
    ///   G2 = 1 + 0.5 (0.5 * 8 + 0.5 * 8) = 5; G1 = 0.5 (0.5 * 4 + 0.5 * 5) = 2.25;
    ///   G0 = 0.5 (0.5 * 2 + 0.5 * 2.25) = 1.0625.
    /// - episode B, 2 steps ending in defeat, padded to 3: r = [0, -1, 0], Q_tot' = [3, 5, 7,
    ///   9] (7 the terminal state's, 9 padding): G1 = -1; G0 = 0.5 (0.5 * 5 + 0.5 * -1) = 1;
    ///   the padded step's target is 0 and masked.
    #[test]
    fn td_lambda_targets_match_the_worked_example() {
        let (terminated, mask) = batch_masks(&[(3, false), (2, true)], 3).unwrap();
        assert_eq!(terminated, [0., 0., 0., 0., 1., 0.]);
        assert_eq!(mask, [1., 1., 1., 1., 1., 0.]);
        let rewards = [0., 0., 1., 0., -1., 0.];
        let target_qs = [1., 2., 4., 8., 3., 5., 7., 9.];
        let y =
            td_lambda_targets(&rewards, &terminated, &mask, &target_qs, (2, 3), 0.5, 0.5).unwrap();
        assert_eq!(y, [1.0625, 2.25, 5.0, 1.0, -1.0, 0.0]);
        // lambda = 0 is one-step Q-learning: r + gamma Q' (not past a terminal).
        let y0 =
            td_lambda_targets(&rewards, &terminated, &mask, &target_qs, (2, 3), 0.5, 0.0).unwrap();
        assert_eq!(y0[..5], [1.0, 2.0, 5.0, 2.5, -1.0]);
        // Wrong lengths are refused.
        assert!(td_lambda_targets(
            &rewards,
            &terminated,
            &mask,
            &target_qs[1..],
            (2, 3),
            0.5,
            0.5
        )
        .is_err());
    }

    #[test]
    fn a_short_episode_is_masked_past_its_final_observation() {
        // A time-out of 1 step padded to 3: step 0 is real; step 1 is "filled" by the final
        // observation in pymarl2's batch (filled[1] = 1) and so kept in the mask, as pymarl2
        // keeps it; step 2 is padding.
        let (terminated, mask) = batch_masks(&[(1, false)], 3).unwrap();
        assert_eq!(terminated, [0., 0., 0.]);
        assert_eq!(mask, [1., 1., 0.]);
        assert!(batch_masks(&[(4, true)], 3).is_err());
        assert!(batch_masks(&[(0, true)], 3).is_err());
    }

    #[test]
    fn double_q_never_takes_an_unavailable_action() {
        // Row 0: the online net rates action 1 highest but it is unavailable: action 2 (the
        // next best available) is taken, and the target net's value of action 2 returned.
        // Row 1: only action 0 is available (a dead agent), however low its Q.
        let online = [0.0, 9.0, 5.0, -100.0, 3.0, 4.0];
        let target = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0];
        let avail = [1.0, 0.0, 1.0, 1.0, 0.0, 0.0];
        assert_eq!(
            double_q_max(&online, &target, &avail, 3).unwrap(),
            [30.0, 40.0]
        );
        // Ties take the first index.
        let tie = double_q_max(&[1.0, 1.0], &[7.0, 8.0], &[1.0, 1.0], 2).unwrap();
        assert_eq!(tie, [7.0]);
        assert!(double_q_max(&online, &target, &avail[1..], 3).is_err());
    }

    #[test]
    fn epsilon_greedy_only_picks_available_actions() {
        let mut rng = Rng::new(7);
        let row = [5.0, 9.0, 1.0, 8.0];
        let mask = ActionMask(0b1101);
        assert_eq!(greedy(&row, mask), 3);
        let mut seen = [0usize; 4];
        for _ in 0..4_000 {
            seen[epsilon_greedy(&row, mask, 0.5, &mut rng) as usize] += 1;
        }
        assert_eq!(seen[1], 0, "an unavailable action was chosen: {seen:?}");
        // Greedy 1/2 + uniform 1/6 for action 3; 1/6 each for 0 and 2.
        assert!(
            (seen[3] as f32 / 4_000.0 - 2.0 / 3.0).abs() < 0.03,
            "{seen:?}"
        );
        assert!(seen[0] > 500 && seen[2] > 500, "{seen:?}");
        // epsilon 0 is greedy; no available action gives 0.
        assert!((0..100).all(|_| epsilon_greedy(&row, mask, 0.0, &mut rng) == 3));
        assert_eq!(greedy(&row, ActionMask(0)), 0);
    }
}
