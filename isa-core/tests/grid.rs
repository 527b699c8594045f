//! Public behaviour of the grid tasks, rule by rule (`shared/spec/grid-tasks.md`), and a
//! property test against a plain reference model written from the spec.

use isa_core::env::{ActionMask, MultiAgentEnv, StepError, StepOutcome};
use isa_core::grid::{
    GridError, GridOptions, GridTask, GridTaskKind, ShootingReward, EPISODE_LIMIT, LANDMARKS,
    POSITIONS,
};
use isa_core::rng::Rng;
use isa_core::LenMismatch;
use proptest::prelude::*;

use GridTaskKind::{Navigation, Shooting, Unlock};

const STAY: u8 = 0;
const DOWN: u8 = 1; // y-1
const UP: u8 = 2; // y+1
const LEFT: u8 = 3; // x-1
const RIGHT: u8 = 4; // x+1
const SHOOT: u8 = 5;

fn mask(actions: &[u8]) -> ActionMask {
    ActionMask(actions.iter().fold(0, |m, &a| m | 1 << a))
}

/// Moves from `from` to `to`: first along x, then along y.
fn path_x_then_y(from: (u8, u8), to: (u8, u8)) -> Vec<u8> {
    let mut v = Vec::new();
    let (dx, dy) = (to.0 as i32 - from.0 as i32, to.1 as i32 - from.1 as i32);
    v.extend(std::iter::repeat_n(
        if dx > 0 { RIGHT } else { LEFT },
        dx.unsigned_abs() as usize,
    ));
    v.extend(std::iter::repeat_n(
        if dy > 0 { UP } else { DOWN },
        dy.unsigned_abs() as usize,
    ));
    v
}

/// Moves from `from` to `to`: first along y, then along x.
fn path_y_then_x(from: (u8, u8), to: (u8, u8)) -> Vec<u8> {
    let mut v = Vec::new();
    let (dx, dy) = (to.0 as i32 - from.0 as i32, to.1 as i32 - from.1 as i32);
    v.extend(std::iter::repeat_n(
        if dy > 0 { UP } else { DOWN },
        dy.unsigned_abs() as usize,
    ));
    v.extend(std::iter::repeat_n(
        if dx > 0 { RIGHT } else { LEFT },
        dx.unsigned_abs() as usize,
    ));
    v
}

/// Steps `env` with per-agent scripts (agent `i` plays `scripts[i][t]` at step `t`, and `fill`
/// once its script is over or if it has none) for the length of the longest script. Returns
/// every outcome.
fn play(env: &mut GridTask, scripts: &[Vec<u8>], fill: u8) -> Vec<StepOutcome> {
    let len = scripts.iter().map(Vec::len).max().unwrap_or(0);
    (0..len)
        .map(|t| {
            let actions: Vec<u8> = (0..env.n_agents())
                .map(|i| {
                    scripts
                        .get(i)
                        .and_then(|s| s.get(t))
                        .copied()
                        .unwrap_or(fill)
                })
                .collect();
            env.step(&actions).unwrap()
        })
        .collect()
}

fn state(env: &GridTask) -> Vec<f32> {
    let mut s = vec![0.0; env.state_dim()];
    env.write_state(&mut s).unwrap();
    s
}

fn obs(env: &GridTask, i: usize) -> Vec<f32> {
    let mut o = vec![0.0; env.obs_dim()];
    env.write_obs(i, &mut o).unwrap();
    o
}

fn total_reward(outs: &[StepOutcome]) -> f32 {
    outs.iter().map(|o| o.reward).sum()
}

// ---------------------------------------------------------------- kinds and construction

#[test]
fn kind_constants() {
    assert_eq!(GridTaskKind::ALL, [Navigation, Unlock, Shooting]);
    let names: Vec<_> = GridTaskKind::ALL.iter().map(|k| k.name()).collect();
    assert_eq!(names, ["navigation", "unlock", "shooting"]);
    for k in GridTaskKind::ALL {
        assert_eq!(GridTaskKind::from_name(k.name()), Some(k));
        assert_eq!(k.to_string(), k.name());
    }
    assert_eq!(GridTaskKind::from_name("Shooting"), Some(Shooting));
    assert_eq!(GridTaskKind::from_name("mpe"), None);
    assert_eq!(GridTaskKind::from_name(""), None);
    assert_eq!(Navigation.max_agents(), 50);
    assert_eq!(Unlock.max_agents(), 50);
    assert_eq!(Shooting.max_agents(), 5);
    assert_eq!(GridTaskKind::ALL.map(|k| k.default_agents()), [7, 7, 3]);
    assert_eq!(GridTaskKind::ALL.map(|k| k.n_actions()), [5, 5, 6]);
    assert_eq!(GridTask::MAX_AGENTS, 50);
    assert_eq!(EPISODE_LIMIT, 60);
}

