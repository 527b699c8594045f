//! Exported policies: the `.isa` file format, its validation, and the actor's forward pass
//! in fixed buffers, so that one agent can act on a microcontroller with only its own
//! observation and its individual goal.
//!
//! # The file (version 2, every number little-endian)
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 8 | magic `ISAPOLCY` |
//! | 8 | 2 | version, 2 |
//! | 10 | 1 | task: a [`TaskId`] code, 0 navigation, 1 unlock, 2 shooting, 3 `3m`, 4 `8m`, 5 `8m_vs_9m`, 6 `10m_vs_11m`, 7 `2s_vs_1sc` |
//! | 11 | 1 | policy: 0 exploration, 1 goal-conditioned |
//! | 12 | 2 | agents N |
//! | 14 | 2 | actions A |
//! | 16 | 2 | observation length O |
//! | 18 | 2 | network input I = O + A + N (+ G when goal-conditioned) |
//! | 20 | 2 | hidden size H |
//! | 22 | 2 | goal length G (0 for the exploration policy) |
//! | 24 | 2 | state length S |
//! | 26 | 2 | stored goals K |
//! | 28 | 2·N·G | per agent, G state indices: slot j of the agent's individual goal is state value `index[j]`, or 0 when `index[j]` is `0xFFFF` (padding) |
//! | … | 4·K·S | K success states (goals to draw from), f32 |
//! | … | 4·P | the actor's parameters, f32, in [`param_layout`] order (PyTorch layouts) |
//! | end − 4 | 4 | CRC-32 (IEEE 802.3) of every byte before it |
//!
//! A skirmish task (codes 3 to 7) is the built-in scenario with the default
//! [`SkirmishOptions`](crate::skirmish::SkirmishOptions) (super sparse, a time-out worth 0),
//! as the trainer builds it; [`TaskId::build`] builds the task a file names.
//!
//! **Version 1** (the first format, read but no longer written) has the same layout, and its
//! task field holds only the grid codes 0 to 2: a version-1 file naming another code is
//! refused as [`PolicyError::UnknownTask`], as is a version-2 file naming a code above 7.
//! Version 2 changed nothing else, so a version-1 file and the version-2 file of the same
//! policy differ only in bytes 8..10 and the checksum.
//!
//! **Version 3** is the int8 quantised form of a policy, with the same header, goal indices
//! and goals and integer rows in place of the f32 parameters: see [`quant`]. This module's
//! [`PolicyFile::parse`] refuses it ([`PolicyError::Quantized`]).
//!
//! **Versions 4 and 5** are the policies of a scenario read from a file (`isa train
//! --scenario FILE`): version 4 is version 2's f32 file and version 5 version 3's int8 file
//! with, in both, task code 8 ([`SCENARIO_CODE`]) and a 40-byte *scenario record* between the
//! header and the goal indices (every later offset moves by 40):
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 28 | 32 | the scenario's `name`, ASCII, padded with NUL bytes |
//! | 60 | 8 | [`fnv1a64`](crate::skirmish::scenario::fnv1a64) of the scenario file's bytes, `u64` |
//!
//! The header's task is then [`PolicyTask::Scenario`] with that [`ScenarioTag`]; an executor
//! given the scenario file ([`TaskDef::from_scenario_text`]) refuses a policy whose name or
//! hash differ ([`PolicyError::WrongTask`], naming both). Task code 8 in a file of version 1,
//! 2 or 3, or another code in a file of version 4 or 5, is [`PolicyError::UnknownTask`]; a
//! record whose name is not a scenario name is [`PolicyError::Inconsistent`]. The built-in
//! tasks are still written as versions 2 and 3, byte for byte as before, and a build before
//! versions 4 and 5 refuses their files as [`PolicyError::UnsupportedVersion`].
//!
//! The network is `Linear(I, H) + ReLU -> GRUCell(H, H) -> LayerNorm(H) -> Linear(H, A)`; the
//! carried hidden state is the GRU's output. An agent's input is
//! `[obs_i, onehot(previous action, A; all zero before the first), onehot(i, N), g_i]`.
//!
//! [`PolicyFile::parse`] validates a file once (each problem its own [`PolicyError`]);
//! [`Policy::load`] copies it into fixed-capacity storage; [`Policy::act`] makes one decision
//! ([`Policy::write_input`] builds its input, [`Policy::forward`] runs the network).
//!
//! The forward pass has a fixed-size path for hidden size 12 (the trainer's), whose dot
//! products are a few lines of Arm assembly on Cortex-M cores with an FPU and plain loops
//! elsewhere: the same numbers bit for bit on every target. On an emulated Cortex-M4 one
//! decision of the navigation policy takes about 2,940 instructions (`tests/firmware`).
//! Other sizes, such as the skirmish presets' 64, take a general path over arrays of the
//! hidden capacity `H`, whose matrix-vector products and input layer are blocks of 16 rows of
//! Arm assembly on the same cores (plain loops elsewhere, the same numbers): a 3m decision at
//! hidden 64 (29,257 parameters) takes about 52,600 instructions on the emulated Cortex-M4 and
//! about 9 µs on the host (`firmware-sim`).

use core::fmt;

use crate::env::ActionMask;
use crate::rng::Rng;
use crate::skirmish::scenario::MAX_NAME_LEN;
use crate::skirmish::ScenarioTag;
pub use crate::task::PolicyTask;
#[allow(unused_imports)] // named by the module docs
use crate::task::TaskDef;
use crate::task::TaskId;

mod kernel;
pub mod quant;

