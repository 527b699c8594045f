//! Public behaviour of the Skirmish combat simulator, rule by rule (`shared/spec/skirmish.md`
//! and the choices in `isa_core::skirmish`'s module docs), with hand-computed values; a
//! pinned snapshot of a seeded 3m episode; scenario parse errors and a fuzz test of the
//! parser; and a property test of the invariants under random scenarios and actions.

use isa_core::env::{MultiAgentEnv, StepError, StepOutcome};
use isa_core::rng::Rng;
use isa_core::skirmish::{
    scenario::BUILTIN, Action, Direction, Feature, Order, RewardMode, Scenario, ScenarioErrorKind,
    Side, Skirmish, SkirmishOptions, StateDim, TimeoutReward, MAX_ALLIES,
};
use isa_core::LenMismatch;
use proptest::prelude::*;

const STOP: u8 = 1;
const NORTH: u8 = 2;
const SOUTH: u8 = 3;
const EAST: u8 = 4;
const WEST: u8 = 5;
const fn attack(j: u8) -> u8 {
    6 + j
}

/// A scenario from its unit lines, with a name, a 60-step limit and an attack point.
fn scenario(attack_point: &str, units: &str) -> Scenario {
    let text = format!("name = test\nlimit = 60\nattack = {attack_point}\n{units}");
    Scenario::parse(&text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn env_of(attack_point: &str, units: &str) -> Skirmish {
    Skirmish::new(&scenario(attack_point, units), SkirmishOptions::default())
}

fn state(env: &Skirmish) -> Vec<f32> {
    let mut s = vec![f32::NAN; env.state_dim()];
    env.write_state(&mut s).unwrap();
    s
}

fn obs(env: &Skirmish, i: usize) -> Vec<f32> {
    let mut o = vec![f32::NAN; env.obs_dim()];
    env.write_obs(i, &mut o).unwrap();
    o
}

fn steps(env: &mut Skirmish, actions: &[u8], n: usize) -> Vec<StepOutcome> {
    (0..n).map(|_| env.step(actions).unwrap()).collect()
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-4
}

// ---------------------------------------------------------------------------------------
// Built-in scenarios and layouts
// ---------------------------------------------------------------------------------------

#[test]
fn builtin_scenarios_have_the_spec_sizes() {
    // (name, agents, enemies, actions, obs, state, limit)
    let table = [
        ("3m", 3, 3, 9, 30, 48, 60),
        ("8m", 8, 8, 14, 80, 168, 120),
        ("8m_vs_9m", 8, 9, 15, 85, 179, 120),
        ("10m_vs_11m", 10, 11, 17, 105, 243, 150),
        ("2s_vs_1sc", 2, 1, 7, 17, 27, 300),
    ];
    assert_eq!(BUILTIN.len(), table.len());
    for (name, agents, enemies, actions, obs_dim, state_dim, limit) in table {
        let s = Scenario::builtin(name).unwrap();
        let env = Skirmish::new(&s, SkirmishOptions::default());
        assert_eq!(
            (
                env.n_agents(),
                s.n_enemies(),
                env.n_actions(),
                env.obs_dim(),
                env.state_dim(),
                env.episode_limit()
            ),
            (agents, enemies, actions, obs_dim, state_dim, limit),
            "{name}"
        );
        assert!(state_dim <= 256 && actions <= 32);
    }
    let s = Scenario::builtin("2s_vs_1sc").unwrap();
    let pos: Vec<_> = s.allies().iter().map(|u| (u.x, u.y)).collect();
    assert_eq!(pos, [(11.12, 10.34), (16.98, 10.37)]);
    assert_eq!((s.enemies()[0].x, s.enemies()[0].y), (13.92, 20.04));
}

#[test]
fn state_layout_of_3m() {
    let s = Scenario::builtin("3m").unwrap();
    let enemy_health: Vec<_> = (0..3)
        .map(|enemy| {
            s.state_index(StateDim::Enemy {
                enemy,
                feature: Feature::Health,
            })
            .unwrap()
        })
        .collect();
    assert_eq!(enemy_health, [39, 42, 45]);
    let env = Skirmish::new(&s, SkirmishOptions::default());
    let st = state(&env);
    for (i, a) in s.allies().iter().enumerate() {
        assert_eq!(
            st[4 * i..4 * i + 4],
            [1.0, 0.0, (a.x - 16.0) / 16.0, (a.y - 16.0) / 16.0]
        );
    }
    assert!(st[12..39].iter().all(|&v| v == 0.0), "no last action yet");
    for (j, e) in s.enemies().iter().enumerate() {
        assert_eq!(
            st[39 + 3 * j..42 + 3 * j],
            [1.0, (e.x - 16.0) / 16.0, (e.y - 16.0) / 16.0]
        );
    }
    // Labels of the three blocks' first dims.
    let label = |k| s.state_dim_label(k).unwrap().to_string();
    assert_eq!(
        [label(0), label(1), label(2), label(3), label(12), label(20)],
        [
            "a0.health",
            "a0.cooldown",
            "a0.x",
            "a0.y",
            "a0.last.noop",
            "a0.last.attack2"
        ]
    );
    assert_eq!(label(21), "a1.last.noop");
    assert_eq!(
        [label(39), label(46), label(47)],
        ["e0.health", "e2.x", "e2.y"]
    );
    assert_eq!(s.state_dim_label(48), None);
}

#[test]
fn state_layout_of_8m_and_2s_vs_1sc() {
    let s = Scenario::builtin("8m").unwrap();
    assert_eq!(s.state_dim(), 32 + 112 + 24);
    let h = |s: &Scenario, enemy| {
        s.state_index(StateDim::Enemy {
            enemy,
            feature: Feature::Health,
        })
    };
    assert_eq!(h(&s, 0), Some(144));
    assert_eq!(h(&s, 7), Some(165));
    let s = Scenario::builtin("2s_vs_1sc").unwrap();
    assert_eq!(h(&s, 0), Some(24));
    assert_eq!(s.state_dim_label(4).unwrap().to_string(), "a0.shield");
    assert_eq!(s.state_dim_label(24).unwrap().to_string(), "e0.health");
    // The crawler has no shields, so the enemy block has none.
    assert_eq!(
        s.state_index(StateDim::Enemy {
            enemy: 0,
            feature: Feature::Shield
        }),
        None
    );
    let env = Skirmish::new(&s, SkirmishOptions::default());
    let st = state(&env);
    assert_eq!((st[4], st[9]), (1.0, 1.0), "full shields");
    assert_eq!(st[24], 1.0);
}

#[test]
fn state_labels_and_indices_round_trip() {
    for (name, _) in BUILTIN {
        let s = Scenario::builtin(name).unwrap();
        for k in 0..s.state_dim() {
            let label = s.state_dim_label(k).unwrap();
            assert_eq!(s.state_index(label), Some(k), "{name} {label}");
        }
        assert_eq!(
            s.state_index(StateDim::Enemy {
                enemy: 0,
                feature: Feature::Cooldown
            }),
            None
        );
    }
}

#[test]
fn action_labels() {
    let s = Scenario::builtin("3m").unwrap();
    let names: Vec<String> = (0..9)
        .map(|a| s.action_label(a).unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        ["noop", "stop", "north", "south", "east", "west", "attack0", "attack1", "attack2"]
    );
    assert_eq!(s.action_label(9), None);
    assert_eq!(Action::from_index(3), Action::Move(Direction::South));
    for a in 0..20 {
        assert_eq!(Action::from_index(a).index(), a);
    }
}

#[test]
fn observation_layout_with_hand_computed_values() {
    // Agent 0 at (10, 10); ally 1 at (13, 14): distance 5. Enemy 0 at (10, 16): distance 6,
    // attackable (<= 6). Enemy 1 at (19.5, 10): distance 9.5, out of sight.
    let env = env_of(
        "10 10",
        "ally = 1 marine at 10 10\nally = 1 marine at 13 14\n\
         enemy = 1 marine at 10 16\nenemy = 1 marine at 19.5 10",
    );
    assert_eq!(env.obs_dim(), 4 + 2 * 5 + 5 + 1);
    let o = obs(&env, 0);
    assert_eq!(o[..4], [1.0, 1.0, 1.0, 1.0], "all four moves");
    assert_eq!(o[4..9], [1.0, 6.0 / 9.0, 0.0, 6.0 / 9.0, 1.0], "enemy 0");
    assert_eq!(o[9..14], [0.0; 5], "enemy 1 out of sight");
    assert_eq!(
        o[14..19],
        [1.0, 5.0 / 9.0, 3.0 / 9.0, 4.0 / 9.0, 1.0],
        "ally 1"
    );
    assert_eq!(o[19], 1.0, "own health");
    // Agent 1 sees enemy 0 at distance sqrt(9 + 4) = 3.61 (attackable), enemy 1 at
    // sqrt(42.25 + 16) = 7.63 (visible, not attackable).
    let o = obs(&env, 1);
    assert!(close(o[5], 13f32.sqrt() / 9.0) && o[4] == 1.0);
    assert!(close(o[10], 58.25f32.sqrt() / 9.0) && o[9] == 0.0);
    assert_eq!(
        o[14..19],
        [1.0, 5.0 / 9.0, -3.0 / 9.0, -4.0 / 9.0, 1.0],
        "ally 0"
    );
}

#[test]
fn observation_with_shields_2s_vs_1sc() {
    let env = Skirmish::new(
        &Scenario::builtin("2s_vs_1sc").unwrap(),
        SkirmishOptions::default(),
    );
    // 4 moves, crawler 5 (no shield slot), other stalker 6 (with shield), own 2.
    assert_eq!(env.obs_dim(), 17);
    let o = obs(&env, 0);
    // The crawler is 10.1 away: out of sight.
    assert_eq!(o[4..9], [0.0; 5]);
    // The other stalker: (5.86, 0.03) away.
    assert_eq!(o[9], 1.0);
    assert!(close(o[11], 5.86 / 9.0) && close(o[12], 0.03 / 9.0));
    assert_eq!(o[13..15], [1.0, 1.0], "its health and shields");
    assert_eq!(o[15..17], [1.0, 1.0], "own health and shields");
}

// ---------------------------------------------------------------------------------------
// Actions: availability, moves, clamping, separation
// ---------------------------------------------------------------------------------------

#[test]
fn availability_at_the_map_edge_and_shoot_range() {
    // At (0.9, 31.2): north (y + 1 = 32.2) and west (x - 1 < 0) are off the map.
    // Enemy 0 exactly 6 away, enemy 1 6.01 away.
    let env = env_of(
        "0.9 31.2",
        "ally = 1 marine at 0.9 31.2\nenemy = 1 marine at 6.9 31.2\n\
         enemy = 1 marine at 0.9 25.19",
    );
    let m = env.avail_actions(0);
    assert_eq!(m.iter().collect::<Vec<_>>(), [STOP, SOUTH, EAST, attack(0)]);
    let o = obs(&env, 0);
    assert_eq!(o[..4], [0.0, 1.0, 1.0, 0.0]);
    assert!(env.avail_actions(1).is_empty(), "unknown agent");
}

#[test]
fn marine_moves_1_575_per_step_and_stalker_arrives() {
    let mut env = env_of(
        "30 30",
        "ally = 1 marine at 10 10\nally = 1 stalker at 20 10\nenemy = 1 marine at 30 30",
    );
    env.step(&[NORTH, WEST]).unwrap();
    let (m, s) = (env.allies()[0].position(), env.allies()[1].position());
    assert!(close(m.0, 10.0) && close(m.1, 11.575), "{m:?}");
    assert_eq!(s, (18.0, 10.0), "a stalker covers 2.065 > 2 in a step");
    assert_eq!(env.allies()[1].order(), Order::Move { x: 18.0, y: 10.0 });
    env.step(&[EAST, SOUTH]).unwrap();
    let m = env.allies()[0].position();
    assert!(close(m.0, 11.575) && close(m.1, 11.575), "{m:?}");
    // Stop stands still.
    env.step(&[STOP, STOP]).unwrap();
    assert!(close(env.allies()[0].position().0, 11.575));
    assert_eq!(env.allies()[1].position(), (18.0, 8.0));
}

#[test]
fn units_are_clamped_to_the_map_and_unavailable_actions_become_stop() {
    let mut env = env_of(
        "30 30",
        "ally = 1 marine at 1.2 16\nenemy = 1 marine at 30 30",
    );
    env.step(&[WEST]).unwrap();
    assert_eq!(
        env.allies()[0].position(),
        (0.375, 16.0),
        "clamped at the radius"
    );
    assert!(!env.avail_actions(0).contains(WEST));
    // West is now unavailable: it becomes stop, recorded as such in the state.
    env.step(&[WEST]).unwrap();
    assert_eq!(env.last_action(0), Some(STOP));
    let st = state(&env);
    assert_eq!(st[4..4 + 7], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(env.allies()[0].position(), (0.375, 16.0));
}

#[test]
fn overlapping_units_are_pushed_apart() {
    // Two marines 0.5 apart (radii sum 0.75): each moves 0.125 on the first tick.
    let mut env = env_of(
        "30 30",
        "ally = 1 marine at 10 10\nally = 1 marine at 10.5 10\nenemy = 1 marine at 30 30",
    );
    env.step(&[STOP, STOP]).unwrap();
    assert_eq!(env.allies()[0].position(), (9.875, 10.0));
    assert_eq!(env.allies()[1].position(), (10.625, 10.0));
}

#[test]
fn a_static_crawler_is_never_pushed() {
    // A marine 0.5 from a crawler (radii sum 0.875): the marine takes the whole overlap.
    let mut env = env_of(
        "10 10",
        "ally = 1 marine at 10.5 10\nenemy = 1 spine_crawler at 10 10",
    );
    env.step(&[STOP]).unwrap();
    assert_eq!(env.enemies()[0].position(), (10.0, 10.0));
    assert_eq!(env.allies()[0].position(), (10.875, 10.0));
}

// ---------------------------------------------------------------------------------------
// Combat: damage, shields, armor, bonus, cooldown, range, regeneration
// ---------------------------------------------------------------------------------------

#[test]
fn stalker_against_crawler_hand_computed() {
    // Stalker 6 from the crawler: both in range at once (stalker 6 + 0.625 + 0.5 = 7.125,
    // crawler 7 + 1.125 = 8.125). Stalker: 13 + 5 (armored) - 2 armor = 16 per hit, every 22
    // ticks (1.34 s). Crawler: 25 + 5 = 30 per hit on the stalker's shields, every 22 ticks
    // (1.32 s), so hits at ticks 0, 22, 44. The crawler regenerates 0.38/16 per tick when hurt.
    let mut env = env_of(
        "16 10",
        "ally = 1 stalker at 10 10\nenemy = 1 spine_crawler at 16 10",
    );
    assert!(env.avail_actions(0).contains(attack(0)));
    let regen = 0.38 / 16.0;
    env.step(&[attack(0)]).unwrap(); // ticks 0..8
    let (s, c) = (&env.allies()[0], &env.enemies()[0]);
    assert_eq!((s.shield(), s.hp()), (50.0, 80.0));
    assert!(close(c.hp(), 300.0 - 16.0 + 7.0 * regen), "{}", c.hp());
    assert_eq!(env.enemies()[0].target(), Some(0));
    assert_eq!(env.allies()[0].target(), Some(0));
    // Cooldown after 7 ticks: 1.34 - 7/16.
    assert!(close(env.allies()[0].cooldown(), 1.34 - 7.0 / 16.0));
    let st = state(&env);
    assert!(close(st[1], (1.34 - 7.0 / 16.0) / 1.34));
    steps(&mut env, &[attack(0)], 2); // ticks 8..24: second volley at tick 22
    let (s, c) = (&env.allies()[0], &env.enemies()[0]);
    assert_eq!((s.shield(), s.hp()), (20.0, 80.0));
    assert!(
        (c.hp() - (300.0 - 32.0 + 23.0 * regen)).abs() < 1e-3,
        "{}",
        c.hp()
    );
    steps(&mut env, &[attack(0)], 3); // ticks 24..48: third volley at tick 44
                                      // 30 on 20 shields: 20 absorbed, 10 - 1 armor = 9 on hp.
    let (s, c) = (&env.allies()[0], &env.enemies()[0]);
    assert_eq!((s.shield(), s.hp()), (0.0, 71.0));
    assert!(
        (c.hp() - (300.0 - 48.0 + 47.0 * regen)).abs() < 1e-3,
        "{}",
        c.hp()
    );
}

#[test]
fn marine_against_stalker_no_bonus_and_armor() {
    // Marine 5.5 from a stalker: marine reach 5 + 1 = 6, stalker reach 6 + 1 = 7.
    // Marine: 6 on shields. Stalker: 13 on the marine (light, not armored: no bonus).
    let mut env = env_of(
        "15.5 10",
        "ally = 1 marine at 10 10\nenemy = 1 stalker at 15.5 10",
    );
    env.step(&[attack(0)]).unwrap();
    assert_eq!(env.enemies()[0].shield(), 74.0);
    assert_eq!(env.allies()[0].hp(), 32.0);
    // Marine hits every 10 ticks: ticks 10 and 20 in the next two steps (6 + 6 more);
    // the stalker's second hit is at tick 22: 45 - 2 x 13.
    steps(&mut env, &[attack(0)], 2);
    assert_eq!(env.enemies()[0].shield(), 62.0);
    assert_eq!(env.allies()[0].hp(), 19.0);
    // Once the shields are gone a marine hit does 6 - 1 = 5 on hp.
    let mut env = env_of(
        "15.5 10",
        "ally = 3 marine at 10 10\nenemy = 1 stalker at 15.5 10",
    );
    let mut saw_hp_damage = false;
    for _ in 0..30 {
        if env.is_done() {
            break;
        }
        let before = (env.enemies()[0].shield(), env.enemies()[0].hp());
        env.step(&[attack(0); 3]).unwrap();
        let after = (env.enemies()[0].shield(), env.enemies()[0].hp());
        if before.0 == 0.0 && after.1 < before.1 {
            // Whole 5s, but for a killing hit on fewer hit points.
            let ok = after.1 == 0.0 || (before.1 - after.1) % 5.0 == 0.0;
            assert!(ok, "{before:?} {after:?}");
            saw_hp_damage = true;
        }
    }
    assert!(saw_hp_damage);
}

#[test]
fn out_of_range_attacker_walks_in_first() {
    // 6 apart: available (<= 6) but the marine's reach is 5.75: it walks 0.25 first.
    let mut env = env_of(
        "16 10",
        "ally = 1 marine at 10 10\nenemy = 1 marine at 16 10",
    );
    env.step(&[attack(0)]).unwrap();
    let x = env.allies()[0].position().0;
    assert!(x > 10.0 && x < 10.5, "{x}");
    assert!(env.enemies()[0].hp() < 45.0);
}

#[test]
fn shields_regenerate_two_per_second_ten_seconds_after_a_hit() {
    // The crawler hits the stalker at tick 0 (7 away, crawler reach 8.125); the stalker
    // walks 2 south out of reach (9 away) and stays out of reach for the rest.
    let mut env = env_of(
        "10 17",
        "ally = 1 stalker at 10 10\nenemy = 1 spine_crawler at 10 17",
    );
    env.step(&[SOUTH]).unwrap();
    assert_eq!(env.allies()[0].shield(), 50.0);
    steps(&mut env, &[STOP], 19); // ticks 8..160: the delay ends at tick 160
    assert_eq!(env.allies()[0].shield(), 50.0);
    env.step(&[STOP]).unwrap(); // ticks 160..168: 8 x 2/16
    assert_eq!(env.allies()[0].shield(), 51.0);
    steps(&mut env, &[STOP], 2);
    assert_eq!(env.allies()[0].shield(), 53.0);
    assert_eq!(env.allies()[0].hp(), 80.0);
}

#[test]
fn crawler_regenerates_but_never_beyond_its_maximum() {
    // Hit once at tick 0 (16), then the stalker leaves; 0.38 hp/s afterwards.
    let text = "name = t\nlimit = 200\nattack = 10 16\n\
                ally = 1 stalker at 10 10\nenemy = 1 spine_crawler at 10 16";
    let mut env = Skirmish::new(&Scenario::parse(text).unwrap(), SkirmishOptions::default());
    env.step(&[attack(0)]).unwrap();
    env.step(&[SOUTH]).unwrap();
    steps(&mut env, &[SOUTH], 3);
    let hp = env.enemies()[0].hp();
    // Hits at tick 0 only if the stalker is gone before tick 22: 1 hit, 39 regen ticks.
    assert!((hp - (284.0 + 39.0 * 0.38 / 16.0)).abs() < 1e-3, "{hp}");
    steps(&mut env, &[STOP], 100);
    assert_eq!(env.enemies()[0].hp(), 300.0);
}

// ---------------------------------------------------------------------------------------
// auto_acquire: an ally on stop fires at an enemy in its reach (StarCraft's idle units)
// ---------------------------------------------------------------------------------------

/// A scenario of `units` with `auto_acquire` set as given.
fn env_acquiring(attack_point: &str, units: &str, on: bool) -> Skirmish {
    let s = scenario(attack_point, units).with_auto_acquire(on);
    assert_eq!(s.auto_acquire(), on);
    Skirmish::new(&s, SkirmishOptions::default())
}

#[test]
fn a_stopped_ally_fires_only_with_auto_acquire() {
    // 4 apart, inside both marines' reach (5.75) and the enemy's scan range (5.375): in one
    // step (8 ticks) each side fires at tick 0 and would next fire at tick 10.
    let units = "ally = 1 marine at 10 16\nenemy = 1 marine at 14 16";
    let mut off = env_acquiring("14 16", units, false);
    off.step(&[STOP]).unwrap();
    assert_eq!((off.enemies()[0].hp(), off.allies()[0].hp()), (45.0, 39.0));
    assert_eq!(off.allies()[0].target(), None);
    let mut on = env_acquiring("14 16", units, true);
    on.step(&[STOP]).unwrap();
    assert_eq!((on.enemies()[0].hp(), on.allies()[0].hp()), (39.0, 39.0));
    assert_eq!(on.allies()[0].target(), Some(0));
    // It stands: no walking toward the target.
    assert_eq!(on.allies()[0].position(), (10.0, 16.0));
    // A second step: fired at ticks 10 (and not 20, beyond the step's 16): one more hit.
    on.step(&[STOP]).unwrap();
    assert_eq!(on.enemies()[0].hp(), 33.0);
}

#[test]
fn auto_acquire_takes_the_closest_enemy_in_reach_and_never_one_beyond() {
    // Enemy 0 is 5 away, enemy 1 3.5 away: enemy 1 is hit.
    let mut env = env_acquiring(
        "15 16",
        "ally = 1 marine at 10 16\nenemy = 1 marine at 15 16\nenemy = 1 marine at 13.5 16",
        true,
    );
    env.step(&[STOP]).unwrap();
    assert_eq!(env.allies()[0].target(), Some(1));
    assert_eq!((env.enemies()[0].hp(), env.enemies()[1].hp()), (45.0, 39.0));
    // 5.8 away, beyond the reach of 5.75: no shot (and the enemy, beyond its scan range of
    // 5.375 and not attacked, walks to its attack point away from the ally).
    let mut far = env_acquiring(
        "26 16",
        "ally = 1 marine at 10 16\nenemy = 1 marine at 15.8 16",
        true,
    );
    far.step(&[STOP]).unwrap();
    assert_eq!(
        (far.enemies()[0].hp(), far.allies()[0].target()),
        (45.0, None)
    );
}

#[test]
fn a_moving_ally_never_auto_fires() {
    let mut env = env_acquiring(
        "14 16",
        "ally = 1 marine at 10 16\nenemy = 1 marine at 14 16",
        true,
    );
    env.step(&[NORTH]).unwrap();
    assert_eq!(env.enemies()[0].hp(), 45.0);
    assert_eq!(env.allies()[0].target(), None);
}

#[test]
fn a_standing_team_shoots_back_only_with_auto_acquire() {
    // 3m, every ally on stop until the end: off, the enemies are never hurt and win; on,
    // the allies fire back as the enemies come into reach.
    for on in [false, true] {
        let s = Scenario::builtin("3m").unwrap().with_auto_acquire(on);
        let mut env = Skirmish::new(&s, SkirmishOptions::default());
        env.reset(3);
        while !env.is_done() {
            env.step(&[STOP; 3]).unwrap();
        }
        let hurt = env.enemies().iter().filter(|e| e.hp() < 45.0).count();
        if on {
            assert!(hurt > 0, "auto_acquire on: no enemy hurt");
        } else {
            assert_eq!((hurt, env.info().allies_alive), (0, 0));
        }
    }
}

#[test]
fn every_builtin_scenario_keeps_auto_acquire_off() {
    // The presets play as before the option existed: off by default, and an explicit
    // `auto_acquire = off` is the same scenario. (Their trajectories are pinned by
    // `snapshot_of_a_seeded_3m_episode` and the isa-tests snapshot.)
    for (name, text) in BUILTIN {
        let s = Scenario::builtin(name).unwrap();
        assert!(!s.auto_acquire(), "{name}");
        let explicit = Scenario::parse(&format!("{text}\nauto_acquire = off\n")).unwrap();
        assert_eq!(explicit, s, "{name}");
        let on = Scenario::parse(&format!("{text}\nauto_acquire = on\n")).unwrap();
        assert_eq!(on, s.with_auto_acquire(true), "{name}");
    }
}

#[test]
fn auto_acquire_parse_errors() {
    let units = "ally = 1 marine at 3 3\nenemy = 1 marine at 9 9\n";
    let (line, kind, msg) = parse_err(&format!("{HEAD}{units}auto_acquire = yes\n"));
    assert_eq!(line, Some(6));
    assert!(matches!(kind, ScenarioErrorKind::Syntax { .. }));
    assert_eq!(
        msg,
        "line 6: expected `auto_acquire = on` or `auto_acquire = off`"
    );
    let (line, kind, _) = parse_err(&format!(
        "{HEAD}auto_acquire = on\n{units}auto_acquire = off\n"
    ));
    assert_eq!(
        (line, kind),
        (Some(7), ScenarioErrorKind::DuplicateKey("auto_acquire"))
    );
}

// ---------------------------------------------------------------------------------------
// The enemy AI
// ---------------------------------------------------------------------------------------

#[test]
fn enemy_takes_the_closest_ally_in_scan_range() {
    // Scan range 5 + 0.375: ally 0 is 4.8 away, ally 1 4.2 away.
    let mut env = env_of(
        "20 16",
        "ally = 1 marine at 20 20.8\nally = 1 marine at 24.2 16\nenemy = 1 marine at 20 16",
    );
    env.step(&[STOP, STOP]).unwrap();
    assert_eq!(env.enemies()[0].target(), Some(1));
    assert_eq!(env.allies()[1].hp(), 39.0);
    assert_eq!(env.allies()[0].hp(), 45.0);
}

#[test]
fn enemy_answers_an_attacker_beyond_its_scan_range() {
    // Ally 0 is 5.9 away (beyond 5.375) and attacks; ally 1 is 8 away and stops.
    let mut env = env_of(
        "20 16",
        "ally = 1 marine at 14.1 16\nally = 1 marine at 20 24\nenemy = 1 marine at 20 16",
    );
    env.step(&[attack(0), STOP]).unwrap();
    assert_eq!(env.enemies()[0].target(), Some(0));
    // Nobody in scan range and nobody attacking: no target, the enemy walks to its point.
    let mut env = env_of(
        "25 16",
        "ally = 1 marine at 14.1 16\nally = 1 marine at 20 24\nenemy = 1 marine at 20 16",
    );
    env.step(&[STOP, STOP]).unwrap();
    assert_eq!(env.enemies()[0].target(), None);
    assert!(close(env.enemies()[0].position().0, 21.575));
}

#[test]
fn enemy_keeps_its_target_while_in_range_then_rescans() {
    // Ally 0 is 5 away (in scan range): the enemy locks on it. Ally 1 walks from 5.3 to
    // 3.725, closer than ally 0, but the enemy keeps ally 0 while it is within reach.
    let mut env = env_of(
        "20 16",
        "ally = 1 marine at 15 16\nally = 1 marine at 25.3 16\nenemy = 1 marine at 20 16",
    );
    env.step(&[STOP, STOP]).unwrap();
    assert_eq!(env.enemies()[0].target(), Some(0));
    env.step(&[STOP, WEST]).unwrap();
    assert_eq!(env.enemies()[0].target(), Some(0));
    // Ally 0 walks west out of reach (5.75): the enemy rescans and takes ally 1.
    env.step(&[WEST, STOP]).unwrap();
    assert_eq!(env.enemies()[0].target(), Some(1));
}

#[test]
fn crawler_scans_ten_plus_the_target_radius() {
    // 10 + 0.625 = 10.625: a stalker 10.5 away is acquired (not yet in reach), 10.7 is not.
    let near = env_of(
        "10 20.5",
        "ally = 1 stalker at 10 10\nenemy = 1 spine_crawler at 10 20.5",
    );
    let far = env_of(
        "10 20.7",
        "ally = 1 stalker at 10 10\nenemy = 1 spine_crawler at 10 20.7",
    );
    for (mut env, target) in [(near, Some(0)), (far, None)] {
        env.step(&[STOP]).unwrap();
        assert_eq!(env.enemies()[0].target(), target);
        assert_eq!(env.allies()[0].shield(), 80.0, "out of reach: no hit");
    }
}

// ---------------------------------------------------------------------------------------
// Episode ends and rewards
// ---------------------------------------------------------------------------------------

/// Three marines focus one marine (in range): a win within a few steps.
const WIN: &str = "ally = 3 marine at 10 16\nenemy = 1 marine at 15 16";
/// One marine against three: a defeat.
const LOSS: &str = "ally = 1 marine at 10 16\nenemy = 3 marine at 14 16";
/// Far apart, nobody moves (the enemies' attack point is their own spawn).
const APART: &str = "ally = 1 marine at 3 3\nenemy = 1 marine at 29 29";

fn run(env: &mut Skirmish, action: impl Fn(&Skirmish, usize) -> u8) -> Vec<StepOutcome> {
    let mut outs = Vec::new();
    while !env.is_done() {
        let actions: Vec<u8> = (0..env.n_agents()).map(|i| action(env, i)).collect();
        outs.push(env.step(&actions).unwrap());
    }
    outs
}

fn attack_first(env: &Skirmish, i: usize) -> u8 {
    let m = env.avail_actions(i);
    m.iter().find(|&a| a >= 6).unwrap_or(m.first().unwrap())
}

#[test]
fn win_pays_plus_one_on_the_last_step() {
    let mut env = env_of("15 16", WIN);
    let outs = run(&mut env, attack_first);
    let last = outs.last().unwrap();
    assert_eq!(
        (last.reward, last.done, last.success, last.terminal),
        (1.0, true, true, true)
    );
    assert!(outs[..outs.len() - 1].iter().all(|o| o.reward == 0.0));
    let info = env.info();
    assert!(info.battle_won && env.is_success());
    assert_eq!((info.enemies_alive, info.step), (0, outs.len()));
    assert!(info.allies_alive >= 1);
    assert_eq!(
        env.step(&[STOP; 3]).unwrap_err(),
        StepError::EpisodeOver,
        "no step after the end"
    );
}

#[test]
fn attack_orders_on_a_dead_enemy_become_stop() {
    let mut env = env_of("15 16", WIN);
    run(&mut env, |_, _| attack(0));
    assert!(env.is_success());
    for a in env.allies().iter().filter(|a| a.is_alive()) {
        assert_eq!((a.order(), a.target()), (Order::Stop, None));
    }
    assert_eq!(env.enemies()[0].target(), None);
}

#[test]
fn defeat_pays_minus_one_and_dead_agents_only_no_op() {
    let mut env = env_of("14 16", LOSS);
    let outs = run(&mut env, |_, _| STOP);
    let last = outs.last().unwrap();
    assert_eq!(
        (last.reward, last.done, last.success, last.terminal),
        (-1.0, true, false, true)
    );
    let info = env.info();
    assert_eq!((info.battle_won, info.allies_alive), (false, 0));
    assert_eq!(info.enemies_alive, 3);
    assert_eq!(env.avail_actions(0).iter().collect::<Vec<_>>(), [0]);
    assert!(
        obs(&env, 0).iter().all(|&v| v == 0.0),
        "a dead agent sees nothing"
    );
    assert_eq!(
        state(&env)[..4],
        [0.0; 4],
        "a dead ally's state features are 0"
    );
}

#[test]
fn dead_agent_actions_become_no_op() {
    // Two allies; ally 0 dies first (it is the closest to the three enemies).
    let mut env = env_of(
        "13 16",
        "ally = 1 marine at 9.5 16\nally = 1 marine at 3 16\nenemy = 3 marine at 13 16",
    );
    while env.allies()[0].is_alive() {
        env.step(&[STOP, STOP]).unwrap();
    }
    assert!(env.allies()[1].is_alive() && !env.is_done());
    env.step(&[STOP, STOP]).unwrap();
    assert_eq!(
        env.last_action(0),
        Some(0),
        "stop from a dead agent is a no-op"
    );
    let st = state(&env);
    let n_actions = env.n_actions();
    assert_eq!(st[2 * 4], 1.0, "its last action one-hot is the no-op");
    assert_eq!(st[2 * 4 + n_actions + 1], 1.0, "the living agent's is stop");
}

#[test]
fn time_out_pays_zero_or_minus_one() {
    let s = Scenario::parse(&format!("name = t\nlimit = 3\nattack = 29 29\n{APART}")).unwrap();
    for (timeout, reward) in [(TimeoutReward::Zero, 0.0), (TimeoutReward::MinusOne, -1.0)] {
        let options = SkirmishOptions {
            timeout,
            ..SkirmishOptions::default()
        };
        let mut env = Skirmish::new(&s, options);
        let outs = steps(&mut env, &[STOP], 3);
        assert!(outs[..2].iter().all(|o| o.reward == 0.0 && !o.done));
        assert_eq!(
            (
                outs[2].reward,
                outs[2].done,
                outs[2].success,
                outs[2].terminal
            ),
            (reward, true, false, false)
        );
        assert_eq!(env.info().step, 3);
    }
}

#[test]
fn dense_reward_returns_twenty_on_a_win_and_stays_in_bounds() {
    let dense = SkirmishOptions {
        reward: RewardMode::Dense,
        ..SkirmishOptions::default()
    };
    let mut env = Skirmish::new(&scenario("15 16", WIN), dense);
    let total: f32 = run(&mut env, attack_first).iter().map(|o| o.reward).sum();
    assert!(env.is_success());
    assert!(close(total, 20.0), "{total}");
    // One kill of a 45-hp marine is (45 + 10 + 200) * 20 / 255 = 20; check a step's value:
    // the first step's hits are three 6s.
    let mut env = Skirmish::new(&scenario("15 16", WIN), dense);
    let first = env.step(&[attack(0); 3]).unwrap().reward;
    assert!(close(first, 18.0 * 20.0 / 255.0), "{first}");

    // Random play on every built-in scenario: each episode's return is in [0, 20].
    let mut rng = Rng::new(5);
    for (name, _) in BUILTIN {
        let mut env = Skirmish::new(&Scenario::builtin(name).unwrap(), dense);
        for ep in 0..5 {
            env.reset(ep);
            let total: f32 = run(&mut env, |env, i| {
                env.avail_actions(i).sample(&mut rng.clone())
            })
            .iter()
            .map(|o| o.reward)
            .sum();
            assert!((-1e-3..=20.0 + 1e-3).contains(&total), "{name}: {total}");
        }
        rng.next_u32();
    }
}

#[test]
fn step_errors_leave_the_state_unchanged() {
    let mut env = Skirmish::new(
        &Scenario::builtin("3m").unwrap(),
        SkirmishOptions::default(),
    );
    let before = env.clone();
    assert!(matches!(
        env.step(&[STOP, STOP]),
        Err(StepError::WrongActionCount(_))
    ));
    assert_eq!(
        env.step(&[STOP, 9, STOP]),
        Err(StepError::ActionOutOfRange {
            agent: 1,
            action: 9,
            n_actions: 9
        })
    );
    assert!(env == before);
    let mut short = [0.0; 47];
    assert_eq!(
        env.write_state(&mut short),
        Err(LenMismatch {
            what: "state buffer",
            expected: 48,
            got: 47
        })
    );
    let mut o = [0.0; 30];
    assert_eq!(
        env.write_obs(3, &mut o),
        Err(LenMismatch {
            what: "agent index",
            expected: 3,
            got: 3
        })
    );
}

// ---------------------------------------------------------------------------------------
// Determinism and the pinned snapshot
// ---------------------------------------------------------------------------------------

/// FNV-1a over the bytes of a seeded random-action episode: each step's actions, reward bits
/// and state bits. Returns (hash, steps, won, allies alive, enemies alive, return).
fn episode_digest(name: &str, seed: u64) -> (u64, usize, bool, usize, usize, f32) {
    let mut env = Skirmish::new(
        &Scenario::builtin(name).unwrap(),
        SkirmishOptions::default(),
    );
    env.reset(seed);
    let mut rng = Rng::new(seed);
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let mut actions = [0u8; MAX_ALLIES];
    let n = env.n_agents();
    let mut s = vec![0.0; env.state_dim()];
    let mut total = 0.0;
    while !env.is_done() {
        for (i, a) in actions[..n].iter_mut().enumerate() {
            *a = env.avail_actions(i).sample(&mut rng);
        }
        let out = env.step(&actions[..n]).unwrap();
        total += out.reward;
        env.write_state(&mut s).unwrap();
        eat(&actions[..n]);
        eat(&out.reward.to_bits().to_le_bytes());
        for v in &s {
            eat(&v.to_bits().to_le_bytes());
        }
    }
    let info = env.info();
    (
        h,
        info.step,
        info.battle_won,
        info.allies_alive,
        info.enemies_alive,
        total,
    )
}

#[test]
fn same_seed_same_trajectory_different_seeds_differ() {
    for (name, _) in BUILTIN {
        assert_eq!(episode_digest(name, 11), episode_digest(name, 11), "{name}");
        assert_ne!(
            episode_digest(name, 11).0,
            episode_digest(name, 12).0,
            "{name}"
        );
    }
    // The engine's own stream, with the same actions: a different seed gives another
    // acting order, hence (here) another trajectory.
    let s = Scenario::builtin("3m").unwrap();
    let play = |seed| {
        let mut env = Skirmish::new(&s, SkirmishOptions::default());
        env.reset(seed);
        let mut trace = Vec::new();
        for _ in 0..20 {
            if env.is_done() {
                break;
            }
            let a: Vec<u8> = (0..3).map(|i| attack_first(&env, i)).collect();
            env.step(&a).unwrap();
            trace.push(state(&env));
        }
        trace
    };
    assert_eq!(play(1), play(1));
    assert_ne!(play(1), play(2));
}

#[test]
fn reset_restores_the_spawn_state() {
    let s = Scenario::builtin("8m").unwrap();
    let fresh = Skirmish::new(&s, SkirmishOptions::default());
    let mut env = fresh.clone();
    let mut rng = Rng::new(3);
    for _ in 0..15 {
        let a: Vec<u8> = (0..8)
            .map(|i| env.avail_actions(i).sample(&mut rng))
            .collect();
        if env.step(&a).unwrap().done {
            break;
        }
    }
    env.reset(0);
    assert!(env == fresh);
    for (u, sp) in env.allies().iter().zip(s.allies()) {
        assert_eq!(u.position(), (sp.x, sp.y));
    }
}

/// The pinned snapshot of one seeded random-action 3m episode (seed 2024, actions drawn by
/// `Rng::new(2024)`, hashed as `episode_digest` says). The same values are pinned in the
/// cross-target case `isa_tests::cases::skirmish_3m_snapshot`, which also runs on the
/// emulated Cortex-M4.
///
/// A deliberate change of the mechanics changes them: regenerate with
/// `cargo test -p isa-core --test skirmish -- print_snapshot --ignored --nocapture`,
/// check that the change is meant, and paste the printed line here and in isa-tests.
#[test]
fn snapshot_of_a_seeded_3m_episode() {
    assert_eq!(
        episode_digest("3m", 2024),
        // (hash, steps, won, allies alive, enemies alive, return): a time-out at step 60
        // with one ally left hiding from three enemies.
        (9672390432106970210, 60, false, 1, 3, 0.0)
    );
}

#[test]
#[ignore = "prints the snapshot values to pin"]
fn print_snapshot() {
    println!("{:?}", episode_digest("3m", 2024));
}

// ---------------------------------------------------------------------------------------
// Scenario parsing
// ---------------------------------------------------------------------------------------

fn parse_err(text: &str) -> (Option<usize>, ScenarioErrorKind, String) {
    let e = Scenario::parse(text).unwrap_err();
    (e.line, e.kind, e.to_string())
}

const HEAD: &str = "name = t\nlimit = 10\nattack = 16 16\n";

#[test]
fn comments_blank_lines_and_spacing_are_free() {
    let s = Scenario::parse(
        "# a comment\n\n   name=duel   # trailing\nlimit   =   7\n\tattack = 1.5 2\n\
         ally = 2 stalker at 5 5\nenemy = 1 marine at 20 20\n",
    )
    .unwrap();
    assert_eq!((s.name(), s.episode_limit()), ("duel", 7));
    assert_eq!(s.attack_point(), (1.5, 2.0));
    assert_eq!((s.n_agents(), s.n_enemies()), (2, 1));
}

#[test]
fn parse_errors_name_the_problem_and_the_line() {
    use ScenarioErrorKind::*;
    let (line, kind, msg) = parse_err("name = t\nlimit 10\n");
    assert_eq!(
        (line, kind),
        (
            Some(2),
            Syntax {
                expected: "`key = value`"
            }
        )
    );
    assert_eq!(msg, "line 2: expected `key = value`");

    let (line, kind, msg) = parse_err("name = t\nsize = 32\n");
    assert_eq!(line, Some(2));
    assert!(
        matches!(kind, UnknownKey(t) if t.as_str() == "size"),
        "{kind:?}"
    );
    assert_eq!(
        msg,
        "line 2: unknown key `size` (known: name, limit, attack, ally, enemy, auto_acquire)"
    );

    let (line, kind, _) = parse_err("name = a\n\nname = b\n");
    assert_eq!((line, kind), (Some(3), DuplicateKey("name")));

    let (line, kind, msg) = parse_err(&format!("{HEAD}ally = 2 zergling at 3 3\n"));
    assert_eq!(line, Some(4));
    assert!(matches!(kind, UnknownUnitKind(t) if t.as_str() == "zergling"));
    assert_eq!(
        msg,
        "line 4: unknown unit kind `zergling` (known: marine, stalker, spine_crawler)"
    );

    for (bad, token) in [
        ("ally = 2.5 marine at 3 3", "2.5"),
        ("ally = 2 marine at 3 x3", "x3"),
        ("ally = 2 marine at nan 3", "nan"),
        ("ally = -1 marine at 3 3", "-1"),
    ] {
        let (line, kind, _) = parse_err(&format!("{HEAD}{bad}\n"));
        assert_eq!(line, Some(4), "{bad}");
        assert!(
            matches!(kind, BadNumber(t) if t.as_str() == token),
            "{bad}: {kind:?}"
        );
    }
    let (line, kind, _) = parse_err("name = t\nlimit = ten\n");
    assert_eq!(line, Some(2));
    assert!(matches!(kind, BadNumber(_)));
    let (line, kind, _) = parse_err("name = t\nlimit = 0\n");
    assert_eq!((line, kind), (Some(2), ZeroLimit));
    let (line, kind, _) = parse_err(&format!("{HEAD}ally = 0 marine at 3 3\n"));
    assert_eq!((line, kind), (Some(4), ZeroCount));

    let (line, kind, msg) = parse_err(&format!(
        "{HEAD}ally = 10 marine at 8 8\nally = 7 marine at 8 20\n"
    ));
    assert_eq!(
        (line, kind),
        (
            Some(5),
            TooManyUnits {
                side: Side::Ally,
                max: 16
            }
        )
    );
    assert_eq!(msg, "line 5: more than 16 units on the ally side");

    let (line, kind, _) = parse_err("name = t\nlimit = 5\nattack = 33 1\n");
    assert_eq!((line, kind), (Some(3), OffMap { x: 33.0, y: 1.0 }));
    // A single marine at 0.3: its body (radius 0.375) would stick out.
    let (line, kind, _) = parse_err(&format!("{HEAD}ally = 1 marine at 0.3 5\n"));
    assert_eq!((line, kind), (Some(4), OffMap { x: 0.3, y: 5.0 }));
    // A group centred on the map whose grid reaches past the edge.
    let (line, kind, _) = parse_err(&format!("{HEAD}enemy = 9 marine at 31 16\n"));
    assert_eq!(line, Some(4));
    assert!(matches!(kind, OffMap { .. }));

    for bad in [
        "name = has space",
        "name = ",
        &format!("name = {}", "x".repeat(33)),
    ] {
        let (line, kind, _) = parse_err(bad);
        assert_eq!(line, Some(1));
        assert!(matches!(kind, BadName(_)), "{bad}: {kind:?}");
    }
    let (_, kind, _) = parse_err(&format!("{HEAD}ally = 2 marine 3 3\n"));
    assert!(matches!(kind, Syntax { .. }));
    let (_, kind, _) = parse_err("name = t\nlimit = 5\nattack = 3\n");
    assert!(matches!(kind, Syntax { .. }));
}

#[test]
fn missing_keys_and_oversized_states() {
    use ScenarioErrorKind::*;
    let full =
        "name = t\nlimit = 5\nattack = 3 3\nally = 1 marine at 3 3\nenemy = 1 marine at 9 9\n";
    for (key, missing) in ["name", "limit", "attack", "ally", "enemy"]
        .iter()
        .enumerate()
    {
        let text: String = full
            .lines()
            .enumerate()
            .filter(|&(i, _)| i != key)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let e = Scenario::parse(&text).unwrap_err();
        assert_eq!((e.line, e.kind), (None, MissingKey(missing)));
        assert_eq!(e.to_string(), format!("missing key `{missing}`"));
    }
    // 16 v 16 marines: 16 * 4 + 16 * 22 + 16 * 3 = 464 dims.
    let e = Scenario::parse(&format!(
        "{HEAD}ally = 16 marine at 8 16\nenemy = 16 marine at 24 16\n"
    ))
    .unwrap_err();
    // Refused on the line that takes the state over (line 5, the enemies).
    assert_eq!((e.line, e.kind), (Some(5), StateTooLarge { dims: 464 }));
    assert_eq!(
        e.to_string(),
        "line 5: the state would have 464 dimensions, more than 256"
    );
}

// ---------------------------------------------------------------------------------------
// Invariants under random scenarios and actions
// ---------------------------------------------------------------------------------------

fn kind_name(k: u8) -> &'static str {
    ["marine", "stalker", "spine_crawler"][k as usize % 3]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any parsed scenario steps without panicking; hit points and shields stay within
    /// [0, max], living units within the map, the alive counts and availability consistent,
    /// the observation and state within [-1, 1], the episode within its limit.
    #[test]
    fn invariants_hold_under_random_play(
        allies in proptest::collection::vec((0u8..3, 1u32..4, 3.0f32..29.0, 3.0f32..29.0), 1..4),
        enemies in proptest::collection::vec((0u8..3, 1u32..4, 3.0f32..29.0, 3.0f32..29.0), 1..4),
        ax in 0.0f32..32.0, ay in 0.0f32..32.0, seed in any::<u64>(),
    ) {
        let mut text = format!("name = p\nlimit = 40\nattack = {ax} {ay}\n");
        for (side, groups) in [("ally", &allies), ("enemy", &enemies)] {
            for &(k, n, x, y) in groups.iter() {
                text += &format!("{side} = {n} {} at {x} {y}\n", kind_name(k));
            }
        }
        let s = Scenario::parse(&text).unwrap();
        let mut env = Skirmish::new(&s, SkirmishOptions::default());
        env.reset(seed);
        let mut rng = Rng::new(seed);
        let (mut o, mut st) = (vec![0.0; env.obs_dim()], vec![0.0; env.state_dim()]);
        while !env.is_done() {
            let a: Vec<u8> = (0..env.n_agents()).map(|i| env.avail_actions(i).sample(&mut rng)).collect();
            env.step(&a).unwrap();
            for u in env.allies().iter().chain(env.enemies()) {
                let stats = u.kind().stats();
                prop_assert!((0.0..=stats.hp).contains(&u.hp()));
                prop_assert!((0.0..=stats.shield).contains(&u.shield()));
                prop_assert!(u.cooldown() >= 0.0 && u.cooldown() <= stats.cooldown);
                if u.is_alive() {
                    let (x, y) = u.position();
                    let r = stats.radius();
                    prop_assert!((r..=32.0 - r).contains(&x) && (r..=32.0 - r).contains(&y));
                }
            }
            let info = env.info();
            prop_assert_eq!(info.allies_alive, env.allies().iter().filter(|u| u.is_alive()).count());
            prop_assert_eq!(info.enemies_alive, env.enemies().iter().filter(|u| u.is_alive()).count());
            for i in 0..env.n_agents() {
                let m = env.avail_actions(i);
                prop_assert_eq!(m.0 == 1, !env.allies()[i].is_alive());
                prop_assert!(!m.is_empty());
                env.write_obs(i, &mut o).unwrap();
                prop_assert!(o.iter().all(|v| (-1.0..=1.0).contains(v)));
            }
            env.write_state(&mut st).unwrap();
            prop_assert!(st.iter().all(|v| (-1.0..=1.0).contains(v)));
        }
        prop_assert!(env.steps() <= 40);
    }
}

/// Pieces of scenario lines, valid and not, for the parser's fuzz test.
const FRAGMENTS: [&str; 24] = [
    "name = a",
    "name = ",
    "limit = 5",
    "limit = 0",
    "limit = -3",
    "attack = 3 3",
    "attack = 40 3",
    "attack = 1",
    "ally = 1 marine at 5 5",
    "ally = 9 stalker at 16 16",
    "ally = 3 spine_crawler at 0.2 5",
    "enemy = 2 marine at 20 20",
    "enemy = 16 marine at 16 16",
    "enemy = 1 zergling at 3 3",
    "enemy = 1e30 marine at 3 3",
    "ally = 2 marine 3 3",
    "# comment",
    "",
    "=",
    "= =",
    "ally =",
    "name = é",
    "limit = 99999999999",
    "enemy = 1 stalker at inf 3",
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The parser never panics, on fragments of scenario lines or on any text; what it
    /// accepts is within the limits.
    #[test]
    fn parse_never_panics(
        picks in proptest::collection::vec(0usize..FRAGMENTS.len(), 0..12),
        noise in "\\PC{0,64}",
    ) {
        let mut text: String = picks.iter().map(|&k| format!("{}\n", FRAGMENTS[k])).collect();
        for t in [text.clone(), noise.clone(), { text.push_str(&noise); text }] {
            if let Ok(s) = Scenario::parse(&t) {
                prop_assert!(s.n_agents() >= 1 && s.n_agents() <= 16);
                prop_assert!(s.n_enemies() >= 1 && s.n_enemies() <= 16);
                prop_assert!(s.state_dim() <= 256 && s.episode_limit() >= 1);
            }
        }
    }
}