#[test]
fn target_tables() {
    assert_eq!(
        LANDMARKS[..12],
        [
            (12, 5),
            (12, 14),
            (13, 5),
            (6, 1),
            (11, 13),
            (12, 8),
            (2, 6),
            (11, 6),
            (2, 8),
            (10, 13),
            (9, 11),
            (3, 4)
        ]
    );
    assert_eq!(LANDMARKS[49], (14, 4));
    assert_eq!(POSITIONS, [(5, 7), (3, 7), (7, 7), (1, 7), (9, 7)]);
    // The spec's `grid-task-targets.txt`, copied verbatim (one "x y" pair per entry).
    const SPEC: &str = "12 5,12 14,13 5,6 1,11 13,12 8,2 6,11 6,2 8,10 13,9 11,3 4,3 3,5 3,\
        10 2,9 4,1 4,5 8,4 1,7 1,14 2,6 3,2 12,7 11,13 8,3 8,1 14,14 3,3 2,4 10,6 7,8 10,9 5,\
        13 3,10 4,4 13,6 4,8 13,5 14,5 1,9 13,2 5,1 9,12 11,8 12,8 7,4 11,4 4,5 5,14 4";
    let parsed: Vec<(u8, u8)> = SPEC
        .split(',')
        .map(|l| {
            let mut it = l.split_whitespace().map(|v| v.parse::<u8>().unwrap());
            (it.next().unwrap(), it.next().unwrap())
        })
        .collect();
    assert_eq!(parsed, LANDMARKS);
}

#[test]
fn agent_count_errors() {
    assert_eq!(
        GridTask::new(Navigation, 0).unwrap_err(),
        GridError::NoAgents
    );
    assert_eq!(GridTask::new(Shooting, 0).unwrap_err(), GridError::NoAgents);
    let e = GridTask::new(Navigation, 51).unwrap_err();
    assert_eq!(
        e,
        GridError::TooManyAgents {
            kind: Navigation,
            n: 51,
            max: 50
        }
    );
    assert_eq!(
        e.to_string(),
        "the navigation task takes at most 50 agents, got 51"
    );
    let e = GridTask::new(Shooting, 6).unwrap_err();
    assert_eq!(
        e,
        GridError::TooManyAgents {
            kind: Shooting,
            n: 6,
            max: 5
        }
    );
    assert_eq!(
        e.to_string(),
        "the shooting task takes at most 5 agents, got 6"
    );
    assert!(matches!(
        GridTask::new(Unlock, 51),
        Err(GridError::TooManyAgents { max: 50, .. })
    ));
    assert!(GridTask::new(Unlock, usize::MAX).is_err());
    assert_eq!(
        GridError::NoAgents.to_string(),
        "a grid task needs at least one agent"
    );
    for k in GridTaskKind::ALL {
        assert!(GridTask::new(k, 1).is_ok());
        assert!(GridTask::new(k, k.max_agents()).is_ok());
    }
    let _: &dyn std::error::Error = &GridError::NoAgents;
}

#[test]
fn new_starts_in_the_initial_state() {
    for k in GridTaskKind::ALL {
        let env = GridTask::new(k, k.default_agents()).unwrap();
        assert_eq!(env.kind(), k);
        assert_eq!(env.n_agents(), k.default_agents());
        assert_eq!(env.n_actions(), k.n_actions());
        assert_eq!(env.episode_limit(), 60);
        assert_eq!(env.steps(), 0);
        assert!(!env.is_done() && !env.is_success());
        assert_eq!(env.shots(), 0);
        assert_eq!(env.taken_count(), 0);
        for i in 0..env.n_agents() {
            assert_eq!(env.position(i), Some(k.start()));
            assert!(!env.is_frozen(i));
        }
        assert_eq!(env.position(env.n_agents()), None);
        assert_eq!(env.options(), GridOptions::default());
    }
    assert_eq!(
        GridOptions::default().shooting_reward,
        ShootingReward::OnSuccess
    );
}

// ---------------------------------------------------------------- observations and state

#[test]
fn navigation_layouts() {
    for n in [1, 3, 7, 50] {
        let mut env = GridTask::new(Navigation, n).unwrap();
        assert_eq!(env.obs_dim(), 2 * (n + 1));
        assert_eq!(env.state_dim(), 4 * n);
        // Move agent 0 once right, so agents differ.
        let mut a = vec![STAY; n];
        a[0] = RIGHT;
        env.step(&a).unwrap();
        let mut want_obs0 = vec![1.0, 0.0];
        let mut want_obs_last = vec![0.0, 0.0];
        let mut tail = Vec::new();
        for &(x, y) in &LANDMARKS[..n] {
            tail.extend([x as f32, y as f32]);
        }
        want_obs0.extend(&tail);
        if n > 1 {
            want_obs_last.extend(&tail);
            assert_eq!(obs(&env, n - 1), want_obs_last);
        }
        assert_eq!(obs(&env, 0), want_obs0);
        let mut want_state = vec![0.0; 2 * n];
        want_state[0] = 1.0;
        want_state.extend(&tail);
        assert_eq!(state(&env), want_state);
    }
}