/// The file's first bytes.
pub const MAGIC: [u8; 8] = *b"ISAPOLCY";
/// The format version this crate writes for an f32 policy of a built-in task.
pub const VERSION: u16 = 2;
/// The oldest format version this crate reads (grid tasks only).
pub const MIN_VERSION: u16 = 1;
/// The format version of an f32 policy of a scenario file (version 2 with a scenario record).
pub const SCENARIO_VERSION: u16 = 4;
/// The newest format version this crate reads (the int8 file of a scenario file's policy).
pub const MAX_VERSION: u16 = 5;
/// The task code of a scenario file (versions 4 and 5).
pub const SCENARIO_CODE: u8 = 8;
/// Bytes of the fixed header, before the scenario record (versions 4 and 5) or the goal
/// indices.
pub const HEADER_LEN: usize = 28;
/// Bytes of a scenario record: the name (32) and the hash (8).
pub const SCENARIO_RECORD_LEN: usize = MAX_NAME_LEN + 8;
/// Index marking a padding slot of an individual goal.
pub const PAD: u16 = 0xFFFF;
/// LayerNorm's epsilon, as PyTorch's default.
pub const LN_EPS: f32 = 1e-5;

/// Which of ISA's two policies a file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PolicyKind {
    /// pi^e, trained with the count bonus; its input has no goal.
    Exploration,
    /// pi, trained with the credit-assignment reward; its input ends with the goal g_i.
    GoalConditioned,
}

/// The header of a policy file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PolicyHeader {
    /// The task the policy was trained on: a built-in one, or a scenario file's tag.
    pub task: PolicyTask,
    /// Which policy.
    pub kind: PolicyKind,
    /// Agents N.
    pub n_agents: usize,
    /// Actions A.
    pub n_actions: usize,
    /// Observation length O.
    pub obs_dim: usize,
    /// Network input I.
    pub input: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// Goal length G.
    pub goal_len: usize,
    /// State length S.
    pub state_dim: usize,
    /// Stored goals K.
    pub n_goals: usize,
}

impl PolicyHeader {
    /// Number of actor parameters.
    pub fn param_count(&self) -> usize {
        param_count(self.input, self.hidden, self.n_actions)
    }

    /// Total length of a file with this header, in 64 bits: every header field is a `u16`,
    /// so this cannot overflow, where `usize` arithmetic can on a 32-bit target.
    pub fn file_len_u64(&self) -> u64 {
        let (n, a, i, h, g, s, k) = (
            self.n_agents as u64,
            self.n_actions as u64,
            self.input as u64,
            self.hidden as u64,
            self.goal_len as u64,
            self.state_dim as u64,
            self.n_goals as u64,
        );
        let params = h * i + h + 6 * h * h + 6 * h + 2 * h + a * h + a;
        self.indices_at() as u64 + 2 * n * g + 4 * k * s + 4 * params + 4
    }

    /// Total length of a file with this header (for a header of a file that fits in memory,
    /// e.g. one [`PolicyFile::parse`] accepted; see [`PolicyHeader::file_len_u64`]).
    pub fn file_len(&self) -> usize {
        self.indices_at()
            + 2 * self.n_agents * self.goal_len
            + 4 * self.n_goals * self.state_dim
            + 4 * self.param_count()
            + 4
    }

    /// Bytes before the goal indices: the header, and a scenario file's record.
    pub(crate) fn indices_at(&self) -> usize {
        match self.task {
            PolicyTask::Builtin(_) => HEADER_LEN,
            PolicyTask::Scenario(_) => HEADER_LEN + SCENARIO_RECORD_LEN,
        }
    }

    /// The format version of the f32 file of this header: [`VERSION`], or
    /// [`SCENARIO_VERSION`] for a scenario file's policy.
    pub const fn f32_version(&self) -> u16 {
        match self.task {
            PolicyTask::Builtin(_) => VERSION,
            PolicyTask::Scenario(_) => SCENARIO_VERSION,
        }
    }

    fn goals_at(&self) -> usize {
        self.indices_at() + 2 * self.n_agents * self.goal_len
    }

    fn weights_at(&self) -> usize {
        self.goals_at() + 4 * self.n_goals * self.state_dim
    }
}

/// Number of actor parameters of a network with input `input`, hidden size `hidden` and
/// `actions` actions: the sum of [`param_layout`]'s counts, `H·I + H + 6·H² + 6·H + 2·H +
/// A·H + A`. A `const fn`, so that a build can size a [`Policy`] for the largest network it
/// takes (`Policy<{ param_count(I, H, A) }, H, I>`).
pub const fn param_count(input: usize, hidden: usize, actions: usize) -> usize {
    let (i, h, a) = (input, hidden, actions);
    h * i + h + 6 * h * h + 6 * h + 2 * h + a * h + a
}

