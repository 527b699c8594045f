//! Sample efficiency of a group of runs (issue 19's study, `isa report`'s "Sample efficiency"
//! table): per run the env step at which the goal-conditioned phase started (the first
//! success states in the goal buffer), at which a greedy test first reached 0.5 and 0.9, and
//! the steps from phase C's start to 0.9; over the runs their quartiles.
//!
//! A run that never got somewhere counts as getting there at +infinity, so a quartile that
//! falls on such a run is "never": the median of 20 runs of which 11 never reached 0.9 is
//! never, not the median of the 9 that did. Quartiles interpolate as numpy's default
//! (`np.percentile(x, q)`, "linear"); an interpolation that touches +infinity is +infinity
//! unless its weight on it is 0.

/// One run's milestones, env steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Milestones {
    /// Phase C started (none: it never did, or the run has no phase C).
    pub goal_phase: Option<u64>,
    /// First greedy test >= 0.5.
    pub at_0_5: Option<u64>,
    /// First greedy test >= 0.9.
    pub at_0_9: Option<u64>,
}

impl Milestones {
    /// The milestones of a run whose greedy tests are `tests` (env step, success rate, in
    /// step order) and whose phase C started at `goal_phase`.
    pub fn of(tests: &[(f64, f64)], goal_phase: Option<u64>) -> Self {
        let first = |t: f64| tests.iter().find(|p| p.1 >= t).map(|p| p.0 as u64);
        Milestones {
            goal_phase,
            at_0_5: first(0.5),
            at_0_9: first(0.9),
        }
    }

    /// Steps from phase C's start to the first test at 0.9: none (never) when either is
    /// missing; negative when the exploration policy's tests reached 0.9 before phase C.
    pub fn goal_phase_to_0_9(&self) -> Option<i64> {
        Some(self.at_0_9? as i64 - self.goal_phase? as i64)
    }
}

/// The quartiles of values where `None` means "never" (+infinity): `[q1, median, q3]`, each
/// `None` when it is never.
pub fn quartiles(values: &[Option<f64>]) -> [Option<f64>; 3] {
    let mut v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    v.sort_by(f64::total_cmp);
    [0.25, 0.5, 0.75].map(|q| percentile(&v, q))
}

/// numpy's linear percentile of the sorted `v` at `q` in [0, 1]; `None` for an empty `v` or
/// a value at +infinity.
fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let h = (v.len() - 1) as f64 * q;
    let (lo, frac) = (h.floor() as usize, h - h.floor());
    let x = if frac == 0.0 {
        v[lo]
    } else {
        v[lo] + frac * (v[lo + 1] - v[lo])
    };
    x.is_finite().then_some(x)
}

/// One group's figures (one method on one task).
#[derive(Debug, Clone, PartialEq)]
pub struct Efficiency {
    /// Runs counted.
    pub runs: usize,
    /// Quartiles of phase C's start.
    pub goal_phase: [Option<f64>; 3],
    /// Quartiles of the first test at 0.5.
    pub at_0_5: [Option<f64>; 3],
    /// Quartiles of the first test at 0.9.
    pub at_0_9: [Option<f64>; 3],
    /// Quartiles of phase C's start to 0.9.
    pub goal_phase_to_0_9: [Option<f64>; 3],
    /// Runs whose tests reached 0.9.
    pub reached_0_9: usize,
    /// Quartiles of the final success rate.
    pub final_rate: [Option<f64>; 3],
    /// Whether any run has a phase C (false for IPPO: its column reads "-").
    pub has_goal_phase: bool,
}

impl Efficiency {
    /// The figures of runs with `milestones` and final rates `finals`.
    pub fn of(milestones: &[Milestones], finals: &[f64]) -> Self {
        let col = |f: fn(&Milestones) -> Option<f64>| {
            quartiles(&milestones.iter().map(f).collect::<Vec<_>>())
        };
        Efficiency {
            runs: milestones.len(),
            goal_phase: col(|m| m.goal_phase.map(|v| v as f64)),
            at_0_5: col(|m| m.at_0_5.map(|v| v as f64)),
            at_0_9: col(|m| m.at_0_9.map(|v| v as f64)),
            goal_phase_to_0_9: col(|m| m.goal_phase_to_0_9().map(|v| v as f64)),
            reached_0_9: milestones.iter().filter(|m| m.at_0_9.is_some()).count(),
            final_rate: quartiles(&finals.iter().map(|&f| Some(f)).collect::<Vec<_>>()),
            has_goal_phase: milestones.iter().any(|m| m.goal_phase.is_some()),
        }
    }

