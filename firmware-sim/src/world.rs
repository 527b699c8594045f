//! The world: steps the task, and talks to one node per agent, each in its own thread, only
//! through the agent's two links (observations down, actions up).
//!
//! Per step `t` of the run (counted across episodes): every agent's observation is sent down
//! its link; whatever the links deliver at `t` reaches the nodes, which answer each
//! observation they act on; whatever the up-links deliver at `t` is matched to the current
//! step. **An agent whose action for the current step has not arrived stays** (action 0, which
//! every task allows); late actions for older steps are discarded. A node acts only on
//! observations newer than any it has acted on (so duplicates and reordered, older ones are
//! ignored) and only once the episode's goal has arrived. Goals go out once per episode,
//! before its first step, by a reliable (acknowledged) message.
//!
//! The task is the one the policy file names ([`TaskDef::build`]: a grid task, a built-in
//! skirmish, or a scenario file's skirmish, with the default options), checked against the
//! one asked for (a scenario file's policy against the file's name and hash). Episode `k` of a
//! run (counted from 0) resets the task with seed `k`, as `isa eval` does: a skirmish
//! shuffles its units' order by that seed, so the two play the same episodes. In a skirmish
//! action 0 is the dead agent's no-op, and the task turns a living agent's 0 into stop (1):
//! the "stay" of a missing action.

use std::sync::mpsc;
use std::thread;

use isa_core::env::{MultiAgentEnv, StepError};
use isa_core::policy::{PolicyError, PolicyKind};
use isa_core::rng::Rng;
use isa_core::scripted::{Layout, ScriptedAgent, ScriptedError, ScriptedPolicy};
use isa_core::task::{BuildError, Task, TaskDef};
use isa_core::LenMismatch;

use crate::link::{FaultError, Faults, Link, LinkStats};
use crate::node::{AnyFile, Down, Net, Node, Up};

/// A run's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunConfig {
    /// Episodes to play.
    pub episodes: u64,
    /// Seed of the goal draws and of the links' faults.
    pub seed: u64,
    /// The links' faults.
    pub faults: Faults,
}

/// One node's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    /// The agent.
    pub agent: usize,
    /// Bytes of mutable state this build's node holds (capacities for any policy).
    pub state_bytes: usize,
    /// Bytes a node sized for this policy needs.
    pub needed_state_bytes: usize,
    /// Decisions made.
    pub decisions: usize,
    /// Median time per decision, nanoseconds.
    pub median_decision_ns: u64,
    /// Observations ignored as duplicates or stale.
    pub stale: u64,
    /// Observations ignored for want of the episode's goal.
    pub no_goal: u64,
    /// Restarts.
    pub restarts: u64,
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Episodes played.
    pub episodes: u64,
    /// Episodes that succeeded.
    pub successes: u64,
    /// Mean team return per episode.
    pub mean_return: f64,
    /// Mean episode length.
    pub mean_steps: f64,
    /// Agent-steps where the world applied "stay" for a missing action.
    pub stays: u64,
    /// Agent-steps in all.
    pub agent_steps: u64,
    /// Down-links (observations), summed over agents.
    pub down: LinkStats,
    /// Up-links (actions), summed over agents.
    pub up: LinkStats,
    /// Per node.
    pub nodes: Vec<NodeReport>,
}

impl Report {
    /// Share of successful episodes.
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }
}

