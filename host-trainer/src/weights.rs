//! The policy safetensors files (`goal.safetensors`, `explore.safetensors` and their
//! `-best` copies): written with a checksum of their tensors, read with it checked and every
//! value checked finite.
//!
//! The header's `__metadata__` holds one key, `crc32`: the CRC-32 (IEEE) of every tensor's
//! name and bytes, in name order (the checkpoint's checksum, with no state in front), as 8 hex
//! digits. (One key: safetensors writes the metadata in hash order, and a resumed run must
//! write the uninterrupted run's bytes.) A file without `crc32` (written before this build) still loads, with a warning on
//! stderr; a file whose checksum does not match, or holding a NaN or an infinity, is refused
//! with an error naming the file and the tensor. A NaN is refused on writing too, so a run
//! never leaves a policy file that its own readers refuse.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::error::{bail, err, Context, Result};

/// CRC-32 (IEEE) of `prefix` then of every tensor's name and bytes, in the order given (the
/// checkpoint's and the policy files' checksum).
pub fn crc_of<'a>(prefix: &str, tensors: impl Iterator<Item = (&'a str, &'a [u8])>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(prefix.as_bytes());
    for (name, bytes) in tensors {
        h.update(name.as_bytes());
        h.update(bytes);
    }
    h.finalize()
}

/// Refuses `values` of `what` (``tensor `actor.fc.bias` ``, `goal 3`) in `file` (a path, or
/// "the checkpoint") if one is NaN or infinite, naming the first.
pub fn check_finite(file: impl std::fmt::Display, what: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => bail!(
            "{file}: {what} holds {} at index {k} of {}, not a finite number",
            values[k],
            values.len()
        ),
        None => Ok(()),
    }
}

