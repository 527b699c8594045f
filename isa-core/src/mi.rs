//! Mutual-information kernels: equal-width binning of state changes, plug-in entropies and
//! mutual information on count tables, and the scores of ISA's Equation (1) over a
//! fixed-capacity joint histogram.
//!
//! Everything is in nats (natural log; the base cancels in every normalised score) and uses
//! plug-in frequencies: p = n / N. Entropies are accumulated as
//! `H = (N ln N - sum n ln n) / N` (that is `ln N - (1/N) sum n ln n`), so that a variable
//! with a single distinct value has an entropy of exactly 0. No function allocates, reads a
//! clock or panics; the `f32` maths goes through [`libm`], so host and firmware agree
//! bit for bit (on FPU-less cores such as `thumbv6m` every call is soft-float: budget for it).
//!
//! Layers, bottom up:
//! - [`bin`]: `round(delta / w_bin)`, round half away from zero;
//! - [`entropy`], [`mutual_info`], [`normalized_mutual_info`]: plug-in estimates on count
//!   slices;
//! - [`JointHistogram`]: counts over (context, bin, action), and its [`score`]: for the
//!   indicator `Y_a = 1[action == a]`, the normalised conditional MI
//!   `I(X;Y|C) / ((H(X|C) + H(Y|C)) / 2)` (ISA's score), the pooled NMI (the reference code's
//!   score) and the raw conditional MI in nats, as an [`ActionScore`];
//! - [`score_rollout`]: all scores of one agent from its random-interaction data
//!   ([`Rollout`]), maximised over the windows `w = 1..=W`.
//!
//! [`score`]: JointHistogram::score
//!
//! ```
//! use isa_core::mi::{score_rollout, ActionScore, JointHistogram, Rollout, ScoreConfig, NO_ACTION};
//!
//! // One dimension, one episode of four transitions: action 1 moves the dimension by +1,
//! // action 0 leaves it alone. The last state of the episode has no action.
//! let states = [0.0, 1.0, 1.0, 2.0, 2.0];
//! let actions = [1, 0, 1, 0, NO_ACTION];
//! let contexts = [0; 5];
//! let episodes = [7; 5];
//! let rollout = Rollout::new_checked(1, &states, &actions, &contexts, &episodes).unwrap();
//!
//! let cfg = ScoreConfig { w_bin: 1.0, windows: 1, n_actions: 2 };
//! let mut hist = JointHistogram::<1, 4, 2>::new();
//! let mut out = [ActionScore::default(); 2]; // [action][dim]
//! score_rollout(&rollout, &cfg, &mut hist, &mut out).unwrap();
//! // The change is a deterministic function of the action: both indicators score 1.
//! assert!((out[1].conditioned - 1.0).abs() < 1e-6);
//! assert!((out[1].pooled - 1.0).abs() < 1e-6);
//! assert!((out[1].conditional_mi - core::f32::consts::LN_2).abs() < 1e-6);
//! ```

use core::fmt;

use crate::error::check_len;
use crate::LenMismatch;

/// The action recorded on a row that has none: the last state of an episode.
pub const NO_ACTION: u8 = u8::MAX;

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Why [`bin`] could not bin a state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BinError {
    /// The bin width is zero, negative, NaN or infinite.
    InvalidWidth,
    /// The state change is NaN or infinite.
    NonFiniteDelta,
    /// `round(delta / w_bin)` does not fit in an `i32`.
    OutOfRange,
}

impl fmt::Display for BinError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BinError::InvalidWidth => f.write_str("bin width must be finite and positive"),
            BinError::NonFiniteDelta => f.write_str("state change is not finite"),
            BinError::OutOfRange => f.write_str("bin index does not fit in an i32"),
        }
    }
}

impl core::error::Error for BinError {}

/// Why [`JointHistogram::add`] refused a sample. The histogram is unchanged then.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum HistogramError {
    /// The context index is not below the context capacity `C`.
    ContextOutOfRange {
        /// The rejected context.
        context: usize,
        /// The capacity `C`.
        capacity: usize,
    },
    /// The action is not below the action capacity `A`.
    ActionOutOfRange {
        /// The rejected action.
        action: u8,
        /// The capacity `A`.
        capacity: usize,
    },
    /// The sample brings a (B+1)-th distinct bin value. Bins are never merged silently:
    /// widen `w_bin` or raise `B`.
    TooManyBins {
        /// The capacity `B`.
        capacity: usize,
        /// The rejected bin value.
        bin: i32,
    },
    /// The histogram already holds `u32::MAX` samples.
    CountOverflow,
}

impl fmt::Display for HistogramError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HistogramError::ContextOutOfRange { context, capacity } => {
                write!(f, "context {context} is out of range 0..{capacity}")
            }
            HistogramError::ActionOutOfRange { action, capacity } => {
                write!(f, "action {action} is out of range 0..{capacity}")
            }
            HistogramError::TooManyBins { capacity, bin } => write!(
                f,
                "bin {bin} would be distinct bin number {}, the capacity is {capacity}",
                *capacity as u64 + 1
            ),
            HistogramError::CountOverflow => f.write_str("histogram holds u32::MAX samples"),
        }
    }
}

impl core::error::Error for HistogramError {}

/// Why [`Rollout::new_checked`] refused its buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RolloutError {
    /// `dims` is 0.
    ZeroDims,
    /// A buffer's length does not match the number of rows (`actions.len()`).
    Len(LenMismatch),
}

impl fmt::Display for RolloutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RolloutError::ZeroDims => f.write_str("a rollout needs at least one state dimension"),
            RolloutError::Len(e) => write!(f, "inconsistent rollout: {e}"),
        }
    }
}

impl core::error::Error for RolloutError {}

/// Why [`score_rollout`] failed.
///
/// The configuration, the output length, the row count and every row's context and action are checked
/// before any score is written; a [`Bin`](MiError::Bin) or
/// [`Histogram`](MiError::Histogram) error can arise part-way, leaving the output partly
/// written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum MiError {
    /// `ScoreConfig::windows` is 0.
    ZeroWindows,
    /// The rollout has more than `u32::MAX` rows, more samples than a histogram counts.
    TooManyRows {
        /// The number of rows.
        rows: usize,
    },
    /// `ScoreConfig::w_bin` is zero, negative, NaN or infinite.
    InvalidWidth,
    /// `ScoreConfig::n_actions` exceeds the histogram's action capacity `A` (or 255, since
    /// [`NO_ACTION`] is reserved).
    TooManyActions {
        /// Actions asked for.
        n_actions: usize,
        /// The largest number allowed.
        capacity: usize,
    },
    /// The output slice is not `n_actions * dims` long.
    Output(LenMismatch),
    /// A row's context is not below the histogram's context capacity `C`.
    ContextOutOfRange {
        /// The row.
        row: usize,
        /// Its context.
        context: u16,
        /// The capacity `C`.
        capacity: usize,
    },
    /// A row's action is neither [`NO_ACTION`] nor below `n_actions`.
    ActionOutOfRange {
        /// The row.
        row: usize,
        /// Its action.
        action: u8,
        /// `ScoreConfig::n_actions`.
        n_actions: usize,
    },
    /// A state change could not be binned.
    Bin {
        /// The state dimension.
        dim: usize,
        /// The window `w` (the change is `s_{row + w} - s_row`).
        window: usize,
        /// The first row of the pair.
        row: usize,
        /// What went wrong.
        error: BinError,
    },
    /// The histogram refused a sample, typically because dimension `dim` has more distinct
    /// bins than the capacity `B`.
    Histogram {
        /// The state dimension.
        dim: usize,
        /// The window `w`.
        window: usize,
        /// The first row of the pair.
        row: usize,
        /// What went wrong.
        error: HistogramError,
    },
}

impl fmt::Display for MiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MiError::ZeroWindows => f.write_str("the number of windows must be at least 1"),
            MiError::TooManyRows { rows } => {
                write!(f, "{rows} rows exceed the histogram's count range (u32)")
            }
            MiError::InvalidWidth => f.write_str("bin width must be finite and positive"),
            MiError::TooManyActions {
                n_actions,
                capacity,
            } => write!(
                f,
                "{n_actions} actions exceed the histogram capacity of {capacity}"
            ),
            MiError::Output(e) => write!(f, "{e}"),
            MiError::ContextOutOfRange {
                row,
                context,
                capacity,
            } => write!(
                f,
                "row {row}: context {context} is out of range 0..{capacity}"
            ),
            MiError::ActionOutOfRange {
                row,
                action,
                n_actions,
            } => write!(
                f,
                "row {row}: action {action} is out of range 0..{n_actions}"
            ),
            MiError::Bin {
                dim,
                window,
                row,
                error,
            } => write!(f, "dimension {dim}, window {window}, row {row}: {error}"),
            MiError::Histogram {
                dim,
                window,
                row,
                error,
            } => write!(f, "dimension {dim}, window {window}, row {row}: {error}"),
        }
    }
}

