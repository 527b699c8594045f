//! `isa render`: skirmish episodes drawn as a GIF and as a PNG strip.

use std::path::PathBuf;

use host_trainer::export::Which;
use host_trainer::render::{render, RenderOptions};
use isa_core::task::TaskId;

fn options(task: TaskId, out: &str, seed: u64) -> RenderOptions {
    RenderOptions {
        task: Some(task.into()),
        run: None,
        policy: Which::Goal,
        seed,
        out: std::env::temp_dir().join(format!("isa-render-{}-{out}", std::process::id())),
        frame_ms: 100,
        strip: 4,
    }
}

/// Width and height of a PNG from its IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn a_random_episode_is_drawn_frame_by_frame() {
    let o = options(TaskId::M3, "ep.gif", 4);
    let r = render(&o).unwrap();
    assert!(r.steps > 0 && r.steps <= 60, "{r:?}");
    assert_eq!(r.frames, r.steps + 1, "the start and one frame per step");
    assert_eq!(r.player, "random");
    assert_eq!(
        r.team_return,
        if r.won {
            1.0
        } else if r.alive.0 == 0 {
            -1.0
        } else {
            0.0
        }
    );
    let gif = std::fs::read(&o.out).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    // Logical screen: the panel plus the title line.
    assert_eq!(u16::from_le_bytes([gif[6], gif[7]]), 420);
    assert_eq!(u16::from_le_bytes([gif[8], gif[9]]), 484);
    // One image descriptor (0x2C after a graphic control extension) per frame, the last
    // held three times.
    let frames = gif.windows(2).filter(|w| w == &[0x00, 0x2C]).count();
    assert!(
        frames >= r.frames,
        "{frames} image blocks for {} frames",
        r.frames
    );
    // The same seed draws the same episode.
    let again = options(TaskId::M3, "again.gif", 4);
    render(&again).unwrap();
    assert_eq!(std::fs::read(&again.out).unwrap(), gif);
    std::fs::remove_file(&o.out).ok();
    std::fs::remove_file(&again.out).ok();
}

#[test]
fn a_strip_holds_the_asked_frames() {
    let o = options(TaskId::S2Vs1Sc, "strip.png", 1);
    let r = render(&o).unwrap();
    assert_eq!(r.frames, 4);
    assert_eq!(
        png_size(&std::fs::read(&o.out).unwrap()),
        (4 * 420, 460 + 30)
    );
    std::fs::remove_file(&o.out).ok();
}

#[test]
fn grid_tasks_other_files_and_foreign_runs_are_refused() {
    let err = render(&options(TaskId::Navigation, "nav.gif", 0)).unwrap_err();
    assert!(
        err.to_string().contains("navigation is a grid task"),
        "{err}"
    );
    let err = render(&options(TaskId::M3, "ep.bmp", 0)).unwrap_err();
    assert!(err.to_string().contains("name a .gif"), "{err}");
    // The committed navigation run is not a run of 3m.
    let run = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/navigation-run");
    let o = RenderOptions {
        run: Some(run),
        ..options(TaskId::M3, "foreign.gif", 0)
    };
    let err = format!("{:#}", render(&o).unwrap_err());
    assert!(err.contains("is a run of navigation, not of 3m"), "{err}");
}
