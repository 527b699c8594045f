//! The cases. Each one states the reference its expected values come from.

use isa_core::counter::VisitCounter;
use isa_core::env::MultiAgentEnv;
use isa_core::goal::{exploration_bonus, goal_reward, segment_distance};
use isa_core::goal_buffer::{GoalBuffer, Inserted};
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::mi::{mutual_info, normalized_mutual_info, JointHistogram};
use isa_core::policy::quant::{QAgentState, QuantFile, QuantPolicy};
use isa_core::policy::{AgentState, Policy, PolicyFile};
use isa_core::rng::Rng;
use isa_core::scope::{DimSet, Scopes};
use isa_core::scripted::{play_episode, Layout, ScriptedAgent, ScriptedPolicy};
use isa_core::skirmish::{Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};

use crate::trace::Decision;
use crate::{check, check_close, Case, CaseResult};

/// Every case of this module, by name (the host test checks it runs exactly these).
pub const ALL: &[Case] = &[
    ("rng_reference_stream", rng_reference_stream),
    ("dim_set_algebra", dim_set_algebra),
    ("scopes_of_shooting_table", scopes_of_shooting_table),
    ("navigation_scripted_solve", navigation_scripted_solve),
    ("shooting_needs_height", shooting_needs_height),
    ("mi_matches_sklearn", mi_matches_sklearn),
    (
        "conditioned_score_is_a_ratio_of_sums",
        conditioned_score_is_a_ratio_of_sums,
    ),
    ("segment_distance_and_credit", segment_distance_and_credit),
    (
        "visit_counter_is_exact_until_full",
        visit_counter_is_exact_until_full,
    ),
    ("goal_buffer_set_and_eviction", goal_buffer_set_and_eviction),
    (
        "policy_decisions_match_the_host",
        policy_decisions_match_the_host,
    ),
    ("skirmish_3m_snapshot", skirmish_3m_snapshot),
    (
        "policy_numbers_match_the_host",
        policy_numbers_match_the_host,
    ),
    (
        "policy_numbers_3m_match_the_host",
        policy_numbers_3m_match_the_host,
    ),
    (
        "scripted_teams_play_as_on_the_host",
        scripted_teams_play_as_on_the_host,
    ),
    ("int8_numbers_match_the_host", int8_numbers_match_the_host),
    (
        "int8_numbers_3m_match_the_host",
        int8_numbers_3m_match_the_host,
    ),
];

/// PCG32 with `pcg32_srandom_r(42, 54)` gives the reference C demo's first outputs.
pub fn rng_reference_stream() -> CaseResult {
    let mut rng = Rng::with_stream(42, 54);
    for e in [0xa15c02b7u32, 0x7b47f409, 0xba1d3330, 0x83d2f293] {
        check(
            rng.next_u32() == e,
            "PCG32 stream differs from the reference",
        )?;
    }
    Ok(())
}

/// Union, intersection, difference and ascending iteration across word boundaries.
pub fn dim_set_algebra() -> CaseResult {
    let a = DimSet::<4>::from_dims(&[1, 63, 64, 200]).map_err(|_| "from_dims")?;
    let b = DimSet::<4>::from_dims(&[63, 200, 255]).map_err(|_| "from_dims")?;
    check(a.union(&b).iter().eq([1, 63, 64, 200, 255]), "union")?;
    check(a.intersection(&b).iter().eq([63, 200]), "intersection")?;
    check(a.difference(&b).iter().eq([1, 64]), "difference")?;
    let state: [f32; 256] = core::array::from_fn(|k| k as f32);
    let mut out = [0.0f32; 4];
    check(a.project(&state, &mut out) == Ok(4), "projection length")?;
    check(out == [1.0, 63.0, 64.0, 200.0], "projection values")
}