#[test]
fn unlock_layouts() {
    for n in [1, 3, 7, 50] {
        let mut env = GridTask::new(Unlock, n).unwrap();
        assert_eq!(env.obs_dim(), 4);
        assert_eq!(env.state_dim(), 4 * n);
        let mut a = vec![STAY; n];
        a[n - 1] = UP;
        env.step(&a).unwrap();
        for (i, &(lx, ly)) in LANDMARKS[..n].iter().enumerate() {
            let y = if i == n - 1 { 1.0 } else { 0.0 };
            assert_eq!(obs(&env, i), [0.0, y, lx as f32, ly as f32], "agent {i}");
        }
        let mut want = vec![0.0; 2 * n];
        want[2 * n - 1] = 1.0;
        for &(x, y) in &LANDMARKS[..n] {
            want.extend([x as f32, y as f32]);
        }
        assert_eq!(state(&env), want);
    }
}

#[test]
fn shooting_layouts() {
    for n in [1, 3, 5] {
        let mut env = GridTask::new(Shooting, n).unwrap();
        assert_eq!(env.obs_dim(), 3);
        assert_eq!(env.state_dim(), 2 * n + 1);
        assert_eq!(obs(&env, 0), [1.0, 1.0, 0.0]);
        // Agent 0 climbs to y = 6 and shoots twice; the others stay.
        let script = vec![UP, UP, UP, UP, UP, SHOOT, SHOOT, RIGHT];
        play(&mut env, &[script], STAY);
        assert_eq!(env.shots(), 2);
        assert_eq!(obs(&env, 0), [2.0, 6.0, 2.0]);
        if n > 1 {
            assert_eq!(obs(&env, n - 1), [1.0, 1.0, 2.0]);
        }
        let mut want = vec![1.0; 2 * n + 1];
        want[0] = 2.0;
        want[1] = 6.0;
        want[2 * n] = 2.0;
        assert_eq!(state(&env), want);
    }
}

#[test]
fn buffer_and_agent_errors() {
    let env = GridTask::new(Navigation, 3).unwrap();
    let mut short = [0.0; 7];
    assert_eq!(
        env.write_obs(0, &mut short),
        Err(LenMismatch {
            what: "observation buffer",
            expected: 8,
            got: 7
        })
    );
    let mut o = [0.0; 8];
    assert_eq!(
        env.write_obs(3, &mut o),
        Err(LenMismatch {
            what: "agent index",
            expected: 3,
            got: 3
        })
    );
    let mut s = [0.0; 13];
    assert_eq!(
        env.write_state(&mut s),
        Err(LenMismatch {
            what: "state buffer",
            expected: 12,
            got: 13
        })
    );
    assert_eq!(env.avail_actions(3), ActionMask(0));
    assert_eq!(env.avail_actions(usize::MAX), ActionMask(0));
}

// ---------------------------------------------------------------- availability

#[test]
fn availability_at_walls_and_corners_navigation() {
    // n = 50: no landmark lies on the row y = 0 or the column x = 19, so nobody freezes.
    let mut env = GridTask::new(Navigation, 50).unwrap();
    assert_eq!(env.avail_actions(0), mask(&[STAY, UP, RIGHT]));
    // An unavailable move is "stay", not an error.
    let mut a = vec![STAY; 50];
    a[0] = DOWN;
    a[1] = LEFT;
    env.step(&a).unwrap();
    assert_eq!(env.position(0), Some((0, 0)));
    assert_eq!(env.position(1), Some((0, 0)));
    // Agent 0 to (19, 0), agent 1 to (19, 19), agent 2 to (0, 19) via y, agent 3 to (10, 0).
    let scripts = vec![
        vec![RIGHT; 19],
        [vec![RIGHT; 19], vec![UP; 19]].concat(),
        vec![UP; 19],
        vec![RIGHT; 10],
    ];
    play(&mut env, &scripts, STAY);
    assert_eq!(env.position(0), Some((19, 0)));
    assert_eq!(env.position(1), Some((19, 19)));
    assert_eq!(env.position(2), Some((0, 19)));
    assert_eq!(env.position(3), Some((10, 0)));
    assert!((0..4).all(|i| !env.is_frozen(i)));
    assert_eq!(env.avail_actions(0), mask(&[STAY, UP, LEFT]));
    assert_eq!(env.avail_actions(1), mask(&[STAY, DOWN, LEFT]));
    assert_eq!(env.avail_actions(2), mask(&[STAY, DOWN, RIGHT]));
    assert_eq!(env.avail_actions(3), mask(&[STAY, UP, LEFT, RIGHT]));
    // Pushing into the walls keeps them in place.
    let mut a = vec![STAY; 50];
    a[0] = RIGHT;
    a[1] = UP;
    a[2] = LEFT;
    a[3] = DOWN;
    env.step(&a).unwrap();
    assert_eq!(env.position(0), Some((19, 0)));
    assert_eq!(env.position(1), Some((19, 19)));
    assert_eq!(env.position(2), Some((0, 19)));
    assert_eq!(env.position(3), Some((10, 0)));
    // Interior cell: all moves.
    play(&mut env, &[vec![], vec![DOWN]], STAY);
    assert_eq!(env.position(1), Some((19, 18)));
    a.fill(STAY);
    a[3] = UP;
    env.step(&a).unwrap();
    assert_eq!(env.avail_actions(3), ActionMask::all(5));
}

