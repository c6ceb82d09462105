//! Stack peak by painting: fill the stack below the running frame with a pattern at start-up;
//! the deepest word no longer holding it marks the peak.

use core::ptr::{addr_of, read_volatile, write_volatile};

/// Bytes below the top of the stack that are painted (the measurable peak).
pub const PAINTED_BYTES: u32 = 32 * 1024;
const PAINT: u32 = 0xDEAD_BEEF;
/// Bytes left unpainted just below the painting function's stack pointer.
const MARGIN_BYTES: usize = 64;

extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

fn top() -> usize {
    // Linker symbols: only their addresses are used.
    addr_of!(_stack_start) as usize
}

fn bottom() -> usize {
    // As in `top`.
    let end = addr_of!(_stack_end) as usize;
    end.max(top() - PAINTED_BYTES as usize)
}

/// Paints from below the current stack pointer down to the painted window's bottom.
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    let mut a = (sp - MARGIN_BYTES) & !3;
    while a >= bottom() + 4 {
        a -= 4;
        // SAFETY: unused stack below the live frames (called at start-up, interrupts off:
        // nothing else runs).
        unsafe { write_volatile(a as *mut u32, PAINT) };
    }
}

/// Deepest stack use so far (bytes below the top).
pub fn peak_bytes() -> u32 {
    let mut a = bottom();
    // SAFETY: reads of the painted window, inside RAM.
    while a < top() && unsafe { read_volatile(a as *const u32) } == PAINT {
        a += 4;
    }
    (top() - a) as u32
}