/// Scores shaped like shooting's (2 agents: x, y, shots) give the sets of grid-tasks.md.
pub fn scopes_of_shooting_table() -> CaseResult {
    // dims: x0 y0 x1 y1 shots; actions: stay, y-1, y+1, x-1, x+1, shoot.
    let mut scores = [0.0f32; 2 * 6 * 5];
    for agent in 0..2 {
        let row = |a: usize| (agent * 6 + a) * 5;
        for a in [1, 2] {
            scores[row(a) + 2 * agent + 1] = 0.9;
        }
        for a in [3, 4] {
            scores[row(a) + 2 * agent] = 0.9;
        }
        scores[row(5) + 4] = 0.7;
        scores[row(0) + 4] = 0.1;
    }
    let s = Scopes::<2, 6>::from_scores(2, 6, 5, &scores, 0.3).map_err(|_| "from_scores")?;
    check(s.d_c().iter().eq([4]), "D^c = {shots}")?;
    check(s.d_i(1).ok_or("no agent 1")?.iter().eq([2, 3, 4]), "D_1")?;
    check(
        s.d_special(1).ok_or("no agent 1")?.iter().eq([2, 3]),
        "D^(1-c)",
    )?;
    check(
        s.touches_common(0, 5) && !s.touches_common(0, 4),
        "the gate",
    )
}

/// Navigation with 2 agents: walking each agent to its landmark, (12,5) and (12,14), solves
/// the task with team reward 2, as grid-tasks.md's rules say.
pub fn navigation_scripted_solve() -> CaseResult {
    let mut env = GridTask::new(GridTaskKind::Navigation, 2).map_err(|_| "new")?;
    env.reset(0);
    let mut total = 0.0;
    let mut done = false;
    // Agent 0: 12 x+1 then 5 y+1. Agent 1: 12 x+1 then 14 y+1.
    for t in 0..26 {
        let a0 = if t < 12 {
            4
        } else if t < 17 {
            2
        } else {
            0
        };
        let a1 = if t < 12 { 4 } else { 2 };
        let out = env.step(&[a0, a1]).map_err(|_| "step")?;
        total += out.reward;
        done = out.done;
        if done {
            check(out.success && out.terminal, "solved episode is a success")?;
            break;
        }
    }
    check(done, "episode ends when both landmarks are occupied")?;
    check(env.steps() == 26, "takes 26 steps")?;
    check(total == 2.0, "team reward 2")
}

/// Shooting: the shoot action is unavailable at y = 5 and available at y = 6.
pub fn shooting_needs_height() -> CaseResult {
    let mut env = GridTask::new(GridTaskKind::Shooting, 1).map_err(|_| "new")?;
    env.reset(0);
    for _ in 0..4 {
        env.step(&[2]).map_err(|_| "step")?;
    }
    check(!env.avail_actions(0).contains(5), "y = 5: no shot")?;
    env.step(&[2]).map_err(|_| "step")?;
    check(env.avail_actions(0).contains(5), "y = 6: shot available")
}

/// MI and NMI of a 3x3 table against scikit-learn 1.9.1:
///
/// ```python
/// from sklearn.metrics import mutual_info_score, normalized_mutual_info_score
/// x = [0]*5 + [1]*3 + [2]*2;  y = [0,0,0,1,2, 1,1,2, 2,0]
/// mutual_info_score(x, y)             # 0.2841810191281737
/// normalized_mutual_info_score(x, y)  # 0.2682784150773996
/// ```
pub fn mi_matches_sklearn() -> CaseResult {
    // Rows x = 0, 1, 2; columns y = 0, 1, 2.
    let joint = [3, 1, 1, 0, 2, 1, 1, 0, 1];
    let mi = mutual_info(&joint, 3, 3).map_err(|_| "shape")?;
    let nmi = normalized_mutual_info(&joint, 3, 3).map_err(|_| "shape")?;
    check_close(mi, 0.284_181_02, 1e-5, "MI differs from sklearn")?;
    check_close(nmi, 0.268_278_42, 1e-5, "NMI differs from sklearn")?;
    // Both constant: sklearn says 1.0, ISA's convention is 0.
    let constant = normalized_mutual_info(&[7], 1, 1).map_err(|_| "shape")?;
    check(constant == 0.0, "NMI of constants is 0")
}

