//! `isa.Policy`: an exported `.isa` policy file deciding in Python, one recurrent state per
//! agent, through isa-core's forward pass (the same decisions as `firmware-sim`'s nodes):
//! the f32 network of format versions 1, 2 and 4, or the int8 one of versions 3 and 5
//! (`isa export --quantize int8`, [`isa_core::policy::quant`]).

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use isa_core::env::ActionMask;
use isa_core::policy::quant::{quantize_value, QAgentState, QRow, QuantFile, QuantRef};
use isa_core::policy::{
    is_quant_version, AgentState, PolicyFile, PolicyHeader, PolicyKind, PolicyRef,
};
use isa_core::rng::Rng;

use crate::{isa_err, matrix};

/// The largest hidden size a loaded policy may have.
pub const MAX_HIDDEN: usize = 512;

/// The network of a file and each agent's recurrent state.
enum Net {
    /// Format versions 1 and 2.
    F32 {
        weights: Vec<f32>,
        states: Vec<AgentState<MAX_HIDDEN>>,
        input: Vec<f32>,
    },
    /// Format version 3: integer rows and weights, each input column's scale.
    Int8 {
        rows: Vec<QRow>,
        weights: Vec<i8>,
        scales: Vec<f32>,
        states: Vec<QAgentState<MAX_HIDDEN>>,
        input: Vec<i8>,
        obs: Vec<i8>,
        goal: Vec<i8>,
    },
}

/// A validated policy file and each agent's recurrent state.
#[pyclass(module = "isa._isa")]
pub struct Policy {
    bytes: Vec<u8>,
    header: PolicyHeader,
    net: Net,
    logits: Vec<f32>,
    rng: Rng,
}

/// Whether `bytes` claim an int8 format version (3, or 5 for a scenario file's policy; the
/// parsers check everything else).
fn is_quantised(bytes: &[u8]) -> bool {
    bytes.len() >= 10 && is_quant_version(u16::from_le_bytes([bytes[8], bytes[9]]))
}

impl Policy {
    fn from_vec(bytes: Vec<u8>, seed: u64) -> PyResult<Self> {
        let (header, net) = if is_quantised(&bytes) {
            let file = QuantFile::parse(&bytes).map_err(isa_err)?;
            let h = *file.header();
            let net = Net::Int8 {
                rows: file.rows().collect(),
                weights: file.weights().collect(),
                scales: (0..h.input).map(|j| file.input_scale(j)).collect(),
                states: vec![QAgentState::default(); h.n_agents],
                input: vec![0; h.input],
                obs: vec![0; h.obs_dim],
                goal: vec![0; h.goal_len],
            };
            (h, net)
        } else {
            let file = PolicyFile::parse(&bytes).map_err(isa_err)?;
            let h = *file.header();
            let net = Net::F32 {
                weights: file.weights().collect(),
                states: vec![AgentState::default(); h.n_agents],
                input: vec![0.0; h.input],
            };
            (h, net)
        };
        if header.hidden > MAX_HIDDEN {
            return Err(isa_err(format!(
                "policy hidden size {} is above this build's {MAX_HIDDEN}",
                header.hidden
            )));
        }
        Ok(Policy {
            header,
            net,
            logits: vec![0.0; header.n_actions],
            rng: Rng::new(seed),
            bytes,
        })
    }

    /// Stored goal `k` of the file, and agent `agent`'s individual goal of `state`.
    fn goal_of(&self, k: usize, out: &mut [f32]) -> PyResult<()> {
        match self.net {
            Net::F32 { .. } => PolicyFile::parse(&self.bytes).and_then(|f| f.goal(k, out)),
            Net::Int8 { .. } => QuantFile::parse(&self.bytes).and_then(|f| f.goal(k, out)),
        }
        .map_err(isa_err)
    }

    fn individual_goal_of(&self, agent: usize, state: &[f32], out: &mut [f32]) -> PyResult<()> {
        match self.net {
            Net::F32 { .. } => {
                PolicyFile::parse(&self.bytes).and_then(|f| f.individual_goal(agent, state, out))
            }
            Net::Int8 { .. } => {
                QuantFile::parse(&self.bytes).and_then(|f| f.individual_goal(agent, state, out))
            }
        }
        .map_err(isa_err)
    }