/// The actor's parameters in file order: name and number of values.
pub fn param_layout(input: usize, hidden: usize, actions: usize) -> [(&'static str, usize); 10] {
    let (i, h, o) = (input, hidden, actions);
    [
        ("fc.weight", h * i),
        ("fc.bias", h),
        ("gru.weight_ih_l0", 3 * h * h),
        ("gru.weight_hh_l0", 3 * h * h),
        ("gru.bias_ih_l0", 3 * h),
        ("gru.bias_hh_l0", 3 * h),
        ("norm.weight", h),
        ("norm.bias", h),
        ("head.weight", o * h),
        ("head.bias", o),
    ]
}

/// Why a policy file was refused, or a decision could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PolicyError {
    /// The file ends before `needed` bytes.
    Truncated {
        /// Bytes the header says the file has (or the header itself).
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The file is longer than its header says.
    TrailingBytes {
        /// Bytes the header says the file has.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// Not a policy file.
    BadMagic,
    /// A version this build does not read.
    UnsupportedVersion(u16),
    /// The stored checksum does not match the contents.
    Checksum {
        /// In the file.
        stored: u32,
        /// Of the contents.
        computed: u32,
    },
    /// An unknown task code.
    UnknownTask(u8),
    /// An unknown policy code.
    UnknownKind(u8),
    /// A dimension is zero, or the input length does not add up.
    Inconsistent(&'static str),
    /// A goal index names no state dimension.
    GoalIndex {
        /// The agent.
        agent: usize,
        /// The index.
        index: u16,
    },
    /// A dimension exceeds this build's capacity.
    Capacity {
        /// Which dimension.
        what: &'static str,
        /// Its value.
        got: usize,
        /// The capacity.
        max: usize,
    },
    /// The policy is for another task (or another scenario file: a name or hash differs).
    WrongTask {
        /// The task asked for.
        expected: PolicyTask,
        /// The file's.
        found: PolicyTask,
    },
    /// A caller's buffer has the wrong length.
    Len {
        /// Which buffer.
        what: &'static str,
        /// The length needed.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An agent index beyond the file's agents.
    Agent(usize),
    /// An int8 quantised file (format version 3) given to the f32 agent.
    Quantized,
    /// An f32 file (format version 1 or 2) given to an integer-only agent.
    NotQuantized(u16),
    /// A policy the quantiser cannot express in integers.
    Quantize(&'static str),
    /// A stored weight or goal value is NaN or infinite.
    NotFinite {
        /// `"weight"` or `"goal value"`.
        what: &'static str,
        /// Its index among the file's weights (in [`param_layout`] order) or goal values.
        index: usize,
    },
}

impl fmt::Display for PolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PolicyError::Truncated { needed, got } => {
                write!(f, "truncated policy file: {got} bytes, expected {needed}")
            }
            PolicyError::TrailingBytes { expected, got } => {
                write!(f, "policy file has {got} bytes, its header says {expected}")
            }
            PolicyError::BadMagic => write!(f, "not a policy file (bad magic bytes)"),
            PolicyError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "policy file version {v}, this build reads versions {MIN_VERSION} to {MAX_VERSION}"
                )
            }
            PolicyError::Checksum { stored, computed } => write!(
                f,
                "policy file is damaged: checksum {stored:#010x}, contents give {computed:#010x}"
            ),
            PolicyError::UnknownTask(t) => write!(f, "policy file names unknown task code {t}"),
            PolicyError::UnknownKind(k) => write!(f, "policy file names unknown policy {k}"),
            PolicyError::Inconsistent(what) => write!(f, "inconsistent policy file: {what}"),
            PolicyError::GoalIndex { agent, index } => write!(
                f,
                "policy file: agent {agent}'s goal index {index} is beyond the state"
            ),
            PolicyError::Capacity { what, got, max } => {
                write!(f, "policy {what} is {got}, this build holds at most {max}")
            }
            PolicyError::WrongTask { expected, found } => {
                write!(f, "policy was trained on {found}, not {expected}")
            }
            PolicyError::Len {
                what,
                expected,
                got,
            } => write!(f, "{what} has length {got}, expected {expected}"),
            PolicyError::Agent(i) => write!(f, "agent {i} is not in the policy file"),
            PolicyError::Quantized => write!(
                f,
                "policy file version 3 holds an int8 quantised network: load it with \
                 `policy::quant::QuantFile` (the integer agent), not as an f32 policy"
            ),
            PolicyError::Quantize(what) => write!(f, "cannot quantise the policy: {what}"),
            PolicyError::NotQuantized(v) => write!(
                f,
                "policy file version {v} holds an f32 network, and this agent runs only int8 \
                 quantised policies (version 3: `isa export --quantize int8`)"
            ),
            PolicyError::NotFinite { what, index } => {
                write!(f, "policy {what} {index} is not a finite number")
            }
        }
    }
}

impl core::error::Error for PolicyError {}

/// CRC-32 (IEEE 802.3, reflected, as zlib's `crc32`) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in bytes {
        crc ^= byte as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// The task of code `code` in a file of format `version` (1: the grid tasks only).
fn task_of(version: u16, code: u8) -> Result<TaskId, PolicyError> {
    match TaskId::from_code(code) {
        Some(task) if version >= 2 || !task.is_skirmish() => Ok(task),
        _ => Err(PolicyError::UnknownTask(code)),
    }
}

/// The network input `[obs, onehot(previous action), onehot(agent), goal]` of agent `agent`
/// into `out`, in either number format (`zero` and `one` its values of the one-hots), after
/// checking every length against the header: the layout both the f32 and the int8 paths use.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_input_of<T: Copy>(
    h: &PolicyHeader,
    agent: usize,
    prev_action: Option<u8>,
    obs: &[T],
    goal: &[T],
    out: &mut [T],
    zero: T,
    one: T,
) -> Result<(), PolicyError> {
    if agent >= h.n_agents {
        return Err(PolicyError::Agent(agent));
    }
    check_len("observation", h.obs_dim, obs.len())?;
    let g = match h.kind {
        PolicyKind::Exploration => 0,
        PolicyKind::GoalConditioned => h.goal_len,
    };
    check_len("goal", g, goal.len())?;
    check_len("input buffer", h.input, out.len())?;
    let (o, rest) = out.split_at_mut(h.obs_dim);
    o.copy_from_slice(obs);
    let (a, rest) = rest.split_at_mut(h.n_actions);
    for (k, v) in a.iter_mut().enumerate() {
        *v = if prev_action == Some(k as u8) {
            one
        } else {
            zero
        };
    }
    let (i, rest) = rest.split_at_mut(h.n_agents);
    for (k, v) in i.iter_mut().enumerate() {
        *v = if k == agent { one } else { zero };
    }
    rest.copy_from_slice(goal);
    Ok(())
}

/// Whether format `version` is an int8 one (3, or 5 for a scenario file's policy).
pub const fn is_quant_version(version: u16) -> bool {
    version == quant::QUANT_VERSION || version == quant::QUANT_SCENARIO_VERSION
}

