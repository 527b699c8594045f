//! Int8 quantisation of an f32 policy file (`isa_core::policy::quant`), calibrated on the
//! policy's own episodes, and the agreement of the two policies' greedy actions.
//!
//! Calibration plays `episodes` centralised greedy episodes of the f32 policy (episode `k`
//! resets the task with seed `k`, goals drawn with `Rng::new(seed)`, as [`crate::world::run`]
//! plays them) and records every agent's every network input: the scale of an observation or
//! goal column is the largest magnitude it took divided by 127 (or, for a column that took
//! only whole numbers, `1 / floor(127 / max)`, so that they stay exact), that of the fc's output the
//! largest ReLU output divided by 32767. [`agreement`] then replays other episodes (seeds
//! from [`HELD_OUT`]) along the f32 policy's trajectory, the int8 policy fed the same
//! observations, goals and previous actions, and counts the decisions on which the two greedy
//! actions agree.

use isa_core::env::MultiAgentEnv;
use isa_core::policy::quant::{file_len, quantize as quantize_into, Calibration};
use isa_core::policy::{AgentState, PolicyFile};
use isa_core::rng::Rng;
use isa_core::task::TaskDef;

use crate::node::{AnyFile, Net, NodePolicy};
use crate::world::{draw_goals, make_env, RunError};

/// The first episode seed of [`agreement`]'s default episodes: far from the calibration's
/// (0, 1, 2, ...), so that the agreement is measured on episodes the scales never saw.
pub const HELD_OUT: u64 = 1_000_000;

/// What calibration measured: the scales and means of [`Calibration`], owned.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    /// See [`Calibration::input_scales`].
    pub input_scales: Vec<f32>,
    /// See [`Calibration::z_scale`].
    pub z_scale: f32,
    /// See [`Calibration::input_mean`].
    pub input_mean: Vec<f32>,
    /// See [`Calibration::z_mean`].
    pub z_mean: Vec<f32>,
    /// See [`Calibration::h_mean`].
    pub h_mean: Vec<f32>,
    /// See [`Calibration::y_mean`].
    pub y_mean: Vec<f32>,
    /// Decisions seen.
    pub decisions: u64,
}

impl Calibrated {
    /// The borrowed form the quantiser takes.
    pub fn as_calibration(&self) -> Calibration<'_> {
        Calibration {
            input_scales: &self.input_scales,
            z_scale: self.z_scale,
            input_mean: &self.input_mean,
            z_mean: &self.z_mean,
            h_mean: &self.h_mean,
            y_mean: &self.y_mean,
        }
    }
}

/// Calibrates `file` on `episodes` of its greedy episodes of `task` (see the module docs).
pub fn calibrate(
    file: &PolicyFile<'_>,
    task: impl Into<TaskDef>,
    episodes: u64,
    seed: u64,
) -> Result<Calibrated, RunError> {
    if episodes == 0 {
        return Err(RunError::NoCalibrationEpisodes);
    }
    let any = AnyFile::F32(*file);
    let mut env = make_env(&any, task)?;
    let h = *file.header();
    let (ni, nh) = (h.input, h.hidden);
    let weights: Vec<f32> = file.weights().collect();
    let (fc_w, fc_b) = (&weights[..nh * ni], &weights[nh * ni..nh * ni + nh]);
    let policy = Box::new(NodePolicy::load(file)?);
    let mut rng = Rng::new(seed);
    let (mut x_max, mut z_max) = (vec![0.0f32; ni], 0.0f32);
    let mut integral = vec![true; ni];
    let mut sums = [
        vec![0.0f64; ni],
        vec![0.0; nh],
        vec![0.0; nh],
        vec![0.0; nh],
    ];
    let mut decisions = 0u64;
    let (mut obs, mut x) = (vec![0.0; h.obs_dim], vec![0.0; ni]);
    for episode in 0..episodes {
        env.reset(episode);
        let goals = draw_goals(&any, &mut rng)?;
        let mut states = vec![AgentState::default(); h.n_agents];
        while !env.is_done() {
            let mut acts = Vec::with_capacity(h.n_agents);
            for (i, state) in states.iter_mut().enumerate() {
                env.write_obs(i, &mut obs)?;
                policy.write_input(i, state, &obs, &goals[i], &mut x)?;
                for (((m, int), v), s) in x_max
                    .iter_mut()
                    .zip(integral.iter_mut())
                    .zip(&x)
                    .zip(&mut sums[0])
                {
                    *m = m.max(v.abs());
                    *int &= v.fract() == 0.0;
                    *s += *v as f64;
                }
                for ((row, b), s) in fc_w.chunks_exact(ni).zip(fc_b).zip(&mut sums[1]) {
                    let z = b + row.iter().zip(&x).map(|(w, v)| w * v).sum::<f32>();
                    z_max = z_max.max(z);
                    *s += z.max(0.0) as f64;
                }
                for (s, v) in sums[2].iter_mut().zip(&state.hidden[..nh]) {
                    *s += *v as f64;
                }
                acts.push(policy.act(state, &x, env.avail_actions(i), None)?);
                let hn = &state.hidden[..nh];
                let mean = hn.iter().sum::<f32>() / nh as f32;
                let var = hn.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / nh as f32;
                let rstd = 1.0 / (var + isa_core::policy::LN_EPS).sqrt();
                for (s, v) in sums[3].iter_mut().zip(hn) {
                    *s += ((v - mean) * rstd) as f64;
                }
                decisions += 1;
            }
            env.step(&acts)?;
        }
    }
    let input_scales = x_max
        .iter()
        .zip(&integral)
        .map(|(&m, &int)| match m {
            m if m <= 0.0 => 1.0 / 127.0,
            // Whole numbers up to 127 (grid coordinates, counts) stay exact: 1/k per step.
            m if int && m <= 127.0 => 1.0 / (127.0 / m).floor(),
            m => m / 127.0,
        })
        .collect();
    let z_scale = if z_max > 0.0 {
        z_max / 32767.0
    } else {
        1.0 / 32767.0
    };
    let k = decisions.max(1) as f64;
    let [a, b, c, d] = sums.map(|v| v.into_iter().map(|s| (s / k) as f32).collect::<Vec<_>>());
    Ok(Calibrated {
        input_scales,
        z_scale,
        input_mean: a,
        z_mean: b,
        h_mean: c,
        y_mean: d,
        decisions,
    })
}

