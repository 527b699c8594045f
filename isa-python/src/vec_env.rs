//! `isa.VecEnv`: B copies of a built-in task stepped in Rust per call, their outputs written
//! in place into numpy arrays that the object owns (no copy, no allocation per step).

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use isa_core::env::MultiAgentEnv;
use isa_core::rng::Rng;
use isa_core::task::{Task, TaskId};

use crate::{build_task, isa_err, read_actions, write_mask};

/// The most environments one VecEnv holds (about 2^20: far beyond a CPU's useful batch, and
/// small enough that no buffer size overflows or asks for more memory than a machine has).
pub const MAX_ENVS: usize = 1 << 20;

/// The arrays a step writes, borrowed for writing: slices of `floats` and `flags`.
struct Out<'a> {
    obs: &'a mut [f32],
    state: &'a mut [f32],
    rewards: &'a mut [f32],
    masks: &'a mut [bool],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    success: &'a mut [bool],
}

impl<'a> Out<'a> {
    /// Splits the two output buffers of `num_envs` environments.
    fn split(
        floats: &'a mut [f32],
        flags: &'a mut [bool],
        num_envs: usize,
        obs_len: usize,
        mask_len: usize,
    ) -> Self {
        let (obs, rest) = floats.split_at_mut(num_envs * obs_len);
        let (state, rewards) = rest.split_at_mut(rest.len() - num_envs);
        let (masks, rest) = flags.split_at_mut(num_envs * mask_len);
        let (terminated, rest) = rest.split_at_mut(num_envs);
        let (truncated, success) = rest.split_at_mut(num_envs);
        Out {
            obs,
            state,
            rewards,
            masks,
            terminated,
            truncated,
            success,
        }
    }
}

/// `base[start..start + len]` reshaped to `shape`: a numpy view, no copy.
fn view<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    base: &Bound<'py, PyArray1<T>>,
    start: usize,
    shape: &[usize],
) -> PyResult<Py<numpy::PyArray<T, D>>> {
    let len: usize = shape.iter().product();
    let slice = pyo3::types::PySlice::new(base.py(), start as isize, (start + len) as isize, 1);
    let v = base
        .as_any()
        .get_item(slice)?
        .call_method1("reshape", (PyTuple::new(base.py(), shape)?,))?;
    Ok(v.cast_into::<numpy::PyArray<T, D>>()?.unbind())
}

/// B environments of one task, stepped together.
///
/// `step(actions)` takes an integer array of shape `action_shape == (num_envs, n_agents)`
/// and returns `(obs, rewards, terminated, truncated)`: `obs` `(num_envs, n_agents,
/// obs_dim)` float32, `rewards` `(num_envs,)` float32 (the team reward), `terminated` (a
/// true terminal state: success or defeat) and `truncated` (the step limit) `(num_envs,)`
/// bool. An environment whose episode ended is reset at once (its next episode's seed drawn
/// from its own generator): `obs`, `state` and `action_masks()` then show the new episode's
/// first step, and `final_obs` / `final_state` hold that environment's last observation and
/// state of the ended episode. `success` says which ended in success.
///
/// Every array is the same object on every call, written in place: copy what you keep.
#[pyclass(module = "isa._isa")]
pub struct VecEnv {
    id: TaskId,
    envs: Vec<Task>,
    rngs: Vec<Rng>,
    actions: Vec<u8>,
    n_agents: usize,
    n_actions: usize,
    obs_dim: usize,
    state_dim: usize,
    /// Every float output, `[obs | state | rewards]`: one borrow per step writes them all.
    floats: Py<PyArray1<f32>>,
    /// Every bool output, `[masks | terminated | truncated | success]`.
    flags: Py<PyArray1<bool>>,
    // Views of `floats` and `flags`: the arrays Python sees.
    obs: Py<PyArray3<f32>>,
    state: Py<PyArray2<f32>>,
    masks: Py<PyArray3<bool>>,
    rewards: Py<PyArray1<f32>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    success: Py<PyArray1<bool>>,
    final_obs: Py<PyArray3<f32>>,
    final_state: Py<PyArray2<f32>>,
    /// `(obs, rewards, terminated, truncated)`, built once: what every `step` returns.
    outputs: Py<PyTuple>,
}

