//! `isa._isa`: the native half of the `isa` Python package (PyO3, abi3, CPython >= 3.9).
//!
//! Everything ISA computes is isa-core's: the tasks ([`isa_core::task`]), the influence-scope
//! scores and sets ([`isa_core::mi`], [`isa_core::scope`]), the policy file and its forward
//! pass ([`isa_core::policy`]) and the seeded generator ([`isa_core::rng`]). This crate only
//! moves numbers between numpy arrays and the core, and turns the core's errors into Python
//! exceptions ([`IsaError`], a `ValueError`; a wrong dtype is a `TypeError`) carrying the
//! core's message. The pure-Python half (`python/isa/`) builds the PettingZoo `ParallelEnv`
//! and the `influence_scope` front end on these classes.

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod policy;
mod scope;
mod vec_env;

use isa_core::env::{ActionMask, MultiAgentEnv};
use isa_core::rng::Rng as CoreRng;
use isa_core::task::{Task, TaskId};

pyo3::create_exception!(
    _isa,
    IsaError,
    PyValueError,
    "An error reported by isa-core (bad task, shape, file or capacity), with its message."
);

/// An [`IsaError`] with `msg`.
pub(crate) fn isa_err(msg: impl std::fmt::Display) -> PyErr {
    IsaError::new_err(msg.to_string())
}

/// The built-in task called `name` with `n_agents` agents (the paper's count when `None`).
pub(crate) fn build_task(name: &str, n_agents: Option<usize>) -> PyResult<(TaskId, Task)> {
    let id = TaskId::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = TaskId::ALL.iter().map(|t| t.name()).collect();
        isa_err(format!(
            "unknown task {name:?}; the tasks are {}",
            names.join(", ")
        ))
    })?;
    let n = match (n_agents, id.grid_kind(), id.scenario()) {
        (Some(n), _, _) => n,
        (None, Some(kind), _) => kind.default_agents(),
        (None, None, Some(Ok(s))) => s.n_agents(),
        (None, None, Some(Err(e))) => return Err(isa_err(format!("built-in scenario: {e}"))),
        (None, None, None) => 0,
    };
    let task = id
        .build(n)
        .map_err(|e| isa_err(format!("task {name}, n_agents={n}: {e}")))?;
    Ok((id, task))
}

/// Reads an integer numpy array of `expected` elements (of any integer dtype, any shape
/// with that many elements in C order) into `out` as actions `0..n_actions`.
pub(crate) fn read_actions(
    actions: &Bound<'_, PyAny>,
    shape: &[usize],
    n_actions: usize,
    out: &mut [u8],
) -> PyResult<()> {
    macro_rules! try_dtype {
        ($($t:ty),*) => {$(
            if let Ok(a) = actions.cast::<numpy::PyArrayDyn<$t>>() {
                if a.shape() != shape {
                    return Err(isa_err(format!(
                        "actions have shape {:?}, expected {:?}",
                        a.shape(),
                        shape
                    )));
                }
                // A copy (a few bytes per agent) costs less than numpy's borrow tracking.
                let owned = a.to_owned_array();
                for (k, (slot, &v)) in out.iter_mut().zip(owned.iter()).enumerate() {
                    #[allow(clippy::unnecessary_fallible_conversions)]
                    let ok = i64::try_from(v).ok().filter(|&v| v >= 0 && (v as usize) < n_actions);
                    match ok {
                        Some(v) => *slot = v as u8,
                        None => {
                            let (row, col) = if shape.len() == 2 {
                                (k / shape[1].max(1), k % shape[1].max(1))
                            } else {
                                (0, k)
                            };
                            let at = if shape.len() == 2 {
                                format!("actions[{row}, {col}]")
                            } else {
                                format!("actions[{k}]")
                            };
                            return Err(isa_err(format!(
                                "{at} = {v} is out of range: the task has actions 0..{n_actions}"
                            )));
                        }
                    }
                }
                return Ok(());
            }
        )*};
    }
    try_dtype!(i64, i32, u8, i8, i16, u16, u32, u64);
    let dtype = actions
        .getattr("dtype")
        .map(|d| d.to_string())
        .unwrap_or_else(|_| actions.get_type().to_string());
    Err(PyTypeError::new_err(format!(
        "actions must be a numpy array of integers with shape {shape:?}, got {dtype}"
    )))
}

