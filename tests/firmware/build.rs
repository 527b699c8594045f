//! Puts `memory.x` where the linker script of cortex-m-rt finds it, and turns the agent
//! image's exported policy into a `static` array of its weights, so that they stay in flash
//! (the file itself is embedded too, and checked against them at start).
use std::{env, fs, path::PathBuf};

use isa_core::policy::PolicyFile;

const POLICY: &str = "../../firmware-sim/tests/fixtures/navigation-goal.isa";

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("memory.x beside build.rs");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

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