impl VecEnv {
    /// The output slices of the borrowed buffers.
    fn split<'a>(
        &self,
        floats: &'a mut numpy::PyReadwriteArray1<'_, f32>,
        flags: &'a mut numpy::PyReadwriteArray1<'_, bool>,
    ) -> PyResult<Out<'a>> {
        Ok(Out::split(
            floats.as_slice_mut().map_err(isa_err)?,
            flags.as_slice_mut().map_err(isa_err)?,
            self.envs.len(),
            self.n_agents * self.obs_dim,
            self.n_agents * self.n_actions,
        ))
    }

    /// Writes env `b`'s observations, state and masks into the rows of `out`.
    fn write_env(&self, b: usize, out: &mut Out<'_>) -> PyResult<()> {
        let env = &self.envs[b];
        let (n, o, s, a) = (self.n_agents, self.obs_dim, self.state_dim, self.n_actions);
        let obs = &mut out.obs[b * n * o..(b + 1) * n * o];
        for i in 0..n {
            env.write_obs(i, &mut obs[i * o..(i + 1) * o])
                .map_err(isa_err)?;
        }
        env.write_state(&mut out.state[b * s..(b + 1) * s])
            .map_err(isa_err)?;
        let masks = &mut out.masks[b * n * a..(b + 1) * n * a];
        for i in 0..n {
            write_mask(env.avail_actions(i), &mut masks[i * a..(i + 1) * a]);
        }
        Ok(())
    }

    /// One step of every environment with the actions in `self.actions` (already checked):
    /// the batched step shared by [`VecEnv::step`] and [`VecEnv::step_repeated`].
    fn step_all(&mut self, py: Python<'_>) -> PyResult<()> {
        let (mut floats, mut flags) = (
            writable(self.floats.bind(py))?,
            writable(self.flags.bind(py))?,
        );
        let mut out = self.split(&mut floats, &mut flags)?;
        // Borrowed only when an episode ends (most steps, none does).
        let (mut final_obs, mut final_state) = (None, None);
        let (n, o, s) = (self.n_agents, self.obs_dim, self.state_dim);
        for b in 0..self.envs.len() {
            let step = self.envs[b]
                .step(&self.actions[b * n..(b + 1) * n])
                .map_err(|e| isa_err(format!("environment {b}: {e}")))?;
            out.rewards[b] = step.reward;
            out.terminated[b] = step.terminal;
            out.truncated[b] = step.done && !step.terminal;
            out.success[b] = step.success;
            if step.done {
                let env = &self.envs[b];
                let fo = match &mut final_obs {
                    Some(fo) => fo,
                    None => final_obs.insert(writable(self.final_obs.bind(py))?),
                };
                let fo = &mut fo.as_slice_mut().map_err(isa_err)?[b * n * o..(b + 1) * n * o];
                for i in 0..n {
                    env.write_obs(i, &mut fo[i * o..(i + 1) * o])
                        .map_err(isa_err)?;
                }
                let fs = match &mut final_state {
                    Some(fs) => fs,
                    None => final_state.insert(writable(self.final_state.bind(py))?),
                };
                let fs = &mut fs.as_slice_mut().map_err(isa_err)?[b * s..(b + 1) * s];
                env.write_state(fs).map_err(isa_err)?;
                let seed = self.rngs[b].next_u64();
                self.envs[b].reset(seed);
            }
            self.write_env(b, &mut out)?;
        }
        Ok(())
    }

    fn reset_all(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<()> {
        if let Some(seed) = seed {
            self.rngs = seeded_rngs(seed, self.envs.len());
        }
        for (env, rng) in self.envs.iter_mut().zip(&mut self.rngs) {
            env.reset(rng.next_u64());
        }
        let (mut floats, mut flags) = (
            writable(self.floats.bind(py))?,
            writable(self.flags.bind(py))?,
        );
        let mut out = self.split(&mut floats, &mut flags)?;
        for b in 0..self.envs.len() {
            self.write_env(b, &mut out)?;
        }
        Ok(())
    }
}

