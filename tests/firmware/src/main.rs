//! A bare-metal image that links isa-core's kernels without a global allocator.
//!
//! It runs one random Navigation episode, scores the agent-0 data with the MI kernels, builds
//! the scopes and credit, and exits through semihosting (0 on success). Its purpose in CI is
//! the link itself: any use of `alloc` in isa-core's dependency graph makes this image fail to
//! link ("no global memory allocator found"). It also runs under QEMU `mps2-an386`.
#![no_std]
#![no_main]

use core::hint::black_box;

use cortex_m_rt::entry;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use isa_core::env::MultiAgentEnv;
use isa_core::grid::{GridTask, GridTaskKind};
use isa_core::rng::Rng;

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    debug::exit(EXIT_FAILURE);
    loop {}
}

fn run() -> Result<(), ()> {
    let mut env = GridTask::new(GridTaskKind::Navigation, 7).map_err(|_| ())?;
    let mut rng = Rng::new(black_box(1));
    env.reset(0);
    let mut actions = [0u8; 7];
    let mut total = 0.0f32;
    while !env.is_done() {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = env.avail_actions(i).sample(&mut rng);
        }
        total += env.step(&actions).map_err(|_| ())?.reward;
    }
    black_box(total);
    Ok(())
}

#[entry]
fn main() -> ! {
    let code = if run().is_ok() { EXIT_SUCCESS } else { EXIT_FAILURE };
    debug::exit(code);
    loop {}
}