#[test]
fn availability_at_walls_and_corners_shooting() {
    let mut env = GridTask::new(Shooting, 3).unwrap();
    assert_eq!(env.avail_actions(0), mask(&[STAY, DOWN, UP, LEFT, RIGHT]));
    // Agent 0 to (0, 0), agent 1 to (9, 9) avoiding the positions, agent 2 to (9, 0).
    let scripts = vec![
        vec![LEFT, DOWN],
        [vec![RIGHT; 8], vec![UP; 8]].concat(),
        [vec![RIGHT; 8], vec![DOWN]].concat(),
    ];
    play(&mut env, &scripts, STAY);
    assert_eq!(env.position(0), Some((0, 0)));
    assert_eq!(env.position(1), Some((9, 9)));
    assert_eq!(env.position(2), Some((9, 0)));
    assert!(!env.is_frozen(1));
    assert_eq!(env.avail_actions(0), mask(&[STAY, UP, RIGHT]));
    assert_eq!(env.avail_actions(1), mask(&[STAY, DOWN, LEFT, SHOOT]));
    assert_eq!(env.avail_actions(2), mask(&[STAY, UP, LEFT]));
}

#[test]
fn shoot_needs_y_above_5() {
    let mut env = GridTask::new(Shooting, 1).unwrap();
    play(&mut env, &[vec![UP; 4]], STAY);
    assert_eq!(env.position(0), Some((1, 5)));
    assert!(!env.avail_actions(0).contains(SHOOT));
    // Shooting at y = 5 is "stay": no shot, no move, no error.
    env.step(&[SHOOT]).unwrap();
    assert_eq!((env.position(0), env.shots()), (Some((1, 5)), 0));
    env.step(&[UP]).unwrap();
    assert_eq!(env.position(0), Some((1, 6)));
    assert_eq!(env.avail_actions(0), ActionMask::all(6));
    env.step(&[SHOOT]).unwrap();
    assert_eq!((env.position(0), env.shots()), (Some((1, 6)), 1));
    // Back down to y = 5: unavailable again.
    env.step(&[DOWN]).unwrap();
    assert!(!env.avail_actions(0).contains(SHOOT));
    // Navigation and Unlock never shoot, even high up; action 5 is out of range there.
    let mut nav = GridTask::new(Navigation, 1).unwrap();
    play(&mut nav, &[vec![UP; 10]], STAY);
    assert_eq!(nav.avail_actions(0), mask(&[STAY, DOWN, UP, RIGHT]));
}

#[test]
fn frozen_agent_cannot_move_but_can_stay_and_shoot() {
    // Shooting: agent 0 takes (3, 7), which is P[1].
    let mut env = GridTask::new(Shooting, 2).unwrap();
    play(&mut env, &[path_x_then_y((1, 1), (3, 7))], STAY);
    assert!(env.is_frozen(0) && env.is_taken(1) && !env.is_taken(0));
    assert_eq!(env.avail_actions(0), mask(&[STAY, SHOOT]));
    for a in [STAY, DOWN, UP, LEFT, RIGHT] {
        env.step(&[a, STAY]).unwrap();
        assert_eq!(env.position(0), Some((3, 7)));
    }
    env.step(&[SHOOT, STAY]).unwrap();
    assert_eq!((env.position(0), env.shots()), (Some((3, 7)), 1));

    // Navigation: frozen on its landmark, only "stay".
    let mut env = GridTask::new(Navigation, 2).unwrap();
    play(&mut env, &[path_y_then_x((0, 0), (12, 14))], STAY);
    assert!(env.is_frozen(0) && env.is_taken(1));
    assert_eq!(env.avail_actions(0), mask(&[STAY]));
    env.step(&[LEFT, STAY]).unwrap();
    assert_eq!(env.position(0), Some((12, 14)));
}

// ---------------------------------------------------------------- navigation

#[test]
fn navigation_scripted_solve_two_agents() {
    let mut env = GridTask::new(Navigation, 2).unwrap();
    // Agent 1 goes up first, so it never crosses landmark 0 at (12, 5).
    let scripts = vec![
        path_x_then_y((0, 0), (12, 5)),
        path_y_then_x((0, 0), (12, 14)),
    ];
    let outs = play(&mut env, &scripts, STAY);
    assert_eq!(outs.len(), 26);
    assert_eq!(outs[16].reward, 1.0); // agent 0 arrives at step 17
    assert_eq!(total_reward(&outs[..25]), 1.0);
    let last = outs[25];
    assert_eq!(
        last,
        StepOutcome {
            reward: 1.0,
            done: true,
            success: true,
            terminal: true
        }
    );
    assert!(outs[..25].iter().all(|o| !o.done && !o.success));
    assert_eq!(total_reward(&outs), 2.0);
    assert_eq!(env.steps(), 26);
    assert!(env.is_success() && env.is_done());
    assert_eq!(env.step(&[STAY, STAY]), Err(StepError::EpisodeOver));
}

