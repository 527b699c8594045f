//! The scripted team policies (`isa_core::scripted`), rule by rule on hand-built observations
//! (each expected action worked out from the rule in the module docs), then whole episodes on
//! the real tasks whose lengths are worked out by hand from the grid spec
//! (`shared/spec/grid-tasks.md`).

use isa_core::env::{ActionMask, MultiAgentEnv};
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::rng::Rng;
use isa_core::scripted::{
    play_episode, Layout, ScriptedAgent, ScriptedError, ScriptedPolicy, AGENT_STREAM,
};
use isa_core::skirmish::{Direction, Scenario, Skirmish, SkirmishOptions};
use isa_core::task::{Task, TaskId};

use ScriptedPolicy::*;

const STOP: u8 = 1;
const SOUTH: u8 = 3;
const EAST: u8 = 4;
const WEST: u8 = 5;

/// One ally against two marines, no shields: obs = 4 move bits, 2 enemy blocks of 5
/// (attackable, distance, dx, dy, health, all over the sight range 9), own health.
const DUEL: Layout = Layout::Skirmish {
    n_allies: 1,
    n_enemies: 2,
    ally_shields: false,
    enemy_shields: false,
    advance: Direction::East,
};

/// An observation of [`DUEL`]: every move available, the two enemies' blocks as given.
fn duel_obs(e0: [f32; 5], e1: [f32; 5]) -> Vec<f32> {
    let mut o = vec![1.0, 1.0, 1.0, 1.0];
    o.extend(e0);
    o.extend(e1);
    o.push(1.0);
    o
}

/// Stop, the four moves, and the attacks of the enemies in `attackable`.
fn alive_mask(attackable: &[usize]) -> ActionMask {
    let mut m = 0b111110u32;
    for &j in attackable {
        m |= 1 << (6 + j);
    }
    ActionMask(m)
}

fn agent(policy: ScriptedPolicy, layout: Layout, i: usize) -> ScriptedAgent {
    ScriptedAgent::new(policy, layout, i).unwrap()
}

fn act(policy: ScriptedPolicy, obs: &[f32], avail: ActionMask) -> u8 {
    agent(policy, DUEL, 0).act(obs, avail).unwrap()
}

const GONE: [f32; 5] = [0.0; 5];

// ---------------------------------------------------------------------------------------
// Skirmish rules on hand-built observations
// ---------------------------------------------------------------------------------------

#[test]
fn attack_nearest_takes_the_nearest_attackable_enemy_not_the_first() {
    // Enemy 0 at distance 5.4 (0.6 of 9), enemy 1 at 3.6 (0.4): both attackable.
    let obs = duel_obs([1.0, 0.6, 0.6, 0.0, 1.0], [1.0, 0.4, 0.4, 0.0, 1.0]);
    assert_eq!(act(AttackNearest, &obs, alive_mask(&[0, 1])), 7);
    // Only enemy 0 attackable (enemy 1's attack unavailable): enemy 0.
    assert_eq!(act(AttackNearest, &obs, alive_mask(&[0])), 6);
    // A tie of distances: the lower index.
    let tie = duel_obs([1.0, 0.4, 0.4, 0.0, 1.0], [1.0, 0.4, 0.0, 0.4, 1.0]);
    assert_eq!(act(AttackNearest, &tie, alive_mask(&[0, 1])), 6);
}

#[test]
fn focus_fire_takes_the_weakest_attackable_enemy_then_the_nearest() {
    // Enemy 0 nearer at full health, enemy 1 farther at half health.
    let obs = duel_obs([1.0, 0.4, 0.4, 0.0, 1.0], [1.0, 0.6, 0.6, 0.0, 0.5]);
    assert_eq!(act(FocusFire, &obs, alive_mask(&[0, 1])), 7);
    assert_eq!(act(AttackNearest, &obs, alive_mask(&[0, 1])), 6);
    // The weakest is out of reach (attack unavailable): the one in reach.
    assert_eq!(act(FocusFire, &obs, alive_mask(&[0])), 6);
    // Equal health: the nearer.
    let even = duel_obs([1.0, 0.6, 0.6, 0.0, 0.5], [1.0, 0.4, 0.4, 0.0, 0.5]);
    assert_eq!(act(FocusFire, &even, alive_mask(&[0, 1])), 7);
}