/// Two contexts, hand-computed. Context 0: X = Y exactly (2 samples each of (0,0), (1,1));
/// context 1: X constant 0, Y balanced (4 samples). I(X;Y|C) = 0.5 ln 2, H(X|C) = 0.5 ln 2,
/// H(Y|C) = ln 2, so the conditioned score is 0.5 / 0.75 = 2/3, while the mean of the
/// per-context NMIs would be (1 + 0) / 2 = 1/2.
pub fn conditioned_score_is_a_ratio_of_sums() -> CaseResult {
    let mut h = JointHistogram::<2, 4, 2>::new();
    for (c, x, a) in [(0, 0, 0), (0, 0, 0), (0, 1, 1), (0, 1, 1)] {
        h.add(c, x, a).map_err(|_| "add")?;
    }
    for (c, x, a) in [(1, 0, 0), (1, 0, 0), (1, 0, 1), (1, 0, 1)] {
        h.add(c, x, a).map_err(|_| "add")?;
    }
    let s = h.score(1);
    check_close(s.conditioned, 2.0 / 3.0, 1e-5, "conditioned score")?;
    check_close(
        s.conditional_mi,
        0.5 * core::f32::consts::LN_2,
        1e-5,
        "conditional MI",
    )
}

/// Euclid + lambda * Hamming, and the gate of Equation (4).
pub fn segment_distance_and_credit() -> CaseResult {
    // |(0,3) - (4,0)| = 5, two components differ.
    let d = segment_distance(&[0.0, 3.0], &[4.0, 0.0], 10.0).map_err(|_| "len")?;
    check_close(d, 25.0, 1e-6, "5 + 10 * 2")?;
    let d_c = DimSet::<4>::from_dims(&[2]).map_err(|_| "dims")?;
    let d_s = DimSet::<4>::from_dims(&[0]).map_err(|_| "dims")?;
    let (s, s_next) = ([0.0, 9.0, 0.0], [1.0, 9.0, 1.0]);
    let (g_c, g_s) = ([3.0], [2.0]);
    let open =
        goal_reward(&s, &s_next, &g_c, &g_s, &d_c, &d_s, true, 0.5, 0.0).map_err(|_| "reward")?;
    // Common: 3 - 2 = 1; special: 0.5 * (2 - 1) = 0.5.
    check_close(open.total, 1.5, 1e-6, "gate open")?;
    let shut =
        goal_reward(&s, &s_next, &g_c, &g_s, &d_c, &d_s, false, 0.5, 0.0).map_err(|_| "reward")?;
    check_close(shut.total, 0.5, 1e-6, "gate shut")?;
    let bonus = exploration_bonus(4, 16, false, 0.2).map_err(|_| "bonus")?;
    check_close(
        bonus.total,
        0.2 / 4.0,
        1e-7,
        "Eq. 5 without the common term",
    )
}

/// Counts are exact while the table has room; a new key in a full table is refused.
pub fn visit_counter_is_exact_until_full() -> CaseResult {
    let mut c = VisitCounter::<4>::new();
    for (k, times) in [(1, 3u32), (2, 1), (3, 2), (4, 5)] {
        for t in 1..=times {
            check(c.increment(&[k, -k]) == Ok(t), "count goes up by one")?;
        }
    }
    check(c.is_full(), "four keys fill four slots")?;
    check(c.increment(&[5, -5]).is_err(), "a fifth key is refused")?;
    check(
        c.get(&[4, -4]) == 5 && c.get(&[5, -5]) == 0,
        "counts unchanged",
    )?;
    check(c.increment(&[1, -1]) == Ok(4), "known keys still count")
}