/// Whether format `version` is an f32 one this build reads (1, 2, or 4 for a scenario
/// file's policy).
pub const fn is_f32_version(version: u16) -> bool {
    (MIN_VERSION <= version && version <= VERSION) || version == SCENARIO_VERSION
}

/// The first checks of both formats: long enough for a header, the magic; gives the version.
pub(crate) fn read_version(bytes: &[u8]) -> Result<u16, PolicyError> {
    if bytes.len() < HEADER_LEN + 4 {
        return Err(PolicyError::Truncated {
            needed: HEADER_LEN + 4,
            got: bytes.len(),
        });
    }
    if bytes[..8] != MAGIC {
        return Err(PolicyError::BadMagic);
    }
    Ok(u16_at(bytes, 8))
}

/// The checks both formats make once the header is read, in this order: the file is exactly
/// `needed` bytes long (its format's length for this header), its checksum, the header's
/// codes and every goal index.
pub(crate) fn check_frame(
    bytes: &[u8],
    header: PolicyHeader,
    needed: u64,
) -> Result<PolicyFile<'_>, PolicyError> {
    // In 64 bits: once it is known not to exceed the slice, the `usize` offsets below
    // cannot overflow either.
    if (bytes.len() as u64) < needed {
        return Err(PolicyError::Truncated {
            needed: usize::try_from(needed).unwrap_or(usize::MAX),
            got: bytes.len(),
        });
    }
    let needed = needed as usize;
    if bytes.len() > needed {
        return Err(PolicyError::TrailingBytes {
            expected: needed,
            got: bytes.len(),
        });
    }
    let stored = u32::from_le_bytes([
        bytes[needed - 4],
        bytes[needed - 3],
        bytes[needed - 2],
        bytes[needed - 1],
    ]);
    let computed = crc32(&bytes[..needed - 4]);
    if stored != computed {
        return Err(PolicyError::Checksum { stored, computed });
    }
    check_header(&header)?;
    let file = PolicyFile { bytes, header };
    for agent in 0..header.n_agents {
        for j in 0..header.goal_len {
            let index = file.goal_index(agent, j);
            if index != PAD && index as usize >= header.state_dim {
                return Err(PolicyError::GoalIndex { agent, index });
            }
        }
    }
    Ok(file)
}

/// The header fields of `bytes` (at least [`HEADER_LEN`] + 4 long) in a file of format
/// `version`, with a scenario file's record (versions 4 and 5).
pub(crate) fn read_header(bytes: &[u8], version: u16) -> Result<PolicyHeader, PolicyError> {
    let code = bytes[10];
    let task = if version == SCENARIO_VERSION || version == quant::QUANT_SCENARIO_VERSION {
        if code != SCENARIO_CODE {
            return Err(PolicyError::UnknownTask(code));
        }
        let needed = HEADER_LEN + SCENARIO_RECORD_LEN + 4;
        if bytes.len() < needed {
            return Err(PolicyError::Truncated {
                needed,
                got: bytes.len(),
            });
        }
        let name = &bytes[HEADER_LEN..HEADER_LEN + MAX_NAME_LEN];
        let len = name.iter().position(|&b| b == 0).unwrap_or(MAX_NAME_LEN);
        let mut hash = [0u8; 8];
        hash.copy_from_slice(&bytes[HEADER_LEN + MAX_NAME_LEN..HEADER_LEN + SCENARIO_RECORD_LEN]);
        let padded = name[len..].iter().all(|&b| b == 0);
        match ScenarioTag::new(&name[..len], u64::from_le_bytes(hash)) {
            Some(tag) if padded => PolicyTask::Scenario(tag),
            _ => {
                return Err(PolicyError::Inconsistent(
                    "the scenario record's name is not a scenario name",
                ))
            }
        }
    } else {
        PolicyTask::Builtin(task_of(version, code)?)
    };
    let kind = match bytes[11] {
        0 => PolicyKind::Exploration,
        1 => PolicyKind::GoalConditioned,
        k => return Err(PolicyError::UnknownKind(k)),
    };
    let field = |at: usize| u16_at(bytes, at) as usize;
    Ok(PolicyHeader {
        task,
        kind,
        n_agents: field(12),
        n_actions: field(14),
        obs_dim: field(16),
        input: field(18),
        hidden: field(20),
        goal_len: field(22),
        state_dim: field(24),
        n_goals: field(26),
    })
}

/// A validated policy file, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct PolicyFile<'a> {
    bytes: &'a [u8],
    header: PolicyHeader,
}

