//! Int8 quantisation of the committed navigation policy (a full run's, so CI checks it without
//! training): calibrated on its own episodes, the integer policy agrees with the f32 one on
//! at least 99% of greedy decisions of 256 held-out episodes and succeeds as often (within 3
//! points) in the decentralised executor; the committed int8 fixture is what the quantiser
//! makes of it.

use firmware_sim::link::Faults;
use firmware_sim::node::AnyFile;
use firmware_sim::quantize::{agreement, calibrate, quantize, HELD_OUT};
use firmware_sim::world::{run, RunConfig};
use isa_core::policy::quant::QuantFile;
use isa_core::policy::PolicyFile;
use isa_core::task::TaskId;

const NAV: &[u8] = include_bytes!("fixtures/navigation-goal.isa");
const NAV_INT8: &[u8] = include_bytes!("fixtures/navigation-goal-int8.isa");

#[test]
fn the_committed_int8_fixture_is_the_quantisers_output() {
    let f = PolicyFile::parse(NAV).unwrap();
    let q = quantize(&f, TaskId::Navigation, 64, 0).unwrap();
    assert_eq!(q, NAV_INT8, "regenerate: firmware-sim quantize --policy navigation-goal.isa --out navigation-goal-int8.isa");
    let qf = QuantFile::parse(&q).unwrap();
    assert_eq!(qf.header(), f.header());
}

#[test]
fn calibration_sees_the_observations() {
    let f = PolicyFile::parse(NAV).unwrap();
    let cal = calibrate(&f, TaskId::Navigation, 4, 0).unwrap();
    let h = *f.header();
    assert_eq!(cal.input_scales.len(), h.input);
    // Grid coordinates are whole numbers up to 14: a step of 1/9 keeps them exact.
    assert_eq!(cal.input_scales[0], 1.0 / 9.0);
    assert!(cal.z_scale > 0.0 && cal.decisions == 4 * 7 * 26);
}

#[test]
fn int8_agrees_with_f32_on_held_out_episodes() {
    let f = PolicyFile::parse(NAV).unwrap();
    let q = QuantFile::parse(NAV_INT8).unwrap();
    let a = agreement(&f, &q, TaskId::Navigation, HELD_OUT, 256, 0).unwrap();
    assert_eq!(a.episodes, 256);
    assert!(a.rate() >= 0.99, "agreement {:.4}", a.rate());
    let cfg = RunConfig {
        episodes: 256,
        seed: 0,
        faults: Faults::NONE,
    };
    let rf = run(&f, TaskId::Navigation, &cfg).unwrap();
    let rq = run(AnyFile::Int8(q), TaskId::Navigation, &cfg).unwrap();
    assert!(
        (rf.success_rate() - rq.success_rate()).abs() <= 0.03,
        "f32 {} int8 {}",
        rf.success_rate(),
        rq.success_rate()
    );
}
