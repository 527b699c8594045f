//! Individual goals, the segment distance, and the rewards of ISA's Equations (4) and (5)
//! (spec sections 2-4).
//!
//! - [`individual_goal`]: g_i = [Proj_{D^c}(g), Proj_{D^(i-c)}(g)], zero-padded to G. The
//!   same call on the current state gives the agent's "achieved" vector.
//! - [`segment_distance`]: d(u, v) = Euclid(u, v) + lambda * Hamming(u, v);
//!   [`scoped_distance`] is the same on a projection, without a buffer.
//! - [`goal_reward`]: Equation (4), the gated credit-assignment reward R_i.
//! - [`exploration_bonus`]: Equation (5), the gated count bonus R_{i+}.
//!
//! All maths is `f32` through `libm`, so results are identical on host and target (on an
//! FPU-less core such as thumbv6m each operation is a soft-float call).
//!
//! ```
//! use isa_core::goal::{goal_reward, individual_goal};
//! use isa_core::scope::DimSet;
//!
//! // State (x, y, shots); D^c = {shots}, D^(i-c) = {x, y}.
//! let d_c = DimSet::<1>::from_dims(&[2]).unwrap();
//! let d_sp = DimSet::<1>::from_dims(&[0, 1]).unwrap();
//! let goal = [3.0, 4.0, 1.0];
//! let mut g_i = [9.0; 4]; // G = 4
//! assert_eq!(individual_goal(&goal, &d_c, &d_sp, &mut g_i), Ok(3));
//! assert_eq!(g_i, [1.0, 3.0, 4.0, 0.0]);
//!
//! // Moving from (0, 0) to (0, 4) brings the agent from 5 to 3 away from (3, 4).
//! let r = goal_reward(
//!     &[0.0, 0.0, 0.0], &[0.0, 4.0, 0.0], &g_i[..1], &g_i[1..3],
//!     &d_c, &d_sp, false, 1.0, 0.0,
//! ).unwrap();
//! assert_eq!(r.total, 2.0);
//! assert!(r.gated && r.common == 0.0);
//! ```

use core::fmt;

use crate::scope::{DimOutOfRange, DimSet, ProjectError};
use crate::LenMismatch;

/// Why a goal, distance or reward could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum GoalError {
    /// A scope holds a dimension the state does not have.
    Dim(DimOutOfRange),
    /// The goal segments do not fit in the output: |D^c| + |D^(i-c)| exceeds G.
    GoalTooLong {
        /// |D^c| + |D^(i-c)|.
        needed: usize,
        /// The output's length, G.
        got: usize,
    },
    /// A slice has the wrong length (a goal segment against its scope, or s' against s).
    Len(LenMismatch),
    /// The common visit count N^c is 0 (a visit is counted before its bonus is read).
    ZeroCommonCount,
    /// The agent's visit count N^(i-c) is 0 (a visit is counted before its bonus is read).
    ZeroSpecialCount,
}

impl fmt::Display for GoalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GoalError::Dim(e) => write!(f, "scope does not fit the state: {e}"),
            GoalError::GoalTooLong { needed, got } => write!(
                f,
                "individual goal needs {needed} values but the goal length is {got}"
            ),
            GoalError::Len(e) => write!(f, "{e}"),
            GoalError::ZeroCommonCount => write!(f, "common visit count is 0"),
            GoalError::ZeroSpecialCount => write!(f, "agent visit count is 0"),
        }
    }
}

impl core::error::Error for GoalError {}

impl From<LenMismatch> for GoalError {
    fn from(e: LenMismatch) -> Self {
        GoalError::Len(e)
    }
}

impl From<ProjectError> for GoalError {
    fn from(e: ProjectError) -> Self {
        match e {
            ProjectError::Dim(d) => GoalError::Dim(d),
            ProjectError::OutputTooShort { needed, got } => GoalError::GoalTooLong { needed, got },
        }
    }
}

/// Errors unless every dimension of `dims` is below `state_len`.
#[inline]
fn check_dims<const W: usize>(dims: &DimSet<W>, state_len: usize) -> Result<(), GoalError> {
    let end = dims.end();
    if end > state_len {
        Err(GoalError::Dim(DimOutOfRange {
            dim: end - 1,
            bound: state_len,
        }))
    } else {
        Ok(())
    }
}