impl<'a> PolicyFile<'a> {
    /// Validates `bytes`: length, magic, version, checksum, codes, the input's make-up, every
    /// goal index and every weight and goal value (finite), in that order, each failure its own
    /// error.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, PolicyError> {
        let version = read_version(bytes)?;
        if is_quant_version(version) {
            return Err(PolicyError::Quantized);
        }
        if !is_f32_version(version) {
            return Err(PolicyError::UnsupportedVersion(version));
        }
        let header = read_header(bytes, version)?;
        let file = check_frame(bytes, header, header.file_len_u64())?;
        // A NaN the checksum vouches for is still a NaN (every logit of its row NaN, every
        // decision the first action): refused here, once, not met in a decision.
        let goals_at = header.goals_at();
        let goals = (0..header.n_goals * header.state_dim).map(|k| f32_at(bytes, goals_at + 4 * k));
        check_finite("goal value", goals)?;
        check_finite("weight", file.weights())?;
        Ok(file)
    }

    /// The header.
    pub fn header(&self) -> &PolicyHeader {
        &self.header
    }

    /// The file's format version: [`VERSION`], 1 for a file of the first format, or
    /// [`SCENARIO_VERSION`] for a scenario file's policy (an int8 file's, through
    /// [`quant::QuantFile`]: 3 or 5).
    pub fn version(&self) -> u16 {
        u16_at(self.bytes, 8)
    }

    /// Slot `j` of `agent`'s individual goal: a state index, or [`PAD`].
    fn goal_index(&self, agent: usize, j: usize) -> u16 {
        let g = self.header.goal_len;
        u16_at(self.bytes, self.header.indices_at() + 2 * (agent * g + j))
    }

    /// Writes `agent`'s individual goal g_i of the success state `state` into `out` (length
    /// G): its slots as the file lists them, padding 0.
    pub fn individual_goal(
        &self,
        agent: usize,
        state: &[f32],
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        let h = &self.header;
        if agent >= h.n_agents {
            return Err(PolicyError::Agent(agent));
        }
        check_len("state", h.state_dim, state.len())?;
        check_len("goal buffer", h.goal_len, out.len())?;
        for (j, slot) in out.iter_mut().enumerate() {
            let index = self.goal_index(agent, j);
            *slot = if index == PAD {
                0.0
            } else {
                state[index as usize]
            };
        }
        Ok(())
    }

    /// Stored success state `k` into `out` (length S).
    pub fn goal(&self, k: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        let h = &self.header;
        if k >= h.n_goals {
            return Err(PolicyError::Len {
                what: "goal index",
                expected: h.n_goals,
                got: k,
            });
        }
        check_len("state buffer", h.state_dim, out.len())?;
        let at = h.goals_at() + 4 * k * h.state_dim;
        for (d, v) in out.iter_mut().enumerate() {
            *v = f32_at(self.bytes, at + 4 * d);
        }
        Ok(())
    }

    /// The actor's parameters in [`param_layout`] order.
    pub fn weights(&self) -> impl Iterator<Item = f32> + 'a {
        let at = self.header.weights_at();
        let bytes = self.bytes;
        (0..self.header.param_count()).map(move |k| f32_at(bytes, at + 4 * k))
    }
}

/// Refuses the first value of `values` that is NaN or infinite.
fn check_finite(
    what: &'static str,
    values: impl IntoIterator<Item = f32>,
) -> Result<(), PolicyError> {
    match values.into_iter().position(|v| !v.is_finite()) {
        Some(index) => Err(PolicyError::NotFinite { what, index }),
        None => Ok(()),
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), PolicyError> {
    if expected == got {
        Ok(())
    } else {
        Err(PolicyError::Len {
            what,
            expected,
            got,
        })
    }
}

fn check_header(h: &PolicyHeader) -> Result<(), PolicyError> {
    if h.n_agents == 0 || h.n_actions == 0 || h.obs_dim == 0 || h.hidden == 0 {
        return Err(PolicyError::Inconsistent(
            "agents, actions, observation and hidden size must all be at least 1",
        ));
    }
    if h.n_actions > ActionMask::CAPACITY {
        return Err(PolicyError::Capacity {
            what: "action count",
            got: h.n_actions,
            max: ActionMask::CAPACITY,
        });
    }
    let goal = match h.kind {
        PolicyKind::Exploration => 0,
        PolicyKind::GoalConditioned => h.goal_len,
    };
    if h.kind == PolicyKind::Exploration && h.goal_len != 0 {
        return Err(PolicyError::Inconsistent(
            "an exploration policy has no goal",
        ));
    }
    if h.input != h.obs_dim + h.n_actions + h.n_agents + goal {
        return Err(PolicyError::Inconsistent(
            "input is not observation + actions + agents (+ goal)",
        ));
    }
    Ok(())
}

/// Writes a policy file of format [`VERSION`] (a scenario file's: [`SCENARIO_VERSION`], with
/// its record) into `out` (of exactly [`PolicyHeader::file_len`] bytes):
/// `indices` holds N·G goal indices (agent-major), `goals` K·S values, `weights` the
/// [`PolicyHeader::param_count`] parameters. The inverse of [`PolicyFile::parse`].
pub fn encode(
    header: &PolicyHeader,
    indices: &[u16],
    goals: &[f32],
    weights: &[f32],
    out: &mut [u8],
) -> Result<(), PolicyError> {
    check_header(header)?;
    check_len(
        "goal indices",
        header.n_agents * header.goal_len,
        indices.len(),
    )?;
    check_len("goals", header.n_goals * header.state_dim, goals.len())?;
    check_len("weights", header.param_count(), weights.len())?;
    check_len("policy file buffer", header.file_len(), out.len())?;
    check_finite("goal value", goals.iter().copied())?;
    check_finite("weight", weights.iter().copied())?;
    for (k, &index) in indices.iter().enumerate() {
        if index != PAD && index as usize >= header.state_dim {
            return Err(PolicyError::GoalIndex {
                agent: k / header.goal_len.max(1),
                index,
            });
        }
    }
    let fields = [
        header.n_agents,
        header.n_actions,
        header.obs_dim,
        header.input,
        header.hidden,
        header.goal_len,
        header.state_dim,
        header.n_goals,
    ];
    for (k, &v) in fields.iter().enumerate() {
        if v > u16::MAX as usize {
            return Err(PolicyError::Capacity {
                what: "header field",
                got: v,
                max: u16::MAX as usize,
            });
        }
        out[12 + 2 * k..14 + 2 * k].copy_from_slice(&(v as u16).to_le_bytes());
    }
    out[..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&header.f32_version().to_le_bytes());
    out[10] = match header.task {
        PolicyTask::Builtin(t) => t.code(),
        PolicyTask::Scenario(_) => SCENARIO_CODE,
    };
    if let PolicyTask::Scenario(tag) = header.task {
        out[HEADER_LEN..HEADER_LEN + MAX_NAME_LEN].copy_from_slice(tag.name_bytes());
        out[HEADER_LEN + MAX_NAME_LEN..HEADER_LEN + SCENARIO_RECORD_LEN]
            .copy_from_slice(&tag.hash().to_le_bytes());
    }
    out[11] = match header.kind {
        PolicyKind::Exploration => 0,
        PolicyKind::GoalConditioned => 1,
    };
    let mut at = header.indices_at();
    for &index in indices {
        out[at..at + 2].copy_from_slice(&index.to_le_bytes());
        at += 2;
    }
    for &v in goals.iter().chain(weights) {
        out[at..at + 4].copy_from_slice(&v.to_le_bytes());
        at += 4;
    }
    let crc = crc32(&out[..at]);
    out[at..at + 4].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// One agent's recurrent state: the hidden vector and its previous action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState<const H: usize> {
    /// The GRU's output of the last step (zero at the start of an episode).
    pub hidden: [f32; H],
    /// The previous action, `None` before the first.
    pub prev_action: Option<u8>,
}

impl<const H: usize> Default for AgentState<H> {
    fn default() -> Self {
        AgentState {
            hidden: [0.0; H],
            prev_action: None,
        }
    }
}

impl<const H: usize> AgentState<H> {
    /// Back to the start of an episode.
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// A policy in fixed storage: up to `P` parameters, hidden size up to `H`, inputs up to `I`.
/// Its decisions are [`PolicyRef`]'s, over its own copy of the weights.
#[derive(Debug, Clone)]
pub struct Policy<const P: usize, const H: usize, const I: usize> {
    header: PolicyHeader,
    weights: [f32; P],
}

/// A policy over borrowed weights (for instance a `static` array in flash), hidden size up
/// to `H`: builds inputs and makes decisions.
#[derive(Debug, Clone, Copy)]
pub struct PolicyRef<'a, const H: usize> {
    header: PolicyHeader,
    weights: &'a [f32],
}

/// `e^x` by range reduction and a degree-6 polynomial: relative error below 3e-7, no table,
/// no branch, saturating below -87 and above 88 (a microcontroller's `expf` costs several times
/// more). The same function on every target. It weighs the sampled actions of
/// [`PolicyRef::act`]; the gates of the forward pass use cheaper versions of their own (the
/// private `kernel` module). Always inlined: the host trainer's vectorised kernel uses it (and
/// [`sigmoid`] and [`tanh`]) inside its loops.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    let x = x.clamp(-87.0, 88.0);
    let k = (x * LOG2E + ROUND) - ROUND;
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((k as i32 + 127) << 23) as u32)
}

