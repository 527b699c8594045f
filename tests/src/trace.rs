//! Reading a decision trace (`firmware-sim trace`, whose module documents the format): one
//! agent's goals, observations, available actions and the host's choices.

/// A validated trace, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct Trace<'a> {
    /// The agent.
    pub agent: usize,
    /// Observation length O.
    pub obs_dim: usize,
    /// Goal length G.
    pub goal_len: usize,
    records: usize,
    body: &'a [u8],
}

/// One decision of the trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// Whether it is an episode's first step.
    pub first: bool,
    /// The available actions.
    pub avail: u32,
    /// The host's action.
    pub action: u8,
}

fn le_u16(b: &[u8], at: usize) -> usize {
    u16::from_le_bytes([b[at], b[at + 1]]) as usize
}

fn le_f32(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

impl<'a> Trace<'a> {
    /// Checks the magic, version and length.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, &'static str> {
        if bytes.len() < 20 || &bytes[..8] != b"ISATRACE" || le_u16(bytes, 8) != 1 {
            return Err("not a version-1 trace");
        }
        let (agent, obs_dim, goal_len) = (le_u16(bytes, 10), le_u16(bytes, 12), le_u16(bytes, 14));
        let records = u32::from_le_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]) as usize;
        let t = Trace {
            agent,
            obs_dim,
            goal_len,
            records,
            body: &bytes[20..],
        };
        if t.body.len() != records * t.record_len() {
            return Err("the trace's length does not match its record count");
        }
        Ok(t)
    }

    fn record_len(&self) -> usize {
        1 + 4 * self.goal_len + 4 * self.obs_dim + 4 + 1
    }

    /// Decisions in the trace.
    pub fn len(&self) -> usize {
        self.records
    }

    /// Whether it holds no decision.
    pub fn is_empty(&self) -> bool {
        self.records == 0
    }

    /// Decision `r`, its goal written into `goal` (G values) and its observation into `obs`
    /// (O values).
    pub fn decision(
        &self,
        r: usize,
        goal: &mut [f32],
        obs: &mut [f32],
    ) -> Result<Decision, &'static str> {
        if r >= self.records || goal.len() != self.goal_len || obs.len() != self.obs_dim {
            return Err("a decision index or buffer that does not fit the trace");
        }
        let at = r * self.record_len();
        let b = self.body;
        for (k, g) in goal.iter_mut().enumerate() {
            *g = le_f32(b, at + 1 + 4 * k);
        }
        let o_at = at + 1 + 4 * self.goal_len;
        for (k, o) in obs.iter_mut().enumerate() {
            *o = le_f32(b, o_at + 4 * k);
        }
        let a_at = o_at + 4 * self.obs_dim;
        Ok(Decision {
            first: b[at] == 1,
            avail: u32::from_le_bytes([b[a_at], b[a_at + 1], b[a_at + 2], b[a_at + 3]]),
            action: b[a_at + 4],
        })
    }
}
