//! Weights checked: a NaN in `goal.safetensors` (with a right checksum, or in a file of an
//! older build with none) is refused by `isa eval`, `isa explain` and `isa export`, naming the
//! file and the tensor, and a flipped byte in a policy file's tensor data is detected; a file
//! of an older build without a checksum still loads, with a warning.

mod common;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use common::{isa, run_dir};
use host_trainer::eval::eval;
use host_trainer::export::{export, Which};
use host_trainer::train::GOAL_POLICY;
use host_trainer::weights;
use isa_core::task::TaskId;
use safetensors::tensor::{Dtype, TensorView};

/// `base` with value `at` of tensor `name` set to `v`.
fn with_value(
    base: &HashMap<String, Tensor>,
    name: &str,
    at: usize,
    v: f32,
) -> HashMap<String, Tensor> {
    let mut t = base.clone();
    let old = &t[name];
    let mut values = old.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    values[at] = v;
    let new = Tensor::from_vec(values, old.dims(), &Device::Cpu).unwrap();
    t.insert(name.to_string(), new);
    t
}

/// Writes `tensors` as a policy file whose checksum is right for them (as a trainer without
/// the finite check would have written it).
fn write_sealed(path: &Path, tensors: &HashMap<String, Tensor>) {
    let mut data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, t)| {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (k.clone(), t.dims().to_vec(), b)
        })
        .collect();
    data.sort();
    let crc = weights::crc_of("", data.iter().map(|(k, _, b)| (k.as_str(), b.as_slice())));
    let views: Vec<(&str, TensorView<'_>)> = data
        .iter()
        .map(|(k, s, b)| {
            (
                k.as_str(),
                TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
            )
        })
        .collect();
    let meta = HashMap::from([("crc32".to_string(), format!("{crc:08x}"))]);
    std::fs::write(path, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
}

fn refused_everywhere(dir: &Path, needle: &str) {
    let err = format!("{:#}", eval(dir, Which::Goal, 1, 0).err().unwrap());
    assert!(err.contains(needle), "eval: {err}");
    let err = format!("{:#}", export(dir, Which::Goal).err().unwrap());
    assert!(err.contains(needle), "export: {err}");
    let run = dir.to_str().unwrap();
    let out_isa = dir.join("out.isa");
    for args in [
        vec!["eval", "--run", run, "--episodes", "1"],
        vec!["explain", "--run", run],
        vec!["export", "--run", run, "--out", out_isa.to_str().unwrap()],
    ] {
        let out = isa(&args, "");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted it");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(!out_isa.exists(), "export wrote a file");
}

#[test]
fn a_nan_in_goal_safetensors_is_refused_by_eval_explain_and_export() {
    let (dir, _) = run_dir(TaskId::Navigation, 2, "weights-nan");
    let path = dir.join(GOAL_POLICY);
    // The trainer's file: it carries its checksum, and loads with no warning.
    let out = isa(
        &["eval", "--run", dir.to_str().unwrap(), "--episodes", "1"],
        "",
    );
    assert!(out.status.success(), "{out:?}");
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let good = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    // A NaN under a right checksum.
    write_sealed(
        &path,
        &with_value(&good, "actor.gru.weight_hh_l0", 5, f32::NAN),
    );
    refused_everywhere(
        &dir,
        "goal.safetensors: tensor `actor.gru.weight_hh_l0` holds NaN at index 5",
    );
    // An infinity in a file with no checksum (an older build's).
    candle_core::safetensors::save(
        &with_value(&good, "actor.head.bias", 1, f32::INFINITY),
        &path,
    )
    .unwrap();
    refused_everywhere(&dir, "tensor `actor.head.bias` holds inf at index 1");
    // A NaN in the critic is refused too (every tensor is checked, not only the actor's).
    write_sealed(&path, &with_value(&good, "critic.norm.bias", 0, f32::NAN));
    refused_everywhere(&dir, "tensor `critic.norm.bias` holds NaN");
    // The trainer will not write one.
    write_sealed(&path, &good);
    let learner =
        host_trainer::ppo::Learner::new(16, 12, 5, 5e-4, 1e-5, &mut isa_core::rng::Rng::new(0))
            .unwrap();
    {
        let data = learner.actor_vars.data().lock().unwrap();
        let v = &data["actor.fc.bias"];
        v.set(&(v.as_tensor() + f64::NAN).unwrap()).unwrap();
    }
    let err = learner.save(&path).unwrap_err().to_string();
    assert!(
        err.contains("refusing to write a policy") && err.contains("actor.fc.bias"),
        "{err}"
    );
    assert!(weights::load(&path).is_ok(), "the good file was replaced");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_flipped_byte_in_tensor_data_is_detected() {
    let (dir, _) = run_dir(TaskId::Navigation, 2, "weights-flip");
    let path = dir.join(GOAL_POLICY);
    let good = std::fs::read(&path).unwrap();
    let header = 8 + u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    // Every 97th byte of the tensor data, one bit each (a finite value stays finite for most).
    let mut flips = 0;
    for at in (header..good.len()).step_by(97) {
        let mut b = good.clone();
        b[at] ^= 0x02;
        let err = weights::load_bytes(&path, &b).unwrap_err().to_string();
        assert!(
            err.contains("goal.safetensors") && (err.contains("damaged") || err.contains("finite")),
            "byte {at}: {err}"
        );
        flips += 1;
    }
    assert!(flips > 10, "{flips}");
    std::fs::write(&path, {
        let mut b = good.clone();
        b[header + 40] ^= 0x02;
        b
    })
    .unwrap();
    refused_everywhere(&dir, "goal.safetensors: the file is damaged");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_policy_of_an_older_build_loads_with_a_warning() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/navigation-run");
    let out = isa(
        &[
            "eval",
            "--run",
            fixture.to_str().unwrap(),
            "--episodes",
            "1",
        ],
        "",
    );
    assert!(out.status.success(), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("goal.safetensors carries no checksum") && err.contains("warning"),
        "{err}"
    );
}
