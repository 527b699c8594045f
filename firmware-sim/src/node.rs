//! One agent's node: its own copy of the policy, its own recurrent state and goal, and
//! nothing else. It sees the world only through the messages it is sent.
//!
//! The policy is an exported network ([`Node::new`]) or one of the core's scripted team
//! policies ([`Node::scripted`], `isa_core::scripted`): a scripted node takes the same
//! messages, an empty goal starting each episode (it then restarts its rule's random stream
//! and memory with the run's seed + the episode).

use std::time::Instant;

use isa_core::env::ActionMask;
use isa_core::policy::quant::{
    quantize_value, row_count, weight_count, QAgentState, QuantFile, QuantPolicy,
};
use isa_core::policy::{param_count, AgentState, Policy, PolicyError, PolicyFile, PolicyHeader};
use isa_core::scripted::ScriptedAgent;

/// Hidden-size capacity: the skirmish presets' 64 (the grid tasks' is 12).
pub const MAX_HIDDEN: usize = 64;
/// Action-count capacity: every action an `ActionMask` holds (the built-in scenarios have at
/// most 17, `10m_vs_11m`'s).
pub const MAX_ACTIONS: usize = 32;
/// Goal-length capacity: a goal of every state dimension of any scenario the skirmish engine
/// takes (`isa_core::skirmish::MAX_STATE_DIM`; the largest built-in state, `10m_vs_11m`'s,
/// has 243 dimensions).
pub const MAX_GOAL: usize = 256;
/// Input-length capacity: observation + actions + agents + goal of every built-in task with
/// a goal of its whole state (at most `10m_vs_11m`'s 105 + 17 + 10 + 243 = 375).
pub const MAX_INPUT: usize = 384;
/// Parameter capacity: the network of [`MAX_INPUT`] inputs, [`MAX_HIDDEN`] units and
/// [`MAX_ACTIONS`] actions (51,808 values, 207 KB per node, on the heap).
pub const MAX_PARAMS: usize = param_count(MAX_INPUT, MAX_HIDDEN, MAX_ACTIONS);

/// The policy as a node stores it.
pub type NodePolicy = Policy<MAX_PARAMS, MAX_HIDDEN, MAX_INPUT>;

/// An int8 quantised policy as a node stores it (the same capacities as [`NodePolicy`]).
pub type QNodePolicy = QuantPolicy<
    { weight_count(MAX_INPUT, MAX_HIDDEN, MAX_ACTIONS) },
    { row_count(MAX_HIDDEN, MAX_ACTIONS) },
    MAX_HIDDEN,
    MAX_INPUT,
>;

/// A validated policy file of either number format: f32 (versions 1 and 2) or int8
/// (version 3).
#[derive(Debug, Clone, Copy)]
pub enum AnyFile<'a> {
    /// An f32 file.
    F32(PolicyFile<'a>),
    /// An int8 quantised file.
    Int8(QuantFile<'a>),
}

impl<'a> AnyFile<'a> {
    /// Parses `bytes` as whichever format its version names.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, PolicyError> {
        match PolicyFile::parse(bytes) {
            Err(PolicyError::Quantized) => QuantFile::parse(bytes).map(AnyFile::Int8),
            r => r.map(AnyFile::F32),
        }
    }

    /// The header.
    pub fn header(&self) -> &PolicyHeader {
        match self {
            AnyFile::F32(f) => f.header(),
            AnyFile::Int8(f) => f.header(),
        }
    }

    /// Stored success state `k` into `out`.
    pub fn goal(&self, k: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        match self {
            AnyFile::F32(f) => f.goal(k, out),
            AnyFile::Int8(f) => f.goal(k, out),
        }
    }

    /// Agent `agent`'s individual goal of the success state `state`, into `out`.
    pub fn individual_goal(
        &self,
        agent: usize,
        state: &[f32],
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        match self {
            AnyFile::F32(f) => f.individual_goal(agent, state, out),
            AnyFile::Int8(f) => f.individual_goal(agent, state, out),
        }
    }
}

