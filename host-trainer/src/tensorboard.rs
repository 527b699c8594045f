//! TensorBoard event files: a run's `metrics.csv` as scalars, readable by TensorBoard.
//!
//! A small writer of the format, rather than a crate: the maintained Rust writers pull in
//! a protobuf code generator or an image stack for what is a few dozen bytes per scalar.
//! An event file is a sequence of TFRecords: each record is its length (u64, little
//! endian), the masked CRC-32C of those 8 bytes (u32 LE), the data, and the data's masked
//! CRC-32C (the mask: rotate right by 15 bits, add `0xa282ead8`). Each record's data is one
//! `tensorflow.Event` protocol buffer: the first holds `file_version = "brain.Event:2"`,
//! every later one a `wall_time`, a `step` and a `Summary` with one `Value` per scalar
//! (`tag`, `simple_value`). Encoded by hand: `Event { double wall_time = 1; int64 step = 2;
//! string file_version = 3; Summary summary = 5; }`, `Summary { repeated Value value = 1; }`,
//! `Value { string tag = 1; float simple_value = 2; }`.
//!
//! `tests/tensorboard.rs` checks the CRC against the standard check value and, where the
//! `tensorboard` Python package is installed, reads a written file back with its event
//! reader (`.ci/tensorboard-read.py`).

use std::fs;
use std::path::Path;

use crate::error::{bail, Context, Result};

/// The name of a run's event file (TensorBoard reads any file whose name holds `tfevents`).
pub const EVENT_FILE: &str = "events.out.tfevents.isa";

/// The CRC-32C (Castagnoli, reflected polynomial `0x82f63b78`) of `data`.
pub fn crc32c(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0x82f6_3b78
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut crc = !0u32;
    for &b in data {
        crc = TABLE[((crc ^ u32::from(b)) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

/// TFRecord's masked CRC of `data`.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends `data` to `out` as one TFRecord.
fn record(out: &mut Vec<u8>, data: &[u8]) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field (wire type 2).
fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, u64::from(field << 3 | 2));
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// One `Event` with `wall_time` and `step`, and either `file_version` or a summary of
/// `scalars` (tag, value).
fn event(
    wall_time: f64,
    step: i64,
    file_version: Option<&str>,
    scalars: &[(&str, f32)],
) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(1 << 3 | 1); // wall_time, 64-bit
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(2 << 3); // step, varint (an int64 as its two's complement)
    varint(&mut e, step as u64);
    if let Some(v) = file_version {
        bytes_field(&mut e, 3, v.as_bytes());
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            let mut v = Vec::new();
            bytes_field(&mut v, 1, tag.as_bytes());
            v.push(2 << 3 | 5); // simple_value, 32-bit
            v.extend_from_slice(&value.to_le_bytes());
            bytes_field(&mut summary, 1, &v);
        }
        bytes_field(&mut e, 5, &summary);
    }
    e
}

/// One step's scalars: (env step, seconds since the run started, (tag, value) pairs).
pub type Step = (u64, f64, Vec<(String, f32)>);

/// The bytes of an event file holding `steps`.
pub fn encode(steps: &[Step]) -> Vec<u8> {
    let mut out = Vec::new();
    record(&mut out, &event(0.0, 0, Some("brain.Event:2"), &[]));
    for (step, wall, scalars) in steps {
        let pairs: Vec<(&str, f32)> = scalars.iter().map(|(t, v)| (t.as_str(), *v)).collect();
        record(&mut out, &event(*wall, *step as i64, None, &pairs));
    }
    out
}

/// The scalars of the run `run`'s `metrics.csv`: every numeric column but `env_step` as a
/// tag of the same name (`test_success_rate`, `policy_loss`, ...), at the row's env step;
/// the wall time of a row is `env_step / sps` (seconds since the run started; the file
/// records no clock time). Non-numeric cells (`phase`) and empty ones are left out.
pub fn read_metrics(run: &Path) -> Result<Vec<Step>> {
    let path = run.join("metrics.csv");
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .with_context(|| format!("{} is empty", path.display()))?
        .split(',')
        .collect();
    let Some(step_col) = header.iter().position(|c| *c == "env_step") else {
        bail!("{}: no column env_step", path.display());
    };
    let sps_col = header.iter().position(|c| *c == "sps");
    let mut steps = Vec::new();
    for (k, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let step: u64 = cells
            .get(step_col)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("{} line {}: a malformed env_step", path.display(), k + 2))?;
        let sps = sps_col
            .and_then(|i| cells.get(i))
            .and_then(|v| v.parse::<f64>().ok())
            .filter(|v| *v > 0.0);
        let wall = sps.map_or(0.0, |s| step as f64 / s);
        let scalars = header
            .iter()
            .zip(&cells)
            .enumerate()
            .filter(|(i, _)| *i != step_col)
            .filter_map(|(_, (name, cell))| cell.parse::<f32>().ok().map(|v| (name.to_string(), v)))
            .collect();
        steps.push((step, wall, scalars));
    }
    Ok(steps)
}

/// Writes the event file of the run `run` into the folder `out` (created), as
/// `out/`[`EVENT_FILE`]; returns the number of steps written.
pub fn write_run(run: &Path, out: &Path) -> Result<usize> {
    let steps = read_metrics(run)?;
    fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join(EVENT_FILE);
    crate::atomic::write(&path, &encode(&steps))?;
    Ok(steps.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_has_the_standard_check_value() {
        // The check value of CRC-32C (RFC 3720, B.4): "123456789" -> 0xe3069283.
        assert_eq!(crc32c(b"123456789"), 0xe306_9283);
        // RFC 3720 B.4: 32 bytes of zeros -> 0x8a9136aa.
        assert_eq!(crc32c(&[0u8; 32]), 0x8a91_36aa);
    }

    #[test]
    fn a_record_frames_its_data_with_two_masked_crcs() {
        let mut out = Vec::new();
        record(&mut out, b"abc");
        assert_eq!(out.len(), 8 + 4 + 3 + 4);
        assert_eq!(&out[..8], &3u64.to_le_bytes());
        assert_eq!(
            &out[8..12],
            &masked_crc32c(&3u64.to_le_bytes()).to_le_bytes()
        );
        assert_eq!(&out[12..15], b"abc");
        assert_eq!(&out[15..], &masked_crc32c(b"abc").to_le_bytes());
    }

    #[test]
    fn an_event_is_the_protobuf_encoding_of_its_fields() {
        let e = event(1.5, 300, None, &[("x", 0.25)]);
        let mut want = vec![0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 0xac, 0x02]); // 300 as a varint
                                                     // summary (field 5) { value (field 1) { tag "x", simple_value 0.25 } }
        want.extend_from_slice(&[0x2a, 10, 0x0a, 8, 0x0a, 1, b'x', 0x15]);
        want.extend_from_slice(&0.25f32.to_le_bytes());
        assert_eq!(e, want);
    }
}