/// Why a run (or a calibration, a trace, an agreement check) could not be made. The core's
/// errors are held as they are; `Display` prints them after a word on where they came from
/// (so `source()` is `None`: a chain printer shows each cause once).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum RunError {
    /// The policy file, or a node's decision.
    Policy(PolicyError),
    /// The task could not be built (its agent count, or a built-in scenario's text).
    Build(BuildError),
    /// The task refused a step.
    Step(StepError),
    /// The task's observation did not fit the policy's buffer.
    Obs(LenMismatch),
    /// A scripted policy does not play the task.
    Scripted(ScriptedError),
    /// The faults asked for are not possible.
    Faults(FaultError),
    /// A run of no episode.
    NoEpisodes,
    /// A calibration on no episode.
    NoCalibrationEpisodes,
    /// A goal-conditioned policy file holds no goal to draw.
    NoGoals,
    /// The agent asked for is not one of the policy's.
    Agent {
        /// The agent asked for.
        agent: usize,
        /// The policy's agents.
        n_agents: usize,
    },
    /// Two policy files compared are not files of the same policy (their headers differ).
    DifferentPolicies,
    /// A node's thread died, or panicked on a message.
    Node(usize),
    /// The nodes' reply channel closed.
    NodesGone,
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Policy(e) => write!(f, "{e}"),
            RunError::Build(e) => write!(f, "task: {e}"),
            RunError::Step(e) => write!(f, "task: {e}"),
            RunError::Obs(e) => write!(f, "task: {e}"),
            RunError::Scripted(e) => write!(f, "{e}"),
            RunError::Faults(e) => write!(f, "{e}"),
            RunError::NoEpisodes => f.write_str("a run needs at least one episode"),
            RunError::NoCalibrationEpisodes => {
                f.write_str("calibration needs at least one episode")
            }
            RunError::NoGoals => {
                f.write_str("the goal-conditioned policy file stores no goal to draw")
            }
            RunError::Agent { agent, n_agents } => write!(f, "agent {agent} of {n_agents}"),
            RunError::DifferentPolicies => {
                f.write_str("the two policy files have different headers (not the same policy)")
            }
            RunError::Node(i) => write!(f, "agent {i}'s node stopped"),
            RunError::NodesGone => write!(f, "the nodes stopped answering"),
        }
    }
}

impl std::error::Error for RunError {}

macro_rules! from_errors {
    ($($variant:ident($ty:ty)),* $(,)?) => {$(
        impl From<$ty> for RunError {
            fn from(e: $ty) -> Self {
                RunError::$variant(e)
            }
        }
    )*};
}

from_errors!(
    Policy(PolicyError),
    Build(BuildError),
    Step(StepError),
    Obs(LenMismatch),
    Scripted(ScriptedError),
    Faults(FaultError),
);

/// The task of `file`, with its agents, checked against `task`.
pub(crate) fn make_env(file: &AnyFile<'_>, task: impl Into<TaskDef>) -> Result<Task, RunError> {
    let task = task.into();
    let h = file.header();
    if h.task != task.policy_task() {
        return Err(PolicyError::WrongTask {
            expected: task.policy_task(),
            found: h.task,
        }
        .into());
    }
    let env = task.build(h.n_agents)?;
    if env.obs_dim() != h.obs_dim
        || env.n_actions() != h.n_actions
        || env.state_dim() != h.state_dim
    {
        return Err(PolicyError::Inconsistent("the file's dimensions are not the task's").into());
    }
    Ok(env)
}

/// Episode `episode`'s goal for every agent: a stored success state drawn with `rng`,
/// decomposed into the agents' individual goals (empty for the exploration policy).
pub(crate) fn draw_goals(file: &AnyFile<'_>, rng: &mut Rng) -> Result<Vec<Vec<f32>>, RunError> {
    let h = file.header();
    let n = h.n_agents;
    if h.kind == PolicyKind::Exploration {
        return Ok(vec![Vec::new(); n]);
    }
    if h.n_goals == 0 {
        return Err(RunError::NoGoals);
    }
    let mut state = vec![0.0; h.state_dim];
    file.goal(rng.below(h.n_goals as u32) as usize, &mut state)?;
    (0..n)
        .map(|i| {
            let mut g = vec![0.0; h.goal_len];
            file.individual_goal(i, &state, &mut g)?;
            Ok(g)
        })
        .collect()
}

/// The same episodes played centrally, every agent's decision made directly (no link, no
/// thread): the reference a fault-free decentralised run must equal.
pub fn centralised<'a>(
    file: impl Into<AnyFile<'a>>,
    task: impl Into<TaskDef>,
    episodes: u64,
    seed: u64,
) -> Result<(u64, f64, f64), RunError> {
    let file = &file.into();
    if episodes == 0 {
        return Err(RunError::NoEpisodes);
    }
    let mut env = make_env(file, task)?;
    let n = env.n_agents();
    let mut brains: Vec<Net> = (0..n).map(|_| Net::load(file)).collect::<Result<_, _>>()?;
    let h = *file.header();
    let mut rng = Rng::new(seed);
    let (mut successes, mut ret, mut steps) = (0u64, 0.0f64, 0u64);
    let mut obs = vec![0.0; h.obs_dim];
    for episode in 0..episodes {
        env.reset(episode);
        let goals = draw_goals(file, &mut rng)?;
        brains.iter_mut().for_each(Net::reset);
        while !env.is_done() {
            let mut acts = Vec::with_capacity(n);
            for (i, b) in brains.iter_mut().enumerate() {
                env.write_obs(i, &mut obs)?;
                acts.push(b.decide(i, &obs, &goals[i], env.avail_actions(i))?);
            }
            let out = env.step(&acts)?;
            ret += out.reward as f64;
            steps += 1;
            if out.done {
                successes += out.success as u64;
            }
        }
    }
    let k = episodes.max(1) as f64;
    Ok((successes, ret / k, steps as f64 / k))
}

