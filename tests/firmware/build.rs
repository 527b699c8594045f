//! Puts the target's memory map where the linker script of cortex-m-rt finds it, as
//! `OUT_DIR/memory.x` (`memory-mps2.x` for the Cortex-M4F's mps2-an386, `memory-microbit.x`
//! for the Cortex-M0's micro:bit; neither is named `memory.x`, which the linker would find
//! in the package's folder first), and
//! turns the agent images' exported policies into `static` arrays, so that they stay in
//! flash (the files themselves are embedded too, and checked against them at start): the
//! f32 policy's weights, and the int8 policy's rows and weights with agent 0's recorded
//! trace quantised by the file's input scales (so the integer image needs no `f32`).
use std::{env, fs, path::PathBuf};

use isa_core::policy::quant::QuantFile;
use isa_core::policy::PolicyFile;

const POLICY: &str = "../../firmware-sim/tests/fixtures/navigation-goal.isa";
const POLICY_INT8: &str = "../../firmware-sim/tests/fixtures/navigation-goal-int8.isa";
const TRACE_INT8: &str = "../../firmware-sim/tests/fixtures/navigation-goal-int8-agent0.trace";

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let target = env::var("TARGET").unwrap_or_default();
    let memory = if target.starts_with("thumbv6m") {
        "memory-microbit.x"
    } else {
        "memory-mps2.x"
    };
    fs::copy(memory, out.join("memory.x")).expect("the memory map beside build.rs");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory-mps2.x");
    println!("cargo:rerun-if-changed=memory-microbit.x");
    int8(&out);

    let bytes = fs::read(POLICY).unwrap_or_else(|e| panic!("reading {POLICY}: {e}"));
    let file = PolicyFile::parse(&bytes).unwrap_or_else(|e| panic!("{POLICY}: {e}"));
    let weights: Vec<String> = file
        .weights()
        .map(|w| format!("f32::from_bits({:#010x})", w.to_bits()))
        .collect();
    let code = format!(
        "/// The embedded policy's weights, bit-exact, in flash.\n\
         pub static WEIGHTS: [f32; {}] = [{}];\n",
        weights.len(),
        weights.join(", ")
    );
    fs::write(out.join("policy_weights.rs"), code).expect("writing policy_weights.rs");
    println!("cargo:rerun-if-changed={POLICY}");
}

/// The int8 policy's rows and weights, and its trace quantised: per record the flag, the
/// quantised goal and observation, the available actions and the host's action.
fn int8(out: &std::path::Path) {
    let bytes = fs::read(POLICY_INT8).unwrap_or_else(|e| panic!("reading {POLICY_INT8}: {e}"));
    let file = QuantFile::parse(&bytes).unwrap_or_else(|e| panic!("{POLICY_INT8}: {e}"));
    let h = *file.header();
    let rows: Vec<String> = file
        .rows()
        .map(|r| {
            format!(
                "QRow {{ bias: {}, mult: {}, shift: {} }}",
                r.bias, r.mult, r.shift
            )
        })
        .collect();
    let weights: Vec<String> = file.weights().map(|w| w.to_string()).collect();
    let t = fs::read(TRACE_INT8).unwrap_or_else(|e| panic!("reading {TRACE_INT8}: {e}"));
    let u16_at = |at: usize| u16::from_le_bytes([t[at], t[at + 1]]) as usize;
    let f32_at = |at: usize| f32::from_le_bytes([t[at], t[at + 1], t[at + 2], t[at + 3]]);
    assert_eq!(&t[..8], b"ISATRACE", "{TRACE_INT8}: not a trace");
    let (agent, o, g) = (u16_at(10), u16_at(12), u16_at(14));
    assert_eq!(
        (o, g),
        (h.obs_dim, h.goal_len),
        "{TRACE_INT8}: not the policy's trace"
    );
    let n = u32::from_le_bytes([t[16], t[17], t[18], t[19]]) as usize;
    let len = 1 + 4 * g + 4 * o + 4 + 1;
    let goal_at = h.obs_dim + h.n_actions + h.n_agents;
    let mut recs = Vec::new();
    for r in 0..n {
        let at = 20 + r * len;
        let goal: Vec<f32> = (0..g).map(|k| f32_at(at + 1 + 4 * k)).collect();
        let obs: Vec<f32> = (0..o).map(|k| f32_at(at + 1 + 4 * g + 4 * k)).collect();
        let (mut gq, mut oq) = (vec![0i8; g], vec![0i8; o]);
        file.quantize_input(goal_at, &goal, &mut gq).expect("goal");
        file.quantize_input(0, &obs, &mut oq).expect("observation");
        let end = at + len;
        let avail = u32::from_le_bytes([t[end - 5], t[end - 4], t[end - 3], t[end - 2]]);
        recs.push(format!(
            "Record {{ first: {}, goal: {:?}, obs: {:?}, avail: {avail}, action: {} }}",
            t[at] == 1,
            gq,
            oq,
            t[end - 1]
        ));
    }
    let code = format!(
        "/// The int8 policy's rows, in flash.\n\
         static QROWS: [QRow; {}] = [{}];\n\
         /// The int8 policy's weights, in flash.\n\
         static QWEIGHTS: [i8; {}] = [{}];\n\
         /// The recorded agent.\n\
         const TRACE_AGENT: usize = {agent};\n\
         /// Observation and goal lengths.\n\
         const OBS: usize = {o};\n\
         /// Goal length.\n\
         const GOAL: usize = {g};\n\
         /// The quantised trace.\n\
         static TRACE: [Record; {}] = [{}];\n",
        rows.len(),
        rows.join(", "),
        weights.len(),
        weights.join(", "),
        recs.len(),
        recs.join(", ")
    );
    fs::write(out.join("policy_int8.rs"), code).expect("writing policy_int8.rs");
    println!("cargo:rerun-if-changed={POLICY_INT8}");
    println!("cargo:rerun-if-changed={TRACE_INT8}");
}