impl<'a> From<&PolicyFile<'a>> for AnyFile<'a> {
    fn from(f: &PolicyFile<'a>) -> Self {
        AnyFile::F32(*f)
    }
}

impl<'a> From<&QuantFile<'a>> for AnyFile<'a> {
    fn from(f: &QuantFile<'a>) -> Self {
        AnyFile::Int8(*f)
    }
}

impl<'a> From<&AnyFile<'a>> for AnyFile<'a> {
    fn from(f: &AnyFile<'a>) -> Self {
        *f
    }
}

/// One agent's decision maker: its own copy of the policy, its recurrent state and its input
/// buffers. The int8 one quantises the observation and goal it is given by the file's input
/// scales, then decides in integers.
#[derive(Debug, Clone)]
pub enum Net {
    /// An f32 policy.
    F32 {
        /// The policy.
        policy: Box<NodePolicy>,
        /// Hidden state and previous action.
        state: AgentState<MAX_HIDDEN>,
        /// The network input.
        input: Vec<f32>,
    },
    /// An int8 quantised policy.
    Int8 {
        /// The policy.
        policy: Box<QNodePolicy>,
        /// The input columns' scales.
        scales: Vec<f32>,
        /// Hidden state (Q15) and previous action.
        state: QAgentState<MAX_HIDDEN>,
        /// The quantised observation, goal and network input.
        buffers: (Vec<i8>, Vec<i8>, Vec<i8>),
    },
}

impl Net {
    /// A copy of `file`'s policy, at the start of an episode.
    pub fn load<'a>(file: impl Into<AnyFile<'a>>) -> Result<Self, PolicyError> {
        Ok(match file.into() {
            AnyFile::F32(f) => {
                let policy = Box::new(NodePolicy::load(&f)?);
                let input = vec![0.0; policy.header().input];
                Net::F32 {
                    policy,
                    state: AgentState::default(),
                    input,
                }
            }
            AnyFile::Int8(f) => {
                let policy = Box::new(QNodePolicy::load(&f)?);
                let h = *policy.header();
                Net::Int8 {
                    policy,
                    scales: (0..h.input).map(|j| f.input_scale(j)).collect(),
                    state: QAgentState::default(),
                    buffers: (vec![0; h.obs_dim], vec![0; h.goal_len], vec![0; h.input]),
                }
            }
        })
    }

    /// The policy's header.
    pub fn header(&self) -> &PolicyHeader {
        match self {
            Net::F32 { policy, .. } => policy.header(),
            Net::Int8 { policy, .. } => policy.header(),
        }
    }

    /// Back to the start of an episode (hidden state and previous action lost).
    pub fn reset(&mut self) {
        match self {
            Net::F32 { state, .. } => state.reset(),
            Net::Int8 { state, .. } => state.reset(),
        }
    }

    /// Sets the previous action (as if it had chosen `action`).
    pub fn set_prev_action(&mut self, action: u8) {
        match self {
            Net::F32 { state, .. } => state.prev_action = Some(action),
            Net::Int8 { state, .. } => state.prev_action = Some(action),
        }
    }

    /// One greedy decision of agent `agent` on its observation and goal.
    pub fn decide(
        &mut self,
        agent: usize,
        obs: &[f32],
        goal: &[f32],
        avail: ActionMask,
    ) -> Result<u8, PolicyError> {
        match self {
            Net::F32 {
                policy,
                state,
                input,
            } => {
                policy.write_input(agent, state, obs, goal, input)?;
                policy.act(state, input, avail, None)
            }
            Net::Int8 {
                policy,
                scales,
                state,
                buffers: (oq, gq, input),
            } => {
                let h = *policy.header();
                if obs.len() != oq.len() || goal.len() > gq.len() {
                    return Err(PolicyError::Len {
                        what: "observation",
                        expected: oq.len(),
                        got: obs.len(),
                    });
                }
                let goal_at = h.obs_dim + h.n_actions + h.n_agents;
                for (j, (o, &v)) in oq.iter_mut().zip(obs).enumerate() {
                    *o = quantize_value(v, scales[j]);
                }
                let gq = &mut gq[..goal.len()];
                for (j, (o, &v)) in gq.iter_mut().zip(goal).enumerate() {
                    *o = quantize_value(v, scales.get(goal_at + j).copied().unwrap_or(0.0));
                }
                let p = QNodePolicy::as_ref(policy);
                p.write_input(agent, state, oq, gq, input)?;
                p.act(state, input, avail)
            }
        }
    }
}