/// Writes the individual goal `[Proj_{D^c}(state), Proj_{D^(i-c)}(state)]` into the front of
/// `out` and zero-pads the rest; returns the unpadded length |D^c| + |D^(i-c)|.
///
/// - Lengths: `out.len()` is the padded goal length G (= max_i |D_i| for a shared network);
///   each projection is in ascending dimension order. The sets are concatenated as given
///   (they are disjoint when they come from [`crate::scope::Scopes`]).
/// - Edge cases: empty scopes (a dummy agent) give an all-zero goal and 0.
/// - Errors, leaving `out` unchanged: a dimension not below `state.len()`
///   ([`GoalError::Dim`]), or |D^c| + |D^(i-c)| > `out.len()` ([`GoalError::GoalTooLong`]).
///
/// *O*(W + G), no allocation.
pub fn individual_goal<const W: usize>(
    state: &[f32],
    d_c: &DimSet<W>,
    d_special: &DimSet<W>,
    out: &mut [f32],
) -> Result<usize, GoalError> {
    check_dims(d_c, state.len())?;
    check_dims(d_special, state.len())?;
    let (nc, ns) = (d_c.len(), d_special.len());
    let needed = nc + ns;
    if needed > out.len() {
        return Err(GoalError::GoalTooLong {
            needed,
            got: out.len(),
        });
    }
    let (common, rest) = out.split_at_mut(nc);
    let (special, pad) = rest.split_at_mut(ns);
    // Neither projection can fail now: dimensions and lengths were checked above.
    d_c.project(state, common)?;
    d_special.project(state, special)?;
    pad.fill(0.0);
    Ok(needed)
}

/// Writes `next` into `out` with the goal's segments written in: `common` on the dimensions
/// of `d_c` and `special` on those of `d_special` (each in ascending dimension order, as
/// [`individual_goal`] and `DimSet::project` lay them). The segment distances of `out` to the
/// goal are then 0: the state a success step counts as when the task's success is taken as
/// reaching the goal (the trainer's `success_credit = "reached"`).
///
/// - Errors, leaving `out` unspecified: `out.len() != next.len()` or a segment of another
///   length than its set ([`GoalError::Len`]), a dimension not below `next.len()`
///   ([`GoalError::Dim`]).
///
/// *O*(S + W), no allocation.
pub fn goal_filled<const W: usize>(
    next: &[f32],
    d_c: &DimSet<W>,
    common: &[f32],
    d_special: &DimSet<W>,
    special: &[f32],
    out: &mut [f32],
) -> Result<(), GoalError> {
    crate::error::check_len("goal-filled state", next.len(), out.len())?;
    check_dims(d_c, next.len())?;
    check_dims(d_special, next.len())?;
    crate::error::check_len("common goal segment", d_c.len(), common.len())?;
    crate::error::check_len("special goal segment", d_special.len(), special.len())?;
    out.copy_from_slice(next);
    for (dims, values) in [(d_c, common), (d_special, special)] {
        for (d, &v) in dims.iter().zip(values) {
            out[d] = v;
        }
    }
    Ok(())
}

/// `Euclid + lambda * Hamming` over pairs, summed in the pairs' order.
#[inline]
fn distance(pairs: impl Iterator<Item = (f32, f32)>, lambda: f32) -> f32 {
    let mut sq = 0.0f32;
    let mut unequal = 0u32;
    for (a, b) in pairs {
        let d = a - b;
        sq += d * d;
        // `!=` on f32: IEEE inequality, so NaN counts as unequal and -0.0 == 0.0.
        unequal += u32::from(a != b);
    }
    let euclid = libm::sqrtf(sq);
    if unequal == 0 {
        // lambda * 0 is 0 even for an infinite lambda.
        euclid
    } else {
        euclid + lambda * unequal as f32
    }
}

/// The segment distance d(u, v) = Euclid(u, v) + lambda * Hamming(u, v).
///
/// - Lengths: `u` and `v` must have the same length (else [`LenMismatch`]); empty slices
///   give 0.
/// - Units: those of the state for the Euclidean part, plus `lambda` per unequal component.
///   Hamming counts components with `u[k] != v[k]` (exact IEEE inequality: `-0.0 == 0.0`,
///   and a NaN is unequal to everything).
/// - Edge cases: the squared differences are summed in `f32` in index order, then
///   `libm::sqrtf`; a NaN input gives NaN, and differences beyond about 1.8e19 overflow the
///   sum to infinity. When u == v the result is 0 whatever `lambda` is.
///
/// *O*(n), no allocation.
pub fn segment_distance(u: &[f32], v: &[f32], lambda: f32) -> Result<f32, LenMismatch> {
    crate::error::check_len("distance operand", u.len(), v.len())?;
    Ok(distance(u.iter().copied().zip(v.iter().copied()), lambda))
}

