//! What a run reports: the metrics row of each greedy test, the summary at its end, the best
//! tests, the wall-time shares and the rolling train success.

use std::collections::VecDeque;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::files::{MetricsRow, EXPLORE_BEST_POLICY, GOALS_BEST, GOAL_BEST_POLICY};
use super::isa::Isa;
use super::trainee::Trainee;
use crate::error::{Context, Result};

/// Where the wall time went (the paper's overhead table).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TimeShares {
    /// Influence-scope phase, seconds.
    pub influence_scope: f64,
    /// Acting in the environments (network forward passes and env steps), seconds.
    pub data_collection: f64,
    /// ISA rewards: counts, bonuses, goals and credit, seconds.
    pub credit_assignment: f64,
    /// PPO updates, seconds.
    pub training: f64,
    /// Greedy tests, seconds.
    pub evaluation: f64,
}

/// The end of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Last greedy test success rate.
    pub final_success_rate: f32,
    /// Env step at which the test success rate first reached 0.5, if it did.
    pub first_step_at_0_5: Option<usize>,
    /// Env step at which it first reached 0.9, if it did.
    pub first_step_at_0_9: Option<usize>,
    /// Env step at which the goal-conditioned phase (C) started: the goal buffer first held
    /// `goals_to_start` success states (none for IPPO and MAPPO, or when no episode succeeded). The
    /// steps before it are exploration (phase A and B), those after it the goal-conditioned
    /// policy's.
    pub goal_phase_step: Option<usize>,
    /// Env steps taken.
    pub env_steps: usize,
    /// Wall time, seconds.
    pub wall_seconds: f64,
    /// Where it went.
    pub time: TimeShares,
    /// The exploration (or IPPO or MAPPO) policy's best greedy test (its networks then:
    /// [`EXPLORE_BEST_POLICY`]).
    pub best_explore: Option<BestTest>,
    /// The goal-conditioned policy's best greedy test ([`GOAL_BEST_POLICY`]).
    pub best_goal: Option<BestTest>,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
}

/// A policy's best greedy test: the first test of the highest success rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BestTest {
    /// Its success rate.
    pub success_rate: f32,
    /// The env step it ran at.
    pub env_step: usize,
}

/// Whether a test of success rate `rate` is a new best after `best` (a tie is not).
pub(super) fn beats(best: Option<BestTest>, rate: f32) -> bool {
    best.is_none_or(|b| rate > b.success_rate)
}

impl Summary {
    /// Keeps the trainee's networks (and, for the goal-conditioned policy, the goal buffer)
    /// as its best policy when `row`'s test beats every earlier test of the same policy (a
    /// tie keeps the earlier one).
    pub(super) fn keep_best(
        &mut self,
        row: &MetricsRow,
        trainee: &Trainee,
        isa: &Isa<'_>,
        out: &Path,
    ) -> Result<()> {
        let (slot, file) = if trainee.with_goal {
            (&mut self.best_goal, GOAL_BEST_POLICY)
        } else {
            (&mut self.best_explore, EXPLORE_BEST_POLICY)
        };
        if !beats(*slot, row.test_success_rate) {
            return Ok(());
        }
        trainee
            .learner
            .save(&out.join(file))
            .with_context(|| format!("saving the best policy to {file}"))?;
        if trainee.with_goal {
            isa.write_goals(&out.join(GOALS_BEST))?;
        }
        *slot = Some(BestTest {
            success_rate: row.test_success_rate,
            env_step: row.env_step,
        });
        Ok(())
    }

    /// Folds one test into the final success rate and the first steps at 0.5 and 0.9.
    pub(super) fn record(&mut self, row: &MetricsRow) {
        self.final_success_rate = row.test_success_rate;
        for (threshold, slot) in [
            (0.5, &mut self.first_step_at_0_5),
            (0.9, &mut self.first_step_at_0_9),
        ] {
            if row.test_success_rate >= threshold && slot.is_none() {
                *slot = Some(row.env_step);
            }
        }
    }
}

/// Rolling success of the latest training episodes.
#[derive(Default)]
pub(super) struct Rolling(VecDeque<bool>);

impl Rolling {
    pub(super) fn push(&mut self, success: bool) {
        self.0.push_back(success);
        if self.0.len() > 32 {
            self.0.pop_front();
        }
    }
    pub(super) fn rate(&self) -> f32 {
        if self.0.is_empty() {
            0.0
        } else {
            self.0.iter().filter(|&&s| s).count() as f32 / self.0.len() as f32
        }
    }
}
impl Summary {
    /// An empty summary, `time` spent so far.
    pub(super) fn new(time: TimeShares) -> Self {
        Summary {
            final_success_rate: 0.0,
            first_step_at_0_5: None,
            first_step_at_0_9: None,
            goal_phase_step: None,
            env_steps: 0,
            wall_seconds: 0.0,
            time,
            best_explore: None,
            best_goal: None,
            error: None,
        }
    }