#[test]
fn same_landmark_same_step_lower_index_wins() {
    let mut env = GridTask::new(Navigation, 2).unwrap();
    let p = path_x_then_y((0, 0), (12, 5));
    let outs = play(&mut env, &[p.clone(), p], STAY);
    let o = outs[16];
    assert_eq!(o.reward, 1.0);
    assert!(env.is_taken(0) && !env.is_taken(1));
    assert!(env.is_frozen(0) && !env.is_frozen(1));
    assert_eq!(env.position(1), Some((12, 5)));
    // Agent 1 may move on; standing still on the taken landmark does nothing.
    for _ in 0..3 {
        assert_eq!(env.step(&[STAY, STAY]).unwrap().reward, 0.0);
    }
    assert!(!env.is_frozen(1) && env.taken_count() == 1);
    // It walks to landmark 1 and solves the task.
    let outs = play(&mut env, &[vec![], vec![UP; 9]], STAY);
    assert_eq!(total_reward(&outs), 1.0);
    assert!(outs[8].success && outs[8].terminal);
}

#[test]
fn later_index_can_take_a_landmark_first() {
    // Agent 1 reaches (12, 5) one step before agent 0 and takes landmark 0; agent 0 then
    // stands on a taken landmark, which does nothing, and walks on to landmark 1.
    let mut env = GridTask::new(Navigation, 2).unwrap();
    let p = path_x_then_y((0, 0), (12, 5));
    let outs = play(&mut env, &[[vec![STAY], p.clone()].concat(), p], STAY);
    assert_eq!(outs.len(), 18);
    assert_eq!(outs[16].reward, 1.0);
    assert_eq!(outs[17].reward, 0.0);
    assert!(env.is_frozen(1) && !env.is_frozen(0));
    assert_eq!(env.position(0), Some((12, 5)));
    let outs = play(&mut env, &[vec![UP; 9]], STAY);
    assert_eq!(total_reward(&outs), 1.0);
    assert!(env.is_success());
    assert_eq!(env.steps(), 27);
}

#[test]
fn passing_over_a_free_landmark_occupies_it() {
    // With n = 2, agent 0 heading for (12, 14) along x then y crosses landmark 0 at (12, 5):
    // it takes that one, freezes there, and never reaches (12, 14).
    let mut env = GridTask::new(Navigation, 2).unwrap();
    let outs = play(&mut env, &[path_x_then_y((0, 0), (12, 14))], STAY);
    assert_eq!(total_reward(&outs), 1.0);
    assert_eq!(env.position(0), Some((12, 5)));
    assert!(env.is_taken(0) && !env.is_taken(1));
}

// ---------------------------------------------------------------- unlock

#[test]
fn unlock_only_own_lock() {
    let mut env = GridTask::new(Unlock, 2).unwrap();
    // Agents swap: 0 walks to lock 1, 1 to lock 0. Nothing happens.
    let scripts = vec![
        path_y_then_x((0, 0), LANDMARKS[1]),
        path_x_then_y((0, 0), LANDMARKS[0]),
    ];
    let outs = play(&mut env, &scripts, STAY);
    assert_eq!(total_reward(&outs), 0.0);
    assert_eq!(env.taken_count(), 0);
    assert!(!env.is_frozen(0) && !env.is_frozen(1));
    assert_eq!(env.position(0), Some((12, 14)));
    assert_eq!(env.position(1), Some((12, 5)));
    assert_eq!(env.avail_actions(0), ActionMask::all(5));
    // Agent 0 walks down to its own lock (12, 5), where agent 1 stands: it unlocks lock 0.
    let outs = play(&mut env, &[vec![DOWN; 9]], STAY);
    assert_eq!(outs[8].reward, 1.0);
    assert_eq!(total_reward(&outs), 1.0);
    assert!(env.is_taken(0) && env.is_frozen(0) && !env.is_frozen(1));
    // Agent 1 goes to (12, 14): unlocks lock 1, success.
    let outs = play(&mut env, &[vec![], vec![UP; 9]], STAY);
    let last = *outs.last().unwrap();
    assert_eq!(
        (last.reward, last.success, last.terminal, last.done),
        (1.0, true, true, true)
    );
    assert_eq!(env.steps(), 26 + 9 + 9);
}

#[test]
fn unlock_lock_stays_open_and_pays_once() {
    let mut env = GridTask::new(Unlock, 3).unwrap();
    let outs = play(&mut env, &[path_x_then_y((0, 0), LANDMARKS[0])], STAY);
    assert_eq!(total_reward(&outs), 1.0);
    for _ in 0..5 {
        assert_eq!(env.step(&[STAY, STAY, STAY]).unwrap().reward, 0.0);
    }
    assert_eq!(env.taken_count(), 1);
}

// ---------------------------------------------------------------- shooting