/// The version-3 (int8) file of the f32 policy `file`, calibrated on `episodes` of its own
/// greedy episodes of task `task`.
pub fn quantize(
    file: &PolicyFile<'_>,
    task: impl Into<TaskDef>,
    episodes: u64,
    seed: u64,
) -> Result<Vec<u8>, RunError> {
    let cal = calibrate(file, task, episodes, seed)?;
    let mut out = vec![0u8; file_len(file.header())];
    quantize_into(file, &cal.as_calibration(), &mut out)?;
    Ok(out)
}

/// How often two policies' greedy actions agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Agreement {
    /// Episodes played.
    pub episodes: u64,
    /// Decisions compared (every agent's, every step).
    pub decisions: u64,
    /// Decisions on which the two actions agree.
    pub agreed: u64,
}

impl Agreement {
    /// The share of decisions that agree.
    pub fn rate(&self) -> f64 {
        self.agreed as f64 / self.decisions.max(1) as f64
    }
}

/// Plays `episodes` greedy episodes of `reference` (episode seeds `first..first + episodes`,
/// goals drawn with `Rng::new(seed)`) and, at every decision, asks `other` too, fed the same
/// observation, goal and previous action (the reference's, the one the task executed).
pub fn agreement<'a>(
    reference: impl Into<AnyFile<'a>>,
    other: impl Into<AnyFile<'a>>,
    task: impl Into<TaskDef>,
    first: u64,
    episodes: u64,
    seed: u64,
) -> Result<Agreement, RunError> {
    let (reference, other) = (&reference.into(), &other.into());
    if reference.header() != other.header() {
        return Err(RunError::DifferentPolicies);
    }
    let mut env = make_env(reference, task)?;
    let h = *reference.header();
    let n = h.n_agents;
    let load = |f: &AnyFile<'a>| (0..n).map(|_| Net::load(f)).collect::<Result<Vec<_>, _>>();
    let (mut a, mut b) = (load(reference)?, load(other)?);
    let mut rng = Rng::new(seed);
    let mut obs = vec![0.0; h.obs_dim];
    let mut out = Agreement::default();
    for episode in first..first.saturating_add(episodes) {
        env.reset(episode);
        let goals = draw_goals(reference, &mut rng)?;
        a.iter_mut().chain(b.iter_mut()).for_each(Net::reset);
        while !env.is_done() {
            let mut acts = Vec::with_capacity(n);
            for i in 0..n {
                env.write_obs(i, &mut obs)?;
                let avail = env.avail_actions(i);
                let x = a[i].decide(i, &obs, &goals[i], avail)?;
                let y = b[i].decide(i, &obs, &goals[i], avail)?;
                b[i].set_prev_action(x);
                out.decisions += 1;
                out.agreed += (x == y) as u64;
                acts.push(x);
            }
            env.step(&acts)?;
        }
        out.episodes += 1;
    }
    Ok(out)
}