    /// Agent `i`'s decision on `obs` and `goal` (its rows), greedy or sampled.
    fn decide(
        &mut self,
        i: usize,
        obs: &[f32],
        goal: &[f32],
        avail: ActionMask,
        greedy: bool,
    ) -> PyResult<u8> {
        let h = self.header;
        match &mut self.net {
            Net::F32 {
                weights,
                states,
                input,
            } => {
                let policy: PolicyRef<'_, MAX_HIDDEN> =
                    PolicyRef::new(h, weights).map_err(isa_err)?;
                policy
                    .write_input(i, &states[i], obs, goal, input)
                    .map_err(isa_err)?;
                let rng = if greedy { None } else { Some(&mut self.rng) };
                policy
                    .act(&mut states[i], input, avail, rng)
                    .map_err(isa_err)
            }
            Net::Int8 {
                rows,
                weights,
                scales,
                states,
                input,
                obs: oq,
                goal: gq,
            } => {
                if !greedy {
                    return Err(isa_err(
                        "an int8 policy decides greedily only (greedy=False needs an f32 file)",
                    ));
                }
                let goal_at = h.obs_dim + h.n_actions + h.n_agents;
                for (j, (q, &v)) in oq.iter_mut().zip(obs).enumerate() {
                    *q = quantize_value(v, scales[j]);
                }
                let gq = &mut gq[..goal.len()];
                for (j, (q, &v)) in gq.iter_mut().zip(goal).enumerate() {
                    *q = quantize_value(v, scales.get(goal_at + j).copied().unwrap_or(0.0));
                }
                let policy: QuantRef<'_, MAX_HIDDEN> =
                    QuantRef::new(h, rows, weights).map_err(isa_err)?;
                policy
                    .write_input(i, &states[i], oq, gq, input)
                    .map_err(isa_err)?;
                policy.act(&mut states[i], input, avail).map_err(isa_err)
            }
        }
    }
}

#[pymethods]
impl Policy {
    /// Reads and validates a `.isa` file (`isa export`'s output); `seed` seeds the sampling
    /// of `act(..., greedy=False)`.
    #[staticmethod]
    #[pyo3(signature = (path, seed=0))]
    fn load(path: std::path::PathBuf, seed: u64) -> PyResult<Self> {
        let bytes = std::fs::read(&path)
            .map_err(|e| isa_err(format!("reading {}: {e}", path.display())))?;
        Self::from_vec(bytes, seed).map_err(|e| isa_err(format!("{}: {e}", path.display())))
    }

    /// A policy from the bytes of a `.isa` file.
    #[staticmethod]
    #[pyo3(signature = (data, seed=0))]
    fn from_bytes(data: Vec<u8>, seed: u64) -> PyResult<Self> {
        Self::from_vec(data, seed)
    }

    /// Back to the start of an episode: every agent's hidden state zero, no previous action.
    fn reset(&mut self) {
        match &mut self.net {
            Net::F32 { states, .. } => states.iter_mut().for_each(AgentState::reset),
            Net::Int8 { states, .. } => states.iter_mut().for_each(QAgentState::reset),
        }
    }