/// Shooting with 2 agents: both reach their positions in 10 steps without shooting.
fn shooting_at_positions(reward: ShootingReward) -> GridTask {
    let mut env = GridTask::with_options(
        Shooting,
        2,
        GridOptions {
            shooting_reward: reward,
        },
    )
    .unwrap();
    let scripts = vec![
        path_x_then_y((1, 1), POSITIONS[0]),
        path_x_then_y((1, 1), POSITIONS[1]),
    ];
    let outs = play(&mut env, &scripts, STAY);
    assert_eq!(outs.len(), 10);
    assert_eq!(total_reward(&outs), 0.0);
    assert!(env.is_taken(0) && env.is_taken(1));
    assert!(env.is_frozen(0) && env.is_frozen(1));
    assert_eq!(env.shots(), 0);
    env
}

#[test]
fn shooting_success_needs_51_shots() {
    let mut env = shooting_at_positions(ShootingReward::OnSuccess);
    let outs = play(&mut env, &vec![vec![SHOOT; 25]; 2], STAY);
    assert_eq!(env.shots(), 50);
    assert!(outs.iter().all(|o| *o
        == StepOutcome {
            reward: 0.0,
            done: false,
            success: false,
            terminal: false
        }));
    assert!(!env.is_success() && !env.is_done());
    let o = env.step(&[SHOOT, STAY]).unwrap();
    assert_eq!(env.shots(), 51);
    assert_eq!(
        o,
        StepOutcome {
            reward: 1.0,
            done: true,
            success: true,
            terminal: true
        }
    );
    assert_eq!(env.steps(), 36);
}

#[test]
fn shooting_reward_never() {
    let mut env = shooting_at_positions(ShootingReward::Never);
    let outs = play(&mut env, &vec![vec![SHOOT; 26]; 2], STAY);
    assert_eq!(total_reward(&outs), 0.0);
    let last = *outs.last().unwrap();
    assert_eq!(env.shots(), 52);
    assert_eq!(
        (last.reward, last.success, last.terminal, last.done),
        (0.0, true, true, true)
    );
}

#[test]
fn shooting_needs_every_position() {
    // Agent 0 takes (5, 7); agent 1 shoots from (1, 6) but holds no position.
    let mut env = GridTask::new(Shooting, 2).unwrap();
    let scripts = vec![
        path_x_then_y((1, 1), POSITIONS[0]),
        [vec![UP; 5], vec![SHOOT; 51]].concat(),
    ];
    let outs = play(&mut env, &scripts, SHOOT);
    assert!(env.shots() >= 51);
    assert!(outs.iter().all(|o| !o.success && o.reward == 0.0));
    // Agent 1 steps up onto (1, 7), which is P[3] but not one of the first 2: still nothing.
    env.step(&[SHOOT, UP]).unwrap();
    assert_eq!(env.position(1), Some((1, 7)));
    assert!(!env.is_success() && !env.is_frozen(1));
    // Then right twice to (3, 7) = P[1]: success on arrival.
    env.step(&[SHOOT, RIGHT]).unwrap();
    let o = env.step(&[STAY, RIGHT]).unwrap();
    assert!(o.success && o.terminal && o.reward == 1.0);
    assert_eq!(env.steps(), 59);
}

#[test]
fn shooting_any_agent_any_position() {
    // Agent 1 takes P[0]; agent 0, arriving later at P[0], does nothing, then takes P[1].
    let mut env = GridTask::new(Shooting, 2).unwrap();
    let to_p0 = path_x_then_y((1, 1), POSITIONS[0]);
    play(&mut env, &[vec![], to_p0.clone()], STAY);
    play(&mut env, &[to_p0], STAY);
    assert!(env.is_frozen(1) && !env.is_frozen(0));
    play(&mut env, &[vec![LEFT, LEFT]], STAY);
    assert!(env.is_frozen(0) && env.is_taken(1));
}

#[test]
fn single_shooter_cannot_succeed_in_time() {
    // 10 moves to (5, 7) and 51 shots take 61 steps > 60: n = 1 always times out.
    let mut env = GridTask::new(Shooting, 1).unwrap();
    let outs = play(
        &mut env,
        &[[path_y_then_x((1, 1), POSITIONS[0]), vec![SHOOT; 50]].concat()],
        SHOOT,
    );
    assert_eq!(outs.len(), 60);
    assert_eq!(env.shots(), 50);
    let last = outs[59];
    assert!(last.done && !last.success && !last.terminal);
}

// ---------------------------------------------------------------- limit and errors

#[test]
fn time_out_at_step_60() {
    for k in GridTaskKind::ALL {
        let n = k.default_agents();
        let mut env = GridTask::new(k, n).unwrap();
        let stay = vec![STAY; n];
        for t in 1..60 {
            let o = env.step(&stay).unwrap();
            assert!(!o.done, "{k} step {t}");
            assert_eq!(env.steps(), t);
        }
        let o = env.step(&stay).unwrap();
        assert_eq!(
            o,
            StepOutcome {
                reward: 0.0,
                done: true,
                success: false,
                terminal: false
            }
        );
        assert!(env.is_done() && !env.is_success());
        assert_eq!(env.steps(), 60);
        let before = env.clone();
        assert_eq!(env.step(&stay), Err(StepError::EpisodeOver));
        assert_eq!(env, before);
        assert_eq!(env.steps(), 60);
    }
}

