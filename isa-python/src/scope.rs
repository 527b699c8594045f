//! The influence scope (ISA's step 1) of any environment's recorded interaction.
//!
//! Each agent's transitions `(s_t, a_t, s'_t)` become the rows of an isa-core
//! [`Rollout`]: consecutive transitions whose `s'_t` is the next `s_{t+1}` form one episode
//! (unless `dones[t]` ends it), and an episode's last `s'` is a row with no action, exactly
//! the rows `isa scope` collects. The scores are [`isa_core::mi::score_rollout`]'s, the sets
//! [`isa_core::scope::Scopes::from_scores`]'s, so the numbers are those of `isa scope` on
//! the same data.

use std::sync::Mutex;

use numpy::{PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use isa_core::mi::{
    score_rollout, ActionScore, JointHistogram, Rollout, ScoreConfig, ScoreKind, NO_ACTION,
};
use isa_core::scope::{DimSet, Scopes};

use crate::{isa_err, matrix};

/// Distinct contexts one agent's data may hold (as `isa scope`).
pub const MAX_CONTEXTS: usize = 512;
/// Distinct bins of one state dimension's change (as `isa scope`).
pub const MAX_BINS: usize = 512;
/// Actions per agent.
pub const MAX_ACTIONS: usize = 32;
/// Agents of a team.
pub const MAX_AGENTS: usize = 64;

type Histogram = JointHistogram<MAX_CONTEXTS, MAX_BINS, MAX_ACTIONS>;
type TeamScopes = Scopes<MAX_AGENTS, MAX_ACTIONS>;

/// The process's one histogram (32 MiB of zeros in a `static`, never on a stack).
static HISTOGRAM: Mutex<Histogram> = Mutex::new(Histogram::new());

/// One agent's rows in the layout of [`Rollout`].
#[derive(Default)]
struct Rows {
    states: Vec<f32>,
    actions: Vec<u8>,
    contexts: Vec<u16>,
    episodes: Vec<u32>,
}

/// Agent `agent`'s transitions as rollout rows; `actions[t] < 0` is a step that enters no
/// score (no choice was made), `contexts` are dense indices below [`MAX_CONTEXTS`].
fn rows_of(
    agent: usize,
    states: &PyReadonlyArray2<'_, f32>,
    next_states: &PyReadonlyArray2<'_, f32>,
    actions: &PyReadonlyArray1<'_, i64>,
    contexts: &PyReadonlyArray1<'_, i64>,
    dones: Option<&PyReadonlyArray1<'_, bool>>,
    n_actions: usize,
) -> PyResult<(usize, Rows)> {
    let (t_len, dims, s) = matrix("states", states)?;
    let (t_next, dims_next, s_next) = matrix("next_states", next_states)?;
    let a = actions.as_slice().map_err(isa_err)?;
    let c = contexts.as_slice().map_err(isa_err)?;
    let d = match dones {
        Some(d) => Some(d.as_slice().map_err(isa_err)?),
        None => None,
    };
    let who = format!("agent {agent}");
    if (t_next, dims_next) != (t_len, dims) {
        return Err(isa_err(format!(
            "{who}: next_states has shape ({t_next}, {dims_next}), states ({t_len}, {dims})"
        )));
    }
    for (what, len) in [("actions", a.len()), ("contexts", c.len())]
        .into_iter()
        .chain(d.map(|d| ("dones", d.len())))
    {
        if len != t_len {
            return Err(isa_err(format!(
                "{who}: {what} has {len} rows, states has {t_len}"
            )));
        }
    }
    if t_len == 0 || dims == 0 {
        return Err(isa_err(format!(
            "{who}: no transitions (states has shape ({t_len}, {dims}))"
        )));
    }
    let mut rows = Rows::default();
    let mut episode = 0u32;
    for t in 0..t_len {
        let action = match a[t] {
            v if v < 0 => NO_ACTION,
            v if (v as u64) < n_actions as u64 => v as u8,
            v => {
                return Err(isa_err(format!(
                    "{who}: actions[{t}] = {v} is out of range 0..{n_actions}"
                )))
            }
        };
        let context = match u16::try_from(c[t]) {
            Ok(k) if usize::from(k) < MAX_CONTEXTS => k,
            _ => {
                let msg = format!(
                    "{who}: context {} at row {t}; at most {MAX_CONTEXTS} contexts per agent",
                    c[t]
                );
                return Err(isa_err(msg));
            }
        };
        let s_t = &s[t * dims..(t + 1) * dims];
        let s_next_t = &s_next[t * dims..(t + 1) * dims];
        rows.states.extend_from_slice(s_t);
        rows.actions.push(action);
        rows.contexts.push(context);
        rows.episodes.push(episode);
        let chained = t + 1 < t_len && s_next_t == &s[(t + 1) * dims..(t + 2) * dims];
        let done = d.is_some_and(|d| d[t]);
        if d.is_some() && !done && !chained && t + 1 < t_len {
            return Err(isa_err(format!(
                "{who}: dones[{t}] is False but next_states[{t}] is not states[{}]",
                t + 1
            )));
        }
        if done || !chained {
            rows.states.extend_from_slice(s_next_t);
            rows.actions.push(NO_ACTION);
            rows.contexts.push(context);
            rows.episodes.push(episode);
            episode = episode.wrapping_add(1);
        }
    }
    Ok((dims, rows))
}

fn dims_of<const W: usize>(d: Option<&DimSet<W>>) -> Vec<usize> {
    d.map_or_else(Vec::new, |d| d.iter().collect())
}

/// Scores every agent's data and builds the sets: a dict with `scores` (the chosen kind),
/// `scores_conditioned`, `scores_pooled`, `scores_mi` (each `(n_agents, n_actions, dims)`
/// float32), `d_action`, `d_i`, `d_c`, `d_special`, `dummy_agents` and `transitions`.
///
/// `agents[i]` is `(states, next_states, actions, contexts, dones)` of agent i: float32
/// `(T_i, dims)` twice, int64 `(T_i,)` twice, and bool `(T_i,)` or `None`.
#[pyfunction]
#[allow(clippy::type_complexity)]
#[pyo3(signature = (agents, n_actions, w_bin, window, delta, scoring))]
pub fn score_agents<'py>(
    py: Python<'py>,
    agents: Vec<(
        PyReadonlyArray2<'py, f32>,
        PyReadonlyArray2<'py, f32>,
        PyReadonlyArray1<'py, i64>,
        PyReadonlyArray1<'py, i64>,
        Option<PyReadonlyArray1<'py, bool>>,
    )>,
    n_actions: usize,
    w_bin: f32,
    window: usize,
    delta: Option<f32>,
    scoring: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = ScoreKind::from_name(scoring).ok_or_else(|| {
        isa_err(format!(
            "scoring={scoring:?}; expected \"conditioned\", \"pooled\" or \"mi\""
        ))
    })?;
    let delta = delta.unwrap_or(kind.default_delta());
    if !(delta.is_finite() && delta >= 0.0) {
        return Err(isa_err(format!(
            "delta={delta}: the threshold must be a finite number >= 0"
        )));
    }
    if agents.is_empty() || agents.len() > MAX_AGENTS {
        return Err(isa_err(format!(
            "{} agents; between 1 and {MAX_AGENTS} are supported",
            agents.len()
        )));
    }
    if n_actions == 0 || n_actions > MAX_ACTIONS {
        return Err(isa_err(format!(
            "n_actions={n_actions}; between 1 and {MAX_ACTIONS} are supported"
        )));
    }
    let mut dims = None;
    let mut scores: Vec<ActionScore> = Vec::new();
    let mut transitions = Vec::with_capacity(agents.len());
    {
        // A panic while the lock was held leaves nothing half-done: every use clears it.
        let mut hist = HISTOGRAM
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        for (i, (s, s_next, a, c, d)) in agents.iter().enumerate() {
            let (k, rows) = rows_of(i, s, s_next, a, c, d.as_ref(), n_actions)?;
            if *dims.get_or_insert(k) != k {
                return Err(isa_err(format!(
                    "agent {i}: states have {k} dimensions, agent 0's {}",
                    dims.unwrap_or(0)
                )));
            }
            let rollout = Rollout::new_checked(
                k,
                &rows.states,
                &rows.actions,
                &rows.contexts,
                &rows.episodes,
            )
            .map_err(|e| isa_err(format!("agent {i}: {e}")))?;
            let cfg = ScoreConfig {
                w_bin,
                windows: window,
                n_actions,
            };
            let mut out = vec![ActionScore::default(); n_actions * k];
            score_rollout(&rollout, &cfg, &mut hist, &mut out)
                .map_err(|e| isa_err(format!("scoring agent {i}: {e}")))?;
            scores.extend_from_slice(&out);
            transitions.push(a.as_array().len());
        }
    }
    let dims = dims.unwrap_or(0);
    let n = agents.len();
    let flat: Vec<f32> = scores.iter().map(|s| s.get(kind)).collect();
    let scopes =
        Box::new(TeamScopes::from_scores(n, n_actions, dims, &flat, delta).map_err(isa_err)?);
    let table = |f: fn(&ActionScore) -> f32| -> PyResult<Bound<'py, PyArray3<f32>>> {
        let v: Vec<f32> = scores.iter().map(f).collect();
        numpy::PyArray1::from_vec(py, v).reshape([n, n_actions, dims])
    };
    let out = PyDict::new(py);
    out.set_item(
        "scores",
        numpy::PyArray1::from_vec(py, flat).reshape([n, n_actions, dims])?,
    )?;
    out.set_item("scores_conditioned", table(|s| s.conditioned)?)?;
    out.set_item("scores_pooled", table(|s| s.pooled)?)?;
    out.set_item("scores_mi", table(|s| s.conditional_mi)?)?;
    let d_action: Vec<Vec<Vec<usize>>> = (0..n)
        .map(|i| {
            (0..n_actions)
                .map(|a| dims_of(scopes.d_action(i, a)))
                .collect()
        })
        .collect();
    out.set_item("d_action", d_action)?;
    out.set_item(
        "d_i",
        (0..n).map(|i| dims_of(scopes.d_i(i))).collect::<Vec<_>>(),
    )?;
    out.set_item("d_c", dims_of(Some(scopes.d_c())))?;
    out.set_item(
        "d_special",
        (0..n)
            .map(|i| dims_of(scopes.d_special(i)))
            .collect::<Vec<_>>(),
    )?;
    out.set_item(
        "dummy_agents",
        (0..n).filter(|&i| scopes.is_dummy(i)).collect::<Vec<_>>(),
    )?;
    out.set_item("transitions", transitions)?;
    out.set_item("delta", delta)?;
    out.set_item("scoring", kind.name())?;
    Ok(out)
}
