//! Host fuzzing of the policy parsers: mutated copies of the committed f32 (format version 1)
//! and int8 (version 3) navigation policies go to `PolicyFile::parse` and
//! `QuantFile::parse`; whatever they accept is loaded into fixed storage and makes a
//! decision on a random input. Nothing may panic, and every refusal is an error value.
//!
//! `FUZZ_FILES` sets the number of mutated files (default 20,000, CI's bounded count; the
//! full run: `FUZZ_FILES=1000000 cargo test --release -p isa-core --test fuzz`). Half the
//! mutations get their checksum made right, so that they reach the checks after it.

use isa_core::env::ActionMask;
use isa_core::policy::quant::{QAgentState, QuantFile, QuantPolicy};
use isa_core::policy::{crc32, AgentState, Policy, PolicyFile};
use isa_core::rng::Rng;

const NAV: &[u8] = include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal.isa");
const NAV_INT8: &[u8] =
    include_bytes!("../../firmware-sim/tests/fixtures/navigation-goal-int8.isa");

/// One mutation of `base`: bit flips, random bytes, a header field set to an extreme or
/// random value, a truncation or an extension, or several of them.
fn mutate(base: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(6) {
            0 => {
                let at = rng.below(b.len().max(1) as u32) as usize;
                if let Some(x) = b.get_mut(at) {
                    *x ^= 1 << rng.below(8);
                }
            }
            1 => {
                let at = rng.below(b.len().max(1) as u32) as usize;
                if let Some(x) = b.get_mut(at) {
                    *x = rng.below(256) as u8;
                }
            }
            2 => {
                // A header field (offsets 8..28, u16 each) set to 0, 1, a random or the largest value.
                let at = 8 + 2 * rng.below(10) as usize;
                let v = match rng.below(4) {
                    0 => 0u16,
                    1 => 1,
                    2 => rng.below(65536) as u16,
                    _ => u16::MAX,
                };
                if b.len() >= at + 2 {
                    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
                }
            }
            3 => {
                let keep = rng.below(b.len() as u32 + 1) as usize;
                b.truncate(keep);
            }
            4 => {
                for _ in 0..1 + rng.below(64) {
                    b.push(rng.below(256) as u8);
                }
            }
            _ => {
                // A row's shift or multiplier, or a weight, in the int8 body.
                let at = 28 + rng.below(b.len().saturating_sub(32).max(1) as u32) as usize;
                if let Some(x) = b.get_mut(at) {
                    *x = [0u8, 62, 63, 255, 127, 128][rng.below(6) as usize];
                }
            }
        }
    }
    if rng.below(2) == 0 && b.len() >= 4 {
        let n = b.len();
        let crc = crc32(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
    }
    b
}

/// Whatever the parsers accept decides once; returns how many files were accepted.
fn exercise(bytes: &[u8], rng: &mut Rng) -> (u32, u32) {
    let mut accepted = (0, 0);
    if let Ok(f) = PolicyFile::parse(bytes) {
        accepted.0 += 1;
        if let Ok(p) = Policy::<1600, 16, 40>::load(&f) {
            let h = *p.header();
            let x: Vec<f32> = (0..h.input).map(|_| rng.next_f32() * 4.0 - 2.0).collect();
            let mut s = AgentState::<16>::default();
            let _ = p.act(&mut s, &x, ActionMask(rng.below(1 << 16)), None);
            let _ = p.act(&mut s, &x, ActionMask(u32::MAX), Some(rng));
        }
        let mut g = vec![0.0; f.header().state_dim.min(4096)];
        let _ = f.goal(0, &mut g);
    }
    if let Ok(f) = QuantFile::parse(bytes) {
        accepted.1 += 1;
        if let Ok(p) = QuantPolicy::<1600, 128, 16, 40>::load(&f) {
            let r = QuantPolicy::as_ref(&p);
            let h = *r.header();
            let x: Vec<i8> = (0..h.input).map(|_| rng.below(256) as u8 as i8).collect();
            let mut s = QAgentState::<16>::default();
            for _ in 0..3 {
                let _ = r.act(&mut s, &x, ActionMask(rng.below(1 << 16)));
            }
        }
        let mut q = vec![0i8; 8];
        let _ = f.quantize_input(0, &[1e9, -1e9, f32::NAN, 0.5, 3.0, -7.0, 1e-9, 2.0], &mut q);
    }
    accepted
}

#[test]
fn mutated_policy_files_never_panic() {
    let n: u64 = std::env::var("FUZZ_FILES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let mut rng = Rng::new(16);
    let (mut f32_ok, mut int8_ok) = (0u64, 0u64);
    let start = std::time::Instant::now();
    for k in 0..n {
        let base = if k % 2 == 0 { NAV } else { NAV_INT8 };
        let file = mutate(base, &mut rng);
        let (a, b) = exercise(&file, &mut rng);
        f32_ok += a as u64;
        int8_ok += b as u64;
    }
    // The unmutated files parse, so the loop above reached the forward passes.
    assert_eq!(exercise(NAV, &mut rng), (1, 0));
    assert_eq!(exercise(NAV_INT8, &mut rng), (0, 1));
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "{n} mutated files in {secs:.1} s ({:.0}/s): {f32_ok} accepted as f32, {int8_ok} as \
         int8, the rest refused",
        n as f64 / secs
    );
    assert!(
        f32_ok + int8_ok > 0,
        "no mutation was accepted: the fuzzer reaches only the refusals"
    );
}
