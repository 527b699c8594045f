//! `isa plot`: learning curves, the greedy test success rate against env steps, like the
//! paper's Fig. 2: per group of runs (seeds), the mean and the min-max band, one colour per
//! group.
//!
//! A group is a directory: either one run (it holds `metrics.csv`) or a folder of runs (each
//! sub-directory holding one). Runs of a group are put on a common grid of env steps (the
//! union of their test steps, each run holding its last value in between) before the mean,
//! the minimum and the maximum are taken.

use std::fs;
use std::path::{Path, PathBuf};

use crate::error::{bail, Context, Result};
use plotters::prelude::*;

use crate::heatmap::register_fonts;

/// One run's curve: (env step, greedy test success rate), in step order.
pub type Curve = Vec<(f64, f64)>;

/// Reads `metrics.csv` of one run directory.
pub fn read_curve(run: &Path) -> Result<Curve> {
    Ok(read_tests(run)?.into_iter().map(|t| (t.0, t.2)).collect())
}

/// Each test of `metrics.csv` as (env step, phase if the file has that column, success
/// rate), in step order; an error names a missing column or a malformed row.
fn read_tests(run: &Path) -> Result<Vec<(f64, Option<String>, f64)>> {
    let path = run.join("metrics.csv");
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .with_context(|| format!("{} is empty", path.display()))?;
    let cols: Vec<&str> = header.split(',').collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (step, rate) = (col("env_step")?, col("test_success_rate")?);
    let phase = cols.iter().position(|c| *c == "phase");
    let mut tests = Vec::new();
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| -> Result<f64> {
            f.get(i)
                .and_then(|v| v.parse::<f64>().ok())
                .with_context(|| format!("{} line {}: a malformed row", path.display(), k + 2))
        };
        let phase = phase.and_then(|i| f.get(i)).map(|p| p.to_string());
        tests.push((parse(step)?, phase, parse(rate)?));
    }
    if tests.is_empty() {
        bail!("{} holds no test", path.display());
    }
    tests.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(tests)
}

/// The runs of a group directory: itself, or its sub-directories that hold `metrics.csv`.
pub fn group_runs(dir: &Path) -> Result<Vec<PathBuf>> {
    if dir.join("metrics.csv").exists() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut runs: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("metrics.csv").exists())
        .collect();
    runs.sort();
    if runs.is_empty() {
        bail!("{} is neither a run nor a folder of runs", dir.display());
    }
    Ok(runs)
}

/// Mean, minimum and maximum of `curves` on the union of their steps (each curve holding its
/// last value after its last test, and its first before its first).
pub fn band(curves: &[Curve]) -> Vec<(f64, f64, f64, f64)> {
    on_common_steps(curves)
        .into_iter()
        .map(|(s, vs)| {
            let mean = vs.iter().sum::<f64>() / vs.len() as f64;
            let lo = vs.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = vs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            (s, mean, lo, hi)
        })
        .collect()
}

/// Every curve's value at each step of the union of their steps, in step order (a curve
/// holds its last value after its last test, and its first before its first).
pub fn on_common_steps(curves: &[Curve]) -> Vec<(f64, Vec<f64>)> {
    let mut steps: Vec<f64> = curves.iter().flatten().map(|p| p.0).collect();
    steps.sort_by(f64::total_cmp);
    steps.dedup();
    let value_at = |c: &Curve, s: f64| -> f64 {
        match c.iter().rposition(|p| p.0 <= s) {
            Some(i) => c[i].1,
            None => c[0].1,
        }
    };
    steps
        .into_iter()
        .map(|s| (s, curves.iter().map(|c| value_at(c, s)).collect()))
        .collect()
}

/// One run of a group, as `isa plot`'s table shows it (from the raw tests, unsmoothed).
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// The run directory's name (`seed-0`, ...).
    pub name: String,
    /// Env step of the last test.
    pub last_step: f64,
    /// Success rate of the last test.
    pub final_rate: f64,
    /// First env step whose test reached 0.9.
    pub first_at_0_9: Option<f64>,
    /// When that test ran in ISA's exploration phase (it tested the exploration policy):
    /// the first step at 0.9 of the goal-conditioned phase, `Some(None)` if it never did.
    pub first_at_0_9_goal: Option<Option<f64>>,
    /// The run wrote its `summary.json` (it spent its budget).
    pub finished: bool,
}

impl RunRow {
    /// Reads the run in `run`.
    pub fn read(run: &Path) -> Result<Self> {
        let tests = read_tests(run)?;
        let (last_step, final_rate) = tests.last().map(|t| (t.0, t.2)).context("a test")?;
        let first = tests.iter().find(|t| t.2 >= 0.9);
        // A first 0.9 from the exploration policy's test: the goal phase's too.
        let first_at_0_9_goal = first
            .filter(|t| t.1.as_deref() == Some("explore"))
            .map(|_| {
                tests
                    .iter()
                    .find(|t| t.1.as_deref() == Some("goal") && t.2 >= 0.9)
                    .map(|t| t.0)
            });
        Ok(RunRow {
            name: run
                .file_name()
                .map_or_else(|| run.display().to_string(), |n| n.to_string_lossy().into()),
            last_step,
            final_rate,
            first_at_0_9: first.map(|t| t.0),
            first_at_0_9_goal,
            finished: run.join(crate::train::SUMMARY).exists(),
        })
    }
}