/// The logistic function through one [`exp`].
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// tanh through one [`exp`].
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// The hidden size of [`forward_fixed`], the trainer's. Other sizes take the general path,
/// which computes the same numbers.
const FIXED_HIDDEN: usize = 12;

/// The actor's parameters for [`FIXED_HIDDEN`] units, as fixed-size arrays.
struct FixedWeights<'a> {
    fc_w: &'a [f32],
    fc_b: &'a [f32; FIXED_HIDDEN],
    /// `weight_ih` then `weight_hh`, adjacent in the file.
    gru_w: &'a [[f32; FIXED_HIDDEN]; 6 * FIXED_HIDDEN],
    /// `bias_ih` then `bias_hh`, adjacent in the file.
    gru_b: &'a [f32; 6 * FIXED_HIDDEN],
    ln_w: &'a [f32; FIXED_HIDDEN],
    ln_b: &'a [f32; FIXED_HIDDEN],
    head_w: &'a [[f32; FIXED_HIDDEN]],
    head_b: &'a [f32],
}

/// A slice of the weights as a borrowed array (its length is the header's, already checked).
fn array_ref<const N: usize>(s: &[f32]) -> Result<&[f32; N], PolicyError> {
    s.try_into()
        .map_err(|_| PolicyError::Inconsistent("parameter length"))
}

/// A matrix of the weights as `R` rows of `C` (its length is the header's, already checked).
fn rows<const R: usize, const C: usize>(s: &[f32]) -> Result<&[[f32; C]; R], PolicyError> {
    s.as_chunks::<C>()
        .0
        .try_into()
        .map_err(|_| PolicyError::Inconsistent("parameter length"))
}

/// One GRU unit, as PyTorch's `GRUCell`, from its previous output `h` and `p`: the reset and
/// update gates' pre-activations `b_ih + W_ih z + b_hh + W_hh h` (summed in that order), then
/// the new gate's input projection `b_ih + W_ih z` and hidden projection `b_hh + W_hh h`.
/// Returns the unit's new output.
#[inline(always)]
fn gru_unit(p: [f32; 4], h: f32) -> f32 {
    let r = kernel::sigmoid(p[0]);
    let u = kernel::sigmoid(p[1]);
    let n = kernel::tanh(p[2] + r * p[3]);
    n + u * (h - n) // (1 - u) n + u h
}

/// LayerNorm of `h` into `y` (same length) with weight `w` and bias `b`, as PyTorch's.
#[inline(always)]
fn layer_norm(h: &[f32], w: &[f32], b: &[f32], y: &mut [f32]) {
    let n = h.len() as f32;
    let mean = h.iter().sum::<f32>() / n;
    let var = h.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let rstd = 1.0 / kernel::sqrt(var + LN_EPS);
    for (((y, h), w), b) in y.iter_mut().zip(h).zip(w).zip(b) {
        *y = (h - mean) * rstd * w + b;
    }
}

/// [`PolicyRef::forward`] for [`FIXED_HIDDEN`] units: every loop has a constant trip count,
/// and the dot products are [`kernel`]'s. The same numbers as the general path.
fn forward_fixed(
    w: &FixedWeights<'_>,
    h: &mut [f32; FIXED_HIDDEN],
    input: &[f32],
    logits: &mut [f32],
) {
    const K: usize = FIXED_HIDDEN;
    let (h_old, mut p) = (*h, [0.0f32; 4]);
    // z is written whole by the fc; starting from a copy of h costs four instructions where
    // clearing 48 bytes is a call to memclr.
    let mut z = h_old;
    kernel::fc12_relu(w.fc_w, w.fc_b, input, &mut z);
    for (k, h) in h.iter_mut().enumerate() {
        kernel::gru12_unit(w.gru_w, w.gru_b, &z, &h_old, k, &mut p);
        *h = gru_unit(p, h_old[k]);
    }
    let mut y = [0.0f32; K];
    layer_norm(h, w.ln_w, w.ln_b, &mut y);
    kernel::rows12(w.head_w, w.head_b, &y, logits);
}