#[test]
fn focus_fire_counts_shields_with_health() {
    // Stalkers: enemy blocks have a shield slot. Enemy 0: health 0.5, shields 0.6 (1.1);
    // enemy 1: health 0.9, shields 0.1 (1.0): enemy 1 is the weaker.
    let layout = Layout::Skirmish {
        n_allies: 1,
        n_enemies: 2,
        ally_shields: true,
        enemy_shields: true,
        advance: Direction::East,
    };
    let mut obs = vec![1.0; 4];
    obs.extend([1.0, 0.3, 0.3, 0.0, 0.5, 0.6]);
    obs.extend([1.0, 0.5, 0.5, 0.0, 0.9, 0.1]);
    obs.extend([1.0, 1.0]);
    assert_eq!(obs.len(), layout.obs_dim());
    let mut a = agent(FocusFire, layout, 0);
    assert_eq!(a.act(&obs, alive_mask(&[0, 1])).unwrap(), 7);
}

#[test]
fn with_none_in_reach_they_chase_the_nearest_visible_enemy_along_its_larger_offset() {
    // Enemy 1 visible at (dx, dy) = (0.3, -0.7) of 9 (distance 0.76), enemy 0 farther at
    // (0.9, 0.1): chase enemy 1, south first (|dy| > |dx|).
    let obs = duel_obs([0.0, 0.91, 0.9, 0.1, 1.0], [0.0, 0.76, 0.3, -0.7, 1.0]);
    for p in [AttackNearest, FocusFire] {
        assert_eq!(act(p, &obs, alive_mask(&[])), SOUTH, "{p}");
        // South blocked (map edge): east, the other axis.
        assert_eq!(act(p, &obs, ActionMask(0b10110)), EAST, "{p}");
        // Both blocked: stop.
        assert_eq!(act(p, &obs, ActionMask(0b100110)), STOP, "{p}");
    }
    // A tie of offsets goes along x; west for a negative dx.
    let tie = duel_obs(GONE, [0.0, 0.5, -0.35, 0.35, 1.0]);
    assert_eq!(act(AttackNearest, &tie, alive_mask(&[])), WEST);
    // An offset along one axis only: no second axis to fall back to.
    let ahead = duel_obs(GONE, [0.0, 0.8, 0.0, 0.8, 1.0]);
    assert_eq!(act(AttackNearest, &ahead, ActionMask(0b111010)), STOP);
}