/// d(Proj_D(state), goal_segment), without writing the projection anywhere.
///
/// Bit-identical to [`segment_distance`] on the projected slice. Errors if a dimension of
/// `dims` is not below `state.len()` ([`GoalError::Dim`]) or `goal_segment.len()` is not
/// `dims.len()` ([`GoalError::Len`]). An empty `dims` gives 0. *O*(W + |D|).
pub fn scoped_distance<const W: usize>(
    state: &[f32],
    dims: &DimSet<W>,
    goal_segment: &[f32],
    lambda: f32,
) -> Result<f32, GoalError> {
    check_dims(dims, state.len())?;
    crate::error::check_len("goal segment", dims.len(), goal_segment.len())?;
    Ok(distance(
        dims.iter()
            .map(|k| state[k])
            .zip(goal_segment.iter().copied()),
        lambda,
    ))
}

/// The parts of an agent's goal reward R_i (Equation 4) for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GoalReward {
    /// The R^c_i actually paid: 0 when the gate closed (`gated`).
    pub common: f32,
    /// alpha_1 * R^(i-c)_i.
    pub special: f32,
    /// R_i = `common + special`.
    pub total: f32,
    /// Whether the action could not move D^c, so R^c_i was withheld.
    pub gated: bool,
}

impl GoalReward {
    /// The training reward of the goal-conditioned policy: R_i + alpha_2 * r, for the team
    /// reward `team_reward`.
    #[inline]
    pub fn with_team(&self, team_reward: f32, alpha_2: f32) -> f32 {
        self.total + alpha_2 * team_reward
    }
}

/// Equation (4): the credit-assignment reward of agent i for the step s -> s'.
///
/// R^c = d(Proj_{D^c}(s), g^c) - d(Proj_{D^c}(s'), g^c) and R^(i-c) the same on D^(i-c),
/// with d the [`segment_distance`] (positive when the step approaches the goal). Then
/// R_i = R^c + alpha_1 * R^(i-c) if `touches_common` (D(a_i) ∩ D^c ≠ ∅, e.g. from
/// [`crate::scope::Scopes::touches_common`]), else alpha_1 * R^(i-c).
///
/// - Lengths: `s_next.len() == s.len()`, `goal_common.len() == d_c.len()`,
///   `goal_special.len() == d_special.len()` (the first two segments of
///   [`individual_goal`]'s output); every dimension below `s.len()`.
/// - Edge cases: an agent with empty scopes (a dummy agent) gets 0. Non-finite inputs
///   propagate as in IEEE arithmetic. Ablations: "w/o Eq. 4" is `touches_common = true`
///   always; "individual goal" is a [`segment_distance`] difference on the whole g_i.
/// - The team term alpha_2 * r is added by the caller ([`GoalReward::with_team`]).
///
/// *O*(W + |D^c| + |D^(i-c)|), no allocation.
#[allow(clippy::too_many_arguments)]
pub fn goal_reward<const W: usize>(
    s: &[f32],
    s_next: &[f32],
    goal_common: &[f32],
    goal_special: &[f32],
    d_c: &DimSet<W>,
    d_special: &DimSet<W>,
    touches_common: bool,
    alpha_1: f32,
    lambda: f32,
) -> Result<GoalReward, GoalError> {
    crate::error::check_len("next state", s.len(), s_next.len())?;
    let r_common = scoped_distance(s, d_c, goal_common, lambda)?
        - scoped_distance(s_next, d_c, goal_common, lambda)?;
    let r_special = scoped_distance(s, d_special, goal_special, lambda)?
        - scoped_distance(s_next, d_special, goal_special, lambda)?;
    let common = if touches_common { r_common } else { 0.0 };
    let special = alpha_1 * r_special;
    Ok(GoalReward {
        common,
        special,
        total: common + special,
        gated: !touches_common,
    })
}

/// The parts of an agent's exploration bonus R_{i+} (Equation 5) for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ExplorationBonus {
    /// 1 / sqrt(N^c) when the action can move D^c, else 0.
    pub common: f32,
    /// beta_1 / sqrt(N^(i-c)_i).
    pub special: f32,
    /// R_{i+} = `common + special`.
    pub total: f32,
}