    /// One decision of every agent: `obs` `(n_agents, obs_dim)` float32, `goal`
    /// `(n_agents, goal_len)` float32 (each agent's individual goal; `None` for the
    /// exploration policy), `mask` `(n_agents, n_actions)` int8 (nonzero = available;
    /// `None` = all available). Returns the actions, `(n_agents,)` int64: greedy, or
    /// sampled from the softmax with `greedy=False`. Each agent's recurrent state advances.
    #[pyo3(signature = (obs, goal=None, mask=None, greedy=true))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        goal: Option<PyReadonlyArray2<'py, f32>>,
        mask: Option<PyReadonlyArray2<'py, i8>>,
        greedy: bool,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let h = self.header;
        let (n, o) = (h.n_agents, h.obs_dim);
        let (rows, cols, obs) = matrix("obs", &obs)?;
        if (rows, cols) != (n, o) {
            return Err(isa_err(format!(
                "obs has shape ({rows}, {cols}), expected ({n}, {o})"
            )));
        }
        let g = match h.kind {
            PolicyKind::Exploration => 0,
            PolicyKind::GoalConditioned => h.goal_len,
        };
        let goal = match (&goal, h.kind) {
            (Some(goal), _) => {
                let (rows, cols, data) = matrix("goal", goal)?;
                if (rows, cols) != (n, g) {
                    return Err(isa_err(format!(
                        "goal has shape ({rows}, {cols}), expected ({n}, {g})"
                    )));
                }
                data
            }
            (None, PolicyKind::Exploration) => &[][..],
            (None, PolicyKind::GoalConditioned) => {
                return Err(isa_err(format!(
                    "this goal-conditioned policy needs goal of shape ({n}, {g}) \
                     (individual_goals(state) of a goal state)"
                )))
            }
        };
        let masks: Vec<ActionMask> = match &mask {
            None => vec![ActionMask::all(h.n_actions); n],
            Some(m) => {
                let shape = m.shape();
                if shape != [n, h.n_actions] {
                    return Err(isa_err(format!(
                        "mask has shape {shape:?}, expected ({n}, {})",
                        h.n_actions
                    )));
                }
                let data = m
                    .as_slice()
                    .map_err(|_| isa_err("mask must be C-contiguous"))?;
                data.chunks_exact(h.n_actions.max(1))
                    .map(|row| {
                        ActionMask(
                            row.iter()
                                .enumerate()
                                .fold(0, |acc, (a, &v)| acc | (u32::from(v != 0) << a)),
                        )
                    })
                    .collect()
            }
        };
        let mut actions = Vec::with_capacity(n);
        for (i, &avail) in masks.iter().enumerate() {
            if avail.is_empty() {
                return Err(isa_err(format!("agent {i} has no available action")));
            }
            let a = self.decide(
                i,
                &obs[i * o..(i + 1) * o],
                &goal[i * g..(i + 1) * g],
                avail,
                greedy,
            )?;
            actions.push(i64::from(a));
        }
        Ok(PyArray1::from_vec(py, actions))
    }

    /// The action logits of agent `agent` for `obs` and `goal`, without advancing its state
    /// (an f32 policy; an int8 one's logits are integers inside its forward pass).
    #[pyo3(signature = (agent, obs, goal=None))]
    fn logits<'py>(
        &mut self,
        py: Python<'py>,
        agent: usize,
        obs: Vec<f32>,
        goal: Option<Vec<f32>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let Net::F32 {
            weights,
            states,
            input,
        } = &mut self.net
        else {
            return Err(isa_err(
                "logits() reads f32 policies; this file is int8 (version 3)",
            ));
        };
        let policy: PolicyRef<'_, MAX_HIDDEN> =
            PolicyRef::new(self.header, weights).map_err(isa_err)?;
        let state = states
            .get(agent)
            .ok_or_else(|| isa_err(format!("agent {agent} is not in the policy file")))?;
        let goal = goal.unwrap_or_default();
        policy
            .write_input(agent, state, &obs, &goal, input)
            .map_err(isa_err)?;
        let mut scratch = *state;
        policy
            .forward(&mut scratch, input, &mut self.logits)
            .map_err(isa_err)?;
        Ok(PyArray1::from_slice(py, &self.logits))
    }

    /// Stored success state `k` (a goal to draw), `(state_dim,)` float32.
    fn goal<'py>(&self, py: Python<'py>, k: usize) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let mut out = vec![0.0; self.header.state_dim];
        self.goal_of(k, &mut out)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Every agent's individual goal g_i of the state `state`, `(n_agents, goal_len)`.
    fn individual_goals<'py>(
        &self,
        py: Python<'py>,
        state: Vec<f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let h = self.header;
        let arr = PyArray2::<f32>::zeros(py, [h.n_agents, h.goal_len], false);
        {
            let mut rw = arr.readwrite();
            let buf = rw.as_slice_mut().map_err(isa_err)?;
            for i in 0..h.n_agents {
                self.individual_goal_of(i, &state, &mut buf[i * h.goal_len..(i + 1) * h.goal_len])?;
            }
        }
        Ok(arr)
    }

    /// The task the policy was trained on.
    #[getter]
    fn task(&self) -> String {
        self.header.task.name().to_string()
    }
    /// `"f32"` (format versions 1 and 2) or `"int8"` (version 3).
    #[getter]
    fn precision(&self) -> &'static str {
        match self.net {
            Net::F32 { .. } => "f32",
            Net::Int8 { .. } => "int8",
        }
    }
    /// `"exploration"` or `"goal"`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.header.kind {
            PolicyKind::Exploration => "exploration",
            PolicyKind::GoalConditioned => "goal",
        }
    }
    #[getter]
    fn n_agents(&self) -> usize {
        self.header.n_agents
    }
    #[getter]
    fn n_actions(&self) -> usize {
        self.header.n_actions
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.header.obs_dim
    }
    #[getter]
    fn goal_len(&self) -> usize {
        self.header.goal_len
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.header.state_dim
    }
    #[getter]
    fn n_goals(&self) -> usize {
        self.header.n_goals
    }
    #[getter]
    fn hidden(&self) -> usize {
        self.header.hidden
    }
}
