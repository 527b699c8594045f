//! The aggregate metrics of rliable (Agarwal et al. 2021, "Deep Reinforcement Learning at the
//! Edge of the Statistical Precipice"), with its stratified-bootstrap confidence intervals.
//!
//! Scores are a matrix of `runs x tasks` ([`Scores`]): `scores[n][m]` is run `n` on task `m`
//! (here the final greedy test success rate, in [0, 1], so no normalisation is needed).
//! The point estimates are rliable's `metrics.aggregate_mean`, `aggregate_median`,
//! `aggregate_iqm`, `aggregate_optimality_gap` (gamma = 1) and
//! `probability_of_improvement`, computed the same way (IQM: scipy's `trim_mean` at 25% over
//! every run of every task; median and mean: of the per-task means; optimality gap:
//! `gamma - mean(min(score, gamma))`; probability of improvement: the Mann-Whitney U
//! statistic over `n_x * n_y` per task, 0.5 where the two columns are equal, averaged over
//! the tasks).
//!
//! The intervals are rliable's `get_interval_estimates(..., method="percentile")`: the
//! stratified bootstrap resamples the runs of each task with replacement, independently per
//! task (for the probability of improvement, each method's matrix independently, first
//! `x` then `y`), and the interval is the 2.5th and 97.5th percentiles of the statistic over
//! the resamples (numpy's linear interpolation). The resampling is rliable's own, draw for
//! draw: rliable draws its indices with numpy's global legacy generator
//! (`np.random.choice(n_runs, (n_runs, n_tasks))`, row-major), which is MT19937 seeded by
//! `np.random.seed(seed)` with numpy's masked rejection for bounded integers; [`Mt19937`]
//! is that generator. So `bootstrap(scores, stat, reps, seed)` gives the interval that
//! `np.random.seed(seed)` followed by one `get_interval_estimates` call for one method gives
//! (up to the rounding of sums, about 1e-15): `tests/rliable.rs` checks both against values
//! printed by rliable 1.2.0.

use crate::error::{bail, Result};

/// A `runs x tasks` score matrix, row-major: `get(n, m)` is run `n`'s score on task `m`.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    runs: usize,
    tasks: usize,
    data: Vec<f64>,
}

impl Scores {
    /// The matrix of `rows` (one row per run, each with one score per task). An empty
    /// matrix, rows of different lengths or a score that is not finite are errors.
    pub fn new(rows: &[Vec<f64>]) -> Result<Self> {
        let runs = rows.len();
        let tasks = rows.first().map_or(0, Vec::len);
        if runs == 0 || tasks == 0 {
            bail!("a score matrix needs at least one run and one task");
        }
        if let Some(k) = rows.iter().position(|r| r.len() != tasks) {
            bail!(
                "run {k} has {} task scores, run 0 has {tasks}",
                rows[k].len()
            );
        }
        let data: Vec<f64> = rows.iter().flatten().copied().collect();
        if let Some(v) = data.iter().find(|v| !v.is_finite()) {
            bail!("a score is not a finite number: {v}");
        }
        Ok(Scores { runs, tasks, data })
    }

    /// The matrix of one task: one score per run.
    pub fn one_task(scores: &[f64]) -> Result<Self> {
        let rows: Vec<Vec<f64>> = scores.iter().map(|&s| vec![s]).collect();
        Self::new(&rows)
    }

    /// Runs (rows).
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// Tasks (columns).
    pub fn tasks(&self) -> usize {
        self.tasks
    }

    /// Run `n`'s score on task `m`.
    pub fn get(&self, n: usize, m: usize) -> f64 {
        self.data[n * self.tasks + m]
    }

    /// The mean score of each task over its runs.
    fn task_means(&self) -> Vec<f64> {
        (0..self.tasks)
            .map(|m| (0..self.runs).map(|n| self.get(n, m)).sum::<f64>() / self.runs as f64)
            .collect()
    }