/// World to node.
#[derive(Debug, Clone, PartialEq)]
pub enum Down {
    /// The agent's individual goal for `episode` (sent once, before its first observation).
    Goal {
        /// Episode number.
        episode: u64,
        /// g_i, padded to G.
        goal: Vec<f32>,
    },
    /// The agent's observation at `step` of `episode` and its available actions.
    Obs {
        /// Episode number.
        episode: u64,
        /// Step within the episode.
        step: u64,
        /// obs_i.
        obs: Vec<f32>,
        /// Available actions.
        avail: u32,
    },
}

/// Node to world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Up {
    /// The agent.
    pub agent: usize,
    /// Episode the observation belonged to.
    pub episode: u64,
    /// Step the observation belonged to.
    pub step: u64,
    /// The chosen action.
    pub action: u8,
}

/// The part of a node that changes while it runs (what a microcontroller would hold in RAM).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeState {
    /// The goal of the current episode, if it has arrived.
    pub goal: Option<(u64, [f32; MAX_GOAL])>,
    /// The newest (episode, step) acted on.
    pub last: Option<(u64, u64)>,
}

/// What decides in a node.
#[derive(Debug)]
enum Brain {
    /// An exported policy, f32 or int8.
    Network(Box<Net>),
    /// A scripted rule, and the run's seed (episode `k` restarts it with seed + k).
    Scripted(Box<ScriptedAgent>, u64),
}

impl Brain {
    /// Back to the start of an episode: a network's recurrent state is lost (a scripted
    /// rule restarts when its episode's goal arrives).
    fn reset(&mut self) {
        if let Brain::Network(n) = self {
            n.reset();
        }
    }
}

/// One agent's node.
#[derive(Debug)]
pub struct Node {
    agent: usize,
    brain: Brain,
    state: NodeState,
    /// Nanoseconds per decision, one entry per decision made.
    pub decision_ns: Vec<u64>,
    /// Observations ignored as duplicates or older than one already acted on.
    pub stale: u64,
    /// Observations ignored because the episode's goal had not arrived.
    pub no_goal: u64,
    /// Restarts so far.
    pub restarts: u64,
}