impl ExplorationBonus {
    /// The training reward of the exploration policy: R_{i+} + beta_2 * r, for the team
    /// reward `team_reward`.
    #[inline]
    pub fn with_team(&self, team_reward: f32, beta_2: f32) -> f32 {
        self.total + beta_2 * team_reward
    }
}

/// Equation (5): the count-based exploration bonus of agent i.
///
/// R_{i+} = 1/sqrt(N^c) + beta_1/sqrt(N^(i-c)) if `touches_common`, else
/// beta_1/sqrt(N^(i-c)). `n_common` is the team counter's count of phi(Proj_{D^c}(s')) and
/// `n_special` the agent's counter's count of phi(Proj_{D^(i-c)}(s')), both read after this
/// visit's increment (see [`crate::counter::VisitCounter::observe`]).
///
/// - Edge cases: counts are at least 1 by that protocol, so a 0 is an error
///   ([`GoalError::ZeroCommonCount`] even when the gate is closed, or
///   [`GoalError::ZeroSpecialCount`]), never a division by zero. Counts above 2^24 are
///   rounded to `f32` first. The "w/o Eq. 5" ablation is `touches_common = true` always.
///
/// Constant time.
pub fn exploration_bonus(
    n_common: u32,
    n_special: u32,
    touches_common: bool,
    beta_1: f32,
) -> Result<ExplorationBonus, GoalError> {
    if n_common == 0 {
        return Err(GoalError::ZeroCommonCount);
    }
    if n_special == 0 {
        return Err(GoalError::ZeroSpecialCount);
    }
    let common = if touches_common {
        1.0 / libm::sqrtf(n_common as f32)
    } else {
        0.0
    };
    let special = beta_1 / libm::sqrtf(n_special as f32);
    Ok(ExplorationBonus {
        common,
        special,
        total: common + special,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    type D = DimSet<1>;

    fn sets() -> (D, D) {
        // A 3-dim state (x, y, z): D^c = {2}, D^(i-c) = {0, 1}.
        (D::from_dims(&[2]).unwrap(), D::from_dims(&[0, 1]).unwrap())
    }

    #[test]
    fn goal_filled_writes_the_segments_and_their_distances_vanish() {
        let (d_c, d_sp) = sets();
        let next = [4.0, 5.0, 6.0];
        let mut out = [0.0; 3];
        // D^c = {2} takes the common value, D^(i-c) = {0, 1} the special ones in order.
        goal_filled(&next, &d_c, &[9.0], &d_sp, &[7.0, 8.0], &mut out).unwrap();
        assert_eq!(out, [7.0, 8.0, 9.0]);
        let r = goal_reward(
            &next,
            &out,
            &[9.0],
            &[7.0, 8.0],
            &d_c,
            &d_sp,
            true,
            0.5,
            2.0,
        )
        .unwrap();
        // All of the distance from `next`: common |6-9| + 2 * 1, special 0.5 * (sqrt 18 + 2 * 2).
        assert!((r.common - 5.0).abs() < 1e-6, "{r:?}");
        assert!(
            (r.special - 0.5 * (18f32.sqrt() + 4.0)).abs() < 1e-6,
            "{r:?}"
        );
        // Lengths are checked: a segment of the wrong length, or a short output.
        assert!(matches!(
            goal_filled(&next, &d_c, &[9.0, 1.0], &d_sp, &[7.0, 8.0], &mut out),
            Err(GoalError::Len(_))
        ));
        assert!(matches!(
            goal_filled(&next, &d_c, &[9.0], &d_sp, &[7.0, 8.0], &mut [0.0; 2]),
            Err(GoalError::Len(_))
        ));
    }

    #[test]
    fn individual_goal_orders_and_pads() {
        let (d_c, d_sp) = sets();
        let mut out = [7.0; 5];
        assert_eq!(
            individual_goal(&[10.0, 20.0, 30.0], &d_c, &d_sp, &mut out),
            Ok(3)
        );
        // Common part first, then the special part in ascending order, then zeros.
        assert_eq!(out, [30.0, 10.0, 20.0, 0.0, 0.0]);
        // Exactly G = 3: no padding.
        let mut out = [7.0; 3];
        assert_eq!(
            individual_goal(&[10.0, 20.0, 30.0], &d_c, &d_sp, &mut out),
            Ok(3)
        );
        assert_eq!(out, [30.0, 10.0, 20.0]);
        // Dummy agent: all zeros.
        let mut out = [7.0; 2];
        assert_eq!(
            individual_goal(&[1.0, 2.0, 3.0], &D::new(), &D::new(), &mut out),
            Ok(0)
        );
        assert_eq!(out, [0.0; 2]);
    }

    #[test]
    fn individual_goal_errors_leave_output() {
        let (d_c, d_sp) = sets();
        let mut out = [7.0; 2];
        assert_eq!(
            individual_goal(&[1.0, 2.0, 3.0], &d_c, &d_sp, &mut out),
            Err(GoalError::GoalTooLong { needed: 3, got: 2 })
        );
        let mut out = [7.0; 4];
        assert_eq!(
            individual_goal(&[1.0, 2.0], &d_c, &d_sp, &mut out),
            Err(GoalError::Dim(DimOutOfRange { dim: 2, bound: 2 }))
        );
        assert_eq!(out, [7.0; 4]);
    }

    #[test]
    fn distance_worked_examples() {
        // (0, 0) to (3, 4): Euclid 5, Hamming 2.
        assert_eq!(segment_distance(&[0.0, 0.0], &[3.0, 4.0], 0.0), Ok(5.0));
        assert_eq!(segment_distance(&[0.0, 0.0], &[3.0, 4.0], 50.0), Ok(105.0));
        // (3, 0) to (3, 4): Euclid 4, Hamming 1.
        assert_eq!(segment_distance(&[3.0, 0.0], &[3.0, 4.0], 50.0), Ok(54.0));
        assert_eq!(segment_distance(&[], &[], 50.0), Ok(0.0));
        // -0.0 == 0.0 for the Hamming part.
        assert_eq!(segment_distance(&[-0.0], &[0.0], 50.0), Ok(0.0));
        assert_eq!(
            segment_distance(&[1.0; 3], &[1.0; 3], f32::INFINITY),
            Ok(0.0)
        );
        assert!(segment_distance(&[f32::NAN], &[f32::NAN], 1.0)
            .unwrap()
            .is_nan());
        assert_eq!(
            segment_distance(&[1.0], &[1.0, 2.0], 0.0),
            Err(LenMismatch {
                what: "distance operand",
                expected: 1,
                got: 2
            })
        );
    }

    #[test]
    fn scoped_distance_checks() {
        let (_, d_sp) = sets();
        let s = [0.0, 0.0, 9.0];
        assert_eq!(scoped_distance(&s, &d_sp, &[3.0, 4.0], 50.0), Ok(105.0));
        assert_eq!(scoped_distance(&s, &D::new(), &[], 50.0), Ok(0.0));
        assert_eq!(
            scoped_distance(&s, &d_sp, &[3.0], 0.0),
            Err(GoalError::Len(LenMismatch {
                what: "goal segment",
                expected: 2,
                got: 1
            }))
        );
        assert_eq!(
            scoped_distance(&s[..1], &d_sp, &[3.0, 4.0], 0.0),
            Err(GoalError::Dim(DimOutOfRange { dim: 1, bound: 1 }))
        );
    }

    /// Goal g = (3, 4, 1) on (x, y, z), D^c = {2}, D^(i-c) = {0, 1}: g^c = [1], g^(i-c) =
    /// [3, 4]. The step goes from s = (0, 0, 0) to s' = (3, 0, 1): x reaches the goal and the
    /// common dimension z is achieved.
    ///
    /// lambda = 0:
    /// - common:  d([0], [1]) = 1, d([1], [1]) = 0, so R^c = 1.
    /// - special: d([0, 0], [3, 4]) = 5, d([3, 0], [3, 4]) = 4, so R^(i-c) = 1.
    ///
    /// lambda = 50:
    /// - common:  1 + 50 = 51 before, 0 after, so R^c = 51.
    /// - special: 5 + 2 * 50 = 105 before, 4 + 50 = 54 after, so R^(i-c) = 51.
    ///
    /// With alpha_1 = 0.5: total = R^c + 0.5 R^(i-c) when the action touches D^c, else
    /// 0.5 R^(i-c).
    #[test]
    fn goal_reward_worked_examples() {
        let (d_c, d_sp) = sets();
        let s = [0.0, 0.0, 0.0];
        let s2 = [3.0, 0.0, 1.0];
        let (gc, gs) = ([1.0], [3.0, 4.0]);
        let r = goal_reward(&s, &s2, &gc, &gs, &d_c, &d_sp, true, 0.5, 0.0).unwrap();
        assert_eq!(
            r,
            GoalReward {
                common: 1.0,
                special: 0.5,
                total: 1.5,
                gated: false
            }
        );
        let r = goal_reward(&s, &s2, &gc, &gs, &d_c, &d_sp, false, 0.5, 0.0).unwrap();
        assert_eq!(
            r,
            GoalReward {
                common: 0.0,
                special: 0.5,
                total: 0.5,
                gated: true
            }
        );
        let r = goal_reward(&s, &s2, &gc, &gs, &d_c, &d_sp, true, 0.5, 50.0).unwrap();
        assert_eq!(
            r,
            GoalReward {
                common: 51.0,
                special: 25.5,
                total: 76.5,
                gated: false
            }
        );
        let r = goal_reward(&s, &s2, &gc, &gs, &d_c, &d_sp, false, 0.5, 50.0).unwrap();
        assert_eq!((r.common, r.special, r.total), (0.0, 25.5, 25.5));
        // Stepping back is the negative reward.
        let r = goal_reward(&s2, &s, &gc, &gs, &d_c, &d_sp, true, 0.5, 50.0).unwrap();
        assert_eq!(r.total, -76.5);
        // alpha_2 * r from the team: 76.5 + 0.1 * 10.
        let r = goal_reward(&s, &s2, &gc, &gs, &d_c, &d_sp, true, 0.5, 50.0).unwrap();
        assert_eq!(r.with_team(10.0, 0.1), 77.5);
    }

    #[test]
    fn goal_reward_dummy_and_errors() {
        let (d_c, d_sp) = sets();
        let e = D::new();
        let r = goal_reward(&[0.0; 3], &[1.0; 3], &[], &[], &e, &e, true, 0.5, 50.0).unwrap();
        assert_eq!((r.common, r.special, r.total), (0.0, 0.0, 0.0));
        assert_eq!(
            goal_reward(
                &[0.0; 3],
                &[0.0; 2],
                &[1.0],
                &[3.0, 4.0],
                &d_c,
                &d_sp,
                true,
                1.0,
                0.0
            ),
            Err(GoalError::Len(LenMismatch {
                what: "next state",
                expected: 3,
                got: 2
            }))
        );
        assert!(matches!(
            goal_reward(
                &[0.0; 3],
                &[0.0; 3],
                &[1.0, 2.0],
                &[3.0, 4.0],
                &d_c,
                &d_sp,
                true,
                1.0,
                0.0
            ),
            Err(GoalError::Len(_))
        ));
        assert!(matches!(
            goal_reward(
                &[0.0; 2],
                &[0.0; 2],
                &[1.0],
                &[3.0, 4.0],
                &d_c,
                &d_sp,
                true,
                1.0,
                0.0
            ),
            Err(GoalError::Dim(_))
        ));
    }

    /// N^c = 4, N^(i-c) = 16, beta_1 = 0.5: 1/sqrt(4) = 0.5 and 0.5/sqrt(16) = 0.125.
    #[test]
    fn exploration_bonus_worked_examples() {
        assert_eq!(
            exploration_bonus(4, 16, true, 0.5),
            Ok(ExplorationBonus {
                common: 0.5,
                special: 0.125,
                total: 0.625
            })
        );
        assert_eq!(
            exploration_bonus(4, 16, false, 0.5),
            Ok(ExplorationBonus {
                common: 0.0,
                special: 0.125,
                total: 0.125
            })
        );
        // First visits: 1 + beta_1.
        assert_eq!(exploration_bonus(1, 1, true, 0.5).unwrap().total, 1.5);
        // 0.625 + 0.2 * 1.
        assert_eq!(
            exploration_bonus(4, 16, true, 0.5)
                .unwrap()
                .with_team(1.0, 0.2),
            0.825
        );
        assert_eq!(
            exploration_bonus(0, 1, false, 0.5),
            Err(GoalError::ZeroCommonCount)
        );
        assert_eq!(
            exploration_bonus(1, 0, true, 0.5),
            Err(GoalError::ZeroSpecialCount)
        );
        assert_eq!(
            exploration_bonus(u32::MAX, u32::MAX, true, 1.0)
                .unwrap()
                .total,
            2.0 / 65_536.0
        );
    }

    #[test]
    fn errors_display() {
        assert_eq!(
            GoalError::GoalTooLong { needed: 3, got: 2 }.to_string(),
            "individual goal needs 3 values but the goal length is 2"
        );
        assert_eq!(
            GoalError::Dim(DimOutOfRange { dim: 2, bound: 2 }).to_string(),
            "scope does not fit the state: dimension 2 is out of range 0..2"
        );
    }
}