    /// A stratified resample: entry (n, m) is run `idx[n * tasks + m]` of task m.
    fn resample(&self, rng: &mut Mt19937, out: &mut Scores) {
        for n in 0..self.runs {
            for m in 0..self.tasks {
                let pick = rng.below(self.runs as u32) as usize;
                out.data[n * self.tasks + m] = self.get(pick, m);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Point estimates (rliable's `metrics` module)
// ---------------------------------------------------------------------------------------

/// The mean over tasks of the per-task mean scores (`aggregate_mean`).
pub fn mean(s: &Scores) -> f64 {
    let means = s.task_means();
    means.iter().sum::<f64>() / means.len() as f64
}

/// The median over tasks of the per-task mean scores (`aggregate_median`; for an even
/// number of tasks, the mean of the two middle ones, as numpy's).
pub fn median(s: &Scores) -> f64 {
    let mut means = s.task_means();
    means.sort_by(f64::total_cmp);
    let k = means.len();
    if k % 2 == 1 {
        means[k / 2]
    } else {
        (means[k / 2 - 1] + means[k / 2]) / 2.0
    }
}

/// The interquartile mean over every run of every task (`aggregate_iqm`, scipy's
/// `trim_mean(scores, 0.25, axis=None)`): the mean of the sorted scores with
/// `floor(0.25 n)` cut from each end.
pub fn iqm(s: &Scores) -> f64 {
    let mut all = s.data.clone();
    all.sort_by(f64::total_cmp);
    let cut = all.len() / 4;
    let kept = &all[cut..all.len() - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// The optimality gap at threshold 1 (`aggregate_optimality_gap`): how far the scores fall
/// short of 1 on average, scores above 1 counting as 1.
pub fn optimality_gap(s: &Scores) -> f64 {
    1.0 - s.data.iter().map(|&v| v.min(1.0)).sum::<f64>() / s.data.len() as f64
}

/// The probability that method `x` scores higher than method `y` on a task drawn at
/// random, a run of each drawn at random (ties count one half): rliable's
/// `probability_of_improvement`. The two matrices need the same tasks (columns), not the
/// same runs.
pub fn probability_of_improvement(x: &Scores, y: &Scores) -> Result<f64> {
    if x.tasks != y.tasks {
        bail!(
            "the probability of improvement compares methods on the same tasks: {} tasks \
             against {}",
            x.tasks,
            y.tasks
        );
    }
    Ok(poi(x, y))
}

fn poi(x: &Scores, y: &Scores) -> f64 {
    let mut sum = 0.0;
    for m in 0..x.tasks {
        let col = |s: &Scores| (0..s.runs).map(|n| s.get(n, m)).collect::<Vec<f64>>();
        let (cx, cy) = (col(x), col(y));
        sum += if cx == cy {
            0.5
        } else {
            let mut u = 0.0;
            for &a in &cx {
                for &b in &cy {
                    if a > b {
                        u += 1.0;
                    } else if a == b {
                        u += 0.5;
                    }
                }
            }
            u / (cx.len() * cy.len()) as f64
        };
    }
    sum / x.tasks as f64
}

// ---------------------------------------------------------------------------------------
// Stratified bootstrap
// ---------------------------------------------------------------------------------------

/// A point estimate and its confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The statistic on the scores themselves.
    pub point: f64,
    /// The lower end of the interval.
    pub lo: f64,
    /// The upper end of the interval.
    pub hi: f64,
}

/// rliable's default number of bootstrap resamples.
pub const DEFAULT_REPS: usize = 50_000;

/// A statistic of a score matrix.
pub type Statistic = fn(&Scores) -> f64;

/// The four aggregate metrics, in rliable's paper's order.
pub const AGGREGATES: [(&str, Statistic); 4] = [
    ("median", median),
    ("iqm", iqm),
    ("mean", mean),
    ("optimality_gap", optimality_gap),
];

/// Each statistic of `stats` on `s`, with its stratified-bootstrap 95% percentile interval
/// over `reps` resamples (every statistic on the same resamples, as one rliable call with
/// a function returning all of them), the generator seeded with `seed`.
///
/// Cost: `reps` resamples of `runs x tasks` draws, each statistic computed on each (IQM
/// sorts the resample: *O*(reps n log n) for n scores).
pub fn bootstrap(s: &Scores, stats: &[Statistic], reps: usize, seed: u32) -> Result<Vec<Estimate>> {
    if reps < 2 {
        bail!("a bootstrap needs at least 2 resamples, got {reps}");
    }
    let mut rng = Mt19937::new(seed);
    let mut resampled = s.clone();
    let mut values: Vec<Vec<f64>> = vec![Vec::with_capacity(reps); stats.len()];
    for _ in 0..reps {
        s.resample(&mut rng, &mut resampled);
        for (v, stat) in values.iter_mut().zip(stats) {
            v.push(stat(&resampled));
        }
    }
    Ok(stats
        .iter()
        .zip(values)
        .map(|(stat, v)| interval(stat(s), v, 0.95))
        .collect())
}

/// The probability of improvement of `x` over `y` with its 95% interval: each rep
/// resamples `x`'s runs, then `y`'s, per task (rliable's `StratifiedIndependentBootstrap`).
pub fn bootstrap_poi(x: &Scores, y: &Scores, reps: usize, seed: u32) -> Result<Estimate> {
    let point = probability_of_improvement(x, y)?;
    if reps < 2 {
        bail!("a bootstrap needs at least 2 resamples, got {reps}");
    }
    let mut rng = Mt19937::new(seed);
    let (mut rx, mut ry) = (x.clone(), y.clone());
    let mut values = Vec::with_capacity(reps);
    for _ in 0..reps {
        x.resample(&mut rng, &mut rx);
        y.resample(&mut rng, &mut ry);
        values.push(poi(&rx, &ry));
    }
    Ok(interval(point, values, 0.95))
}

/// The percentile interval of coverage `size` of `values` around `point`, with arch's
/// tail arithmetic and numpy's linear interpolation (`np.percentile`), float for float.
fn interval(point: f64, mut values: Vec<f64>, size: f64) -> Estimate {
    values.sort_by(f64::total_cmp);
    let alpha = (1.0 - size) / 2.0;
    let q = |p: f64| percentile_sorted(&values, p);
    Estimate {
        point,
        lo: q(100.0 * alpha),
        hi: q(100.0 * (1.0 - alpha)),
    }
}

/// numpy's `percentile(values, p)` (method "linear") of sorted, non-empty `values`.
fn percentile_sorted(values: &[f64], p: f64) -> f64 {
    let n = values.len();
    let virtual_index = (n - 1) as f64 * (p / 100.0);
    let below = virtual_index.floor();
    let t = virtual_index - below;
    let i = (below as usize).min(n - 1);
    let (a, b) = (values[i], values[(i + 1).min(n - 1)]);
    // numpy's `_lerp`: from the nearer end.
    let d = b - a;
    if t >= 0.5 {
        b - d * (1.0 - t)
    } else {
        a + d * t
    }
}

// ---------------------------------------------------------------------------------------
// numpy's legacy generator
// ---------------------------------------------------------------------------------------

/// MT19937 as numpy's legacy `RandomState` runs it: `np.random.seed(s)` is `new(s)`
/// (Matsumoto and Nishimura's `init_genrand`), `next_u32` is `genrand_int32`, and
/// [`Mt19937::below`] draws an integer in `0..n` as `np.random.randint(0, n)` does.
#[derive(Clone)]
pub struct Mt19937 {
    mt: [u32; 624],
    pos: usize,
}

impl Mt19937 {
    /// The generator seeded with `seed` (numpy's `np.random.seed(seed)`).
    pub fn new(seed: u32) -> Self {
        let mut mt = [0u32; 624];
        mt[0] = seed;
        for i in 1..624 {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Mt19937 { mt, pos: 624 }
    }

    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        if self.pos >= 624 {
            self.twist();
        }
        let mut y = self.mt[self.pos];
        self.pos += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    fn twist(&mut self) {
        const UPPER: u32 = 0x8000_0000;
        const LOWER: u32 = 0x7fff_ffff;
        for i in 0..624 {
            let y = (self.mt[i] & UPPER) | (self.mt[(i + 1) % 624] & LOWER);
            let mut next = self.mt[(i + 397) % 624] ^ (y >> 1);
            if y & 1 == 1 {
                next ^= 0x9908_b0df;
            }
            self.mt[i] = next;
        }
        self.pos = 0;
    }

    /// An integer uniform in `0..n` (`n >= 1`) by numpy's masked rejection: 32-bit draws
    /// masked to the bits of `n - 1` until one is below `n`. `n = 1` draws nothing.
    pub fn below(&mut self, n: u32) -> u32 {
        let max = n.saturating_sub(1);
        if max == 0 {
            return 0;
        }
        let mask = u32::MAX >> max.leading_zeros();
        loop {
            let v = self.next_u32() & mask;
            if v <= max {
                return v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `np.random.seed(0); np.random.randint(0, 2**32, size=3, dtype=np.uint32)` prints
    /// `[2357136044 2546248239 3071714933]` (numpy 2.4.6), the first outputs of the
    /// reference MT19937's `init_genrand(0)`.
    #[test]
    fn the_generator_is_numpys_legacy_mt19937() {
        let mut r = Mt19937::new(0);
        assert_eq!(
            [r.next_u32(), r.next_u32(), r.next_u32()],
            [2_357_136_044, 2_546_248_239, 3_071_714_933]
        );
        // `np.random.seed(0); np.random.choice(5, (2, 3))` prints [[4 0 3] [3 3 1]].
        let mut r = Mt19937::new(0);
        let drawn: Vec<u32> = (0..6).map(|_| r.below(5)).collect();
        assert_eq!(drawn, [4, 0, 3, 3, 3, 1]);
    }

    #[test]
    fn percentiles_interpolate_as_numpys() {
        // np.percentile([1, 2, 3, 4], [2.5, 50, 97.5]) = [1.075, 2.5, 3.925]
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((percentile_sorted(&v, 2.5) - 1.075).abs() < 1e-12);
        assert_eq!(percentile_sorted(&v, 50.0), 2.5);
        assert!((percentile_sorted(&v, 97.5) - 3.925).abs() < 1e-12);
        assert_eq!(percentile_sorted(&[7.0], 97.5), 7.0);
    }

    #[test]
    fn a_ragged_or_empty_matrix_is_refused() {
        assert!(Scores::new(&[]).is_err());
        let e = Scores::new(&[vec![1.0, 2.0], vec![1.0]]).unwrap_err();
        assert!(e.to_string().contains("run 1 has 1 task scores"), "{e}");
        assert!(Scores::new(&[vec![f64::NAN]]).is_err());
    }
}
