//! One agent's node: its own copy of the policy, its own recurrent state and goal, and
//! nothing else. It sees the world only through the messages it is sent.
//!
//! The policy is an exported network ([`Node::new`]) or one of the core's scripted team
//! policies ([`Node::scripted`], `isa_core::scripted`): a scripted node takes the same
//! messages, an empty goal starting each episode (it then restarts its rule's random stream
//! and memory with the run's seed + the episode).

use std::time::Instant;

use isa_core::env::ActionMask;
use isa_core::policy::{param_count, AgentState, Policy, PolicyError, PolicyFile};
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
    /// Hidden state and previous action.
    pub agent: AgentState<MAX_HIDDEN>,
    /// The goal of the current episode, if it has arrived.
    pub goal: Option<(u64, [f32; MAX_GOAL])>,
    /// The newest (episode, step) acted on.
    pub last: Option<(u64, u64)>,
}

/// What decides in a node.
#[derive(Debug)]
enum Brain {
    /// An exported policy.
    Network(Box<NodePolicy>),
    /// A scripted rule, and the run's seed (episode `k` restarts it with seed + k).
    Scripted(Box<ScriptedAgent>, u64),
}

/// One agent's node.
#[derive(Debug)]
pub struct Node {
    agent: usize,
    brain: Brain,
    state: NodeState,
    input: Vec<f32>,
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
    pub fn new(agent: usize, file: &PolicyFile<'_>) -> Result<Self, PolicyError> {
        let policy = Box::new(NodePolicy::load(file)?);
        let h = *policy.header();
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
            input: vec![0.0; h.input],
            brain: Brain::Network(policy),
            state: NodeState {
                agent: AgentState::default(),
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
                agent: AgentState::default(),
                goal: None,
                last: None,
            },
            input: Vec::new(),
            decision_ns: Vec::new(),
            stale: 0,
            no_goal: 0,
            restarts: 0,
        }
    }

    /// Bytes of mutable state the node holds (its [`NodeState`]; a scripted node's rule
    /// instead, its random stream and memory).
    pub fn state_bytes(&self) -> usize {
        match &self.brain {
            Brain::Network(_) => std::mem::size_of::<NodeState>(),
            Brain::Scripted(..) => std::mem::size_of::<ScriptedAgent>(),
        }
    }

    /// Bytes of mutable state a node sized exactly for its policy needs: the hidden vector,
    /// the previous action, the goal and the (episode, step) stamp (a scripted node: its
    /// rule and the stamp).
    pub fn needed_state_bytes(&self) -> usize {
        match &self.brain {
            Brain::Network(p) => {
                let h = p.header();
                4 * h.hidden + 1 + 4 * h.goal_len + 16
            }
            Brain::Scripted(..) => std::mem::size_of::<ScriptedAgent>() + 16,
        }
    }

    /// A restart: the recurrent state (hidden vector, previous action) is lost; the goal,
    /// written to non-volatile memory when it arrived, survives.
    pub fn restart(&mut self) {
        self.state.agent.reset();
        self.restarts += 1;
    }

    /// Handles one message; returns the action to send back, if any.
    pub fn handle(&mut self, msg: Down) -> Result<Option<Up>, PolicyError> {
        let goal_len = match &self.brain {
            Brain::Network(p) => p.header().goal_len,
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
                self.state.agent.reset();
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
                    self.state.agent.reset();
                }
                let started = Instant::now();
                let action = match &mut self.brain {
                    Brain::Network(p) => {
                        p.write_input(self.agent, &self.state.agent, &obs, goal, &mut self.input)?;
                        p.act(&mut self.state.agent, &self.input, ActionMask(avail), None)?
                    }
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
