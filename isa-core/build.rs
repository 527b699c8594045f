//! Sets `cfg(isa_arm_dsp)` for the Arm targets whose cores all have the DSP extension
//! (`thumbv7em`: Cortex-M4 and M7), where the int8 kernels use `smlad`. (Stable Rust has no
//! `cfg(target_feature = "dsp")` for Arm.)
fn main() {
    println!("cargo::rustc-check-cfg=cfg(isa_arm_dsp)");
    println!("cargo::rerun-if-changed=build.rs");
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv7em") {
        println!("cargo::rustc-cfg=isa_arm_dsp");
    }
}
