//! `isa render`: one skirmish episode drawn, as an animated GIF or a PNG strip.
//!
//! The episode is played by a trained run's saved policy (greedy, goals drawn as `isa eval`
//! draws them) or, without a run, by uniformly random available actions. Each frame shows the
//! map after one agent step (the square of the 32 x 32 map the units move in, the same in
//! every frame): allies blue, enemies red, each unit a disc of its size
//! with its hit points (green) and shields (cyan) above it, a line from every unit to the one
//! it is attacking, dead units as grey crosses, and the step, the living units and the
//! outcome in the header.

use std::path::{Path, PathBuf};

use crate::error::{bail, err, Context, Error, Result};
use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::skirmish::{Skirmish, Unit};
use isa_core::task::{Task, TaskId};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;

use crate::eval::{greedy_actions, load};
use crate::export::Which;
use crate::heatmap::register_fonts;
use crate::input::agent_input;
use crate::task::{make_task, TaskSpec};

/// What `isa render` is asked to draw.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// The skirmish scenario (a built-in one or a file); `None`: the run's, or `3m` without
    /// a run. Given with a run, it must be the run's.
    pub task: Option<TaskSpec>,
    /// A trained run whose saved policy plays (random actions without one).
    pub run: Option<PathBuf>,
    /// Which of the run's policies.
    pub policy: Which,
    /// Seed of the episode (its reset, the goal draw, the random actions).
    pub seed: u64,
    /// `.gif`: an animation, one frame per step; `.png`: a strip of `strip` frames.
    pub out: PathBuf,
    /// Milliseconds per frame of the GIF, [`FRAME_MS`].
    pub frame_ms: u32,
    /// Frames of the PNG strip, evenly spaced from the first to the last.
    pub strip: usize,
}

/// What was drawn.
#[derive(Debug, Clone, Serialize)]
pub struct Rendered {
    /// The task drawn (a scenario file's `name`).
    pub task: String,
    /// Who played: `random` or the policy file.
    pub player: String,
    /// Agent steps of the episode.
    pub steps: usize,
    /// Frames written.
    pub frames: usize,
    /// Whether every enemy died.
    pub won: bool,
    /// Living allies and enemies at the end.
    pub alive: (usize, usize),
    /// The team return.
    pub team_return: f32,
}

/// One frame: the battle after `step` agent steps.
struct Frame {
    battle: Skirmish,
    step: usize,
    reward: f32,
}

/// The frame times a GIF can hold: its delay is a `u16` of centiseconds (10 ms to 655.35 s;
/// more wrapped round, 655,360 ms to a delay of 0).
pub const FRAME_MS: std::ops::RangeInclusive<u32> = 10..=655_350;

/// Plays one episode as `opts` says and draws it into `opts.out`.
pub fn render(opts: &RenderOptions) -> Result<Rendered> {
    if !FRAME_MS.contains(&opts.frame_ms) {
        bail!(
            "--frame-ms {}: a GIF frame lasts {} to {} ms (its delay is 1 to 65,535 centiseconds)",
            opts.frame_ms,
            FRAME_MS.start(),
            FRAME_MS.end()
        );
    }
    let ext = opts
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("gif" | "png")) {
        bail!(
            "--out {}: name a .gif (an animation) or a .png (a strip of frames)",
            opts.out.display()
        );
    }
    let task = task_of(opts)?;
    let (frames, player) = play(opts, &task)?;
    let last = frames.last().ok_or_else(|| err!("no frame"))?;
    let info = last.battle.info();
    let team_return = frames.iter().map(|f| f.reward).sum();
    let title = format!("{} ({player}, seed {})", task.name(), opts.seed);
    let written = match ext.as_deref() {
        Some("gif") => draw_gif(&frames, &title, opts.frame_ms, &opts.out)?,
        _ => draw_strip(&frames, &title, opts.strip, &opts.out)?,
    };
    Ok(Rendered {
        task: task.name().to_string(),
        player,
        steps: last.step,
        frames: written,
        won: info.battle_won,
        alive: (info.allies_alive, info.enemies_alive),
        team_return,
    })
}

