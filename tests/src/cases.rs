//! The cases. Each one states the reference its expected values come from.

use isa_core::env::MultiAgentEnv;
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::rng::Rng;
use isa_core::scope::{DimSet, Scopes};

use crate::{check, CaseResult};

/// Every case of this module, by name (the host test checks it runs exactly these).
pub const ALL: &[(&str, fn() -> CaseResult)] = &[
    ("rng_reference_stream", rng_reference_stream),
    ("dim_set_algebra", dim_set_algebra),
    ("scopes_of_shooting_table", scopes_of_shooting_table),
    ("navigation_scripted_solve", navigation_scripted_solve),
    ("shooting_needs_height", shooting_needs_height),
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
    check(s.d_i(1).iter().eq([2, 3, 4]), "D_1")?;
    check(s.d_special(1).iter().eq([2, 3]), "D^(1-c)")?;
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