impl Node {
    /// Agent `agent`'s node, with its own copy of the policy in `file`.
    pub fn new<'a>(agent: usize, file: impl Into<AnyFile<'a>>) -> Result<Self, PolicyError> {
        let net = Net::load(file)?;
        let h = *net.header();
        if h.goal_len > MAX_GOAL {
            return Err(PolicyError::Capacity {
                what: "goal length",
                got: h.goal_len,
                max: MAX_GOAL,
            });
        }
        if agent >= h.n_agents {
            return Err(PolicyError::Agent(agent));
        }
        Ok(Node {
            agent,
            brain: Brain::Network(Box::new(net)),
            state: NodeState {
                goal: None,
                last: None,
            },
            decision_ns: Vec::new(),
            stale: 0,
            no_goal: 0,
            restarts: 0,
        })
    }

    /// A node that plays the scripted agent `agent` (its index is the node's), whose
    /// episode `k` is seeded `seed + k` (as `isa scripted --seed` seeds it).
    pub fn scripted(agent: ScriptedAgent, seed: u64) -> Node {
        Node {
            agent: agent.agent(),
            brain: Brain::Scripted(Box::new(agent), seed),
            state: NodeState {
                goal: None,
                last: None,
            },
            decision_ns: Vec::new(),
            stale: 0,
            no_goal: 0,
            restarts: 0,
        }
    }

    /// Bytes of mutable state the node holds (its [`NodeState`] and its recurrent state; a
    /// scripted node's rule instead, its random stream and memory).
    pub fn state_bytes(&self) -> usize {
        match &self.brain {
            Brain::Network(n) => {
                std::mem::size_of::<NodeState>()
                    + match **n {
                        Net::F32 { .. } => std::mem::size_of::<AgentState<MAX_HIDDEN>>(),
                        Net::Int8 { .. } => std::mem::size_of::<QAgentState<MAX_HIDDEN>>(),
                    }
            }
            Brain::Scripted(..) => std::mem::size_of::<ScriptedAgent>(),
        }
    }

    /// Bytes of mutable state a node sized exactly for its policy needs: the hidden vector
    /// (4 bytes a unit in f32, 2 in int8), the previous action, the goal and the
    /// (episode, step) stamp (a scripted node: its rule and the stamp).
    pub fn needed_state_bytes(&self) -> usize {
        match &self.brain {
            Brain::Network(n) => {
                let h = n.header();
                let unit = match **n {
                    Net::F32 { .. } => 4,
                    Net::Int8 { .. } => 2,
                };
                unit * h.hidden + 1 + 4 * h.goal_len + 16
            }
            Brain::Scripted(..) => std::mem::size_of::<ScriptedAgent>() + 16,
        }
    }

    /// A restart: the recurrent state (hidden vector, previous action) is lost; the goal,
    /// written to non-volatile memory when it arrived, survives.
    pub fn restart(&mut self) {
        self.brain.reset();
        self.restarts += 1;
    }

    /// Handles one message; returns the action to send back, if any.
    pub fn handle(&mut self, msg: Down) -> Result<Option<Up>, PolicyError> {
        let goal_len = match &self.brain {
            Brain::Network(n) => n.header().goal_len,
            Brain::Scripted(..) => 0,
        };
        match msg {
            Down::Goal { episode, goal } => {
                if self.state.goal.is_some_and(|(e, _)| e >= episode) {
                    return Ok(None); // a duplicate
                }
                if goal.len() != goal_len {
                    return Err(PolicyError::Len {
                        what: "goal message",
                        expected: goal_len,
                        got: goal.len(),
                    });
                }
                if let Brain::Scripted(a, seed) = &mut self.brain {
                    a.reset(seed.wrapping_add(episode));
                }
                let mut g = [0.0f32; MAX_GOAL];
                g[..goal.len()].copy_from_slice(&goal);
                self.state.goal = Some((episode, g));
                self.brain.reset();
                Ok(None)
            }
            Down::Obs {
                episode,
                step,
                obs,
                avail,
            } => {
                if self.state.last.is_some_and(|last| last >= (episode, step)) {
                    self.stale += 1;
                    return Ok(None);
                }
                let goal = match self.state.goal {
                    Some((e, ref g)) if e == episode => &g[..goal_len],
                    _ => {
                        self.no_goal += 1;
                        return Ok(None);
                    }
                };
                if self.state.last.is_some_and(|(e, _)| e != episode) {
                    // A new episode whose goal came: its first observation.
                    self.brain.reset();
                }
                let started = Instant::now();
                let action = match &mut self.brain {
                    Brain::Network(n) => n.decide(self.agent, &obs, goal, ActionMask(avail))?,
                    Brain::Scripted(a, _) => {
                        a.act(&obs, ActionMask(avail))
                            .map_err(|l| PolicyError::Len {
                                what: l.what,
                                expected: l.expected,
                                got: l.got,
                            })?
                    }
                };
                self.decision_ns.push(started.elapsed().as_nanos() as u64);
                self.state.last = Some((episode, step));
                Ok(Some(Up {
                    agent: self.agent,
                    episode,
                    step,
                    action,
                }))
            }
        }
    }
}