enum ToNode {
    Msg(Down),
    Restart,
    Stop,
}

/// A decentralised run: see the module docs.
pub fn run<'a>(
    file: impl Into<AnyFile<'a>>,
    task: impl Into<TaskDef>,
    cfg: &RunConfig,
) -> Result<Report, RunError> {
    let file = &file.into();
    check(cfg)?;
    let env = make_env(file, task)?;
    let nodes = (0..env.n_agents())
        .map(|i| Node::new(i, file))
        .collect::<Result<Vec<_>, _>>()?;
    drive(
        env,
        nodes,
        cfg,
        |episode| episode,
        |rng| draw_goals(file, rng),
    )
}

/// A decentralised run of the core's scripted team policy `policy` on the built-in `task`
/// (its default agents and options), one scripted node per agent: episode `k` resets the
/// task, and every node's rule, with `cfg.seed + k`, as `isa scripted --seed` does, so a
/// fault-free run plays `isa scripted`'s episodes. Each episode starts with an empty goal
/// message (reliable, as a goal); the faults apply as in [`run`].
pub fn run_scripted(
    task: impl Into<TaskDef>,
    policy: ScriptedPolicy,
    cfg: &RunConfig,
) -> Result<Report, RunError> {
    check(cfg)?;
    let task = task.into();
    let n = match task {
        TaskDef::Scenario(s, _) => s.n_agents(),
        TaskDef::Builtin(t) => match (t.grid_kind(), t.scenario()) {
            (Some(kind), _) => kind.default_agents(),
            (None, Some(Ok(s))) => s.n_agents(),
            (None, Some(Err(e))) => return Err(BuildError::Scenario(e).into()),
            // Not reached (every task that is not a grid task is a scenario); `build`
            // refuses it.
            (None, None) => 0,
        },
    };
    let env = task.build(n)?;
    let layout = Layout::of_task(&env);
    let nodes = (0..n)
        .map(|i| {
            ScriptedAgent::new(policy, layout, i)
                .map(|a| Node::scripted(a, cfg.seed))
                .map_err(RunError::from)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let seed = cfg.seed;
    drive(
        env,
        nodes,
        cfg,
        |episode| seed.wrapping_add(episode),
        |_| Ok(vec![Vec::new(); n]),
    )
}

/// Refuses bad faults and a run of no episode.
fn check(cfg: &RunConfig) -> Result<(), RunError> {
    cfg.faults.validate()?;
    if cfg.episodes == 0 {
        return Err(RunError::NoEpisodes);
    }
    Ok(())
}

/// Plays `cfg.episodes` episodes of `env` with `nodes` (node `i` is agent `i`), each in its
/// own thread: episode `k` resets the task with `reset_seed(k)` and sends the goals that
/// `goals` draws.
fn drive(
    mut env: Task,
    nodes: Vec<Node>,
    cfg: &RunConfig,
    reset_seed: impl Fn(u64) -> u64,
    mut goals: impl FnMut(&mut Rng) -> Result<Vec<Vec<f32>>, RunError>,
) -> Result<Report, RunError> {
    let n = env.n_agents();
    // The nodes, each in its own thread with only its own policy copy and state.
    type Reply = (usize, Result<Result<Option<Up>, PolicyError>, usize>);
    let (reply_tx, reply_rx) = mpsc::channel::<Reply>();
    let mut to_nodes = Vec::with_capacity(n);
    let mut handles = Vec::with_capacity(n);
    for (i, mut node) in nodes.into_iter().enumerate() {
        let (tx, rx) = mpsc::channel::<ToNode>();
        let reply = reply_tx.clone();
        handles.push(thread::spawn(move || {
            while let Ok(cmd) = rx.recv() {
                match cmd {
                    ToNode::Msg(m) => {
                        // A panicking node answers with an error rather than leaving the world
                        // waiting for its reply.
                        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            node.handle(m)
                        }))
                        .map_err(|_| i);
                        if reply.send((i, r)).is_err() {
                            break;
                        }
                    }
                    ToNode::Restart => node.restart(),
                    ToNode::Stop => break,
                }
            }
            node
        }));
        to_nodes.push(tx);
    }
    // Only the nodes hold senders now: if they all stop, `recv` fails instead of waiting.
    drop(reply_tx);
    let mut down: Vec<Link<Down>> = (0..n)
        .map(|i| Link::new(cfg.faults, cfg.seed, 0x1000 + i as u64))
        .collect();
    let mut up: Vec<Link<Up>> = (0..n)
        .map(|i| Link::new(cfg.faults, cfg.seed, 0x2000 + i as u64))
        .collect();
    let mut goal_rng = Rng::new(cfg.seed);
    let mut fault_rng = Rng::with_stream(cfg.seed, 7);
    let send = |i: usize, m: ToNode| to_nodes[i].send(m).map_err(|_| RunError::Node(i));
    let recv = || reply_rx.recv().map_err(|_| RunError::NodesGone);

    let mut report = Report {
        episodes: cfg.episodes,
        successes: 0,
        mean_return: 0.0,
        mean_steps: 0.0,
        stays: 0,
        agent_steps: 0,
        down: LinkStats::default(),
        up: LinkStats::default(),
        nodes: Vec::new(),
    };
    let (mut total_return, mut total_steps) = (0.0f64, 0u64);
    let mut now: u64 = 0;
    let mut obs = vec![0.0; env.obs_dim()];
    for episode in 0..cfg.episodes {
        env.reset(reset_seed(episode));
        // The goals, reliably, before the first step.
        for (i, g) in goals(&mut goal_rng)?.into_iter().enumerate() {
            send(i, ToNode::Msg(Down::Goal { episode, goal: g }))?;
        }
        for _ in 0..n {
            recv()?.1.map_err(RunError::Node)??;
        }
        let mut step = 0u64;
        while !env.is_done() {
            for (i, link) in down.iter_mut().enumerate() {
                if cfg.faults.restart > 0.0 && fault_rng.next_f32() < cfg.faults.restart {
                    send(i, ToNode::Restart)?;
                }
                env.write_obs(i, &mut obs)?;
                link.send(
                    now,
                    Down::Obs {
                        episode,
                        step,
                        obs: obs.clone(),
                        avail: env.avail_actions(i).0,
                    },
                );
            }
            let mut expected = 0;
            for (i, link) in down.iter_mut().enumerate() {
                for m in link.deliver(now) {
                    send(i, ToNode::Msg(m))?;
                    expected += 1;
                }
            }
            for _ in 0..expected {
                let (i, r) = recv()?;
                if let Some(a) = r.map_err(RunError::Node)?? {
                    up[i].send(now, a);
                }
            }
            let mut acts = vec![0u8; n];
            for (i, link) in up.iter_mut().enumerate() {
                let mine = link
                    .deliver(now)
                    .into_iter()
                    .find(|a| a.episode == episode && a.step == step);
                match mine {
                    Some(a) => acts[i] = a.action,
                    None => report.stays += 1,
                }
            }
            report.agent_steps += n as u64;
            let out = env.step(&acts)?;
            total_return += out.reward as f64;
            total_steps += 1;
            if out.done {
                report.successes += out.success as u64;
            }
            step += 1;
            now += 1;
        }
    }
    for tx in &to_nodes {
        tx.send(ToNode::Stop).ok();
    }
    for (i, handle) in handles.into_iter().enumerate() {
        let node = handle.join().map_err(|_| RunError::Node(i))?;
        let mut ns = node.decision_ns.clone();
        ns.sort_unstable();
        report.nodes.push(NodeReport {
            agent: i,
            state_bytes: node.state_bytes(),
            needed_state_bytes: node.needed_state_bytes(),
            decisions: ns.len(),
            median_decision_ns: ns.get(ns.len() / 2).copied().unwrap_or(0),
            stale: node.stale,
            no_goal: node.no_goal,
            restarts: node.restarts,
        });
    }
    for l in &down {
        add(&mut report.down, &l.stats);
    }
    for l in &up {
        add(&mut report.up, &l.stats);
    }
    let k = cfg.episodes.max(1) as f64;
    report.mean_return = total_return / k;
    report.mean_steps = total_steps as f64 / k;
    Ok(report)
}

fn add(total: &mut LinkStats, s: &LinkStats) {
    total.sent += s.sent;
    total.dropped += s.dropped;
    total.delayed += s.delayed;
    total.duplicated += s.duplicated;
    total.delivered += s.delivered;
}