    /// One Markdown row: `| method | runs | phase C | 0.5 | 0.9 | C to 0.9 | reached | final |`.
    pub fn markdown_row(&self, method: &str) -> String {
        let steps = |q: &[Option<f64>; 3]| {
            let f = |x: &Option<f64>| x.map_or("never".to_string(), |v| format!("{v:.0}"));
            format!("{} [{}, {}]", f(&q[1]), f(&q[0]), f(&q[2]))
        };
        let (phase, c_to) = if self.has_goal_phase {
            (steps(&self.goal_phase), steps(&self.goal_phase_to_0_9))
        } else {
            ("-".to_string(), "-".to_string())
        };
        let rate = |x: &Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
        format!(
            "| {method} | {} | {phase} | {} | {} | {c_to} | {} of {} | {} [{}, {}] |",
            self.runs,
            steps(&self.at_0_5),
            steps(&self.at_0_9),
            self.reached_0_9,
            self.runs,
            rate(&self.final_rate[1]),
            rate(&self.final_rate[0]),
            rate(&self.final_rate[2]),
        )
    }

    /// The figures as JSON (`null` for never).
    pub fn json(&self) -> serde_json::Value {
        let q = |q: &[Option<f64>; 3]| serde_json::json!({"q1": q[0], "median": q[1], "q3": q[2]});
        serde_json::json!({
            "runs": self.runs,
            "goal_phase_step": q(&self.goal_phase),
            "first_step_at_0_5": q(&self.at_0_5),
            "first_step_at_0_9": q(&self.at_0_9),
            "goal_phase_to_0_9": q(&self.goal_phase_to_0_9),
            "reached_0_9": self.reached_0_9,
            "final_success_rate": q(&self.final_rate),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_are_numpys_with_never_as_infinity() {
        // np.percentile([1, 2, 3, 4], [25, 50, 75]) = [1.75, 2.5, 3.25].
        let v = [Some(4.0), Some(1.0), Some(3.0), Some(2.0)];
        assert_eq!(quartiles(&v), [Some(1.75), Some(2.5), Some(3.25)]);
        // np.percentile([10, 20, 30, 40, 50], 50) = 30, exactly on a value: a never above
        // it does not matter, one at the third quartile does.
        let v = [Some(10.0), Some(20.0), Some(30.0), Some(40.0), None];
        assert_eq!(quartiles(&v), [Some(20.0), Some(30.0), Some(40.0)]);
        let v = [Some(10.0), Some(20.0), None, None];
        // Positions 0.75, 1.5, 2.25: the median interpolates towards a never.
        assert_eq!(quartiles(&v), [Some(17.5), None, None]);
        assert_eq!(quartiles(&[]), [None, None, None]);
    }

    #[test]
    fn milestones_are_the_first_tests_over_each_threshold() {
        let tests = [(0.0, 0.0), (2.0, 0.5), (4.0, 0.4), (6.0, 0.95), (8.0, 1.0)];
        let m = Milestones::of(&tests, Some(3));
        assert_eq!((m.at_0_5, m.at_0_9), (Some(2), Some(6)));
        assert_eq!(m.goal_phase_to_0_9(), Some(3));
        assert_eq!(Milestones::of(&tests, None).goal_phase_to_0_9(), None);
        assert_eq!(
            Milestones::of(&tests[..3], Some(1)).goal_phase_to_0_9(),
            None
        );
        // The exploration policy got there first.
        assert_eq!(
            Milestones::of(&tests, Some(7)).goal_phase_to_0_9(),
            Some(-1)
        );
    }

    #[test]
    fn a_row_reads_never_and_counts_the_runs_at_0_9() {
        let ms = [
            Milestones::of(&[(2.0, 1.0)], Some(1)),
            Milestones::of(&[(4.0, 0.6)], Some(3)),
        ];
        let e = Efficiency::of(&ms, &[1.0, 0.6]);
        assert_eq!(e.reached_0_9, 1);
        assert_eq!(
            e.markdown_row("isa"),
            "| isa | 2 | 2 [2, 2] | 3 [2, 4] | never [never, never] | never [never, never] | 1 of 2 | 0.80 [0.70, 0.90] |"
        );
        let ippo = Efficiency::of(&[Milestones::of(&[(2.0, 1.0)], None)], &[1.0]);
        assert!(ippo
            .markdown_row("ippo")
            .starts_with("| ippo | 1 | - | 2 [2, 2] |"));
    }
}