/// No exact duplicates, oldest evicted first, uniform sampling from a seeded RNG.
pub fn goal_buffer_set_and_eviction() -> CaseResult {
    let mut b = GoalBuffer::<2, 3>::new(3).map_err(|_| "new")?;
    check(b.insert(&[1.0, 2.0, 3.0]) == Ok(Inserted::New), "first")?;
    check(
        b.insert(&[1.0, 2.0, 3.0]) == Ok(Inserted::Duplicate),
        "duplicate",
    )?;
    check(b.insert(&[4.0, 5.0, 6.0]) == Ok(Inserted::New), "second")?;
    check(
        b.insert(&[7.0, 8.0, 9.0]) == Ok(Inserted::NewEvicted),
        "third evicts",
    )?;
    check(
        b.get(0) == Some(&[4.0, 5.0, 6.0][..]),
        "oldest left is the second",
    )?;
    let mut rng = Rng::new(5);
    let mut seen = [0u32; 2];
    for _ in 0..200 {
        let g = b.sample(&mut rng).ok_or("sample")?;
        seen[(g[0] == 7.0) as usize] += 1;
    }
    check(seen[0] > 70 && seen[1] > 70, "both goals are drawn")
}

/// The goal-conditioned navigation policy of a full training run (`isa export`), and agent 0's
/// decisions in two centralised episodes as the host made them (`firmware-sim trace`).
const POLICY: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal.isa");
const TRACE: &[u8] =
    include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal-agent0.trace");

/// The exported policy parses (checksum included) and, fed the trace's observations and goal,
/// makes every decision the host made: the same agent, bit for bit, on any target.
pub fn policy_decisions_match_the_host() -> CaseResult {
    let file = PolicyFile::parse(POLICY).map_err(|_| "the policy file does not parse")?;
    let policy = Policy::<1600, 16, 40>::load(&file).map_err(|_| "the policy does not load")?;
    play_trace(&policy, TRACE, |state, input, d| {
        let action = policy
            .act(state, input, isa_core::env::ActionMask(d.avail), None)
            .map_err(|_| "no decision")?;
        check(action == d.action, "a decision differs from the host's")
    })
}

/// Plays the recorded trace through `policy` as a node does: for each decision, the agent's
/// state (reset at an episode's first step) and the input built from the recorded
/// observation and goal go to `decide`.
fn play_trace<const P: usize, const H: usize, const I: usize>(
    policy: &Policy<P, H, I>,
    trace: &[u8],
    mut decide: impl FnMut(&mut AgentState<H>, &[f32], Decision) -> CaseResult,
) -> CaseResult {
    let h = *policy.header();
    let trace = crate::trace::Trace::parse(trace)?;
    check(
        trace.obs_dim == h.obs_dim && trace.goal_len == h.goal_len,
        "the trace's sizes are not the policy's",
    )?;
    check(trace.len() > 20, "too short a trace")?;
    let mut state = AgentState::<H>::default();
    let (mut goal, mut obs, mut x) = ([0.0f32; 64], [0.0f32; 64], [0.0f32; I]);
    let goal = goal
        .get_mut(..trace.goal_len)
        .ok_or("the trace's goal is too long")?;
    let obs = obs
        .get_mut(..trace.obs_dim)
        .ok_or("the trace's observation is too long")?;
    let input = x
        .get_mut(..h.input)
        .ok_or("the policy's input is too long")?;
    for r in 0..trace.len() {
        let d = trace.decision(r, goal, obs)?;
        if d.first {
            state.reset();
        }
        policy
            .write_input(trace.agent, &state, obs, goal, input)
            .map_err(|_| "the input does not build")?;
        decide(&mut state, input, d)?;
    }
    Ok(())
}

