//! `isa explain`: why each agent was paid. One greedy episode of a run's goal-conditioned
//! policy as a per-step credit log (each agent's action, whether it can move the common scope
//! D^c, and the common and special parts of its Equation (4) reward: the paper's Fig. 4d),
//! and a picture of the episode's goal decomposed into the agents' goal segments (Fig. 3).

use std::path::Path;

use crate::error::{bail, Context, Result};
use isa_core::env::MultiAgentEnv;
use isa_core::goal::{goal_filled, goal_reward};
use isa_core::scope::DimSet;
use plotters::prelude::*;
use serde::Serialize;

use crate::config::{Ablation, SuccessCredit, TrainConfig};
use crate::eval::{greedy_actions, load, Loaded};
use crate::export::Which;
use crate::heatmap::register_fonts;
use crate::input::agent_input;
use crate::task::action_names;

/// One agent's step in the log.
#[derive(Debug, Clone, Serialize)]
pub struct AgentStep {
    /// Step of the episode.
    pub step: usize,
    /// The agent.
    pub agent: usize,
    /// Its action's name.
    pub action: String,
    /// Whether the action can move D^c (D(a) ∩ D^c ≠ ∅): the gate of R^c.
    pub touches_common: bool,
    /// R^c_i paid (0 when gated).
    pub common: f32,
    /// alpha_1 · R^(i-c)_i.
    pub special: f32,
    /// R_i, the credit.
    pub credit: f32,
    /// Whether R^c_i was withheld by the gate.
    pub gated: bool,
}

/// A whole explained episode.
#[derive(Debug, Clone, Serialize)]
pub struct Explanation {
    /// The task.
    pub task: String,
    /// The success state the episode's goal was.
    pub goal: Vec<f32>,
    /// Names of the state dimensions.
    pub dim_names: Vec<String>,
    /// D^c.
    pub d_c: Vec<usize>,
    /// D^(i-c) per agent.
    pub d_special: Vec<Vec<usize>>,
    /// Every agent's every step.
    pub steps: Vec<AgentStep>,
    /// The team reward of each step.
    pub team_rewards: Vec<f32>,
    /// Whether the episode succeeded.
    pub success: bool,
}

fn set(dims: &[usize]) -> Result<DimSet> {
    DimSet::from_dims(dims).context("a scope dimension")
}

/// One greedy episode of run `run`'s goal-conditioned policy, the goal drawn as `isa eval`
/// draws the first one with `seed`, explained.
pub fn explain(run: &Path, seed: u64) -> Result<Explanation> {
    let Loaded {
        scopes,
        mut env,
        learner,
        goals,
        width,
    } = load(run, Which::Goal)?;
    let n = scopes.d_special.len();
    let cfg = TrainConfig::from_file(&scopes.task, &run.join("config.toml"))?;
    if cfg.ablation == Ablation::IndividualGoal {
        bail!(
            "{} is the individual-goal ablation: its agents were paid the distance change on \
             the whole g_i, which has no common and special parts to show",
            run.display()
        );
    }
    // "w/o Eq. 4" pays the common part whatever the action.
    let ungated = cfg.ablation == Ablation::NoEq4;
    let d_action: Vec<Vec<DimSet>> = scopes
        .d_action
        .iter()
        .map(|agent| agent.iter().map(|a| set(a)).collect::<Result<Vec<_>>>())
        .collect::<Result<_>>()?;
    let d_c = set(&scopes.d_c)?;
    let d_s: Vec<DimSet> = scopes
        .d_special
        .iter()
        .map(|d| set(d))
        .collect::<Result<_>>()?;
    let mut rng = isa_core::rng::Rng::new(seed);
    let g = goals[rng.below(goals.len() as u32) as usize].clone();
    let agent_goals = scopes.agent_goals(&g);
    let mut proj = vec![0.0f32; g.len()];
    let k = d_c.project(&g, &mut proj)?;
    let goal_common = proj[..k].to_vec();
    let goal_special: Vec<Vec<f32>> = d_s
        .iter()
        .map(|d| {
            let k = d.project(&g, &mut proj)?;
            Ok(proj[..k].to_vec())
        })
        .collect::<Result<_>>()?;

    env.reset(0);
    let a_n = env.n_actions();
    let names = action_names(&scopes.task, a_n);
    let mut prev = vec![None; n];
    let mut h = learner.actor.zero_hidden(n)?;
    let (mut state, mut next) = (vec![0.0; env.state_dim()], vec![0.0; env.state_dim()]);
    let (mut steps, mut team_rewards) = (Vec::new(), Vec::new());
    let mut success = false;
    let mut filled = vec![0.0f32; state.len()];
    let mut t = 0;
    while !env.is_done() {
        let mut x = Vec::with_capacity(n * width);
        for (i, goal) in agent_goals.iter().enumerate() {
            agent_input(&env, i, prev[i], Some(goal), &mut x)?;
        }
        let xt = candle_core::Tensor::from_vec(x, (n, width), learner.device())?;
        let (logits, h_new) = learner.actor.step(&xt, &h)?;
        h = h_new;
        let acts = greedy_actions(&env, &logits.to_vec2::<f32>()?);
        env.write_state(&mut state)?;
        let out = env.step(&acts)?;
        env.write_state(&mut next)?;
        let reached = out.done && out.success && cfg.success_credit == SuccessCredit::Reached;
        for i in 0..n {
            prev[i] = Some(acts[i]);
            let a = acts[i] as usize;
            let touches = d_action[i].get(a).is_some_and(|d| d.intersects(&d_c));
            let r = if scopes.d_i[i].is_empty() {
                None // a dummy agent earns no credit
            } else {
                if reached {
                    goal_filled(
                        &next,
                        &d_c,
                        &goal_common,
                        &d_s[i],
                        &goal_special[i],
                        &mut filled,
                    )?;
                }
                Some(goal_reward(
                    &state,
                    if reached { &filled } else { &next },
                    &goal_common,
                    &goal_special[i],
                    &d_c,
                    &d_s[i],
                    touches || ungated,
                    cfg.alpha_1,
                    cfg.hamming_lambda,
                )?)
            };
            steps.push(AgentStep {
                step: t,
                agent: i,
                action: names.get(a).cloned().unwrap_or_else(|| "?".to_string()),
                touches_common: touches,
                common: r.map_or(0.0, |r| r.common),
                special: r.map_or(0.0, |r| r.special),
                credit: r.map_or(0.0, |r| r.total),
                gated: r.is_some_and(|r| r.gated),
            });
        }
        team_rewards.push(out.reward);
        success |= out.success;
        t += 1;
    }
    Ok(Explanation {
        task: scopes.task.name().to_string(),
        goal: g,
        dim_names: scopes.dim_names.clone(),
        d_c: scopes.d_c.clone(),
        d_special: scopes.d_special.clone(),
        steps,
        team_rewards,
        success,
    })
}

