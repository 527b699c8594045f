//! Heat maps of the influence scores: conditioned beside pooled, one row per (agent, action),
//! one column per state dimension, like the paper's Fig. 4a/4b. Cells above the threshold
//! (members of D(a)) are outlined.

use std::path::Path;
use std::sync::Once;

use crate::error::{err, Error, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::scope::{ScopeReport, Scoring};

const FONT: &str = "sans-serif";

/// Registers the bundled DejaVu Sans as `sans-serif` (once).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled DejaVu Sans is a valid TrueType font; registration cannot fail on it.
        let _ = register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Creates the file `file` a picture `path` is drawn into (its temporary file,
/// [`crate::atomic::write_picture`]), so that a path that cannot be written is an error naming
/// `path` before anything is drawn (plotters' own error prints its internals).
pub fn create_picture(file: &Path, path: &Path) -> Result<()> {
    std::fs::File::create(file)
        .map(drop)
        .map_err(|e| err!("creating {}: {e}", path.display()))
}

/// A perceptually ordered colour map (viridis, 9 anchors, linear in between) for `t` in [0, 1].
pub fn viridis(t: f32) -> RGBColor {
    const ANCHORS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f32;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f32;
    let lerp = |a: u8, b: u8| (a as f32 + (b as f32 - a as f32) * f).round() as u8;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// Draws the two score panels of `report` into the PNG file `path`.
pub fn draw(report: &ScopeReport, path: &Path) -> Result<()> {
    crate::atomic::write_picture(path, |file| draw_into(report, file, path))
}

/// [`draw`] into `file` (`path` names the picture in errors).
fn draw_into(report: &ScopeReport, file: &Path, path: &Path) -> Result<()> {
    register_fonts();
    let n_agents = report.d_i.len();
    let n_actions = report.n_actions;
    let dims = report.state_dims;
    let rows = n_agents * n_actions;
    if rows == 0 || dims == 0 {
        return Err(err!("nothing to draw: {rows} rows and {dims} dimensions"));
    }
    let cell_w = (720 / dims).clamp(4, 28) as i32;
    let cell_h = (900 / rows).clamp(4, 22) as i32;
    let label_w = 86;
    let top = 64;
    // Dimension names run down under their columns: room for the longest.
    let dim_px = (cell_w - 2).clamp(7, 11);
    let longest = report.dim_names.iter().map(|n| n.chars().count()).max();
    let bottom = 16 + (longest.unwrap_or(0) as i32 * dim_px * 3 / 5).max(28);
    let gap = 40;
    let bar_w = 70;
    let panel_w = cell_w * dims as i32;
    let panel_h = cell_h * rows as i32;
    let width = (label_w + panel_w + gap + label_w + panel_w + bar_w + 20) as u32;
    let height = (top + panel_h + bottom) as u32;

    create_picture(file, path)?;
    let root = BitMapBackend::new(file, (width, height)).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| err!("drawing {}: {e}", path.display()))?;
    let c = &report.config;
    let title = format!(
        "Influence scores of {} ({} agents, seed {}, {} transitions per agent)",
        c.task.name(),
        n_agents,
        c.seed,
        report.transitions.iter().min().copied().unwrap_or(0)
    );
    let err =
        |e: DrawingAreaErrorKind<_>| Error::draw(&e).context(format!("drawing {}", path.display()));
    root.draw(&Text::new(
        title,
        (label_w, 8),
        (FONT, 18).into_font().style(FontStyle::Bold),
    ))
    .map_err(err)?;

    let nmi_threshold = matches!(c.scoring, Scoring::Conditioned | Scoring::Pooled);
    let panels = [
        ("conditioned: I(X;Y|C) / mean H", &report.scores_conditioned),
        ("pooled: I(X;Y) / mean H (reference)", &report.scores_pooled),
    ];
    let label_font = (FONT, (cell_h - 2).clamp(8, 13)).into_font();
    let dim_font = (FONT, dim_px)
        .into_font()
        .transform(FontTransform::Rotate90);
    for (p, (name, table)) in panels.iter().enumerate() {
        let x0 = label_w + p as i32 * (panel_w + gap + label_w);
        root.draw(&Text::new(
            name.to_string(),
            (x0, 36),
            (FONT, 14).into_font(),
        ))
        .map_err(err)?;
        for i in 0..n_agents {
            for a in 0..n_actions {
                let r = (i * n_actions + a) as i32;
                let y = top + r * cell_h;
                let label = format!("a{i} {}", report.action_names[a]);
                root.draw(&Text::new(label, (x0 - label_w + 4, y), label_font.clone()))
                    .map_err(err)?;
                for k in 0..dims {
                    let x = x0 + k as i32 * cell_w;
                    let v = table[i][a][k];
                    root.draw(&Rectangle::new(
                        [(x, y), (x + cell_w - 1, y + cell_h - 1)],
                        viridis(v).filled(),
                    ))
                    .map_err(err)?;
                    let member = if nmi_threshold {
                        v > c.delta
                    } else {
                        report.d_action[i][a].contains(&k)
                    };
                    if member {
                        root.draw(&Rectangle::new(
                            [(x, y), (x + cell_w - 2, y + cell_h - 2)],
                            ShapeStyle::from(&RED).stroke_width(2),
                        ))
                        .map_err(err)?;
                    }
                }
            }
            // Separator between agents.
            let y = top + (i * n_actions) as i32 * cell_h;
            root.draw(&PathElement::new(
                vec![(x0 - label_w + 2, y), (x0 + panel_w, y)],
                ShapeStyle::from(&BLACK).stroke_width(1),
            ))
            .map_err(err)?;
        }
        // Dimension names down under the columns, thinned out when the cells are narrower
        // than the text is high.
        let every = (dim_px / cell_w + 1).max(1) as usize;
        for k in (0..dims).step_by(every) {
            let x = x0 + k as i32 * cell_w + (cell_w + dim_px) / 2;
            root.draw(&Text::new(
                report.dim_names[k].clone(),
                (x, top + panel_h + 4),
                dim_font.clone(),
            ))
            .map_err(err)?;
        }
    }
    // Colour bar.
    let bx = width as i32 - bar_w - 10;
    let steps = 100;
    for s in 0..steps {
        let t = 1.0 - s as f32 / steps as f32;
        let y = top + (s * panel_h.max(100)) / steps;
        let y1 = top + ((s + 1) * panel_h.max(100)) / steps;
        root.draw(&Rectangle::new(
            [(bx, y), (bx + 18, y1)],
            viridis(t).filled(),
        ))
        .map_err(err)?;
    }
    for (t, label) in [(1.0f32, "1.0"), (0.5, "0.5"), (0.0, "0.0")] {
        let y = top + ((1.0 - t) * panel_h.max(100) as f32) as i32 - 6;
        root.draw(&Text::new(label, (bx + 22, y), (FONT, 12).into_font()))
            .map_err(err)?;
    }
    let legend = if nmi_threshold {
        format!("red: > {}", c.delta)
    } else {
        "red: in D(a) (MI)".to_string()
    };
    // Right-aligned under the colour bar (about 6.5 px per character at 11 px).
    let lx = (width as i32 - 6 - 13 * legend.chars().count() as i32 / 2).min(bx);
    root.draw(&Text::new(
        legend,
        (lx, top + panel_h.max(100) + 10),
        (FONT, 11).into_font(),
    ))
    .map_err(err)?;
    root.present()
        .map_err(|e| err!("writing {}: {e}", path.display()))?;
    Ok(())
}
