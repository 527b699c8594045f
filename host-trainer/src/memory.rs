//! The memory a training run will need, estimated from its configuration before anything is
//! allocated, so that a configuration beyond the machine (or a `--max-memory` the user sets)
//! is refused with the estimate instead of growing until the kernel kills the process.
//!
//! The estimate counts, in 4-byte floats:
//! - the networks: four (actor and critic of the exploration and of the goal-conditioned
//!   policy), each `H (I + 6H + 9 + O) + O` parameters (fc, GRU, layer norm, head; `I` the
//!   goal-conditioned input width, `O` the actions), four copies of each (the weights, the
//!   gradient and Adam's two moments);
//! - the episode buffer: `buffer_episodes x agents x episode_limit` steps, each the input
//!   width plus the action mask and 8 values (action, log-probability, value, rewards, ...);
//!   for MAPPO also its critic's inputs (the state, the agent's observation and its id),
//!   counted as the goal (which its actor does not have) and `obs + agents` more;
//! - the update's tapes: for each of the four networks (a learner keeps its chunks' tapes
//!   between updates, [`crate::fused::Workspace`]), `buffer_episodes x agents x
//!   episode_limit` cells of `12 H + I` floats (the GRU's gates and states, the fc and norm
//!   activations, scratch, the batch's input);
//! - the scope phase: every agent's `scope_transitions` rows plus a whole batch of
//!   `scope_episodes_per_draw` episodes beyond them, of `state_dim` floats and 3 indices each,
//!   and the process's one joint histogram ([`crate::scope::Histogram`]).
//!
//! It leaves out what does not grow with the configuration (the program, candle's buffers,
//! the environments themselves) and is a rough upper-end figure: a run uses less when its
//! episodes end before the limit, and the kernel's pages a histogram never touches stay
//! unused.

use crate::config::{TrainConfig, GOAL_DIMS};
use crate::error::{bail, Result};
use crate::task::{make_task, TaskSpec};
use isa_core::env::MultiAgentEnv;

/// The parts of a run's estimated memory, in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimate {
    /// The networks with their gradients and Adam's moments.
    pub networks: u64,
    /// The episode buffer.
    pub buffer: u64,
    /// The update's tapes.
    pub tapes: u64,
    /// The scope phase's rows and histogram.
    pub scope: u64,
}

impl Estimate {
    /// The whole estimate.
    pub fn total(&self) -> u64 {
        self.networks + self.buffer + self.tapes + self.scope
    }

    /// `2.3 GiB (networks 1.0 MiB, episode buffer ..., ...)`.
    pub fn describe(&self) -> String {
        format!(
            "{} (networks {}, episode buffer {}, update tapes {}, scope phase {})",
            bytes(self.total()),
            bytes(self.networks),
            bytes(self.buffer),
            bytes(self.tapes),
            bytes(self.scope)
        )
    }
}

/// `n` bytes in KiB, MiB or GiB, one decimal.
pub fn bytes(n: u64) -> String {
    const UNITS: [&str; 4] = ["B", "KiB", "MiB", "GiB"];
    let mut x = n as f64;
    let mut unit = 0;
    while x >= 1024.0 && unit + 1 < UNITS.len() {
        x /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{n} B")
    } else {
        format!("{x:.1} {}", UNITS[unit])
    }
}

/// The estimated memory of a run of `task` under `cfg` (see the module's docs for what it
/// counts). Saturates rather than overflows, so an absurd configuration gives a huge figure.
pub fn estimate(task: impl Into<TaskSpec>, cfg: &TrainConfig) -> Result<Estimate> {
    let env = make_task(task, Some(cfg.agents))?;
    let n = env.n_agents() as u64;
    let actions = env.n_actions() as u64;
    let state = env.state_dim() as u64;
    let limit = env.episode_limit() as u64;
    let goal = state.min(GOAL_DIMS as u64);
    let input = env.obs_dim() as u64 + actions + n + goal;
    let h = cfg.hidden as u64;
    let f = 4u64;
    let mul = |xs: &[u64]| xs.iter().fold(1u64, |a, &x| a.saturating_mul(x));
    if cfg.algo == crate::config::Algo::Qmix {
        return Ok(qmix_estimate(
            cfg,
            [n, actions, env.obs_dim() as u64, state, limit],
        ));
    }
    let per_net = mul(&[h, input + 6 * h + 9 + actions]).saturating_add(actions);
    let networks = mul(&[4, 4, per_net, f]);
    let steps = mul(&[cfg.buffer_episodes as u64, n, limit]);
    let central = if cfg.algo.central_critic() {
        env.obs_dim() as u64 + n
    } else {
        0
    };
    let buffer = mul(&[steps, input + central + 2 * actions + 8, f]);
    let tapes = mul(&[4, steps, 12u64.saturating_mul(h).saturating_add(input), f]);
    let rows_per_agent = (cfg.scope_transitions as u64)
        .saturating_add(mul(&[cfg.scope_episodes_per_draw as u64, limit + 1]));
    let rows = mul(&[n, rows_per_agent, state + 3, f]);
    let scope = rows.saturating_add(std::mem::size_of::<crate::scope::Histogram>() as u64);
    Ok(Estimate {
        networks,
        buffer,
        tapes,
        scope,
    })
}