/// One built-in task, stepped by the pure-Python `ParallelEnv`.
#[pyclass(module = "isa._isa")]
struct Env {
    id: TaskId,
    task: Task,
    actions: Vec<u8>,
}

impl Env {
    fn obs_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, o) = (self.task.n_agents(), self.task.obs_dim());
        let arr = PyArray2::<f32>::zeros(py, [n, o], false);
        {
            let mut rw = arr.readwrite();
            let buf = rw.as_slice_mut().map_err(isa_err)?;
            for (i, row) in buf.chunks_exact_mut(o.max(1)).enumerate().take(n) {
                self.task.write_obs(i, &mut row[..o]).map_err(isa_err)?;
            }
        }
        Ok(arr)
    }

    fn mask_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i8>>> {
        let (n, a) = (self.task.n_agents(), self.task.n_actions());
        let arr = PyArray2::<i8>::zeros(py, [n, a], false);
        {
            let mut rw = arr.readwrite();
            let buf = rw.as_slice_mut().map_err(isa_err)?;
            for (i, row) in buf.chunks_exact_mut(a.max(1)).enumerate().take(n) {
                write_mask(self.task.avail_actions(i), row);
            }
        }
        Ok(arr)
    }
}

/// Writes `mask` as 0/1 per action into `out`.
pub(crate) fn write_mask<T: From<bool>>(mask: ActionMask, out: &mut [T]) {
    for (a, v) in out.iter_mut().enumerate() {
        *v = T::from(mask.contains(a as u8));
    }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (task, n_agents=None))]
    fn new(task: &str, n_agents: Option<usize>) -> PyResult<Self> {
        let (id, task) = build_task(task, n_agents)?;
        let n = task.n_agents();
        Ok(Env {
            id,
            task,
            actions: vec![0; n],
        })
    }

    /// The task's name.
    #[getter]
    fn task(&self) -> &'static str {
        self.id.name()
    }
    #[getter]
    fn n_agents(&self) -> usize {
        self.task.n_agents()
    }
    #[getter]
    fn n_actions(&self) -> usize {
        self.task.n_actions()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.task.obs_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.task.state_dim()
    }
    #[getter]
    fn episode_limit(&self) -> usize {
        self.task.episode_limit()
    }
    /// Steps taken in the current episode.
    #[getter]
    fn steps(&self) -> usize {
        self.task.steps()
    }

    /// Starts an episode with `seed` (grid tasks are deterministic and ignore it).
    fn reset(&mut self, seed: u64) {
        self.task.reset(seed);
    }

    /// Applies one joint action (a sequence of `n_agents` ints); returns
    /// `(obs, masks, reward, terminated, truncated, success)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: Vec<i64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray2<i8>>,
        f32,
        bool,
        bool,
        bool,
    )> {
        let n = self.task.n_agents();
        let n_actions = self.task.n_actions();
        if actions.len() != n {
            return Err(isa_err(format!(
                "{} actions given, the task has {n} agents",
                actions.len()
            )));
        }
        for (i, (&a, slot)) in actions.iter().zip(self.actions.iter_mut()).enumerate() {
            if a < 0 || a as usize >= n_actions {
                return Err(isa_err(format!(
                    "agent {i} got action {a}, but the task has actions 0..{n_actions}"
                )));
            }
            *slot = a as u8;
        }
        let out = self.task.step(&self.actions).map_err(isa_err)?;
        Ok((
            self.obs_array(py)?,
            self.mask_array(py)?,
            out.reward,
            out.terminal,
            out.done && !out.terminal,
            out.success,
        ))
    }

    /// Every agent's observation, `(n_agents, obs_dim)` float32 (a new array).
    fn obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.obs_array(py)
    }

    /// Every agent's available actions, `(n_agents, n_actions)` int8, 1 = available.
    fn action_masks<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i8>>> {
        self.mask_array(py)
    }

    /// The global state, `(state_dim,)` float32 (a new array).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let arr = PyArray1::<f32>::zeros(py, [self.task.state_dim()], false);
        {
            let mut rw = arr.readwrite();
            self.task
                .write_state(rw.as_slice_mut().map_err(isa_err)?)
                .map_err(isa_err)?;
        }
        Ok(arr)
    }

    /// Whether the episode has ended; whether it ended in success.
    fn is_done(&self) -> bool {
        self.task.is_done()
    }
    fn is_success(&self) -> bool {
        self.task.is_success()
    }

    /// The scenario's text labels of the state dimensions (skirmishes), or `None`.
    fn state_labels(&self) -> Option<Vec<String>> {
        let scenario = self.id.scenario()?.ok()?;
        (0..self.task.state_dim())
            .map(|k| scenario.state_dim_label(k).map(|l| l.to_string()))
            .collect()
    }
}