/// Draws the goal decomposed into the agents' segments into the PNG `path`: one row per
/// agent, one column per state dimension; D^c blue (every agent's), D^(i-c) orange (the
/// agent's own), each cell with the goal's value.
pub fn draw_goal(e: &Explanation, path: &Path) -> Result<()> {
    crate::atomic::write_picture(path, |file| draw_goal_into(e, file, path))
}

/// [`draw_goal`] into `file` (`path` names the picture in errors).
fn draw_goal_into(e: &Explanation, file: &Path, path: &Path) -> Result<()> {
    register_fonts();
    let (n, dims) = (e.d_special.len(), e.goal.len());
    if n == 0 || dims == 0 {
        bail!("nothing to draw");
    }
    let cell = 44i32;
    let title = format!(
        "{}: the goal state decomposed into the agents' goals (blue D^c, orange D^(i-c))",
        e.task
    );
    // Dimension names run down above their columns; room for the longest, and for the title.
    let longest = e.dim_names.iter().map(|s| s.chars().count()).max();
    let (left, top) = (70i32, 48 + 8 * longest.unwrap_or(0) as i32);
    let title_w = 10 * title.chars().count() as i32;
    let w = (left + cell * dims as i32 + 20).max(title_w + 20);
    let h = top + cell * n as i32 + 20;
    crate::heatmap::create_picture(file, path)?;
    let root = BitMapBackend::new(file, (w as u32, h as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(title, (10, 10), ("sans-serif", 18).into_font()))?;
    let common = RGBColor(120, 170, 220);
    let special = RGBColor(250, 180, 110);
    let label_font = ("sans-serif", 13)
        .into_font()
        .transform(FontTransform::Rotate90);
    for (j, name) in e.dim_names.iter().enumerate().take(dims) {
        let x = left + cell * j as i32 + cell / 2 + 7;
        root.draw(&Text::new(name.clone(), (x, 42), label_font.clone()))?;
    }
    for i in 0..n {
        let y = top + cell * i as i32;
        root.draw(&Text::new(
            format!("agent {i}"),
            (6, y + cell / 2 - 7),
            ("sans-serif", 14).into_font(),
        ))?;
        for j in 0..dims {
            let x = left + cell * j as i32;
            let fill = if e.d_c.contains(&j) {
                common
            } else if e.d_special[i].contains(&j) {
                special
            } else {
                RGBColor(245, 245, 245)
            };
            root.draw(&Rectangle::new(
                [(x, y), (x + cell - 2, y + cell - 2)],
                fill.filled(),
            ))?;
            if fill != RGBColor(245, 245, 245) {
                root.draw(&Text::new(
                    short(e.goal[j]),
                    (x + 4, y + cell / 2 - 8),
                    ("sans-serif", 13).into_font(),
                ))?;
            }
        }
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// A goal value in a cell: whole numbers as they are, others to two decimals.
fn short(v: f32) -> String {
    if v.fract() == 0.0 && v.abs() < 1e6 {
        format!("{}", v + 0.0)
    } else {
        format!("{v:.2}")
    }
}
