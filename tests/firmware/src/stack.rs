//! Stack painting, shared by the agent images: [`paint_stack`] at start fills the free RAM
//! below the stack pointer with a pattern, [`stack_used`] at the end finds the lowest word
//! no longer painted, so that an image reports the deepest its stack went. The images' only
//! `unsafe` besides their fault handlers: it writes and reads the unused RAM through raw
//! pointers.

/// The word painted over the free stack.
const PAINT: u32 = 0x5AA5_C33C;

extern "C" {
    /// End of the static RAM (cortex-m-rt: start of the heap, unused here).
    static __sheap: u32;
    /// Top of the stack (cortex-m-rt: the initial stack pointer, the end of RAM).
    static _stack_start: u32;
}

/// Paints the RAM between the end of the statics and a little below the stack pointer.
#[inline(never)]
pub fn paint_stack() {
    let sp = cortex_m::register::msp::read() as usize;
    // SAFETY: the words from `__sheap` to 64 bytes below the stack pointer belong to no
    // static and to no live frame (this function's frame is above `sp - 64`).
    unsafe {
        let mut p = core::ptr::addr_of!(__sheap) as usize;
        while p < sp - 64 {
            core::ptr::write_volatile(p as *mut u32, PAINT);
            p += 4;
        }
    }
}

/// The deepest the stack went since [`paint_stack`]: bytes from its top to the lowest word
/// no longer painted.
#[inline(never)]
pub fn stack_used() -> usize {
    // SAFETY: reads of RAM words between the end of the statics and the stack's top.
    unsafe {
        let top = core::ptr::addr_of!(_stack_start) as usize;
        let mut p = core::ptr::addr_of!(__sheap) as usize;
        while p < top && core::ptr::read_volatile(p as *const u32) == PAINT {
            p += 4;
        }
        top - p
    }
}