    /// The part of the summary a checkpoint holds, `wall_seconds` of wall time so far.
    pub(super) fn to_record(&self, wall_seconds: f64) -> SummaryRecord {
        SummaryRecord {
            final_success_rate: self.final_success_rate.to_bits(),
            first_step_at_0_5: self.first_step_at_0_5,
            first_step_at_0_9: self.first_step_at_0_9,
            goal_phase_step: self.goal_phase_step,
            best_explore: self.best_explore.map(BestTestBits::from),
            best_goal: self.best_goal.map(BestTestBits::from),
            time: self.time.into(),
            wall_seconds,
        }
    }

    /// Puts a checkpoint's part back (the wall time is the run's start, see
    /// [`SummaryRecord::wall_seconds`]).
    pub(super) fn restore(&mut self, r: &SummaryRecord) {
        self.final_success_rate = f32::from_bits(r.final_success_rate);
        self.first_step_at_0_5 = r.first_step_at_0_5;
        self.first_step_at_0_9 = r.first_step_at_0_9;
        self.goal_phase_step = r.goal_phase_step;
        self.best_explore = r.best_explore.map(BestTest::from);
        self.best_goal = r.best_goal.map(BestTest::from);
        self.time = r.time.into();
    }
}

/// A checkpoint's part of the summary (fields of the checkpoint's state; every float that
/// reaches an output as its bit pattern).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct SummaryRecord {
    /// [`Summary::final_success_rate`]'s bits.
    final_success_rate: u32,
    first_step_at_0_5: Option<usize>,
    first_step_at_0_9: Option<usize>,
    /// When phase C started (absent in checkpoints of builds before it was kept: a run
    /// resumed from one in phase C reports none).
    #[serde(default)]
    goal_phase_step: Option<usize>,
    /// The best greedy tests so far (absent in checkpoints of builds before they were kept).
    #[serde(default)]
    best_explore: Option<BestTestBits>,
    #[serde(default)]
    best_goal: Option<BestTestBits>,
    time: TimeSharesArray,
    /// Wall time before the checkpoint, seconds (a resumed run's clock starts there).
    pub wall_seconds: f64,
}

/// A [`BestTest`] as a checkpoint stores it: `[success rate's bits, env step]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct BestTestBits(u32, usize);

impl From<BestTest> for BestTestBits {
    fn from(b: BestTest) -> Self {
        BestTestBits(b.success_rate.to_bits(), b.env_step)
    }
}

impl From<BestTestBits> for BestTest {
    fn from(BestTestBits(bits, env_step): BestTestBits) -> Self {
        BestTest {
            success_rate: f32::from_bits(bits),
            env_step,
        }
    }
}

/// [`TimeShares`] as a checkpoint stores it: `[influence_scope, data_collection,
/// credit_assignment, training, evaluation]`, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct TimeSharesArray([f64; 5]);

impl From<TimeShares> for TimeSharesArray {
    fn from(t: TimeShares) -> Self {
        TimeSharesArray([
            t.influence_scope,
            t.data_collection,
            t.credit_assignment,
            t.training,
            t.evaluation,
        ])
    }
}

impl From<TimeSharesArray> for TimeShares {
    fn from(TimeSharesArray([a, b, c, d, e]): TimeSharesArray) -> Self {
        TimeShares {
            influence_scope: a,
            data_collection: b,
            credit_assignment: c,
            training: d,
            evaluation: e,
        }
    }
}

impl Rolling {
    /// The window, oldest first (what a checkpoint holds).
    pub(super) fn to_vec(&self) -> Vec<bool> {
        self.0.iter().copied().collect()
    }

    /// A window of `latest`, oldest first.
    pub(super) fn from_slice(latest: &[bool]) -> Self {
        Rolling(latest.iter().copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_test_is_the_first_of_the_highest_rate() {
        let mut best = None;
        let mut kept = Vec::new();
        for (k, rate) in [0.0, 0.2, 0.5, 0.5, 0.3, 0.75, 0.0, 0.75]
            .into_iter()
            .enumerate()
        {
            if beats(best, rate) {
                best = Some(BestTest {
                    success_rate: rate,
                    env_step: k,
                });
                kept.push(k);
            }
        }
        assert_eq!(kept, [0, 1, 2, 5]);
        assert_eq!(best.map(BestTestBits::from).map(BestTest::from), best);
    }
}