/// Little-endian `f32`s of a tensor's bytes.
fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Writes `tensors` (F32) to the policy file `path` with its checksum, atomically
/// ([`crate::atomic`]); refuses a value that is not finite, naming the tensor.
pub fn save(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let mut data = BTreeMap::new();
    for (name, t) in tensors {
        let values = t
            .flatten_all()?
            .to_vec1::<f32>()
            .with_context(|| format!("writing {}: tensor `{name}`", path.display()))?;
        check_finite(path.display(), &format!("tensor `{name}`"), &values)
            .context("refusing to write a policy")?;
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        data.insert(name.as_str(), (t.dims().to_vec(), bytes));
    }
    let crc = crc_of("", data.iter().map(|(k, (_, b))| (*k, b.as_slice())));
    let metadata = HashMap::from([("crc32".to_string(), format!("{crc:08x}"))]);
    let views = data
        .iter()
        .map(|(k, (shape, bytes))| Ok((*k, TensorView::new(Dtype::F32, shape.clone(), bytes)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let bytes = safetensors::serialize(views, Some(metadata))
        .with_context(|| format!("serialising {}", path.display()))?;
    crate::atomic::write(path, &bytes)
}

/// Reads the policy file `path`: every tensor F32 and finite, and the checksum right (a file
/// without one loads with a warning on stderr).
pub fn load(path: &Path) -> Result<HashMap<String, Tensor>> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    load_bytes(path, &bytes)
}

/// [`load`] of a file's bytes (`path` names it in errors).
pub fn load_bytes(path: &Path, bytes: &[u8]) -> Result<HashMap<String, Tensor>> {
    let st = SafeTensors::deserialize(bytes)
        .with_context(|| format!("reading {}: not a valid safetensors file", path.display()))?;
    let (_, meta) = SafeTensors::read_metadata(bytes)?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let mut names = st.names();
    names.sort_unstable();
    let mut views = Vec::with_capacity(names.len());
    for name in names {
        let view = st.tensor(name)?;
        if view.dtype() != Dtype::F32 {
            bail!(
                "{}: tensor `{name}` is {:?}, a policy's tensors are F32",
                path.display(),
                view.dtype()
            );
        }
        views.push((name, view));
    }
    match meta.get("crc32") {
        Some(stored) => {
            let computed = crc_of("", views.iter().map(|(n, v)| (*n, v.data())));
            if format!("{computed:08x}") != *stored {
                bail!(
                    "refusing {}: the file is damaged (checksum {}, its tensors give \
                     {computed:08x})",
                    path.display(),
                    crate::error::excerpt(stored)
                );
            }
        }
        None => eprintln!(
            "warning: {} carries no checksum (written by a build before policy files had \
             one): its values are checked finite, damage elsewhere cannot be detected",
            path.display()
        ),
    }
    let mut out = HashMap::with_capacity(views.len());
    for (name, view) in views {
        let values = f32s(view.data());
        check_finite(path.display(), &format!("tensor `{name}`"), &values)?;
        let t = Tensor::from_vec(values, view.shape(), &Device::Cpu)?;
        out.insert(name.to_string(), t);
    }
    Ok(out)
}

/// Sets every variable of `vars` from `tensors` (loaded from `path`), each of the variable's
/// shape.
pub fn set_vars(vars: &VarMap, tensors: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| err!("a parameter lock was poisoned"))?;
    for (name, var) in data.iter() {
        let t = tensors
            .get(name)
            .with_context(|| format!("{}: no tensor `{name}`", path.display()))?;
        if t.dims() != var.dims() {
            bail!(
                "{}: tensor `{name}` has shape {:?}, the network's is {:?}",
                path.display(),
                t.dims(),
                var.dims()
            );
        }
        var.set(t)
            .with_context(|| format!("loading {}: `{name}`", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("isa-weights-{tag}-{}", std::process::id()));
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn tensors(v: Vec<f32>) -> HashMap<String, Tensor> {
        let n = v.len();
        HashMap::from([
            (
                "actor.b".to_string(),
                Tensor::from_vec(v, n, &Device::Cpu).unwrap(),
            ),
            (
                "actor.a".to_string(),
                Tensor::from_vec(vec![1.0f32, 2.0, 3.0, 4.0], (2, 2), &Device::Cpu).unwrap(),
            ),
        ])
    }

    #[test]
    fn a_policy_round_trips_with_its_checksum() {
        let d = dir("round");
        let path = d.join("goal.safetensors");
        save(&path, &tensors(vec![0.5, -1.0, 7.0])).unwrap();
        let back = load(&path).unwrap();
        assert_eq!(back["actor.b"].to_vec1::<f32>().unwrap(), [0.5, -1.0, 7.0]);
        assert_eq!(back["actor.a"].dims(), [2, 2]);
        // candle reads it as any safetensors file.
        let plain = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
        assert_eq!(plain.len(), 2);
        // The stored CRC is the CRC of the names and bytes in name order, by hand.
        let mut bytes = b"actor.a".to_vec();
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            bytes.extend(v.to_le_bytes());
        }
        bytes.extend(b"actor.b");
        for v in [0.5f32, -1.0, 7.0] {
            bytes.extend(v.to_le_bytes());
        }
        let raw = fs::read(&path).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&raw).unwrap();
        let meta = meta.metadata().clone().unwrap();
        assert_eq!(
            meta["crc32"],
            format!("{:08x}", isa_core::policy::crc32(&bytes))
        );
        assert_eq!(meta.len(), 1);
        fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_flipped_byte_and_a_nan_are_refused_by_name() {
        let d = dir("bad");
        let path = d.join("goal.safetensors");
        save(&path, &tensors(vec![0.5, -1.0, 7.0])).unwrap();
        let good = fs::read(&path).unwrap();
        // The last tensor data byte (actor.b's 7.0, sign byte): a different finite number.
        let mut b = good.clone();
        let n = b.len();
        b[n - 1] ^= 0x80;
        let e = load_bytes(&path, &b).unwrap_err().to_string();
        assert!(e.contains("goal.safetensors: the file is damaged"), "{e}");
        // A NaN in a file with no checksum (as an older build wrote it): refused by tensor.
        let plain = d.join("old.safetensors");
        candle_core::safetensors::save(&tensors(vec![0.5, f32::NAN, 7.0]), &plain).unwrap();
        let e = load(&plain).unwrap_err().to_string();
        assert!(
            e.contains("old.safetensors: tensor `actor.b` holds NaN at index 1 of 3"),
            "{e}"
        );
        // And never written.
        let e = save(&path, &tensors(vec![f32::INFINITY, 0.0, 0.0]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("refusing to write a policy") && e.contains("`actor.b` holds inf"),
            "{e}"
        );
        assert_eq!(fs::read(&path).unwrap(), good, "the good file is kept");
        // An older file of finite values loads (with a warning on stderr).
        candle_core::safetensors::save(&tensors(vec![1.0, 2.0, 3.0]), &plain).unwrap();
        assert_eq!(load(&plain).unwrap().len(), 2);
        fs::remove_dir_all(&d).ok();
    }
}