/// [`estimate`] of a QMIX run (`--algo qmix`) of `n` agents, `a` actions, observations of `o`
/// and states of `s` values, episodes of at most `limit` steps: the agent network and the
/// mixer, six copies (weights, target, gradient, Adam's two moments, one spare for the
/// target update's copy); the replay buffer (`qmix.buffer_episodes` episodes of `limit + 1`
/// time steps of `n (o + a + 1) + s + 1` floats); a learner step's autograd graph on candle's
/// primitives (`qmix.batch_episodes x n x (limit + 1)` cells of `48 H + I` floats for the
/// online and the target network, the mixer's rows beside them); no scope phase. 3m's preset:
/// 0.8 GiB at a full buffer; a 200,000-step run (3,300 episodes in its buffer) peaked at 662
/// MiB resident.
fn qmix_estimate(cfg: &TrainConfig, [n, a, o, s, limit]: [u64; 5]) -> Estimate {
    let mul = |xs: &[u64]| xs.iter().fold(1u64, |acc, &x| acc.saturating_mul(x));
    let (h, f) = (cfg.hidden as u64, 4u64);
    let q = &cfg.qmix;
    let (e, hyper) = (q.mixing_embed as u64, q.hypernet_embed as u64);
    let input = o + a + n;
    let agent = mul(&[h, input + 6 * h + 9 + a]).saturating_add(a);
    let mixer = mul(&[s + 1, 2 * hyper + 2 * e])
        .saturating_add(mul(&[hyper + 1, n * e + e]))
        .saturating_add(e + 1);
    let networks = mul(&[6, agent.saturating_add(mixer), f]);
    let times = limit + 1;
    let per_time = mul(&[n, o + a + 1]).saturating_add(s + 1);
    let buffer = mul(&[q.buffer_episodes as u64, times, per_time, f]);
    let cells = mul(&[q.batch_episodes as u64, n, times]);
    let agent_graph = mul(&[2, cells, 48u64.saturating_mul(h).saturating_add(input), f]);
    let mixer_rows = mul(&[q.batch_episodes as u64, times]);
    let mixer_graph = mul(&[2, mixer_rows, 2 * hyper + n * e + 4 * e + s, f]);
    Estimate {
        networks,
        buffer,
        tapes: agent_graph.saturating_add(mixer_graph),
        scope: 0,
    }
}

/// This machine's memory (`MemTotal` of `/proc/meminfo`), when it can be read.
pub fn machine_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// A memory size as `--max-memory` takes it: bytes, or a number with `K`, `M`, `G` or `T`
/// (binary units; `KiB`, `MB`, ... alike).
pub fn parse_size(text: &str) -> std::result::Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let x: f64 = num
        .parse()
        .map_err(|_| format!("`{text}` is not a size such as 8G, 512M or 1000000"))?;
    let scale = match unit
        .trim()
        .to_ascii_uppercase()
        .trim_end_matches(['B', 'I'])
    {
        "" => 1u64,
        "K" => 1 << 10,
        "M" => 1 << 20,
        "G" => 1 << 30,
        "T" => 1 << 40,
        _ => return Err(format!("`{text}`: unknown unit (use K, M, G or T)")),
    };
    let bytes = x * scale as f64;
    if !(bytes >= 1.0 && bytes < u64::MAX as f64) {
        return Err(format!("`{text}`: a size of at least one byte is needed"));
    }
    Ok(bytes as u64)
}

/// Refuses `at_once` runs of `task` under `cfg` side by side (`isa train --seeds --jobs`)
/// whose estimate exceeds `limit` bytes (default: this machine's memory; no check when it
/// cannot be read), with the estimate in the message. Returns one run's estimate.
pub fn check(
    task: impl Into<TaskSpec>,
    cfg: &TrainConfig,
    at_once: usize,
    limit: Option<u64>,
) -> Result<Estimate> {
    let est = estimate(task, cfg)?;
    let total = est.total().saturating_mul(at_once.max(1) as u64);
    let (limit, what) = match limit {
        Some(l) => (l, "the --max-memory"),
        None => match machine_memory() {
            Some(l) => (l, "this machine's memory"),
            None => return Ok(est),
        },
    };
    if total > limit {
        let runs = match at_once {
            0 | 1 => String::new(),
            n => format!(" x {n} runs at once = {}", bytes(total)),
        };
        let keys = if cfg.algo == crate::config::Algo::Qmix {
            "`hidden`, `qmix.buffer_episodes` or `qmix.batch_episodes`"
        } else {
            "`hidden`, `buffer_episodes` or `scope_transitions`"
        };
        bail!(
            "this configuration needs an estimated {}{runs}, more than {what} ({}); lower \
             {keys}, or raise --max-memory",
            est.describe(),
            bytes(limit)
        );
    }
    Ok(est)
}