fn skirmish(env: &Task) -> Result<&Skirmish> {
    match env {
        Task::Skirmish(s) => Ok(s),
        Task::Grid(_) => bail!("isa render draws skirmish episodes"),
    }
}

/// The task `opts` draw: the run's (checked against `opts.task` when both are given), else
/// `opts.task`, else `3m`.
pub fn task_of(opts: &RenderOptions) -> Result<TaskSpec> {
    match (&opts.run, &opts.task) {
        (Some(run), given) => {
            let recorded = crate::export::RunScopes::read(run)?.task;
            if let Some(given) = given {
                recorded.check_same(given, &run.display().to_string())?;
            }
            Ok(recorded)
        }
        (None, Some(task)) => Ok(task.clone()),
        (None, None) => Ok(TaskId::M3.into()),
    }
}

/// The episode's frames (the start, then one per step) and who played it.
fn play(opts: &RenderOptions, task: &TaskSpec) -> Result<(Vec<Frame>, String)> {
    if !task.is_skirmish() {
        bail!(
            "isa render draws skirmish episodes (3m, 2s_vs_1sc, 8m, 8m_vs_9m, 10m_vs_11m or a \
             scenario file); {} is a grid task",
            task.name()
        );
    }
    let mut rng = Rng::new(opts.seed);
    let (mut env, player, policy) = match &opts.run {
        None => (make_task(task, None)?, "random".to_string(), None),
        Some(run) => {
            let loaded = load(run, opts.policy)?;
            let goals = if opts.policy.with_goal() {
                let g = &loaded.goals[rng.below(loaded.goals.len() as u32) as usize];
                Some(loaded.scopes.agent_goals(g))
            } else {
                None
            };
            let player = format!("{} policy of {}", opts.policy.file(), run.display());
            let env = make_task(task, None)?;
            (env, player, Some((loaded, goals)))
        }
    };
    env.reset(opts.seed);
    let n = env.n_agents();
    let mut frames = vec![Frame {
        battle: skirmish(&env)?.clone(),
        step: 0,
        reward: 0.0,
    }];
    let mut prev = vec![None; n];
    let mut hidden = match &policy {
        Some((loaded, _)) => Some(loaded.learner.actor.zero_hidden(n)?),
        None => None,
    };
    while !env.is_done() {
        let actions: Vec<u8> = match (&policy, &mut hidden) {
            (Some((loaded, goals)), Some(h)) => {
                let mut x = Vec::with_capacity(n * loaded.width);
                for (i, &p) in prev.iter().enumerate() {
                    let goal = goals.as_ref().map(|g| g[i].as_slice());
                    agent_input(&env, i, p, goal, &mut x)?;
                }
                let xt =
                    candle_core::Tensor::from_vec(x, (n, loaded.width), loaded.learner.device())?;
                let (logits, h_new) = loaded.learner.actor.step(&xt, h)?;
                *h = h_new;
                greedy_actions(&env, &logits.to_vec2::<f32>()?)
            }
            _ => (0..n)
                .map(|i| env.avail_actions(i).sample(&mut rng))
                .collect(),
        };
        let out = env.step(&actions).context("stepping the episode")?;
        for (p, &a) in prev.iter_mut().zip(&actions) {
            *p = Some(a);
        }
        frames.push(Frame {
            battle: skirmish(&env)?.clone(),
            step: env.steps(),
            reward: out.reward,
        });
    }
    Ok((frames, player))
}

const ALLY: RGBColor = RGBColor(40, 110, 200);
const ENEMY: RGBColor = RGBColor(205, 50, 45);
const DEAD: RGBColor = RGBColor(150, 150, 150);
/// Panel size in pixels: a header, then the map.
const PANEL: (u32, u32) = (420, 460);
const HEADER: i32 = 40;