#[test]
fn with_no_enemy_in_sight_they_advance_toward_the_enemy_side() {
    let obs = duel_obs(GONE, GONE);
    assert_eq!(act(AttackNearest, &obs, alive_mask(&[])), EAST);
    assert_eq!(act(FocusFire, &obs, alive_mask(&[])), EAST);
    // At the map's east edge: stop.
    assert_eq!(act(AttackNearest, &obs, ActionMask(0b101110)), STOP);
    // The built-in layouts: the marines' enemies lie east, the crawler north.
    for (name, dir) in [
        ("3m", Direction::East),
        ("8m", Direction::East),
        ("8m_vs_9m", Direction::East),
        ("10m_vs_11m", Direction::East),
        ("2s_vs_1sc", Direction::North),
    ] {
        match Layout::of_scenario(&Scenario::builtin(name).unwrap()) {
            Layout::Skirmish { advance, .. } => assert_eq!(advance, dir, "{name}"),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn stand_stops_and_the_dead_no_op() {
    let obs = duel_obs([1.0, 0.4, 0.4, 0.0, 1.0], GONE);
    assert_eq!(act(Stand, &obs, alive_mask(&[0])), STOP);
    let dead = vec![0.0; DUEL.obs_dim()];
    for p in [Random, Stand, AttackNearest, FocusFire] {
        assert_eq!(act(p, &dead, ActionMask(1)), 0, "{p}");
    }
}

#[test]
fn random_draws_from_the_agents_own_stream() {
    let layout = Layout::of_task(&TaskId::M3.build(3).unwrap());
    let mut a = agent(Random, layout, 2);
    a.reset(11);
    let mut rng = Rng::with_stream(11, AGENT_STREAM + 2);
    let obs = vec![0.0; layout.obs_dim()];
    let mask = ActionMask(0b1011_0110);
    for _ in 0..50 {
        let got = a.act(&obs, mask).unwrap();
        assert_eq!(got, mask.sample(&mut rng));
        assert!(mask.contains(got));
    }
}

#[test]
fn a_policy_refuses_a_task_it_does_not_play_and_a_wrong_observation() {
    let grid = Layout::of_grid(GridTaskKind::Navigation, 3);
    for p in [Stand, AttackNearest, FocusFire] {
        let e = ScriptedAgent::new(p, grid, 0).unwrap_err();
        assert_eq!(
            e,
            ScriptedError::WrongTask {
                policy: p,
                skirmish: false
            }
        );
        assert!(e
            .to_string()
            .contains("does not play a grid task (those that do: random, greedy)"));
    }
    let e = ScriptedAgent::new(Greedy, DUEL, 0).unwrap_err();
    assert!(
        e.to_string().contains("`greedy` does not play a skirmish"),
        "{e}"
    );
    assert_eq!(
        ScriptedAgent::new(Random, grid, 3).unwrap_err(),
        ScriptedError::Agent {
            agent: 3,
            n_agents: 3
        }
    );
    let e = agent(AttackNearest, DUEL, 0)
        .act(&[0.0; 14], alive_mask(&[]))
        .unwrap_err();
    assert_eq!((e.what, e.expected, e.got), ("observation", 15, 14));
}

// ---------------------------------------------------------------------------------------
// Grid rules on hand-built observations
// ---------------------------------------------------------------------------------------

/// Stay and the four moves (not frozen, away from the edges).
const FREE: ActionMask = ActionMask(0b11111);

#[test]
fn greedy_navigation_walks_to_the_nearest_landmark_along_the_larger_offset() {
    let layout = Layout::of_grid(GridTaskKind::Navigation, 2);
    let mut a = agent(Greedy, layout, 0);
    // At (3,3): landmark 0 at (12,5) (distance 11), landmark 1 at (2,9) (distance 7): go to
    // landmark 1, y+1 (|dy| 6 > |dx| 1).
    assert_eq!(a.act(&[3.0, 3.0, 12.0, 5.0, 2.0, 9.0], FREE).unwrap(), 2);
    // At (5,9): landmark 1 at (2,9): x-1.
    assert_eq!(a.act(&[5.0, 9.0, 12.0, 5.0, 2.0, 9.0], FREE).unwrap(), 3);
    // A tie of offsets: x first; y-1 for a target below.
    assert_eq!(a.act(&[4.0, 7.0, 6.0, 5.0, 19.0, 19.0], FREE).unwrap(), 4);
    assert_eq!(a.act(&[6.0, 7.0, 6.0, 5.0, 19.0, 19.0], FREE).unwrap(), 1);
}

#[test]
fn greedy_learns_a_landmark_is_taken_by_standing_on_it_unfrozen() {
    let layout = Layout::of_grid(GridTaskKind::Navigation, 2);
    let mut a = agent(Greedy, layout, 1);
    let obs = [12.0, 5.0, 12.0, 5.0, 12.0, 14.0];
    // On landmark 0 and still free to move: someone holds it; go to landmark 1 (y+1).
    assert_eq!(a.act(&obs, FREE).unwrap(), 2);
    // It remembers: one step off, landmark 0 (distance 1) is still not its target.
    assert_eq!(a.act(&[12.0, 6.0, 12.0, 5.0, 12.0, 14.0], FREE).unwrap(), 2);
    // A new episode forgets.
    a.reset(1);
    assert_eq!(a.act(&[12.0, 6.0, 12.0, 5.0, 12.0, 14.0], FREE).unwrap(), 1);
    // Frozen (no move available): stay. Every target known taken: stay.
    assert_eq!(a.act(&obs, ActionMask(1)).unwrap(), 0);
    let mut b = agent(Greedy, layout, 1);
    b.act(&obs, FREE).unwrap();
    assert_eq!(
        b.act(&[12.0, 14.0, 12.0, 5.0, 12.0, 14.0], FREE).unwrap(),
        0
    );
}

#[test]
fn greedy_unlock_goes_to_its_own_lock_only() {
    let layout = Layout::of_grid(GridTaskKind::Unlock, 3);
    let mut a = agent(Greedy, layout, 2);
    // obs = own cell, own lock: (0,0) to (13,5): x+1.
    assert_eq!(a.act(&[0.0, 0.0, 13.0, 5.0], FREE).unwrap(), 4);
    assert_eq!(a.act(&[13.0, 1.0, 13.0, 5.0], FREE).unwrap(), 2);
    assert_eq!(a.act(&[13.0, 5.0, 13.0, 5.0], ActionMask(1)).unwrap(), 0);
}

#[test]
fn greedy_shooting_walks_to_a_free_position_then_shoots_every_step() {
    let layout = Layout::of_grid(GridTaskKind::Shooting, 3);
    let mut a = agent(Greedy, layout, 1);
    // From (1,1): positions (5,7) (distance 10), (3,7) (8), (7,7) (12): toward (3,7), y+1.
    assert_eq!(a.act(&[1.0, 1.0, 0.0], FREE).unwrap(), 2);
    // On (3,7) unfrozen (taken): on to (5,7), x+1; shooting is available but not yet its job.
    let on_row = ActionMask(0b111111);
    assert_eq!(a.act(&[3.0, 7.0, 4.0], on_row).unwrap(), 4);
    // Frozen on a position: shoot (5 available since y = 7 > 5).
    assert_eq!(a.act(&[5.0, 7.0, 9.0], ActionMask(0b100001)).unwrap(), 5);
}

// ---------------------------------------------------------------------------------------
// Whole episodes
// ---------------------------------------------------------------------------------------

fn team(policy: ScriptedPolicy, env: &Task) -> Vec<ScriptedAgent> {
    let layout = Layout::of_task(env);
    (0..env.n_agents())
        .map(|i| agent(policy, layout, i))
        .collect()
}

fn grid(kind: GridTaskKind, n: usize) -> Task {
    GridTask::new(kind, n).unwrap().into()
}

#[test]
fn greedy_navigation_moves_as_a_convoy() {
    // Two agents from (0,0); landmarks (12,5) (distance 17) and (12,14) (26). Both walk to
    // (12,5) in 17 steps; agent 0 (acting first) takes it; agent 1 learns it at step 18 and
    // walks 9 up to (12,14): success at step 26.
    let mut env = grid(GridTaskKind::Navigation, 2);
    let mut t = team(Greedy, &env);
    let out = play_episode(&mut env, &mut t, 0).unwrap();
    assert_eq!((out.won, out.steps, out.timed_out), (true, 26, false));
    assert_eq!((out.team_return, out.allies_alive), (2.0, None));
}

#[test]
fn greedy_unlock_walks_every_agent_straight_to_its_lock() {
    // Seven locks, the farthest (12,14) at distance 26 from (0,0): success at step 26.
    let mut env = grid(GridTaskKind::Unlock, 7);
    let mut t = team(Greedy, &env);
    let out = play_episode(&mut env, &mut t, 0).unwrap();
    assert_eq!((out.won, out.steps, out.team_return), (true, 26, 7.0));
}

#[test]
fn greedy_shooting_fills_the_positions_then_shoots_51() {
    // From (1,1) all walk 8 steps to (3,7): agent 0 takes it at step 8 and shoots from step
    // 9; agent 1 goes on to (5,7) (step 10, shoots from 11), agent 2 to (7,7) (step 12,
    // shoots from 13). Shots after step t >= 12: (t - 8) + (t - 10) + (t - 12) = 3t - 30,
    // first >= 51 at t = 27.
    let mut env = grid(GridTaskKind::Shooting, 3);
    let mut t = team(Greedy, &env);
    let out = play_episode(&mut env, &mut t, 0).unwrap();
    assert_eq!((out.won, out.steps, out.team_return), (true, 27, 1.0));
}

#[test]
fn a_scripted_episode_is_the_same_as_stepping_by_hand() {
    // play_episode on 3m with focus fire against the same rules called step by step.
    let seed = 5;
    let mut env = TaskId::M3.build(3).unwrap();
    let mut t = team(FocusFire, &env);
    let out = play_episode(&mut env, &mut t, seed).unwrap();

    let scenario = Scenario::builtin("3m").unwrap();
    let mut sk = Skirmish::new(&scenario, SkirmishOptions::default());
    sk.reset(seed);
    let mut t2 = team(FocusFire, &Task::from(sk.clone()));
    for a in &mut t2 {
        a.reset(seed);
    }
    let mut obs = vec![0.0; sk.obs_dim()];
    let mut steps = 0;
    while !sk.is_done() {
        let acts: Vec<u8> = (0..3)
            .map(|i| {
                sk.write_obs(i, &mut obs).unwrap();
                t2[i].act(&obs, sk.avail_actions(i)).unwrap()
            })
            .collect();
        sk.step(&acts).unwrap();
        steps += 1;
    }
    let info = sk.info();
    assert_eq!(
        (out.won, out.steps, out.allies_alive),
        (info.battle_won, steps, Some(info.allies_alive))
    );
    assert_eq!(out.timed_out, !info.battle_won && info.allies_alive > 0);
}

#[test]
fn play_episode_refuses_a_team_of_the_wrong_size_or_order() {
    let mut env = TaskId::M3.build(3).unwrap();
    let mut t = team(Stand, &env);
    assert!(matches!(
        play_episode(&mut env, &mut t[..2], 0),
        Err(ScriptedError::Len(_))
    ));
    t.swap(0, 1);
    assert!(matches!(
        play_episode(&mut env, &mut t, 0),
        Err(ScriptedError::Agent { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// Property: the layout's observation length is the task's, and whatever the observation
// the action is an available one
// ---------------------------------------------------------------------------------------

proptest::proptest! {
    #[test]
    fn every_rule_returns_an_available_action(
        task in 0usize..8,
        policy in 0usize..5,
        agent in 0usize..16,
        mask in 1u32..,
        values in proptest::collection::vec(-2.0f32..20.0, 256),
    ) {
        let env = TaskId::ALL[task]
            .build(match TaskId::ALL[task].grid_kind() {
                Some(kind) => kind.default_agents(),
                None => TaskId::ALL[task].scenario().unwrap().unwrap().n_agents(),
            })
            .unwrap();
        let layout = Layout::of_task(&env);
        proptest::prop_assert_eq!(layout.obs_dim(), env.obs_dim());
        let policy = ScriptedPolicy::ALL[policy];
        let Ok(mut a) = ScriptedAgent::new(policy, layout, agent % env.n_agents()) else {
            return Ok(()); // a policy that does not play this task
        };
        let mask = ActionMask(mask & ActionMask::all(env.n_actions()).0);
        proptest::prop_assume!(!mask.is_empty());
        let got = a.act(&values[..layout.obs_dim()], mask).unwrap();
        proptest::prop_assert!(mask.contains(got), "{policy} gave {got} outside {mask:?}");
    }
}
