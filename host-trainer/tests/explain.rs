//! `isa explain`: the credit log follows Equation (4)'s gate and sums, on a trained
//! navigation run and on shooting (whose shot counter is the common scope), and the picture
//! is written.

mod common;

use common::run_dir;
use host_trainer::explain::{draw_goal, explain};
use isa_core::task::TaskId;

fn check_log(e: &host_trainer::explain::Explanation, n: usize) {
    assert_eq!(e.steps.len(), n * e.team_rewards.len());
    for s in &e.steps {
        assert_eq!(s.gated, !s.touches_common, "{s:?}");
        if s.gated {
            assert_eq!(s.common, 0.0, "{s:?}");
        }
        assert!((s.credit - (s.common + s.special)).abs() < 1e-6, "{s:?}");
    }
}

#[test]
fn a_trained_navigation_episode_is_explained() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/navigation-run");
    let e = explain(&dir, 0).unwrap();
    assert!(e.success, "the trained policy reaches its goal");
    assert!(e.d_c.is_empty(), "navigation's agents share no dimension");
    check_log(&e, 7);
    // Moving towards its own landmark pays each agent: the special parts add up to more
    // than nothing.
    let paid: f32 = e.steps.iter().map(|s| s.special).sum();
    assert!(paid > 1.0, "{paid}");
    let out = std::env::temp_dir().join(format!("isa-explain-{}.png", std::process::id()));
    draw_goal(&e, &out).unwrap();
    assert_eq!(&std::fs::read(&out).unwrap()[1..4], b"PNG");
    std::fs::remove_file(&out).ok();
}

#[test]
fn shooting_gates_the_common_part_on_the_shoot_action() {
    let (dir, _) = run_dir(TaskId::Shooting, 3, "explain-shooting");
    let e = explain(&dir, 1).unwrap();
    assert_eq!(e.d_c.len(), 1, "the shot counter is the common scope");
    check_log(&e, 3);
    for s in &e.steps {
        assert_eq!(s.touches_common, s.action == "shoot", "{s:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