impl core::error::Error for MiError {}

// ---------------------------------------------------------------------------------------------
// Binning
// ---------------------------------------------------------------------------------------------

/// The bin of a state change: `round(delta / w_bin)`, rounding half away from zero
/// (`bin(0.5, 1.0) == Ok(1)`, `bin(-0.5, 1.0) == Ok(-1)`, `bin(-1.4, 1.0) == Ok(-1)`).
///
/// Errors, in this order: [`BinError::InvalidWidth`] if `w_bin` is not finite and positive,
/// [`BinError::NonFiniteDelta`] if `delta` is NaN or infinite, [`BinError::OutOfRange`] if
/// the rounded quotient is outside `i32`. Constant time and branch-free on valid input (one
/// division; the rounding equals [`libm::roundf`]'s).
///
/// ```
/// use isa_core::mi::{bin, BinError};
/// assert_eq!(bin(2.5, 1.0), Ok(3));
/// assert_eq!(bin(-0.24, 0.5), Ok(0));
/// assert_eq!(bin(1.0, 0.0), Err(BinError::InvalidWidth));
/// ```
#[inline]
pub fn bin(delta: f32, w_bin: f32) -> Result<i32, BinError> {
    if !(w_bin.is_finite() && w_bin > 0.0) {
        return Err(BinError::InvalidWidth);
    }
    bin_with_valid_width(delta, w_bin)
}

/// [`bin`] for a width already known to be finite and positive.
#[inline]
fn bin_with_valid_width(delta: f32, w_bin: f32) -> Result<i32, BinError> {
    if !delta.is_finite() {
        return Err(BinError::NonFiniteDelta);
    }
    round_half_away(delta / w_bin)
}

/// `round(q)`, half away from zero, as an `i32`: the same value as [`libm::roundf`], without
/// its function call and branches (the unit tests compare the two).
#[inline]
fn round_half_away(q: f32) -> Result<i32, BinError> {
    // round(q) fits in an i32 iff q is in [-2^31, 2^31): no f32 lies in (2^31 - 128, 2^31)
    // or (-2^31 - 256, -2^31), so no value in range rounds out of it. NaN and the infinite
    // quotient of a tiny width fail this test too.
    if !(-2_147_483_648.0..2_147_483_648.0).contains(&q) {
        return Err(BinError::OutOfRange);
    }
    // Truncation toward zero, exact in range. For |q| < 2^23 the fraction q - t is exact; for
    // larger |q|, q is an integer and the fraction is 0, so the adjustment cannot overflow.
    let t = q as i32;
    let frac = q - t as f32;
    Ok(t + i32::from(frac >= 0.5) - i32::from(frac <= -0.5))
}

// ---------------------------------------------------------------------------------------------
// Plug-in estimates on count slices
// ---------------------------------------------------------------------------------------------

/// `n ln n`, with `0 ln 0 = 0`.
#[inline]
fn xlogx(n: f32) -> f32 {
    if n <= 1.0 {
        0.0
    } else {
        n * libm::logf(n)
    }
}

/// `n ln n` for counts, read from a table of small counts where one is given.
///
/// The table holds `xlogx(i as f32)` at index `i`, so both paths give identical values.
#[derive(Debug, Clone, Copy)]
struct XLogX<'t> {
    table: &'t [f32],
}

/// Length of the `n ln n` table [`score_rollout`] keeps on its stack (1 KiB).
const XLOGX_TABLE_LEN: usize = 256;

impl<'t> XLogX<'t> {
    /// No table: every call evaluates [`libm::logf`].
    const DIRECT: XLogX<'static> = XLogX { table: &[] };

    /// Fills `table` and reads from it.
    fn with_table(table: &'t mut [f32]) -> Self {
        for (i, v) in table.iter_mut().enumerate() {
            *v = xlogx(i as f32);
        }
        XLogX { table }
    }

    #[inline]
    fn get(&self, n: u32) -> f32 {
        match self.table.get(n as usize) {
            Some(&v) => v,
            None => xlogx(n as f32),
        }
    }
}

/// `2 I / (H_x + H_y)` clamped to `[0, 1]`, or 0 when either entropy is 0. The three
/// arguments may share any positive scale factor (such as N).
#[inline]
fn nmi_ratio(mi: f32, hx: f32, hy: f32) -> f32 {
    if hx <= 0.0 || hy <= 0.0 {
        return 0.0;
    }
    (2.0 * mi / (hx + hy)).clamp(0.0, 1.0)
}

/// Plug-in Shannon entropy, in nats, of the distribution with the given counts:
/// `H = ln N - (1/N) sum_i n_i ln n_i` with `N = sum_i n_i`.
///
/// `counts` may have any length and may hold zeros (they contribute nothing). An empty or
/// all-zero slice gives 0; a single non-zero count (one distinct value) gives exactly 0.
/// *O*(n) time with one [`libm::logf`] per non-zero count, no allocation.
///
/// ```
/// use isa_core::mi::entropy;
/// assert!((entropy(&[5, 5]) - core::f32::consts::LN_2).abs() < 1e-6);
/// assert_eq!(entropy(&[0, 9, 0]), 0.0);
/// assert_eq!(entropy(&[]), 0.0);
/// ```
pub fn entropy(counts: &[u32]) -> f32 {
    let mut n = 0u64;
    let mut sum = 0.0f32;
    for &c in counts {
        n += u64::from(c);
        sum += xlogx(c as f32);
    }
    if n == 0 {
        return 0.0;
    }
    let nf = n as f32;
    let h = (xlogx(nf) - sum) / nf;
    if h > 0.0 {
        h
    } else {
        0.0
    }
}

/// `(H(X), H(Y), I(X;Y))` of a row-major joint count table, each scaled by N (nats times N).
fn joint_stats(
    joint: &[u32],
    rows: usize,
    cols: usize,
) -> Result<(f32, f32, f32, u64), LenMismatch> {
    check_len("joint count table", rows.saturating_mul(cols), joint.len())?;
    if rows == 0 || cols == 0 {
        return Ok((0.0, 0.0, 0.0, 0));
    }
    let mut n = 0u64;
    let mut sum_cells = 0.0f32;
    let mut sum_rows = 0.0f32;
    for row in joint.chunks_exact(cols) {
        let mut r = 0u64;
        for &c in row {
            r += u64::from(c);
            sum_cells += xlogx(c as f32);
        }
        n += r;
        sum_rows += xlogx(r as f32);
    }
    let mut sum_cols = 0.0f32;
    for col in 0..cols {
        let c: u64 = joint
            .iter()
            .skip(col)
            .step_by(cols)
            .map(|&v| u64::from(v))
            .sum();
        sum_cols += xlogx(c as f32);
    }
    let t = xlogx(n as f32);
    let hx = t - sum_rows;
    let hy = t - sum_cols;
    // N I = N ln N - sum_r n_r ln n_r - sum_c n_c ln n_c + sum_rc n_rc ln n_rc.
    let mi = sum_cells - sum_rows - sum_cols + t;
    Ok((hx, hy, mi, n))
}

/// Plug-in mutual information `I(X;Y)`, in nats, of a joint count table.
///
/// `joint` is row-major, `rows * cols` long: `joint[x * cols + y]` counts the samples with
/// `X = x` and `Y = y`; otherwise a [`LenMismatch`]. An empty table, an all-zero one, or one
/// where either variable has a single distinct value gives 0. A tiny negative value from
/// rounding is reported as 0, as scikit-learn's `mutual_info_score` does. *O*(rows * cols)
/// time, one [`libm::logf`] per cell, row and column, no allocation.
///
/// ```
/// use isa_core::mi::mutual_info;
/// // X = Y, uniform over two values: I = ln 2.
/// let i = mutual_info(&[3, 0, 0, 3], 2, 2).unwrap();
/// assert!((i - core::f32::consts::LN_2).abs() < 1e-6);
/// ```
pub fn mutual_info(joint: &[u32], rows: usize, cols: usize) -> Result<f32, LenMismatch> {
    let (_, _, mi, n) = joint_stats(joint, rows, cols)?;
    if n == 0 || mi <= 0.0 {
        return Ok(0.0);
    }
    Ok(mi / n as f32)
}