/// One seeded random-action episode of the built-in 3m scenario (env and action seed 2024)
/// hashes to the value pinned in `isa-core/tests/skirmish.rs`
/// (`snapshot_of_a_seeded_3m_episode`, which says how to regenerate it): FNV-1a over each
/// step's actions, reward bits and state bits. On the target this checks that the
/// simulator's `f32` arithmetic, scenario parsing and RNG are bit-identical to the host's.
pub fn skirmish_3m_snapshot() -> CaseResult {
    const HASH: u64 = 9672390432106970210;
    let scenario = Scenario::builtin("3m").ok_or("3m is not a built-in scenario")?;
    let mut env = Skirmish::new(&scenario, SkirmishOptions::default());
    env.reset(2024);
    let mut rng = Rng::new(2024);
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let mut actions = [0u8; 3];
    let mut state = [0.0f32; 48];
    let mut total = 0.0;
    while !env.is_done() {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = env.avail_actions(i).sample(&mut rng);
        }
        let out = env.step(&actions).map_err(|_| "step")?;
        total += out.reward;
        env.write_state(&mut state).map_err(|_| "state length")?;
        eat(&actions);
        eat(&out.reward.to_bits().to_le_bytes());
        for v in &state {
            eat(&v.to_bits().to_le_bytes());
        }
    }
    let info = env.info();
    check(
        (
            info.step,
            info.battle_won,
            info.allies_alive,
            info.enemies_alive,
        ) == (60, false, 1, 3),
        "episode outcome differs from the pinned one (a time-out, 1 ally against 3 enemies)",
    )?;
    check(total == 0.0, "a time-out returns 0")?;
    check(
        h == HASH,
        "trajectory hash differs from the pinned snapshot",
    )
}

/// FNV-1a (32 bits) of the bits of every logit and hidden value of the policy's forward pass
/// over the trace, as the host computes them; see [`policy_numbers_match_the_host`].
const POLICY_NUMBERS_FNV: u32 = 0xa066_6d32;

/// The goal-conditioned 3m policy (hidden 64, `isa train --task 3m --seed 0 --steps 300000`)
/// and agent 0's trace of two of its episodes (`firmware-sim trace`).
const POLICY_3M: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/3m-goal.isa");
const TRACE_3M: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/3m-goal-agent0.trace");

/// The hash of [`policy_numbers_match_the_host`] for the 3m policy over its trace, as the host
/// computes it ([`f32_numbers_fnv_3m`]; `tests/tests/host.rs` prints it when it differs).
pub const POLICY_NUMBERS_3M_FNV: u32 = 0x3f76_1ec7;

/// FNV-1a (32 bits) of the bits of every logit and hidden value of `policy`'s forward pass
/// over `trace`'s inputs, the previous action the trace's.
fn f32_numbers_fnv<const P: usize, const H: usize, const I: usize>(
    policy: &[u8],
    trace: &[u8],
) -> Result<u32, &'static str> {
    let file = PolicyFile::parse(policy).map_err(|_| "the policy file does not parse")?;
    let policy = Policy::<P, H, I>::load(&file).map_err(|_| "the policy does not load")?;
    let mut logits = [0.0f32; 16];
    let logits = logits
        .get_mut(..policy.header().n_actions)
        .ok_or("too many actions")?;
    let mut fnv = 0x811c_9dc5u32;
    play_trace(&policy, trace, |state, input, d| {
        policy
            .forward(state, input, logits)
            .map_err(|_| "no forward pass")?;
        state.prev_action = Some(d.action);
        for v in logits.iter().chain(&state.hidden[..policy.header().hidden]) {
            for byte in v.to_bits().to_le_bytes() {
                fnv = (fnv ^ byte as u32).wrapping_mul(0x0100_0193);
            }
        }
        Ok(())
    })?;
    Ok(fnv)
}

/// The forward pass over the trace's inputs gives the host's numbers bit for bit: every logit
/// and every hidden value (through a hash). Hidden size 12 takes the fixed-size path, whose
/// dot products are assembly on Arm and loops elsewhere.
pub fn policy_numbers_match_the_host() -> CaseResult {
    check(
        f32_numbers_fnv::<1600, 12, 40>(POLICY, TRACE)? == POLICY_NUMBERS_FNV,
        "the forward pass's numbers differ from the host's",
    )
}

/// FNV-1a (32 bits) of every logit and hidden value of the 3m policy's forward pass over its
/// trace (hidden 64: the general path, whose matrix-vector products are blocks of assembly on
/// Arm and loops elsewhere).
pub fn f32_numbers_fnv_3m() -> Result<u32, &'static str> {
    f32_numbers_fnv::<29_257, 64, 55>(POLICY_3M, TRACE_3M)
}