/// isa-core's seeded PCG32 generator: the same stream as the `isa` binary's for the same
/// seed and stream.
#[pyclass(module = "isa._isa")]
struct Rng {
    inner: CoreRng,
}

#[pymethods]
impl Rng {
    #[new]
    #[pyo3(signature = (seed, stream=None))]
    fn new(seed: u64, stream: Option<u64>) -> Self {
        let inner = match stream {
            Some(s) => CoreRng::with_stream(seed, s),
            None => CoreRng::new(seed),
        };
        Rng { inner }
    }

    fn next_u32(&mut self) -> u32 {
        self.inner.next_u32()
    }

    fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// Uniform in `0..n` (`n >= 1`).
    fn below(&mut self, n: u32) -> PyResult<u32> {
        if n == 0 {
            return Err(isa_err("below(0): the range 0..0 is empty"));
        }
        Ok(self.inner.below(n))
    }

    /// An available action drawn as the core draws it (one `below` draw; 0 if none is
    /// available): `mask` is a 1-D array, nonzero = available, at most 32 actions.
    fn sample(&mut self, mask: PyReadonlyArray1<'_, i8>) -> PyResult<u8> {
        let m = mask.as_slice().map_err(isa_err)?;
        if m.len() > ActionMask::CAPACITY {
            return Err(isa_err(format!(
                "a mask of {} actions; at most {}",
                m.len(),
                ActionMask::CAPACITY
            )));
        }
        let bits = m
            .iter()
            .enumerate()
            .fold(0u32, |acc, (a, &v)| acc | (u32::from(v != 0) << a));
        Ok(ActionMask(bits).sample(&mut self.inner))
    }
}

/// The names of the built-in tasks, in code order.
#[pyfunction]
fn task_names() -> Vec<&'static str> {
    TaskId::ALL.iter().map(|t| t.name()).collect()
}

/// Shapes of a task without keeping it: a dict of n_agents, n_actions, obs_dim, state_dim,
/// episode_limit.
#[pyfunction]
#[pyo3(signature = (task, n_agents=None))]
fn task_info<'py>(
    py: Python<'py>,
    task: &str,
    n_agents: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let (_, t) = build_task(task, n_agents)?;
    let d = PyDict::new(py);
    d.set_item("n_agents", t.n_agents())?;
    d.set_item("n_actions", t.n_actions())?;
    d.set_item("obs_dim", t.obs_dim())?;
    d.set_item("state_dim", t.state_dim())?;
    d.set_item("episode_limit", t.episode_limit())?;
    Ok(d)
}

/// A 2-D float32 array's shape and contiguous data.
pub(crate) fn matrix<'a>(
    what: &str,
    a: &'a PyReadonlyArray2<'_, f32>,
) -> PyResult<(usize, usize, &'a [f32])> {
    let s = a.shape();
    let data = a
        .as_slice()
        .map_err(|_| isa_err(format!("{what} must be C-contiguous")))?;
    Ok((s[0], s[1], data))
}

#[pymodule]
fn _isa(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("IsaError", m.py().get_type::<IsaError>())?;
    m.add_class::<Env>()?;
    m.add_class::<vec_env::VecEnv>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<Rng>()?;
    m.add_function(wrap_pyfunction!(task_names, m)?)?;
    m.add_function(wrap_pyfunction!(task_info, m)?)?;
    m.add_function(wrap_pyfunction!(scope::score_agents, m)?)?;
    m.add("MAX_CONTEXTS", scope::MAX_CONTEXTS)?;
    m.add("MAX_BINS", scope::MAX_BINS)?;
    Ok(())
}