/// Normalised mutual information `I(X;Y) / ((H(X) + H(Y)) / 2)` (scikit-learn's
/// `average_method="arithmetic"`) of a joint count table, in `[0, 1]`.
///
/// Same layout, errors and cost as [`mutual_info`]. Returns 0 when either entropy is 0,
/// including when *both* variables are constant: scikit-learn's
/// `normalized_mutual_info_score` returns 1.0 there, which would let a dimension that never
/// moves, paired with an action that is never (or always) taken, into an influence scope.
/// The result is clamped to `[0, 1]` against rounding (a tiny negative MI counts as 0).
///
/// ```
/// use isa_core::mi::normalized_mutual_info;
/// assert!((normalized_mutual_info(&[3, 0, 0, 3], 2, 2).unwrap() - 1.0).abs() < 1e-6);
/// assert_eq!(normalized_mutual_info(&[2, 2, 2, 2], 2, 2), Ok(0.0));
/// // Both constant: 0 here, 1.0 in scikit-learn.
/// assert_eq!(normalized_mutual_info(&[6], 1, 1), Ok(0.0));
/// ```
pub fn normalized_mutual_info(joint: &[u32], rows: usize, cols: usize) -> Result<f32, LenMismatch> {
    let (hx, hy, mi, _) = joint_stats(joint, rows, cols)?;
    Ok(nmi_ratio(mi, hx, hy))
}

// ---------------------------------------------------------------------------------------------
// Joint histogram and ISA's scores
// ---------------------------------------------------------------------------------------------

/// The scores of one action indicator `Y_a = 1[action == a]` against a binned state change
/// `X` with context `C`. All three are 0 when `X` or `Y_a` carries no information.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ActionScore {
    /// ISA's score: `I(X;Y|C) / ((H(X|C) + H(Y|C)) / 2)`, in `[0, 1]`; 0 when either
    /// conditional entropy is 0.
    pub conditioned: f32,
    /// The pooled NMI over all contexts, `I(X;Y) / ((H(X) + H(Y)) / 2)`, in `[0, 1]`; 0 when
    /// either entropy is 0 (the reference code's score, and the paper's "not conditioned"
    /// ablation).
    pub pooled: f32,
    /// The conditional mutual information `I(X;Y|C) = sum_c p(c) I_c`, in nats, `>= 0`.
    pub conditional_mi: f32,
}

/// Which of an [`ActionScore`]'s three scores is thresholded into the influence scopes.
///
/// ```
/// use isa_core::mi::{ActionScore, ScoreKind};
/// let s = ActionScore { conditioned: 0.5, pooled: 0.25, conditional_mi: 0.1 };
/// assert_eq!(s.get(ScoreKind::Pooled), 0.25);
/// assert_eq!(ScoreKind::from_name("mi"), Some(ScoreKind::ConditionalMi));
/// assert_eq!(ScoreKind::ConditionalMi.default_delta(), 0.25);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ScoreKind {
    /// [`ActionScore::conditioned`], ISA's Equation (1) (name `"conditioned"`).
    Conditioned,
    /// [`ActionScore::pooled`], the reference code's score (name `"pooled"`).
    Pooled,
    /// [`ActionScore::conditional_mi`], in nats (name `"mi"`).
    ConditionalMi,
}

/// Default threshold of the raw conditional MI, in nats. On navigation and unlock (seed 0,
/// 2,000 transitions) the included scores are >= 0.37 nats and the excluded <= 0.17; on
/// shooting no threshold separates them (0.11 inside, 0.13 outside), because raw MI scales
/// with the entropy of a rare action's indicator: use a normalised score there.
pub const DEFAULT_MI_DELTA: f32 = 0.25;

/// Default threshold of the normalised scores: the paper's delta.
pub const DEFAULT_NMI_DELTA: f32 = 0.3;

impl ScoreKind {
    /// Every kind.
    pub const ALL: [ScoreKind; 3] = [
        ScoreKind::Conditioned,
        ScoreKind::Pooled,
        ScoreKind::ConditionalMi,
    ];

    /// The name: `"conditioned"`, `"pooled"` or `"mi"` (as `isa scope --scoring` spells it).
    pub const fn name(self) -> &'static str {
        match self {
            ScoreKind::Conditioned => "conditioned",
            ScoreKind::Pooled => "pooled",
            ScoreKind::ConditionalMi => "mi",
        }
    }

    /// The kind called `name` (exactly as [`name`](Self::name) spells it).
    pub fn from_name(name: &str) -> Option<ScoreKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The default threshold: [`DEFAULT_NMI_DELTA`] for the normalised scores,
    /// [`DEFAULT_MI_DELTA`] for the raw MI.
    pub const fn default_delta(self) -> f32 {
        match self {
            ScoreKind::Conditioned | ScoreKind::Pooled => DEFAULT_NMI_DELTA,
            ScoreKind::ConditionalMi => DEFAULT_MI_DELTA,
        }
    }
}

impl ActionScore {
    /// The score of kind `kind`.
    #[inline]
    pub const fn get(&self, kind: ScoreKind) -> f32 {
        match kind {
            ScoreKind::Conditioned => self.conditioned,
            ScoreKind::Pooled => self.pooled,
            ScoreKind::ConditionalMi => self.conditional_mi,
        }
    }
}

/// Joint counts of (context, bin, action) samples, with up to `C` contexts, `B` distinct bin
/// values and `A` actions.
///
/// Bin values are arbitrary `i32`s, mapped to the `B` slots first come, first served; a
/// `(B+1)`-th distinct value is an error ([`HistogramError::TooManyBins`]), never a silent
/// merge. The table takes about `4 * C * B * A` bytes and can live in a `static`
/// ([`new`](Self::new) is `const`). [`clear`](Self::clear) does not touch the counts: a
/// slot's counts are zeroed (*O*(C * A)) when a bin value is first given that slot. Bin
/// values within 15 of 0 are found in constant time, others by a linear search.
///
/// ```
/// use isa_core::mi::JointHistogram;
/// let mut h = JointHistogram::<2, 4, 3>::new();
/// h.add(0, -1, 2).unwrap();
/// h.add(1, 5, 0).unwrap();
/// h.add(1, 5, 0).unwrap();
/// assert_eq!((h.total(), h.n_bins(), h.count(1, 5, 0)), (3, 2, 2));
/// assert_eq!(h.bins(), &[-1, 5]);
/// ```
#[derive(Clone)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct JointHistogram<const C: usize, const B: usize, const A: usize> {
    /// `counts[slot][context][action]`; slots `>= n_bins` hold stale data.
    counts: [[[u32; A]; C]; B],
    /// The bin value of each slot, in order of first appearance.
    bins: [i32; B],
    /// `direct[bin + DIRECT_RADIUS]` is the slot of `bin` plus 1 for the registered bins
    /// within `DIRECT_RADIUS` of 0, and 0 for every other entry: the common small bins are
    /// found without a search (and without a data-dependent branch).
    direct: [u16; DIRECT_LEN],
    n_bins: usize,
    /// One past the highest context counted since the last clear: rows `>= ctx_end` of
    /// every slot hold stale data and are zeroed when a sample first reaches them.
    ctx_end: usize,
    total: u32,
}

/// Bins in `-DIRECT_RADIUS..=DIRECT_RADIUS` have a direct slot lookup.
const DIRECT_RADIUS: i32 = 15;
const DIRECT_LEN: usize = 2 * DIRECT_RADIUS as usize + 1;

impl<const C: usize, const B: usize, const A: usize> Default for JointHistogram<C, B, A> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize, const B: usize, const A: usize> fmt::Debug for JointHistogram<C, B, A> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("JointHistogram")
            .field("contexts", &C)
            .field("bins", &self.bins())
            .field("actions", &A)
            .field("total", &self.total)
            .finish()
    }
}

/// The index of `bin` in the direct lookup table, out of its range for a far bin.
#[inline]
fn direct_index(bin: i32) -> usize {
    bin.wrapping_add(DIRECT_RADIUS) as u32 as usize
}