#[test]
fn failed_steps_leave_the_state_unchanged() {
    let mut env = GridTask::new(Navigation, 3).unwrap();
    env.step(&[RIGHT, UP, STAY]).unwrap();
    let before = env.clone();
    let s_before = state(&env);
    assert_eq!(
        env.step(&[RIGHT, RIGHT, 5]),
        Err(StepError::ActionOutOfRange {
            agent: 2,
            action: 5,
            n_actions: 5
        })
    );
    assert_eq!(
        env.step(&[RIGHT, 200, 7]),
        Err(StepError::ActionOutOfRange {
            agent: 1,
            action: 200,
            n_actions: 5
        })
    );
    assert_eq!(
        env.step(&[RIGHT, RIGHT]),
        Err(StepError::WrongActionCount(LenMismatch {
            what: "action slice",
            expected: 3,
            got: 2
        }))
    );
    assert!(matches!(
        env.step(&[RIGHT; 4]),
        Err(StepError::WrongActionCount(_))
    ));
    assert!(env.step(&[]).is_err());
    assert_eq!(env, before);
    assert_eq!(state(&env), s_before);
    assert_eq!(env.steps(), 1);

    let mut sh = GridTask::new(Shooting, 3).unwrap();
    assert_eq!(
        sh.step(&[SHOOT, 6, STAY]),
        Err(StepError::ActionOutOfRange {
            agent: 1,
            action: 6,
            n_actions: 6
        })
    );
    assert_eq!(sh.steps(), 0);
    assert!(sh.step(&[SHOOT, SHOOT, SHOOT]).is_ok());
    assert_eq!(sh.shots(), 0); // shooting from y = 1 is "stay"
}

#[test]
fn reset_restores_the_initial_state() {
    for k in GridTaskKind::ALL {
        for n in [1, k.default_agents(), k.max_agents()] {
            let fresh = GridTask::new(k, n).unwrap();
            let mut env = fresh.clone();
            let mut rng = Rng::new(5);
            let mut actions = vec![0u8; n];
            for _ in 0..3 {
                while !env.is_done() {
                    for (i, a) in actions.iter_mut().enumerate() {
                        *a = env.avail_actions(i).sample(&mut rng);
                    }
                    env.step(&actions).unwrap();
                }
                env.reset(rng.next_u64());
                assert_eq!(env, fresh);
                assert_eq!(state(&env), state(&fresh));
            }
        }
    }
}

#[test]
fn debug_names_the_task() {
    let env = GridTask::new(Navigation, 2).unwrap();
    let s = format!("{env:?}");
    assert!(s.starts_with("GridTask { kind: Navigation"), "{s}");
    assert!(s.contains("positions: [(0, 0), (0, 0)]"), "{s}");
}

// ---------------------------------------------------------------- reference model

/// The rules of `grid-tasks.md`, written as plainly as possible (no tables, no bitmasks).
#[derive(Clone, Debug)]
struct Model {
    kind: GridTaskKind,
    never: bool,
    pos: Vec<(i32, i32)>,
    frozen: Vec<bool>,
    taken: Vec<bool>,
    targets: Vec<(i32, i32)>,
    shots: u32,
    steps: usize,
    done: bool,
    success: bool,
}

impl Model {
    fn new(kind: GridTaskKind, n: usize, never: bool) -> Self {
        let table: &[(u8, u8)] = match kind {
            Navigation | Unlock => &LANDMARKS,
            Shooting => &POSITIONS,
        };
        let start = if kind == Shooting { (1, 1) } else { (0, 0) };
        Model {
            kind,
            never,
            pos: vec![start; n],
            frozen: vec![false; n],
            taken: vec![false; n],
            targets: table[..n]
                .iter()
                .map(|&(x, y)| (x as i32, y as i32))
                .collect(),
            shots: 0,
            steps: 0,
            done: false,
            success: false,
        }
    }

    fn avail(&self, i: usize) -> Vec<u8> {
        let g = if self.kind == Shooting { 10 } else { 20 };
        let (x, y) = self.pos[i];
        let mut v = vec![0];
        if !self.frozen[i] {
            if y > 0 {
                v.push(1);
            }
            if y < g - 1 {
                v.push(2);
            }
            if x > 0 {
                v.push(3);
            }
            if x < g - 1 {
                v.push(4);
            }
        }
        if self.kind == Shooting && y > 5 {
            v.push(5);
        }
        v
    }

    fn step(&mut self, actions: &[u8]) -> StepOutcome {
        let mut reward = 0.0;
        for (i, &action) in actions.iter().enumerate() {
            let a = if self.avail(i).contains(&action) {
                action
            } else {
                0
            };
            match a {
                1 => self.pos[i].1 -= 1,
                2 => self.pos[i].1 += 1,
                3 => self.pos[i].0 -= 1,
                4 => self.pos[i].0 += 1,
                5 => self.shots += 1,
                _ => {}
            }
            for k in 0..self.targets.len() {
                let own = self.kind != Unlock || k == i;
                if self.targets[k] == self.pos[i] && !self.taken[k] && own {
                    self.taken[k] = true;
                    self.frozen[i] = true;
                    if self.kind != Shooting {
                        reward += 1.0;
                    }
                }
            }
        }
        self.steps += 1;
        let all = self.taken.iter().all(|&t| t);
        self.success = match self.kind {
            Shooting => all && self.shots > 50,
            _ => all,
        };
        if self.kind == Shooting && self.success && !self.never {
            reward = 1.0;
        }
        self.done = self.success || self.steps == 60;
        StepOutcome {
            reward,
            done: self.done,
            success: self.success,
            terminal: self.success,
        }
    }