/// The 3m policy's forward pass over its trace gives the host's numbers bit for bit.
pub fn policy_numbers_3m_match_the_host() -> CaseResult {
    check(
        f32_numbers_fnv_3m()? == POLICY_NUMBERS_3M_FNV,
        "the 3m forward pass's numbers differ from the host's",
    )
}

/// `(wins, total steps, total allies alive)` of `episodes` episodes of `policy` on `env`
/// (episode k of seed k), with a team of `N` agents in fixed storage.
fn scripted_totals<const N: usize>(
    env: &mut Task,
    policy: ScriptedPolicy,
    episodes: u64,
) -> Result<(u32, usize, usize), &'static str> {
    let layout = Layout::of_task(env);
    let first = ScriptedAgent::new(policy, layout, 0).map_err(|_| "the policy does not play it")?;
    let mut team: [ScriptedAgent; N] = core::array::from_fn(|_| first.clone());
    for (i, a) in team.iter_mut().enumerate() {
        *a = ScriptedAgent::new(policy, layout, i).map_err(|_| "no such agent")?;
    }
    let (mut wins, mut steps, mut alive) = (0, 0, 0);
    for k in 0..episodes {
        let o = play_episode(env, &mut team, k).map_err(|_| "the episode does not play")?;
        wins += o.won as u32;
        steps += o.steps;
        alive += o.allies_alive.unwrap_or(0);
    }
    Ok((wins, steps, alive))
}

/// The core's scripted teams (`isa_core::scripted`) play as on the host: the greedy grid
/// rule's episodes, whose lengths follow from the grid spec (unlock: the farthest of 7 locks
/// is 26 steps away; shooting: the convoy of `isa-core/tests/scripted.rs`, 27 steps), and the
/// navigation convoy's 40 steps and eight seeded 3m focus-fire episodes as the host measures
/// them (`isa scripted --task 3m --policy focus-fire --episodes 8`: 3 wins, 131 steps, 3
/// allies alive in all).
pub fn scripted_teams_play_as_on_the_host() -> CaseResult {
    let greedy = ScriptedPolicy::Greedy;
    let grid = |kind, n| {
        GridTask::new(kind, n)
            .map(Task::Grid)
            .map_err(|_| "grid task")
    };
    let got = [
        scripted_totals::<7>(&mut grid(GridTaskKind::Unlock, 7)?, greedy, 1)?,
        scripted_totals::<3>(&mut grid(GridTaskKind::Shooting, 3)?, greedy, 1)?,
        scripted_totals::<7>(&mut grid(GridTaskKind::Navigation, 7)?, greedy, 1)?,
    ];
    check(
        got == [(1, 26, 0), (1, 27, 0), (1, 40, 0)],
        "a greedy grid episode differs from the host's",
    )?;
    let mut env = TaskId::M3.build(3).map_err(|_| "3m")?;
    check(
        scripted_totals::<3>(&mut env, ScriptedPolicy::FocusFire, 8)? == (3, 131, 3),
        "3m focus-fire episodes differ from the host's",
    )
}

/// The int8 quantised form of [`POLICY`] (`firmware-sim quantize`, calibrated on 64 of its
/// episodes; `firmware-sim/tests/quantize.rs` checks the quantiser still makes exactly it).
const POLICY_INT8: &[u8] =
    include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal-int8.isa");

/// FNV-1a (32 bits) of every logit and hidden value (little-endian `i32`, `i16`) of the int8
/// policy's integer forward pass over the trace, as the host computes them
/// ([`int8_numbers_fnv`]; `tests/tests/host.rs` prints it when it differs).
pub const INT8_NUMBERS_FNV: u32 = 0x496d_856f;

/// [`INT8_NUMBERS_FNV`] as this target computes it: the trace's observations and goals
/// quantised by the file's input scales, the previous action the trace's.
pub fn int8_numbers_fnv() -> Result<u32, &'static str> {
    int8_numbers_fnv_of::<1300, 100, 12, 40>(POLICY_INT8, TRACE)
}

/// The int8 form of [`POLICY_3M`] (`firmware-sim quantize`).
const POLICY_3M_INT8: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/3m-goal-int8.isa");

