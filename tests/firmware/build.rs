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
    // The agent images log through defmt: its linker script keeps the log strings' table.
    println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
    println!("cargo:rerun-if-changed=memory-mps2.x");
    println!("cargo:rerun-if-changed=memory-microbit.x");

    let fixtures = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../firmware-sim/tests/fixtures"
    );
    f32_agent(&out, "agent", &format!("{fixtures}/navigation-goal"), 12);
    f32_agent(&out, "agent-3m-f32", &format!("{fixtures}/3m-goal"), 64);
    int8(
        &out,
        "agent-int8",
        &format!("{fixtures}/navigation-goal-int8"),
        12,
        "Navigation",
    );
    int8(
        &out,
        "agent-3m-int8",
        &format!("{fixtures}/3m-goal-int8"),
        64,
        "M3",
    );
}

/// The f32 agent image `bin`'s embedded policy (`STEM.isa`), its weights as a `static`
/// array, its trace (`STEM-agent0.trace`) and its capacities, into `OUT_DIR/BIN.rs`.
fn f32_agent(out: &std::path::Path, bin: &str, stem: &str, hidden: usize) {
    let path = format!("{stem}.isa");
    let bytes = fs::read(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let file = PolicyFile::parse(&bytes).unwrap_or_else(|e| panic!("{path}: {e}"));
    let h = *file.header();
    let weights: Vec<String> = file
        .weights()
        .map(|w| format!("f32::from_bits({:#010x})", w.to_bits()))
        .collect();
    let code = format!(
        "/// The embedded policy's weights, bit-exact, in flash.\n\
         pub static WEIGHTS: [f32; {}] = [{}];\n\
         const POLICY: &[u8] = include_bytes!({path:?});\n\
         const TRACE: &[u8] = include_bytes!(\"{stem}-agent0.trace\");\n\
         const H: usize = {hidden};\n\
         const GOAL_CAP: usize = {};\n\
         const OBS_CAP: usize = {};\n\
         const INPUT_CAP: usize = {};\n",
        weights.len(),
        weights.join(", "),
        h.goal_len.max(1),
        h.obs_dim,
        h.input
    );
    fs::write(out.join(format!("{bin}.rs")), code).expect("writing the f32 agent's data");
    println!("cargo:rerun-if-changed={path}");
    println!("cargo:rerun-if-changed={stem}-agent0.trace");
}

/// The int8 policy's rows and weights, and its trace quantised: per record the flag, the
/// quantised goal and observation, the available actions and the host's action.
fn int8(out: &std::path::Path, bin: &str, stem: &str, hidden: usize, task: &str) {
    let policy = format!("{stem}.isa");
    let trace = format!("{stem}-agent0.trace");
    let bytes = fs::read(&policy).unwrap_or_else(|e| panic!("reading {policy}: {e}"));
    let file = QuantFile::parse(&bytes).unwrap_or_else(|e| panic!("{policy}: {e}"));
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
    let t = fs::read(&trace).unwrap_or_else(|e| panic!("reading {trace}: {e}"));
    let u16_at = |at: usize| u16::from_le_bytes([t[at], t[at + 1]]) as usize;
    let f32_at = |at: usize| f32::from_le_bytes([t[at], t[at + 1], t[at + 2], t[at + 3]]);
    assert_eq!(&t[..8], b"ISATRACE", "{trace}: not a trace");
    let (agent, o, g) = (u16_at(10), u16_at(12), u16_at(14));
    assert_eq!(
        (o, g),
        (h.obs_dim, h.goal_len),
        "{trace}: not the policy's trace"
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
         static TRACE: [Record; {}] = [{}];\n\
         const POLICY: &[u8] = include_bytes!({policy:?});\n\
         /// Hidden-size capacity: the policy's own.\n\
         const H: usize = {hidden};\n\
         /// Input capacity.\n\
         const I: usize = {};\n\
         /// The task the image is built for.\n\
         const TASK: TaskId = TaskId::{task};\n",
        rows.len(),
        rows.join(", "),
        weights.len(),
        weights.join(", "),
        recs.len(),
        recs.join(", "),
        h.input
    );
    fs::write(out.join(format!("{bin}.rs")), code).expect("writing the int8 agent's data");
    println!("cargo:rerun-if-changed={policy}");
    println!("cargo:rerun-if-changed={trace}");
}