impl<const C: usize, const B: usize, const A: usize> JointHistogram<C, B, A> {
    /// An empty histogram. `C`, `B` and `A` must be at least 1, `B` at most 65,535 and `A`
    /// at most 256 (actions are `u8`); other values fail to compile.
    pub const fn new() -> Self {
        const {
            assert!(C > 0, "a JointHistogram needs at least one context");
            assert!(B > 0 && B < 65_536, "a JointHistogram needs 1..=65535 bins");
            assert!(A > 0 && A <= 256, "a JointHistogram needs 1..=256 actions");
        };
        JointHistogram {
            counts: [[[0; A]; C]; B],
            bins: [0; B],
            direct: [0; DIRECT_LEN],
            n_bins: 0,
            ctx_end: 0,
            total: 0,
        }
    }

    /// Forgets every sample and every bin value. *O*(number of distinct bins); the counts
    /// are not touched.
    #[inline]
    pub fn clear(&mut self) {
        for &b in &self.bins[..self.n_bins] {
            if let Some(d) = self.direct.get_mut(direct_index(b)) {
                *d = 0;
            }
        }
        self.n_bins = 0;
        self.ctx_end = 0;
        self.total = 0;
    }

    /// Counts one sample.
    ///
    /// Errors (the histogram is unchanged then): `context >= C`, `action >= A`, a new bin
    /// value when all `B` slots are taken, or `u32::MAX` samples already counted.
    /// *O*(1) for a bin value in `-15..=15` and *O*(number of distinct bins) for others, plus
    /// *O*(contexts seen * A) the first time a bin value appears.
    #[inline]
    pub fn add(&mut self, context: usize, bin: i32, action: u8) -> Result<(), HistogramError> {
        if context >= C {
            return Err(HistogramError::ContextOutOfRange {
                context,
                capacity: C,
            });
        }
        let a = usize::from(action);
        if a >= A {
            return Err(HistogramError::ActionOutOfRange {
                action,
                capacity: A,
            });
        }
        let total = self
            .total
            .checked_add(1)
            .ok_or(HistogramError::CountOverflow)?;
        let slot = self.slot_or_insert(bin)?;
        self.cover_context(context);
        self.counts[slot][context][a] += 1;
        self.total = total;
        Ok(())
    }

    /// Counts one sample whose context and action the caller has checked, without
    /// updating the total (the caller sets it).
    #[inline(always)]
    fn add_uncounted(
        &mut self,
        context: usize,
        bin: i32,
        action: usize,
    ) -> Result<(), HistogramError> {
        let slot = self.slot_or_insert(bin)?;
        self.cover_context(context);
        if let Some(cell) = self.counts[slot]
            .get_mut(context)
            .and_then(|r| r.get_mut(action))
        {
            *cell += 1;
        }
        Ok(())
    }

    /// The slot of `bin`, registering it (and zeroing its counts) if it is new.
    #[inline]
    fn slot_or_insert(&mut self, bin: i32) -> Result<usize, HistogramError> {
        if let Some(slot) = self.slot(bin) {
            return Ok(slot);
        }
        let slot = self.n_bins;
        if slot >= B {
            return Err(HistogramError::TooManyBins { capacity: B, bin });
        }
        self.bins[slot] = bin;
        for row in &mut self.counts[slot][..self.ctx_end] {
            *row = [0; A];
        }
        if let Some(d) = self.direct.get_mut(direct_index(bin)) {
            // slot < B < 65,536, checked at compile time.
            *d = slot as u16 + 1;
        }
        self.n_bins = slot + 1;
        Ok(slot)
    }

    /// Makes rows `..=context` of every registered slot live, zeroing the rows that were
    /// stale. Amortised *O*(n_bins * A) per context first seen.
    #[inline]
    fn cover_context(&mut self, context: usize) {
        if context >= self.ctx_end {
            let end = (context + 1).min(C);
            for slot in &mut self.counts[..self.n_bins] {
                for row in &mut slot[self.ctx_end..end] {
                    *row = [0; A];
                }
            }
            self.ctx_end = end;
        }
    }

    #[inline]
    fn slot(&self, bin: i32) -> Option<usize> {
        match self.direct.get(direct_index(bin)) {
            Some(&d) => usize::from(d).checked_sub(1),
            None => self.bins().iter().position(|&b| b == bin),
        }
    }

    /// The number of samples counted since the last [`clear`](Self::clear).
    #[inline]
    pub fn total(&self) -> u32 {
        self.total
    }

    /// The number of distinct bin values seen since the last [`clear`](Self::clear).
    #[inline]
    pub fn n_bins(&self) -> usize {
        self.n_bins
    }

    /// The distinct bin values seen, in order of first appearance.
    #[inline]
    pub fn bins(&self) -> &[i32] {
        &self.bins[..self.n_bins]
    }

    /// The count of one (context, bin, action) cell; 0 for a bin value never seen and for
    /// an out-of-range context or action. *O*(number of distinct bins).
    pub fn count(&self, context: usize, bin: i32, action: u8) -> u32 {
        match self.slot(bin) {
            Some(slot) => self.counts[slot][..self.ctx_end]
                .get(context)
                .and_then(|row| row.get(usize::from(action)))
                .copied()
                .unwrap_or(0),
            None => 0,
        }
    }

    /// The scores of the indicator `Y = 1[action == a]` against the bin `X`, given the
    /// context `C` (see [`ActionScore`]).
    ///
    /// Plug-in frequencies, natural log; the conditional quantities are the ratio of the
    /// sums `I(X;Y|C) = sum_c p(c) I_c`, `H(X|C) = sum_c p(c) H_c(X)` and `H(Y|C)`, not a mean
    /// of per-context NMIs (which would dilute an action that some contexts never see).
    /// An empty histogram, a single distinct bin, or an action never (or always) taken
    /// gives all zeros; so does an action `>= A`. *O*(C * n_bins * A) time with about
    /// `3 C n_bins` [`libm::logf`] calls; no allocation.
    pub fn score(&self, action: u8) -> ActionScore {
        let mut out = [ActionScore::default()];
        self.score_range(usize::from(action), &mut out, XLogX::DIRECT);
        out[0]
    }

    /// [`score`](Self::score) for every action `0..out.len()` at once, sharing the work that
    /// does not depend on the action: `out[a]` receives the scores of `Y = 1[action == a]`.
    ///
    /// Errors if `out` is longer than `A`. *O*(C * n_bins * A) time in all.
    pub fn score_actions(&self, out: &mut [ActionScore]) -> Result<(), LenMismatch> {
        if out.len() > A {
            return Err(LenMismatch {
                what: "action score buffer",
                expected: A,
                got: out.len(),
            });
        }
        self.score_range(0, out, XLogX::DIRECT);
        Ok(())
    }