    fn obs(&self, i: usize) -> Vec<f32> {
        let (x, y) = self.pos[i];
        let mut o = vec![x as f32, y as f32];
        match self.kind {
            Navigation => {
                for &(tx, ty) in &self.targets {
                    o.extend([tx as f32, ty as f32]);
                }
            }
            Unlock => o.extend([self.targets[i].0 as f32, self.targets[i].1 as f32]),
            Shooting => o.push(self.shots as f32),
        }
        o
    }

    fn state(&self) -> Vec<f32> {
        let mut s: Vec<f32> = self
            .pos
            .iter()
            .flat_map(|&(x, y)| [x as f32, y as f32])
            .collect();
        match self.kind {
            Shooting => s.push(self.shots as f32),
            _ => {
                for &(tx, ty) in &self.targets {
                    s.extend([tx as f32, ty as f32]);
                }
            }
        }
        s
    }
}

fn assert_same(env: &GridTask, model: &Model) {
    assert_eq!(state(env), model.state());
    for i in 0..env.n_agents() {
        assert_eq!(obs(env, i), model.obs(i), "obs of agent {i}");
        let want: Vec<u8> = model.avail(i);
        assert_eq!(env.avail_actions(i), mask(&want), "mask of agent {i}");
    }
    assert_eq!(env.steps(), model.steps);
    assert_eq!(env.is_done(), model.done);
    assert_eq!(env.is_success(), model.success);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Random actions, often unavailable ones, biased towards the targets so that episodes
    /// do reach landmarks, positions and success: the task and the model agree on every
    /// observation, state, mask and outcome, for three episodes in a row.
    #[test]
    fn matches_reference_model(
        kind_ix in 0usize..3,
        n_frac in 0.0f64..1.0,
        seed: u64,
        bias in 0u32..100,
        never: bool,
    ) {
        let kind = GridTaskKind::ALL[kind_ix];
        let n = 1 + (n_frac * kind.max_agents() as f64) as usize;
        let reward = if never { ShootingReward::Never } else { ShootingReward::OnSuccess };
        let mut env = GridTask::with_options(kind, n, GridOptions { shooting_reward: reward }).unwrap();
        let mut rng = Rng::new(seed);
        let mut actions = vec![0u8; n];
        for _ in 0..3 {
            let mut model = Model::new(kind, n, never);
            assert_same(&env, &model);
            while !model.done {
                for (i, a) in actions.iter_mut().enumerate() {
                    *a = if rng.below(100) < bias {
                        // Towards this agent's own target (Unlock) or P[i] / L[i].
                        let (tx, ty) = model.targets[i];
                        let (x, y) = model.pos[i];
                        if kind == Shooting && y > 5 && rng.below(2) == 0 {
                            SHOOT
                        } else if y < ty {
                            UP
                        } else if y > ty {
                            DOWN
                        } else if x < tx {
                            RIGHT
                        } else {
                            LEFT
                        }
                    } else {
                        rng.below(kind.n_actions() as u32) as u8
                    };
                }
                let got = env.step(&actions).unwrap();
                let want = model.step(&actions);
                prop_assert_eq!(got, want);
                assert_same(&env, &model);
            }
            prop_assert_eq!(env.step(&actions), Err(StepError::EpisodeOver));
            env.reset(0);
        }
    }
}

#[test]
fn random_policy_reaches_success_sometimes() {
    // A sanity check on the proptest's coverage: the biased policy solves each task.
    for kind in GridTaskKind::ALL {
        let n = kind.default_agents();
        let mut env = GridTask::new(kind, n).unwrap();
        let mut rng = Rng::new(11);
        let mut wins = 0;
        for _ in 0..50 {
            env.reset(0);
            let mut actions = vec![0u8; n];
            while !env.is_done() {
                for (i, a) in actions.iter_mut().enumerate() {
                    let (tx, ty) = kind.targets()[i];
                    let (x, y) = env.position(i).unwrap();
                    *a = if kind == Shooting && y > 5 && (env.is_frozen(i) || rng.below(2) == 0) {
                        SHOOT
                    } else if rng.below(10) < 2 {
                        env.avail_actions(i).sample(&mut rng)
                    } else if y < ty {
                        UP
                    } else if y > ty {
                        DOWN
                    } else if x < tx {
                        RIGHT
                    } else {
                        LEFT
                    };
                }
                env.step(&actions).unwrap();
            }
            wins += env.is_success() as u32;
        }
        assert!(wins > 5, "{kind}: {wins}");
    }
}