/// The actor's parameters for any hidden size, as slices in [`param_layout`] order.
struct GeneralWeights<'a> {
    fc_w: &'a [f32],
    fc_b: &'a [f32],
    w_ih: &'a [f32],
    w_hh: &'a [f32],
    b_ih: &'a [f32],
    b_hh: &'a [f32],
    ln_w: &'a [f32],
    ln_b: &'a [f32],
    head_w: &'a [f32],
    head_b: &'a [f32],
}

/// [`PolicyRef::forward`] for any hidden size `nh` up to `H` (input `ni`). Not inlined, so
/// that its buffers and kernels weigh nothing on the fixed-size path.
#[inline(never)]
fn forward_general<const H: usize>(
    w: &GeneralWeights<'_>,
    ni: usize,
    nh: usize,
    hidden: &mut [f32; H],
    input: &[f32],
    logits: &mut [f32],
) {
    let GeneralWeights {
        fc_w,
        fc_b,
        w_ih,
        w_hh,
        b_ih,
        b_hh,
        ln_w,
        ln_b,
        head_w,
        head_b,
    } = *w;
    // z = relu(W_fc x + b), column by column, skipping the zero inputs (most of the
    // one-hot part): the same sum, as adding w * 0 changes none.
    // (The caller checked these lengths; said again here, they spare the loops below their
    // bounds checks.)
    if nh > H || input.len() != ni || fc_w.len() != nh * ni || fc_b.len() != nh {
        return;
    }
    // The non-zero inputs are gathered first, 64 columns at a time, then added to each row's
    // sum (adding w * 0 would change none): for each z_j the same additions in the same order.
    let mut z = [0.0f32; H];
    z[..nh].copy_from_slice(fc_b);
    for (c, xs) in input.chunks(64).enumerate() {
        let (mut at, mut val, mut n) = ([0usize; 64], [0.0f32; 64], 0);
        for (i, &x) in xs.iter().enumerate() {
            if x != 0.0 {
                (at[n], val[n]) = (64 * c + i, x);
                n += 1;
            }
        }
        kernel::fc_cols(fc_w, ni, &at[..n], &val[..n], &mut z[..nh]);
    }
    for v in z[..nh].iter_mut() {
        *v = kernel::relu(*v);
    }
    // The gates' projections (3H rows each): xp = b_ih + W_ih z; then hp = b_hh + W_hh h,
    // its sums seeded with xp for the reset and update gates (see `gru_unit`).
    let h = &*hidden;
    let (mut xp, mut hp) = ([[0.0f32; H]; 3], [[0.0f32; H]; 3]);
    let (xp, hp) = (xp.as_flattened_mut(), hp.as_flattened_mut());
    kernel::mat_vec(w_ih, b_ih, &z[..nh], nh, &mut xp[..3 * nh]);
    let mut seed = [[0.0f32; H]; 3];
    let seed = &mut seed.as_flattened_mut()[..3 * nh];
    for (row, s) in seed.iter_mut().enumerate() {
        *s = if row < 2 * nh {
            xp[row] + b_hh[row]
        } else {
            b_hh[row]
        };
    }
    kernel::mat_vec(w_hh, seed, &h[..nh], nh, &mut hp[..3 * nh]);
    let mut h_new = [0.0f32; H];
    for k in 0..nh {
        let p = [hp[k], hp[nh + k], xp[2 * nh + k], hp[2 * nh + k]];
        h_new[k] = gru_unit(p, h[k]);
    }
    hidden[..nh].copy_from_slice(&h_new[..nh]);
    let mut y = [0.0f32; H];
    layer_norm(&h_new[..nh], ln_w, ln_b, &mut y[..nh]);
    kernel::mat_vec(head_w, head_b, &y[..nh], nh, logits);
}

impl<const P: usize, const H: usize, const I: usize> Policy<P, H, I> {
    /// Copies a validated file's actor into fixed storage, checking the capacities: the
    /// hidden size, then the input length, then the parameter count (which follows from
    /// them and the actions), the first one exceeded its [`PolicyError::Capacity`].
    pub fn load(file: &PolicyFile<'_>) -> Result<Self, PolicyError> {
        let h = *file.header();
        for (what, got, max) in [
            ("hidden size", h.hidden, H),
            ("input length", h.input, I),
            ("parameter count", h.param_count(), P),
        ] {
            if got > max {
                return Err(PolicyError::Capacity { what, got, max });
            }
        }
        let mut weights = [0.0f32; P];
        for (w, v) in weights.iter_mut().zip(file.weights()) {
            *w = v;
        }
        Ok(Policy { header: h, weights })
    }

    /// The file's header.
    pub fn header(&self) -> &PolicyHeader {
        &self.header
    }

    /// The decisions, over this policy's weights.
    pub fn as_ref(&self) -> PolicyRef<'_, H> {
        PolicyRef {
            header: self.header,
            weights: &self.weights[..self.header.param_count()],
        }
    }

    /// See [`PolicyRef::write_input`].
    pub fn write_input(
        &self,
        agent: usize,
        state: &AgentState<H>,
        obs: &[f32],
        goal: &[f32],
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.as_ref().write_input(agent, state, obs, goal, out)
    }

    /// See [`PolicyRef::forward`].
    pub fn forward(
        &self,
        state: &mut AgentState<H>,
        input: &[f32],
        logits: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.as_ref().forward(state, input, logits)
    }

    /// See [`PolicyRef::act`].
    pub fn act(
        &self,
        state: &mut AgentState<H>,
        input: &[f32],
        avail: ActionMask,
        rng: Option<&mut Rng>,
    ) -> Result<u8, PolicyError> {
        self.as_ref().act(state, input, avail, rng)
    }
}