    /// Scores the actions `first..first + out.len()` into `out` (zeros beyond `A`).
    fn score_range(&self, first: usize, out: &mut [ActionScore], xl: XLogX<'_>) {
        out.fill(ActionScore::default());
        let k = out.len().min(A.saturating_sub(first));
        let nb = self.n_bins;
        // One distinct bin: H(X) = H(X|C) = 0 and every score is 0.
        if k == 0 || nb < 2 || self.total == 0 {
            return;
        }
        let acts = first..first + k;
        let slots = &self.counts[..nb];

        // Conditional sums, each N times the quantity in nats:
        //   N H(X|C) = sum_c [n_c ln n_c - sum_x n_cx ln n_cx],
        //   N H(Y|C) = sum_c [n_c ln n_c - m_c ln m_c - (n_c - m_c) ln (n_c - m_c)],
        //   N I(X;Y|C) = sum_c [sum_x (m_cx ln m_cx + (n_cx - m_cx) ln (n_cx - m_cx))
        //                       - sum_x n_cx ln n_cx + N_c H_c(Y)],
        // where m counts the samples with action == a. Summed per context, so that the
        // cancellation happens at the scale of n_c, not N.
        let mut hx = 0.0f32;
        let mut hy = [0.0f32; A];
        let mut mi = [0.0f32; A];
        for c in 0..self.ctx_end {
            let mut n_c = 0u32;
            let mut sum_x = 0.0f32;
            let mut m_c = [0u32; A];
            let mut joint = [0.0f32; A];
            for slot in slots {
                let row = &slot[c];
                let n_cx: u32 = row.iter().sum();
                if n_cx == 0 {
                    continue;
                }
                n_c += n_cx;
                sum_x += xl.get(n_cx);
                for ((&m, mc), j) in row[acts.clone()].iter().zip(&mut m_c).zip(&mut joint) {
                    *mc += m;
                    *j += xl.get(m) + xl.get(n_cx - m);
                }
            }
            if n_c == 0 {
                continue;
            }
            let t = xl.get(n_c);
            hx += t - sum_x;
            for (((&m, &j), h), i) in m_c.iter().zip(&joint).zip(&mut hy).zip(&mut mi).take(k) {
                let hy_c = t - xl.get(m) - xl.get(n_c - m);
                *h += hy_c;
                *i += j - sum_x + hy_c;
            }
        }

        // Pooled: the same sums over the marginal counts n_x = sum_c n_cx, m_x = sum_c m_cx.
        let n = self.total;
        let t = xl.get(n);
        let mut sum_x = 0.0f32;
        let mut m_tot = [0u32; A];
        let mut joint = [0.0f32; A];
        for slot in slots {
            let mut n_x = 0u32;
            let mut m_x = [0u32; A];
            for row in &slot[..self.ctx_end] {
                n_x += row.iter().sum::<u32>();
                for (&m, mx) in row[acts.clone()].iter().zip(&mut m_x) {
                    *mx += m;
                }
            }
            sum_x += xl.get(n_x);
            for ((&m, mt), j) in m_x.iter().zip(&mut m_tot).zip(&mut joint).take(k) {
                *mt += m;
                *j += xl.get(m) + xl.get(n_x - m);
            }
        }
        let hx_pooled = t - sum_x;

        let nf = n as f32;
        for (j, o) in out.iter_mut().take(k).enumerate() {
            let hy_pooled = t - xl.get(m_tot[j]) - xl.get(n - m_tot[j]);
            let mi_pooled = joint[j] - sum_x + hy_pooled;
            *o = ActionScore {
                conditioned: nmi_ratio(mi[j], hx, hy[j]),
                pooled: nmi_ratio(mi_pooled, hx_pooled, hy_pooled),
                conditional_mi: if mi[j] > 0.0 { mi[j] / nf } else { 0.0 },
            };
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Per-agent driver
// ---------------------------------------------------------------------------------------------

/// Rows of one agent's random-interaction data (Algorithm 1, lines 2-15).
///
/// Row `r` holds the state `s_r` (`dims` values, row-major in `states`), the agent's action
/// at `s_r` ([`NO_ACTION`] on the last state of an episode), the context index of the row
/// (a dense index of the fixed `a_{-i}` tuple in force) and an episode id. The rows of an
/// episode are contiguous and in time order; an episode is a maximal run of equal ids, so
/// two consecutive episodes must have different ids (ids may be reused later).
///
/// Validated once by [`new_checked`](Self::new_checked); the accessors cannot fail.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Rollout<'a> {
    dims: usize,
    states: &'a [f32],
    actions: &'a [u8],
    contexts: &'a [u16],
    episodes: &'a [u32],
}

impl<'a> Rollout<'a> {
    /// Checks that the buffers agree: with `rows = actions.len()`, `states` is
    /// `rows * dims` long and `contexts` and `episodes` are `rows` long; `dims >= 1`.
    ///
    /// Contexts and actions are checked against the histogram's capacities by
    /// [`score_rollout`]. *O*(1).
    pub fn new_checked(
        dims: usize,
        states: &'a [f32],
        actions: &'a [u8],
        contexts: &'a [u16],
        episodes: &'a [u32],
    ) -> Result<Self, RolloutError> {
        if dims == 0 {
            return Err(RolloutError::ZeroDims);
        }
        let rows = actions.len();
        check_len("state buffer", rows.saturating_mul(dims), states.len())
            .and_then(|()| check_len("context buffer", rows, contexts.len()))
            .and_then(|()| check_len("episode buffer", rows, episodes.len()))
            .map_err(RolloutError::Len)?;
        Ok(Rollout {
            dims,
            states,
            actions,
            contexts,
            episodes,
        })
    }

    /// The number of state dimensions.
    #[inline]
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The number of rows (states).
    #[inline]
    pub fn rows(&self) -> usize {
        self.actions.len()
    }

    /// All states, row-major, `rows * dims` values.
    #[inline]
    pub fn states(&self) -> &'a [f32] {
        self.states
    }

    /// The state of row `r` (`dims` values), or `None` beyond the last row.
    #[inline]
    pub fn state(&self, r: usize) -> Option<&'a [f32]> {
        self.states.chunks_exact(self.dims).nth(r)
    }

    /// The agent's action on each row.
    #[inline]
    pub fn actions(&self) -> &'a [u8] {
        self.actions
    }

    /// The context index of each row.
    #[inline]
    pub fn contexts(&self) -> &'a [u16] {
        self.contexts
    }

    /// The episode id of each row.
    #[inline]
    pub fn episodes(&self) -> &'a [u32] {
        self.episodes
    }
}

/// Parameters of [`score_rollout`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ScoreConfig {
    /// Bin width of the state changes (same unit as the state), finite and positive.
    pub w_bin: f32,
    /// W, the largest window: changes over `w = 1..=W` steps are scored and the maximum
    /// kept. At least 1 (W = 1 except for 2s_vs_1sc, where W = 2).
    pub windows: usize,
    /// The agent's number of actions; each row's action is below it or [`NO_ACTION`].
    pub n_actions: usize,
}

/// Scores every (action, dimension) pair of one agent from its random-interaction data.
///
/// For each dimension k and window w in `1..=W`, each pair of rows `(r, r + w)` inside one
/// episode (rows `r..=r + w` all carry the same episode id) with `actions[r] != NO_ACTION`
/// is a sample `X = bin(s^k_{r+w} - s^k_r)`, `Y = actions[r]`, `C = contexts[r]` (for
/// w = 2 the action at r is paired with the change over two steps); pairs that cross an
/// episode end are dropped. Each of the three scores of [`JointHistogram::score`] is
/// maximised over the windows, separately. `out` is laid out `[action][dim]`,
/// `n_actions * dims` entries (fully overwritten); a dimension whose change takes a single
/// bin value, and any dimension with no pairs, scores 0.
///
/// `hist` is scratch (cleared for each dimension and window); its `B` must hold the
/// distinct bins of every dimension, else [`MiError::Histogram`] names the dimension.
/// Dimensions that never change inside an episode (such as navigation's landmarks) are
/// found by one contiguous pass and skipped: they score 0 without being binned.
///
/// Cost: *O*(rows * dims) for the checks and the skip pass, plus, per moving dimension and
/// window, *O*(rows) samples (each *O*(1) for bins within 15 of 0) and *O*(C * n_bins * A)
/// for the scores. No allocation; about 1.3 KiB of stack (a table of `n ln n` for counts
/// below 256, and `A` scores). Measured on the Navigation task (7 agents, 2,400 transitions
/// each, 28 dimensions, 5 actions, W = 1): about 2 ms for the 7 calls on one x86 core.
pub fn score_rollout<const C: usize, const B: usize, const A: usize>(
    rollout: &Rollout<'_>,
    cfg: &ScoreConfig,
    hist: &mut JointHistogram<C, B, A>,
    out: &mut [ActionScore],
) -> Result<(), MiError> {
    // Validate everything that does not depend on the data values.
    if cfg.windows == 0 {
        return Err(MiError::ZeroWindows);
    }
    let w_bin = cfg.w_bin;
    if !(w_bin.is_finite() && w_bin > 0.0) {
        return Err(MiError::InvalidWidth);
    }
    let n_actions = cfg.n_actions;
    let capacity = A.min(usize::from(NO_ACTION));
    if n_actions > capacity {
        return Err(MiError::TooManyActions {
            n_actions,
            capacity,
        });
    }
    let dims = rollout.dims;
    check_len("score output", n_actions.saturating_mul(dims), out.len())
        .map_err(MiError::Output)?;
    let (states, actions, contexts, episodes) = (
        rollout.states,
        rollout.actions,
        rollout.contexts,
        rollout.episodes,
    );
    for (row, (&action, &context)) in actions.iter().zip(contexts).enumerate() {
        if usize::from(context) >= C {
            return Err(MiError::ContextOutOfRange {
                row,
                context,
                capacity: C,
            });
        }
        if action != NO_ACTION && usize::from(action) >= n_actions {
            return Err(MiError::ActionOutOfRange {
                row,
                action,
                n_actions,
            });
        }
    }

    let rows = rollout.rows();
    if u32::try_from(rows).is_err() {
        return Err(MiError::TooManyRows { rows });
    }
    out.fill(ActionScore::default());
    let mut table = [0.0f32; XLOGX_TABLE_LEN];
    let xl = XLogX::with_table(&mut table);
    let mut scores = [ActionScore::default(); A];
    let scores = &mut scores[..n_actions];
    // A window as long as the data has no pairs and scores 0: never loop past it.
    let windows = cfg.windows.min(rows.saturating_sub(1));

    // Dimensions that never change inside an episode have every change 0, one bin, and
    // score 0: find them with one contiguous pass per block of 64 dimensions and skip them.
    // (Real tasks have many: the landmark coordinates of navigation never move.)
    let mut block = 0;
    while block < dims {
        let width = (dims - block).min(64);
        let moving = moving_dims(rollout, block, width);
        for dim in (block..block + width).filter(|d| (moving >> (d - block)) & 1 == 1) {
            for window in 1..=windows {
                hist.clear();
                // `run_end` is the first row after the episode of row `r`.
                let mut run_end = 0;
                // At most `rows <= u32::MAX` samples (checked above).
                let mut n = 0u32;
                for r in 0..rows.saturating_sub(window) {
                    if r >= run_end {
                        let id = episodes[r];
                        run_end = r + 1;
                        while run_end < rows && episodes[run_end] == id {
                            run_end += 1;
                        }
                    }
                    let action = actions[r];
                    if r + window >= run_end || action == NO_ACTION {
                        continue;
                    }
                    let delta = states[(r + window) * dims + dim] - states[r * dims + dim];
                    let added = bin_with_valid_width(delta, w_bin)
                        .map_err(|error| MiError::Bin {
                            dim,
                            window,
                            row: r,
                            error,
                        })
                        .and_then(|b| {
                            hist.add_uncounted(usize::from(contexts[r]), b, usize::from(action))
                                .map_err(|error| MiError::Histogram {
                                    dim,
                                    window,
                                    row: r,
                                    error,
                                })
                        });
                    if let Err(e) = added {
                        hist.total = n;
                        return Err(e);
                    }
                    n += 1;
                }
                hist.total = n;
                // A constant change (one bin) scores 0: nothing to do.
                if hist.n_bins() < 2 {
                    continue;
                }
                hist.score_range(0, scores, xl);
                for (a, s) in scores.iter().enumerate() {
                    let o = &mut out[a * dims + dim];
                    o.conditioned = max(o.conditioned, s.conditioned);
                    o.pooled = max(o.pooled, s.pooled);
                    o.conditional_mi = max(o.conditional_mi, s.conditional_mi);
                }
            }
        }
        block += width;
    }
    Ok(())
}