/// [`INT8_NUMBERS_FNV`] of the 3m policy's int8 form over the 3m trace, as the host computes
/// it ([`int8_numbers_fnv_3m`]).
pub const INT8_NUMBERS_3M_FNV: u32 = 0x5772_9612;

/// [`INT8_NUMBERS_3M_FNV`] as this target computes it (hidden 64: the general path, whose dot
/// products are `smlad` assembly on a Cortex-M4 and loops elsewhere).
pub fn int8_numbers_fnv_3m() -> Result<u32, &'static str> {
    int8_numbers_fnv_of::<28_672, 457, 64, 55>(POLICY_3M_INT8, TRACE_3M)
}

/// The 3m int8 policy's integer forward pass over the 3m trace gives the host's integers.
pub fn int8_numbers_3m_match_the_host() -> CaseResult {
    check(
        int8_numbers_fnv_3m()? == INT8_NUMBERS_3M_FNV,
        "the 3m int8 forward pass's integers differ from the host's",
    )
}

/// FNV-1a (32 bits) of every logit and hidden value (little-endian `i32`, `i16`) of the int8
/// `policy`'s forward pass over `trace`: its observations and goals quantised by the file's
/// input scales, the previous action the trace's.
fn int8_numbers_fnv_of<const W: usize, const R: usize, const H: usize, const I: usize>(
    policy: &[u8],
    trace: &[u8],
) -> Result<u32, &'static str> {
    let file = QuantFile::parse(policy).map_err(|_| "the int8 policy file does not parse")?;
    let policy =
        QuantPolicy::<W, R, H, I>::load(&file).map_err(|_| "the int8 policy does not load")?;
    let p = QuantPolicy::as_ref(&policy);
    let h = *p.header();
    let trace = crate::trace::Trace::parse(trace)?;
    check(
        trace.obs_dim == h.obs_dim && trace.goal_len == h.goal_len,
        "the trace's sizes are not the policy's",
    )?;
    let (mut goal, mut obs) = ([0.0f32; 64], [0.0f32; 64]);
    let (mut gq, mut oq, mut x) = ([0i8; 64], [0i8; 64], [0i8; I]);
    let goal = goal.get_mut(..h.goal_len).ok_or("goal too long")?;
    let obs = obs.get_mut(..h.obs_dim).ok_or("observation too long")?;
    let (gq, oq) = (&mut gq[..h.goal_len], &mut oq[..h.obs_dim]);
    let input = x.get_mut(..h.input).ok_or("input too long")?;
    let goal_at = h.obs_dim + h.n_actions + h.n_agents;
    let mut state = QAgentState::<H>::default();
    let mut logits = [0i32; 16];
    let logits = logits.get_mut(..h.n_actions).ok_or("too many actions")?;
    let mut fnv = 0x811c_9dc5u32;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            fnv = (fnv ^ b as u32).wrapping_mul(0x0100_0193);
        }
    };
    for r in 0..trace.len() {
        let d = trace.decision(r, goal, obs)?;
        if d.first {
            state.reset();
        }
        file.quantize_input(0, obs, oq).map_err(|_| "observation")?;
        file.quantize_input(goal_at, goal, gq).map_err(|_| "goal")?;
        p.write_input(trace.agent, &state, oq, gq, input)
            .map_err(|_| "the input does not build")?;
        p.forward(&mut state, input, logits)
            .map_err(|_| "no forward pass")?;
        state.prev_action = Some(d.action);
        for l in logits.iter() {
            eat(&l.to_le_bytes());
        }
        for v in &state.hidden[..h.hidden] {
            eat(&v.to_le_bytes());
        }
    }
    Ok(fnv)
}

/// The int8 policy's integer forward pass over the trace gives the host's integers bit for
/// bit (through a hash): the cross-target check of the integer agent.
pub fn int8_numbers_match_the_host() -> CaseResult {
    check(
        int8_numbers_fnv()? == INT8_NUMBERS_FNV,
        "the int8 forward pass's integers differ from the host's",
    )
}