impl<'a, const H: usize> PolicyRef<'a, H> {
    /// The decisions of a file with header `header` over `weights` (its parameters in
    /// [`param_layout`] order), checking their number and the hidden capacity.
    pub fn new(header: PolicyHeader, weights: &'a [f32]) -> Result<Self, PolicyError> {
        check_header(&header)?;
        check_len("weights", header.param_count(), weights.len())?;
        if header.hidden > H {
            return Err(PolicyError::Capacity {
                what: "hidden size",
                got: header.hidden,
                max: H,
            });
        }
        Ok(PolicyRef { header, weights })
    }

    /// The file's header.
    pub fn header(&self) -> &PolicyHeader {
        &self.header
    }

    /// Builds agent `agent`'s network input
    /// `[obs, onehot(previous action), onehot(agent), goal]` into `out` (length I of the
    /// file); `goal` is empty for the exploration policy.
    pub fn write_input(
        &self,
        agent: usize,
        state: &AgentState<H>,
        obs: &[f32],
        goal: &[f32],
        out: &mut [f32],
    ) -> Result<(), PolicyError> {
        write_input_of(
            &self.header,
            agent,
            state.prev_action,
            obs,
            goal,
            out,
            0.0,
            1.0,
        )
    }

    /// One step of the network on `input` (length I): updates `state.hidden` and writes the
    /// logits of every action into `logits` (length A). *O*(H·(I + H + A)), no allocation;
    /// identical results on every target.
    pub fn forward(
        &self,
        state: &mut AgentState<H>,
        input: &[f32],
        logits: &mut [f32],
    ) -> Result<(), PolicyError> {
        let hd = &self.header;
        let (ni, nh, na) = (hd.input, hd.hidden, hd.n_actions);
        check_len("input", ni, input.len())?;
        check_len("logits buffer", na, logits.len())?;
        let mut at = 0;
        let mut take = |n: usize| {
            let s = &self.weights[at..at + n];
            at += n;
            s
        };
        let (fc_w, fc_b) = (take(nh * ni), take(nh));
        let (gru_w, gru_b) = (take(6 * nh * nh), take(6 * nh));
        let (w_ih, w_hh) = gru_w.split_at(3 * nh * nh);
        let (b_ih, b_hh) = gru_b.split_at(3 * nh);
        let (ln_w, ln_b) = (take(nh), take(nh));
        let (head_w, head_b) = (take(na * nh), take(na));
        if nh == FIXED_HIDDEN {
            let w = FixedWeights {
                fc_w,
                fc_b: array_ref(fc_b)?,
                gru_w: rows(gru_w)?,
                gru_b: array_ref(gru_b)?,
                ln_w: array_ref(ln_w)?,
                ln_b: array_ref(ln_b)?,
                head_w: head_w.as_chunks().0,
                head_b,
            };
            let h: &mut [f32; FIXED_HIDDEN] = (&mut state.hidden[..FIXED_HIDDEN])
                .try_into()
                .map_err(|_| PolicyError::Inconsistent("hidden state"))?;
            forward_fixed(&w, h, input, logits);
            return Ok(());
        }
        let w = GeneralWeights {
            fc_w,
            fc_b,
            b_hh,
            w_ih,
            w_hh,
            b_ih,
            ln_w,
            ln_b,
            head_w,
            head_b,
        };
        forward_general(&w, ni, nh, &mut state.hidden, input, logits);
        Ok(())
    }

    /// One decision: the network step on `input`, then the greedy action (`rng` `None`: the
    /// highest logit among the available actions, the lowest index on ties) or one sampled
    /// from the masked softmax. Records the action as the previous one. An empty mask gives
    /// action 0 (stay).
    pub fn act(
        &self,
        state: &mut AgentState<H>,
        input: &[f32],
        avail: ActionMask,
        rng: Option<&mut Rng>,
    ) -> Result<u8, PolicyError> {
        let na = self.header.n_actions;
        // Tasks have a handful of actions: clearing 8 logits takes four stores, 32 a call.
        let (mut few, mut many);
        let logits: &mut [f32] = if na <= 8 {
            few = [0.0f32; 8];
            &mut few[..na]
        } else {
            many = [0.0f32; ActionMask::CAPACITY];
            &mut many[..na.min(ActionMask::CAPACITY)]
        };
        self.forward(state, input, logits)?;
        let allowed = |a: usize| avail.contains(a as u8);
        // The greedy action: the first available one, replaced by any strictly higher.
        let (mut best, mut best_logit) = (None, 0.0f32);
        for (a, &l) in logits.iter().enumerate() {
            if allowed(a) && (best.is_none() || l > best_logit) {
                (best, best_logit) = (Some(a), l);
            }
        }
        let Some(best) = best else {
            state.prev_action = Some(0);
            return Ok(0);
        };
        let action = match rng {
            None => best,
            Some(rng) => {
                let mut p = [0.0f32; ActionMask::CAPACITY];
                let mut total = 0.0f32;
                for a in (0..na).filter(|&a| allowed(a)) {
                    p[a] = exp(logits[a] - best_logit);
                    total += p[a];
                }
                let u = rng.next_f32() * total;
                let mut acc = 0.0f32;
                let mut pick = best;
                for a in (0..na).filter(|&a| allowed(a)) {
                    acc += p[a];
                    if u < acc {
                        pick = a;
                        break;
                    }
                }
                pick
            }
        };
        state.prev_action = Some(action as u8);
        Ok(action as u8)
    }
}