/// A mask of the dimensions `first..first + width` (`width <= 64`, bit `d - first` for
/// dimension `d`) whose value changes, or is not finite, between two consecutive rows of
/// one episode. *O*(rows * width), contiguous reads.
fn moving_dims(rollout: &Rollout<'_>, first: usize, width: usize) -> u64 {
    let all = if width >= 64 {
        u64::MAX
    } else {
        (1u64 << width) - 1
    };
    let mut moving = 0u64;
    let rows = rollout.states.chunks_exact(rollout.dims);
    let next = rollout.states.chunks_exact(rollout.dims).skip(1);
    let same_episode = rollout.episodes.windows(2).map(|e| e[0] == e[1]);
    for ((a, b), same) in rows.zip(next).zip(same_episode) {
        if !same {
            continue;
        }
        let (a, b) = (&a[first..first + width], &b[first..first + width]);
        for (bit, (x, y)) in a.iter().zip(b).enumerate() {
            moving |= u64::from(!(x == y && x.is_finite())) << bit;
        }
        if moving == all {
            break;
        }
    }
    moving
}

#[inline]
fn max(a: f32, b: f32) -> f32 {
    if b > a {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn bin_rounds_half_away_from_zero() {
        assert_eq!(bin(0.5, 1.0), Ok(1));
        assert_eq!(bin(-0.5, 1.0), Ok(-1));
        assert_eq!(bin(1.5, 1.0), Ok(2));
        assert_eq!(bin(2.5, 1.0), Ok(3)); // not banker's rounding
        assert_eq!(bin(-2.5, 1.0), Ok(-3));
        assert_eq!(bin(0.49, 1.0), Ok(0));
        assert_eq!(bin(-0.49, 1.0), Ok(0));
        assert_eq!(bin(-1.4, 1.0), Ok(-1));
        assert_eq!(bin(-1.6, 1.0), Ok(-2));
        assert_eq!(bin(0.0, 1.0), Ok(0));
        assert_eq!(bin(-0.0, 1.0), Ok(0));
        // Width scaling: 0.75 / 0.5 = 1.5 -> 2; -0.3 / 0.2 = -1.5 (inexact) -> -1 or -2.
        assert_eq!(bin(0.75, 0.5), Ok(2));
        assert_eq!(bin(-0.75, 0.5), Ok(-2));
        assert_eq!(bin(100.0, 0.01), Ok(10_000));
        // 0.49999997 (the largest f32 below 0.5) must not round up, as `x + 0.5` would.
        assert_eq!(bin(0.499_999_97, 1.0), Ok(0));
    }

    /// The branch-free rounding equals `libm::roundf` on halves, near-halves, large values
    /// and a sweep of bit patterns.
    #[test]
    fn rounding_matches_libm() {
        let mut values = vec![
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            8_388_607.5,
            -8_388_607.5,
            8_388_609.0,
        ];
        for k in -1000..=1000 {
            let h = k as f32 + 0.5;
            values.extend([h, next_up(h), next_down(h)]);
        }
        // Every 4099th bit pattern: all exponents, both signs.
        values.extend((0..=u32::MAX).step_by(4099).map(f32::from_bits));
        for q in values {
            let want = libm::roundf(q);
            match round_half_away(q) {
                Ok(r) => assert_eq!(r as f32, want, "q = {q:e}"),
                Err(BinError::OutOfRange) => {
                    assert!(
                        !(-2_147_483_648.0..2_147_483_648.0).contains(&want),
                        "q = {q:e}"
                    )
                }
                Err(e) => panic!("{e}"),
            }
        }
    }

    fn next_up(x: f32) -> f32 {
        f32::from_bits(if x >= 0.0 {
            x.to_bits() + 1
        } else {
            x.to_bits() - 1
        })
    }

    fn next_down(x: f32) -> f32 {
        f32::from_bits(if x > 0.0 {
            x.to_bits() - 1
        } else {
            x.to_bits() + 1
        })
    }

    #[test]
    fn bin_errors() {
        for w in [0.0, -1.0, -0.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(bin(1.0, w), Err(BinError::InvalidWidth), "w = {w}");
        }
        // Width is checked before delta.
        assert_eq!(bin(f32::NAN, 0.0), Err(BinError::InvalidWidth));
        for d in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(bin(d, 1.0), Err(BinError::NonFiniteDelta));
        }
        assert_eq!(bin(3.0e9, 1.0), Err(BinError::OutOfRange));
        assert_eq!(bin(-3.0e9, 1.0), Err(BinError::OutOfRange));
        assert_eq!(bin(2_147_483_648.0, 1.0), Err(BinError::OutOfRange));
        assert_eq!(bin(-2_147_483_648.0, 1.0), Ok(i32::MIN));
        assert_eq!(bin(2_147_483_520.0, 1.0), Ok(2_147_483_520)); // largest f32 < 2^31
        assert_eq!(bin(1.0, f32::MIN_POSITIVE), Err(BinError::OutOfRange)); // quotient inf
        assert_eq!(bin(f32::MAX, 0.5), Err(BinError::OutOfRange));
    }

    #[test]
    fn entropy_edge_cases() {
        assert_eq!(entropy(&[]), 0.0);
        assert_eq!(entropy(&[0, 0]), 0.0);
        assert_eq!(entropy(&[7]), 0.0);
        assert_eq!(entropy(&[0, 1234, 0]), 0.0);
        // [1, 1, 2]: H = -(2 * 1/4 ln 1/4 + 1/2 ln 1/2) = 1.5 ln 2.
        assert!(close(
            entropy(&[1, 1, 2]),
            1.5 * core::f32::consts::LN_2,
            1e-6
        ));
        // Counts beyond f32's exact integers still work.
        assert!(close(
            entropy(&[u32::MAX, u32::MAX]),
            core::f32::consts::LN_2,
            1e-4
        ));
    }

    /// A 2x2 joint table, worked out by hand:
    ///
    /// ```text
    ///          Y=0  Y=1
    ///   X=0     3    1      p(x) = (1/2, 1/2), p(y) = (1/2, 1/2), N = 8
    ///   X=1     1    3
    /// ```
    /// I = sum p(x,y) ln(p(x,y) / (p(x) p(y)))
    ///   = 2 * 3/8 ln(3/8 / 1/4) + 2 * 1/8 ln(1/8 / 1/4)
    ///   = 3/4 ln(3/2) + 1/4 ln(1/2) = 0.304099... - 0.173287... = 0.130812 nats;
    /// H(X) = H(Y) = ln 2, so NMI = 0.130812 / 0.693147 = 0.188722.
    #[test]
    fn two_by_two_fixture() {
        let joint = [3, 1, 1, 3];
        let i = mutual_info(&joint, 2, 2).unwrap();
        let expected = 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln();
        assert!(close(expected, 0.130_812, 1e-6));
        assert!(close(i, expected, 1e-6), "{i}");
        let nmi = normalized_mutual_info(&joint, 2, 2).unwrap();
        assert!(
            close(nmi, expected / core::f32::consts::LN_2, 1e-6),
            "{nmi}"
        );
        // Transposing changes nothing; a 2x3 table with an empty column neither.
        assert!(close(
            mutual_info(&[3, 0, 1, 1, 0, 3], 2, 3).unwrap(),
            expected,
            1e-6
        ));
    }

    #[test]
    fn count_table_edge_cases() {
        assert_eq!(mutual_info(&[], 0, 5), Ok(0.0));
        assert_eq!(mutual_info(&[0; 6], 2, 3), Ok(0.0));
        assert_eq!(mutual_info(&[4, 0, 5, 0], 2, 2), Ok(0.0)); // Y constant
        assert_eq!(normalized_mutual_info(&[4, 0, 5, 0], 2, 2), Ok(0.0));
        assert_eq!(normalized_mutual_info(&[0, 0, 0, 9], 2, 2), Ok(0.0)); // both constant
                                                                          // Independent: I is 0 up to rounding, and never negative.
        let i = mutual_info(&[2, 4, 3, 6], 2, 2).unwrap();
        assert!((0.0..1e-6).contains(&i), "{i}");
        assert_eq!(
            mutual_info(&[1, 2, 3], 2, 2),
            Err(LenMismatch {
                what: "joint count table",
                expected: 4,
                got: 3
            })
        );
        assert!(normalized_mutual_info(&[1], usize::MAX, 2).is_err());
    }

    #[test]
    fn histogram_bookkeeping() {
        let mut h = JointHistogram::<2, 2, 3>::new();
        assert_eq!(h.score(0), ActionScore::default());
        h.add(0, 4, 1).unwrap();
        h.add(1, -4, 2).unwrap();
        h.add(1, -4, 2).unwrap();
        assert_eq!(
            h.add(0, 9, 0),
            Err(HistogramError::TooManyBins {
                capacity: 2,
                bin: 9
            })
        );
        assert_eq!(
            h.add(2, 4, 0),
            Err(HistogramError::ContextOutOfRange {
                context: 2,
                capacity: 2
            })
        );
        assert_eq!(
            h.add(0, 4, 3),
            Err(HistogramError::ActionOutOfRange {
                action: 3,
                capacity: 3
            })
        );
        // Refused samples left no trace.
        assert_eq!((h.total(), h.n_bins(), h.bins()), (3, 2, &[4, -4][..]));
        assert_eq!(
            (h.count(0, 4, 1), h.count(1, -4, 2), h.count(0, 9, 0)),
            (1, 2, 0)
        );
        assert_eq!((h.count(5, 4, 1), h.count(0, 4, 200)), (0, 0));

        // After clear, a reused slot starts from zero even though clear did not touch it.
        h.clear();
        assert_eq!((h.total(), h.n_bins()), (0, 0));
        h.add(0, 7, 0).unwrap();
        assert_eq!(
            (h.count(0, 7, 1), h.count(1, 7, 2), h.count(0, 7, 0)),
            (0, 0, 1)
        );
        h.add(1, 8, 2).unwrap();
        assert_eq!((h.count(1, 8, 2), h.count(0, 8, 1)), (1, 0));
        assert_eq!(h.count(0, 4, 1), 0);

        let mut full = JointHistogram::<1, 1, 1>::new();
        full.total = u32::MAX;
        full.n_bins = 1;
        assert_eq!(full.add(0, 0, 0), Err(HistogramError::CountOverflow));
    }

    #[test]
    fn table_and_direct_logs_agree() {
        let mut table = [0.0; XLOGX_TABLE_LEN];
        let xl = XLogX::with_table(&mut table);
        for n in [0u32, 1, 2, 3, 100, 255, 256, 257, 100_000] {
            assert_eq!(xl.get(n).to_bits(), XLogX::DIRECT.get(n).to_bits());
        }
    }

    /// (context, bin, action, count) of the two-context fixture: context 0 has X and Y
    /// dependent, context 1 never sees action 1.
    const TWO_CONTEXTS: &[(usize, i32, u8, usize)] = &[
        (0, 0, 0, 3),
        (0, 0, 1, 1),
        (0, 1, 0, 1),
        (0, 1, 1, 3),
        (1, 0, 0, 2),
        (1, 1, 0, 2),
    ];

    /// Two contexts, X in {0, 1}, two actions; scores for Y = 1[action == 1], by hand.
    ///
    /// ```text
    /// context 0 (8 samples)       context 1 (4 samples)
    ///        Y=0 Y=1                     Y=0 Y=1
    ///  X=0    3   1                X=0    2   0
    ///  X=1    1   3                X=1    2   0
    /// ```
    /// Context 0 is the 2x2 fixture above: I_0 = 0.130812, H_0(X) = H_0(Y) = ln 2.
    /// Context 1 never takes action 1: I_1 = 0, H_1(X) = ln 2, H_1(Y) = 0.
    /// With p(c) = (2/3, 1/3):
    ///   I(X;Y|C) = 2/3 * 0.130812 = 0.087208,
    ///   H(X|C) = ln 2, H(Y|C) = 2/3 ln 2,
    ///   conditioned = 0.087208 / ((ln 2 + 2/3 ln 2) / 2) = 0.087208 / 0.577623 = 0.150977.
    /// Pooled: X/Y table [[5, 1], [3, 3]], N = 12:
    ///   I = 5/12 ln(5/12 / (1/2 * 2/3)) + 1/12 ln(1/12 / (1/2 * 1/3))
    ///     + 3/12 ln(3/12 / (1/2 * 2/3)) + 3/12 ln(3/12 / (1/2 * 1/3))
    ///     = 0.092977 - 0.057762 - 0.071921 + 0.101366 = 0.064660,
    ///   H(X) = ln 2, H(Y) = ln 3 - 2/3 ln 2 = 0.636514, pooled = 0.064660 / 0.664831 = 0.097258.
    #[test]
    fn conditional_score_two_contexts() {
        let mut h = JointHistogram::<2, 4, 2>::new();
        for &(c, x, a, n) in TWO_CONTEXTS {
            for _ in 0..n {
                h.add(c, x, a).unwrap();
            }
        }
        let ln2 = core::f64::consts::LN_2;
        let i0 = 0.75 * 1.5f64.ln() + 0.25 * 0.5f64.ln();
        let cmi = 2.0 / 3.0 * i0;
        let conditioned = cmi / ((ln2 + 2.0 / 3.0 * ln2) / 2.0);
        let p = |a: f64, b: f64| a * (a / b).ln();
        let mi_pooled = p(5.0 / 12.0, 1.0 / 3.0)
            + p(1.0 / 12.0, 1.0 / 6.0)
            + p(3.0 / 12.0, 1.0 / 3.0)
            + p(3.0 / 12.0, 1.0 / 6.0);
        let hy = 3f64.ln() - 2.0 / 3.0 * ln2;
        let pooled = mi_pooled / ((ln2 + hy) / 2.0);
        assert!(close(cmi as f32, 0.087_208, 1e-6) && close(conditioned as f32, 0.150_977, 1e-6));
        assert!(close(mi_pooled as f32, 0.064_660, 1e-6) && close(pooled as f32, 0.097_258, 1e-6));

        let s = h.score(1);
        assert!(close(s.conditional_mi, cmi as f32, 1e-6), "{s:?}");
        assert!(close(s.conditioned, conditioned as f32, 1e-6), "{s:?}");
        assert!(close(s.pooled, pooled as f32, 1e-6), "{s:?}");
        // With two actions, Y_0 is the complement of Y_1: same scores.
        let s0 = h.score(0);
        assert!(close(s0.conditioned, s.conditioned, 1e-6));
        assert!(close(s0.pooled, s.pooled, 1e-6));
        // score_actions agrees with score.
        let mut all = [ActionScore::default(); 2];
        h.score_actions(&mut all).unwrap();
        assert_eq!(all[1], s);
        assert!(h.score_actions(&mut [ActionScore::default(); 3]).is_err());
        // An action beyond the capacity scores 0.
        assert_eq!(h.score(9), ActionScore::default());
    }

    /// The ratio of sums differs from the mean of per-context NMIs: in the example above,
    /// context 0 has NMI 0.188722 and context 1 (action 1 never taken) has 0, so the mean
    /// weighted by p(c) is 2/3 * 0.188722 = 0.125815, while ISA's score is 0.150977: the
    /// context that never sees the action does not dilute the score as much.
    #[test]
    fn ratio_of_sums_is_not_mean_of_nmis() {
        let mut h = JointHistogram::<2, 4, 2>::new();
        let mut c0 = JointHistogram::<1, 4, 2>::new();
        let mut c1 = JointHistogram::<1, 4, 2>::new();
        for &(c, x, a, n) in TWO_CONTEXTS {
            for _ in 0..n {
                h.add(c, x, a).unwrap();
                if c == 0 { &mut c0 } else { &mut c1 }.add(0, x, a).unwrap();
            }
        }
        let nmi0 = c0.score(1).conditioned;
        let nmi1 = c1.score(1).conditioned;
        assert!(close(nmi0, 0.188_722, 1e-6) && nmi1 == 0.0);
        let mean = (8.0 * nmi0 + 4.0 * nmi1) / 12.0;
        let ratio = h.score(1).conditioned;
        assert!(close(mean, 0.125_815, 1e-6));
        assert!(close(ratio, 0.150_977, 1e-6));
        assert!(ratio - mean > 0.02);
    }

    /// A hand-made rollout with two episodes and W = 2.
    ///
    /// ```text
    /// row      0  1  2  3 | 4  5  6
    /// episode  0  0  0  0 | 1  1  1
    /// s        0  1  1  2 | 5  5  6
    /// action   1  0  1  -  | 0  1  -
    /// ```
    /// w = 1: pairs (0,1) (1,2) (2,3) (4,5) (5,6): deltas 1 0 1 0 1 with actions 1 0 1 0 1;
    ///   pair (3,4) crosses episodes (and row 3 has no action).
    /// w = 2: pairs (0,2) (1,3) (4,6): deltas 1 1 1; pairs (2,4) and (3,5) cross episodes.
    ///   Constant delta: scores 0, so the maximum is the w = 1 score, 1.
    #[test]
    fn windows_drop_pairs_across_episodes() {
        let states = [0.0, 1.0, 1.0, 2.0, 5.0, 5.0, 6.0];
        let actions = [1, 0, 1, NO_ACTION, 0, 1, NO_ACTION];
        let contexts = [0; 7];
        let episodes = [0, 0, 0, 0, 1, 1, 1];
        let r = Rollout::new_checked(1, &states, &actions, &contexts, &episodes).unwrap();
        let mut hist = JointHistogram::<1, 2, 2>::new();
        let mut out = [ActionScore::default(); 2];
        for windows in [1, 2] {
            let cfg = ScoreConfig {
                w_bin: 1.0,
                windows,
                n_actions: 2,
            };
            score_rollout(&r, &cfg, &mut hist, &mut out).unwrap();
            assert!(close(out[1].conditioned, 1.0, 1e-6), "{out:?}");
        }
        // The last window's histogram holds exactly the three in-episode pairs: had the
        // crossing pair (2,4) been kept, it would hold a fourth pair and a second bin (4).
        assert_eq!((hist.total(), hist.bins()), (3, &[1][..]));
    }

    #[test]
    fn rollout_checks() {
        let s = [0.0; 6];
        assert_eq!(
            Rollout::new_checked(0, &[], &[], &[], &[]),
            Err(RolloutError::ZeroDims)
        );
        assert!(matches!(
            Rollout::new_checked(2, &s, &[0; 2], &[0; 2], &[0; 2]),
            Err(RolloutError::Len(LenMismatch {
                what: "state buffer",
                expected: 4,
                got: 6
            }))
        ));
        assert!(matches!(
            Rollout::new_checked(2, &s, &[0; 3], &[0; 2], &[0; 3]),
            Err(RolloutError::Len(LenMismatch {
                what: "context buffer",
                ..
            }))
        ));
        assert!(matches!(
            Rollout::new_checked(2, &s, &[0; 3], &[0; 3], &[0; 4]),
            Err(RolloutError::Len(LenMismatch {
                what: "episode buffer",
                ..
            }))
        ));
        let r = Rollout::new_checked(2, &s, &[0; 3], &[0; 3], &[0; 3]).unwrap();
        assert_eq!(
            (r.rows(), r.dims(), r.state(2), r.state(3)),
            (3, 2, Some(&s[4..]), None)
        );
    }

    #[test]
    fn score_rollout_errors() {
        let states = [0.0, 1.0, f32::NAN, 3.0];
        let actions = [0, 1, 2, NO_ACTION];
        let r = Rollout::new_checked(1, &states, &actions, &[0, 1, 1, 0], &[0; 4]).unwrap();
        let mut hist = JointHistogram::<2, 4, 3>::new();
        let mut out = [ActionScore::default(); 3];
        let cfg = ScoreConfig {
            w_bin: 1.0,
            windows: 1,
            n_actions: 3,
        };
        let run =
            |cfg: ScoreConfig, hist: &mut JointHistogram<2, 4, 3>, out: &mut [ActionScore]| {
                score_rollout(&r, &cfg, hist, out)
            };
        assert_eq!(
            run(ScoreConfig { windows: 0, ..cfg }, &mut hist, &mut out),
            Err(MiError::ZeroWindows)
        );
        assert_eq!(
            run(ScoreConfig { w_bin: -1.0, ..cfg }, &mut hist, &mut out),
            Err(MiError::InvalidWidth)
        );
        assert_eq!(
            run(
                ScoreConfig {
                    n_actions: 4,
                    ..cfg
                },
                &mut hist,
                &mut out
            ),
            Err(MiError::TooManyActions {
                n_actions: 4,
                capacity: 3
            })
        );
        assert!(matches!(
            run(cfg, &mut hist, &mut out[..2]),
            Err(MiError::Output(_))
        ));
        assert_eq!(
            run(
                ScoreConfig {
                    n_actions: 2,
                    ..cfg
                },
                &mut hist,
                &mut out[..2]
            ),
            Err(MiError::ActionOutOfRange {
                row: 2,
                action: 2,
                n_actions: 2
            })
        );
        assert_eq!(
            run(cfg, &mut hist, &mut out),
            Err(MiError::Bin {
                dim: 0,
                window: 1,
                row: 1,
                error: BinError::NonFiniteDelta
            })
        );
        let r = Rollout::new_checked(1, &states, &actions, &[0, 2, 1, 0], &[0; 4]).unwrap();
        assert_eq!(
            score_rollout(&r, &cfg, &mut hist, &mut out),
            Err(MiError::ContextOutOfRange {
                row: 1,
                context: 2,
                capacity: 2
            })
        );
        // Too many distinct bins names the dimension.
        let states = [0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 6.0, 0.0];
        let r = Rollout::new_checked(2, &states, &actions, &[0; 4], &[0; 4]).unwrap();
        let mut small = JointHistogram::<2, 2, 3>::new();
        let e = score_rollout(&r, &cfg, &mut small, &mut [ActionScore::default(); 6]).unwrap_err();
        assert_eq!(
            e,
            MiError::Histogram {
                dim: 0,
                window: 1,
                row: 2,
                error: HistogramError::TooManyBins {
                    capacity: 2,
                    bin: 3
                }
            }
        );
        assert_eq!(
            e.to_string(),
            "dimension 0, window 1, row 2: bin 3 would be distinct bin number 3, the capacity is 2"
        );
    }
}