/// A Markdown table of `groups`: one row per group, one cell per run (final success rate,
/// first env step at 0.9; runs still going say at which step they stand), and the mean final
/// rate over the group's finished runs.
pub fn table(groups: &[PathBuf]) -> Result<String> {
    let mut rows = Vec::new();
    for g in groups {
        let runs = group_runs(g)?
            .iter()
            .map(|r| RunRow::read(r))
            .collect::<Result<Vec<_>>>()?;
        rows.push((group_label(g), runs));
    }
    let width = rows.iter().map(|r| r.1.len()).max().unwrap_or(0);
    let steps = |x: f64| {
        if x >= 999_500.0 {
            format!("{:.2}M", x / 1e6)
        } else {
            format!("{:.1}k", x / 1e3)
        }
    };
    let mut out = String::from("| group |");
    for k in 0..width {
        out += &format!(" run {} |", k + 1);
    }
    out += " mean final (finished runs) |\n|---|";
    out += &"---|".repeat(width + 1);
    out.push('\n');
    for (label, runs) in &rows {
        out += &format!("| {label} |");
        for k in 0..width {
            let Some(r) = runs.get(k) else {
                out += " |";
                continue;
            };
            let mut at = r.first_at_0_9.map_or("never".into(), steps);
            if let Some(goal) = r.first_at_0_9_goal {
                at += &format!(
                    " (exploring; goal phase: {})",
                    goal.map_or("never".into(), steps)
                );
            }
            let mut cell = format!(" {}: {:.2}, 0.9 at {at}", r.name, r.final_rate);
            if !r.finished {
                cell += &format!(" (running, at {})", steps(r.last_step));
            }
            out += &cell;
            out += " |";
        }
        let done: Vec<f64> = runs
            .iter()
            .filter(|r| r.finished)
            .map(|r| r.final_rate)
            .collect();
        if done.is_empty() {
            out += " - |\n";
        } else {
            let mean = done.iter().sum::<f64>() / done.len() as f64;
            out += &format!(" {mean:.2} ({} of {}) |\n", done.len(), runs.len());
        }
    }
    Ok(out)
}

/// A group's name in the legend and the table: its directory's name.
fn group_label(g: &Path) -> String {
    g.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| g.display().to_string())
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The running mean of each point and the `window - 1` tests before it (`window` <= 1: the
/// curve itself): greedy tests of 16 episodes are noisy.
pub fn smooth(curve: &Curve, window: usize) -> Curve {
    let w = window.max(1);
    (0..curve.len())
        .map(|i| {
            let from = (i + 1).saturating_sub(w);
            let part = &curve[from..=i];
            let mean = part.iter().map(|p| p.1).sum::<f64>() / part.len() as f64;
            (curve[i].0, mean)
        })
        .collect()
}

/// Draws every group into one chart, the PNG `out`, titled `title`, each run smoothed over
/// `window` tests; returns each group's label and number of runs.
pub fn draw(
    groups: &[PathBuf],
    title: &str,
    window: usize,
    out: &Path,
) -> Result<Vec<(String, usize)>> {
    let mut series = Vec::new();
    for g in groups {
        let runs = group_runs(g)?;
        let curves = runs
            .iter()
            .map(|r| read_curve(r).map(|c| smooth(&c, window)))
            .collect::<Result<Vec<_>>>()?;
        series.push((group_label(g), runs.len(), band(&curves)));
    }
    draw_bands(&series, title, out)?;
    Ok(series.into_iter().map(|(l, n, _)| (l, n)).collect())
}

/// One curve of a chart: its label, its number of runs, and (env step, mean, low, high)
/// points.
pub type Band = (String, usize, Vec<(f64, f64, f64, f64)>);

/// Draws `series` into one chart, the PNG `out`, titled `title`: per series a line (the
/// mean) and a shaded band from low to high, one colour each.
pub fn draw_bands(series: &[Band], title: &str, out: &Path) -> Result<()> {
    crate::atomic::write_picture(out, |file| draw_bands_into(series, title, file, out))
}

/// [`draw_bands`] into `file` (`out` names the picture in errors).
fn draw_bands_into(series: &[Band], title: &str, file: &Path, out: &Path) -> Result<()> {
    register_fonts();
    let x_max = series
        .iter()
        .flat_map(|s| s.2.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    crate::heatmap::create_picture(file, out)?;
    // Millions for long runs, thousands for short ones, so that no two ticks read alike.
    let (unit, decimals, x_desc) = match x_max {
        x if x >= 1e6 => (1e6, 1, "env steps (millions)"),
        x if x >= 1e4 => (1e3, 0, "env steps (thousands)"),
        _ => (1.0, 0, "env steps"),
    };
    let root = BitMapBackend::new(file, (1000, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, 0.0..1.05)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .x_desc(x_desc)
        .y_desc("greedy test success rate")
        .x_label_formatter(&|x| format!("{:.*}", decimals, x / unit))
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .draw()?;
    for (k, (label, n, pts)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let mut poly: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.3)).collect();
        poly.extend(pts.iter().rev().map(|p| (p.0, p.2)));
        chart.draw_series(std::iter::once(Polygon::new(
            poly,
            colour.mix(0.2).filled(),
        )))?;
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                colour.stroke_width(2),
            ))?
            .label(format!(
                "{label} ({n} run{})",
                if *n == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], colour.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