/// One generator per environment: environment `b` draws its episode seeds from stream `b`.
fn seeded_rngs(seed: u64, num_envs: usize) -> Vec<Rng> {
    (0..num_envs as u64)
        .map(|b| Rng::with_stream(seed, b))
        .collect()
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (task, num_envs, seed=0, n_agents=None))]
    fn new(
        py: Python<'_>,
        task: &str,
        num_envs: usize,
        seed: u64,
        n_agents: Option<usize>,
    ) -> PyResult<Self> {
        if num_envs == 0 || num_envs > MAX_ENVS {
            return Err(isa_err(format!(
                "num_envs={num_envs}: a VecEnv holds 1 to {MAX_ENVS} environments"
            )));
        }
        let (id, first) = build_task(task, n_agents)?;
        let (n, a) = (first.n_agents(), first.n_actions());
        let (o, s) = (first.obs_dim(), first.state_dim());
        let (b, obs_len, mask_len) = (num_envs, n * o, n * a);
        let floats = PyArray1::<f32>::zeros(py, [b * (obs_len + s + 1)], false);
        let flags = PyArray1::<bool>::zeros(py, [b * (mask_len + 3)], false);
        let (state_at, rewards_at) = (b * obs_len, b * (obs_len + s));
        let mut v = VecEnv {
            id,
            envs: vec![first; num_envs],
            rngs: seeded_rngs(seed, num_envs),
            actions: vec![0; num_envs * n],
            n_agents: n,
            n_actions: a,
            obs_dim: o,
            state_dim: s,
            obs: view(&floats, 0, &[b, n, o])?,
            state: view(&floats, state_at, &[b, s])?,
            rewards: view(&floats, rewards_at, &[b])?,
            masks: view(&flags, 0, &[b, n, a])?,
            terminated: view(&flags, b * mask_len, &[b])?,
            truncated: view(&flags, b * (mask_len + 1), &[b])?,
            success: view(&flags, b * (mask_len + 2), &[b])?,
            floats: floats.unbind(),
            flags: flags.unbind(),
            final_obs: PyArray3::zeros(py, [num_envs, n, o], false).unbind(),
            final_state: PyArray2::zeros(py, [num_envs, s], false).unbind(),
            outputs: PyTuple::empty(py).unbind(),
        };
        v.outputs = PyTuple::new(
            py,
            [
                v.obs.bind(py).as_any(),
                v.rewards.bind(py).as_any(),
                v.terminated.bind(py).as_any(),
                v.truncated.bind(py).as_any(),
            ],
        )?
        .unbind();
        v.reset_all(py, None)?;
        Ok(v)
    }

    /// Resets every environment (re-seeding their generators when `seed` is given) and
    /// returns `obs`.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<Py<PyArray3<f32>>> {
        self.reset_all(py, seed)?;
        Ok(self.obs.clone_ref(py))
    }

    /// One step of every environment; returns `(obs, rewards, terminated, truncated)`.
    fn step(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<Py<PyTuple>> {
        let shape = [self.envs.len(), self.n_agents];
        read_actions(actions, &shape, self.n_actions, &mut self.actions)?;
        self.step_all(py)?;
        Ok(self.outputs.clone_ref(py))
    }

    /// `steps` batched steps with the same `actions`, in one call: what `step` does, without
    /// the Python call around each (for measuring the binding's per-call overhead).
    fn step_repeated(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        steps: usize,
    ) -> PyResult<()> {
        let shape = [self.envs.len(), self.n_agents];
        read_actions(actions, &shape, self.n_actions, &mut self.actions)?;
        for _ in 0..steps {
            self.step_all(py)?;
        }
        Ok(())
    }

    /// The available actions, `(num_envs, n_agents, n_actions)` bool (written in place).
    fn action_masks(&self, py: Python<'_>) -> Py<PyArray3<bool>> {
        self.masks.clone_ref(py)
    }

    #[getter]
    fn obs(&self, py: Python<'_>) -> Py<PyArray3<f32>> {
        self.obs.clone_ref(py)
    }
    /// The global states, `(num_envs, state_dim)` float32.
    #[getter]
    fn state(&self, py: Python<'_>) -> Py<PyArray2<f32>> {
        self.state.clone_ref(py)
    }
    #[getter]
    fn rewards(&self, py: Python<'_>) -> Py<PyArray1<f32>> {
        self.rewards.clone_ref(py)
    }
    #[getter]
    fn terminated(&self, py: Python<'_>) -> Py<PyArray1<bool>> {
        self.terminated.clone_ref(py)
    }
    #[getter]
    fn truncated(&self, py: Python<'_>) -> Py<PyArray1<bool>> {
        self.truncated.clone_ref(py)
    }
    #[getter]
    fn success(&self, py: Python<'_>) -> Py<PyArray1<bool>> {
        self.success.clone_ref(py)
    }
    #[getter]
    fn final_obs(&self, py: Python<'_>) -> Py<PyArray3<f32>> {
        self.final_obs.clone_ref(py)
    }
    #[getter]
    fn final_state(&self, py: Python<'_>) -> Py<PyArray2<f32>> {
        self.final_state.clone_ref(py)
    }
    #[getter]
    fn task(&self) -> &'static str {
        self.id.name()
    }
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
    #[getter]
    fn n_agents(&self) -> usize {
        self.n_agents
    }
    #[getter]
    fn n_actions(&self) -> usize {
        self.n_actions
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    #[getter]
    fn episode_limit(&self) -> usize {
        self.envs[0].episode_limit()
    }
    /// `(num_envs, n_agents)`: the shape `step` expects.
    #[getter]
    fn action_shape(&self) -> (usize, usize) {
        (self.envs.len(), self.n_agents)
    }
    /// Steps taken in each environment's current episode.
    #[getter]
    fn steps(&self) -> Vec<usize> {
        self.envs.iter().map(|e| e.steps()).collect()
    }
}

/// The read-write view of one of the VecEnv's own output buffers, or an [`IsaError`] (never
/// a panic) when Python code made it read-only (`arr.flags.writeable = False`) or holds a
/// conflicting borrow.
fn writable<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    arr: &Bound<'py, numpy::PyArray<T, D>>,
) -> PyResult<numpy::PyReadwriteArray<'py, T, D>> {
    arr.try_readwrite().map_err(|e| {
        isa_err(format!(
            "a VecEnv output array cannot be written ({e}); do not make the arrays it returns \
             read-only, copy them instead"
        ))
    })
}