/// The square of the map the episode happens in: every unit's position over every frame with
/// a margin of 3, within the 32 x 32 map, as `(x0, y0, side)`.
fn view(frames: &[Frame]) -> (f32, f32, f32) {
    let (mut lo, mut hi) = (
        (f32::INFINITY, f32::INFINITY),
        (f32::NEG_INFINITY, f32::NEG_INFINITY),
    );
    for u in frames
        .iter()
        .flat_map(|f| f.battle.allies().iter().chain(f.battle.enemies()))
    {
        let (x, y) = u.position();
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    if !(lo.0.is_finite() && hi.0.is_finite()) {
        return (0.0, 0.0, 32.0);
    }
    let side = ((hi.0 - lo.0).max(hi.1 - lo.1) + 6.0).clamp(8.0, 32.0);
    let centre = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let start = |c: f32| (c - side / 2.0).clamp(0.0, 32.0 - side);
    (start(centre.0), start(centre.1), side)
}

/// Draws one frame into `area` (a panel of [`PANEL`]), showing the map square `view`.
fn draw_frame(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    f: &Frame,
    limit: usize,
    view: (f32, f32, f32),
) -> Result<()> {
    area.fill(&WHITE)?;
    let info = f.battle.info();
    let status = if info.battle_won {
        "won"
    } else if info.allies_alive == 0 {
        "lost"
    } else if f.step >= limit {
        "time-out"
    } else {
        ""
    };
    area.draw(&Text::new(
        format!(
            "step {}/{limit}   allies {}   enemies {}   {status}",
            f.step, info.allies_alive, info.enemies_alive
        ),
        (10, 12),
        ("sans-serif", 16).into_font(),
    ))?;
    let (w, h) = (PANEL.0 as i32, PANEL.1 as i32);
    let side = (w - 20).min(h - HEADER - 10);
    let (vx, vy, vside) = view;
    let scale = side as f32 / vside;
    let (ox, oy) = (10, HEADER);
    // Map y grows upwards (north is +y): the picture's rows grow downwards.
    let px = |x: f32, y: f32| -> (i32, i32) {
        (
            ox + ((x - vx) * scale).round() as i32,
            oy + side - ((y - vy) * scale).round() as i32,
        )
    };
    area.draw(&Rectangle::new(
        [(ox, oy), (ox + side, oy + side)],
        RGBColor(246, 244, 238).filled(),
    ))?;
    area.draw(&Rectangle::new(
        [(ox, oy), (ox + side, oy + side)],
        BLACK.stroke_width(1),
    ))?;
    let (allies, enemies) = (f.battle.allies(), f.battle.enemies());
    // Attack lines first, so that units sit on top of them.
    for (units, foes, colour) in [(allies, enemies, ALLY), (enemies, allies, ENEMY)] {
        for u in units.iter().filter(|u| u.is_alive()) {
            if let Some(t) = u
                .target()
                .and_then(|j| foes.get(j))
                .filter(|t| t.is_alive())
            {
                let (a, b) = (u.position(), t.position());
                area.draw(&PathElement::new(
                    vec![px(a.0, a.1), px(b.0, b.1)],
                    colour.mix(0.6).stroke_width(2),
                ))?;
            }
        }
    }
    for (units, colour, tag) in [(allies, ALLY, "a"), (enemies, ENEMY, "e")] {
        for (k, u) in units.iter().enumerate() {
            draw_unit(area, u, px, scale, colour, &format!("{tag}{k}"))?;
        }
    }
    Ok(())
}

fn draw_unit(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    u: &Unit,
    px: impl Fn(f32, f32) -> (i32, i32),
    scale: f32,
    colour: RGBColor,
    label: &str,
) -> Result<()> {
    let (x, y) = u.position();
    let (cx, cy) = px(x, y);
    let s = u.kind().stats();
    let r = ((s.size / 2.0) * scale).max(3.0).round() as i32;
    if !u.is_alive() {
        let d = r.max(4);
        for (a, b) in [((-d, -d), (d, d)), ((-d, d), (d, -d))] {
            area.draw(&PathElement::new(
                vec![(cx + a.0, cy + a.1), (cx + b.0, cy + b.1)],
                DEAD.stroke_width(2),
            ))?;
        }
        return Ok(());
    }
    area.draw(&Circle::new((cx, cy), r, colour.filled()))?;
    area.draw(&Circle::new((cx, cy), r, BLACK.stroke_width(1)))?;
    // Bars above the unit: hit points, then shields.
    let bar_w = (2 * r).max(18);
    let mut top = cy - r - 6;
    let mut bar = |frac: f32, fill: RGBColor| -> Result<()> {
        let (l, rgt) = (cx - bar_w / 2, cx + bar_w / 2);
        area.draw(&Rectangle::new(
            [(l, top), (rgt, top + 3)],
            RGBColor(60, 60, 60).filled(),
        ))?;
        let filled = l + ((bar_w as f32) * frac.clamp(0.0, 1.0)).round() as i32;
        area.draw(&Rectangle::new(
            [(l, top), (filled, top + 3)],
            fill.filled(),
        ))?;
        top -= 5;
        Ok(())
    };
    bar(u.hp() / s.hp, RGBColor(60, 190, 70))?;
    if s.has_shield() {
        bar(u.shield() / s.shield, RGBColor(60, 200, 220))?;
    }
    area.draw(&Text::new(
        label.to_string(),
        (cx + r + 2, cy - 4),
        ("sans-serif", 12).into_font(),
    ))?;
    Ok(())
}

fn limit(frames: &[Frame]) -> usize {
    frames.first().map_or(0, |f| f.battle.episode_limit())
}

/// The animation: every frame, `frame_ms` apart (the last one held three times as long).
fn draw_gif(frames: &[Frame], title: &str, frame_ms: u32, path: &Path) -> Result<usize> {
    crate::atomic::write_picture(path, |file| {
        draw_gif_into(frames, title, frame_ms, file, path)
    })
}

/// [`draw_gif`] into `file` (`path` names the picture in errors).
fn draw_gif_into(
    frames: &[Frame],
    title: &str,
    frame_ms: u32,
    file: &Path,
    path: &Path,
) -> Result<usize> {
    register_fonts();
    crate::heatmap::create_picture(file, path)?;
    let root = BitMapBackend::gif(file, (PANEL.0, PANEL.1 + 24), frame_ms)
        .map_err(|e| Error::draw(&e))
        .with_context(|| format!("creating {}", path.display()))?
        .into_drawing_area();
    let (limit, view) = (limit(frames), view(frames));
    let mut last = frames.len();
    for (k, f) in frames.iter().enumerate() {
        let hold = if k + 1 == frames.len() { 3 } else { 1 };
        for _ in 0..hold {
            root.fill(&WHITE)?;
            root.draw(&Text::new(
                title.to_string(),
                (10, 6),
                ("sans-serif", 14).into_font(),
            ))?;
            let (_, panel) = root.split_vertically(24);
            draw_frame(&panel, f, limit, view)?;
            root.present()
                .with_context(|| format!("writing {}", path.display()))?;
        }
        last = k + 1;
    }
    Ok(last)
}

/// The strip: `count` frames evenly spaced from the first to the last, side by side.
fn draw_strip(frames: &[Frame], title: &str, count: usize, path: &Path) -> Result<usize> {
    crate::atomic::write_picture(path, |file| {
        draw_strip_into(frames, title, count, file, path)
    })
}

/// [`draw_strip`] into `file` (`path` names the picture in errors).
fn draw_strip_into(
    frames: &[Frame],
    title: &str,
    count: usize,
    file: &Path,
    path: &Path,
) -> Result<usize> {
    register_fonts();
    let count = count.clamp(1, frames.len());
    let picks: Vec<usize> = if count == 1 {
        vec![frames.len() - 1]
    } else {
        (0..count)
            .map(|k| k * (frames.len() - 1) / (count - 1))
            .collect()
    };
    let w = PANEL.0 * count as u32;
    crate::heatmap::create_picture(file, path)?;
    let root = BitMapBackend::new(file, (w, PANEL.1 + 30)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        title.to_string(),
        (10, 8),
        ("sans-serif", 16).into_font(),
    ))?;
    let (_, body) = root.split_vertically(30);
    let panels = body.split_evenly((1, count));
    let (limit, view) = (limit(frames), view(frames));
    for (panel, &k) in panels.iter().zip(&picks) {
        draw_frame(panel, &frames[k], limit, view)?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(count)
}
