//! Instructions executed by a piece of code, from SysTick under QEMU's `-icount shift=0`.
//!
//! With `shift=0` each instruction advances virtual time by 1 ns. QEMU has no working DWT cycle
//! counter; SysTick on the processor clock runs at mps2-an386's 25 MHz system clock, so it ticks
//! every [`INSTRUCTIONS_PER_TICK`] = 40 instructions. The meter resolves finer than a tick by
//! starting just after a tick edge (a 3-instruction polling loop) and counting the iterations
//! of a 4-instruction polling loop until the next edge after the code; the fixed overhead of
//! the measurement (calibrated by timing an empty call) is subtracted. Resolution: +-4
//! instructions, the same in every run (SysTick restarts for each measurement). On a real
//! Cortex-M4 the same SysTick counts cycles instead.

use core::arch::asm;
use core::ptr::write_volatile;

const SYST_CSR: *mut u32 = 0xE000_E010 as *mut u32;
const SYST_RVR: *mut u32 = 0xE000_E014 as *mut u32;
const SYST_CVR: *mut u32 = 0xE000_E018 as *mut u32;
/// CSR: enable, processor clock source, no interrupt.
const CSR_ENABLE_CPU_CLOCK: u32 = 0b101;
const COUNTER_MASK: u32 = 0x00FF_FFFF;

/// Virtual ns per SysTick tick (25 MHz) over ns per instruction (`-icount shift=0`).
pub const INSTRUCTIONS_PER_TICK: u32 = 40;
/// Instructions in one iteration of the closing polling loop.
const SPIN_LOOP_INSTRUCTIONS: u32 = 4;

/// Waits for the next SysTick edge; returns the counter value just after it.
#[inline(always)]
fn after_edge() -> u32 {
    let v: u32;
    // SAFETY: reads of the SysTick current-value register only.
    unsafe {
        asm!(
            "ldr {a}, [{cvr}]",
            "2:",
            "ldr {b}, [{cvr}]",
            "cmp {b}, {a}",
            "beq 2b",
            cvr = in(reg) SYST_CVR,
            a = out(reg) _,
            b = out(reg) v,
            options(nostack, readonly),
        );
    }
    v
}

/// Polls until the next SysTick edge, counting 4-instruction iterations; returns
/// (counter value after the edge, iterations).
#[inline(always)]
fn spin_to_edge() -> (u32, u32) {
    let v: u32;
    let n: u32;
    // SAFETY: as in `after_edge`.
    unsafe {
        asm!(
            "movs {n}, #0",
            "ldr {a}, [{cvr}]",
            "2:",
            "adds {n}, #1",
            "ldr {b}, [{cvr}]",
            "cmp {b}, {a}",
            "beq 2b",
            cvr = in(reg) SYST_CVR,
            a = out(reg) _,
            b = out(reg) v,
            n = out(reg) n,
            options(nostack, readonly),
        );
    }
    (v, n)
}

/// Instructions from the first SysTick edge before `f` to the first one after it, less the
/// closing loop.
#[inline(never)]
fn raw(f: &mut dyn FnMut()) -> u32 {
    // Restart SysTick so that its edges fall at the same instructions in every run: a counter
    // left running would drift against the code by the (wall-clock dependent) idle time QEMU
    // skips while the core sleeps in WFI, and the +-4 residue would jitter between runs.
    // SAFETY: SysTick registers; nothing else uses SysTick.
    unsafe {
        write_volatile(SYST_CSR, 0);
        write_volatile(SYST_CVR, 0);
        write_volatile(SYST_CSR, CSR_ENABLE_CPU_CLOCK);
    }
    let start = after_edge();
    f();
    let (end, spins) = spin_to_edge();
    // SAFETY: as above; stopped, SysTick sets no QEMU timer while the core sleeps.
    unsafe { write_volatile(SYST_CSR, 0) };
    let ticks = start.wrapping_sub(end) & COUNTER_MASK;
    (ticks * INSTRUCTIONS_PER_TICK).wrapping_sub(spins * SPIN_LOOP_INSTRUCTIONS)
}

/// The calibrated meter.
pub struct Meter {
    overhead: u32,
}

impl Meter {
    /// Sets SysTick's reload (24 bits, processor clock; it runs only while measuring) and
    /// calibrates the overhead.
    pub fn new() -> Self {
        // SAFETY: SysTick's reload register; nothing else uses SysTick.
        unsafe { write_volatile(SYST_RVR, COUNTER_MASK) };
        let mut m = Self { overhead: 0 };
        m.overhead = (0..8).map(|_| raw(&mut || {})).min().unwrap_or(0);
        m
    }

    /// Runs `f` and returns the instructions it executed.
    pub fn measure(&self, f: &mut dyn FnMut()) -> u32 {
        raw(f).saturating_sub(self.overhead)
    }

    /// Measures a block of exactly [`Meter::KNOWN_BLOCK`] instructions: a self-check.
    pub fn check(&self) -> u32 {
        self.measure(&mut || {
            // SAFETY: register-only countdown loop: 1 + 2 * 500 instructions.
            unsafe {
                asm!(
                    "movs {r}, #250",
                    "lsls {r}, {r}, #1",
                    "2:",
                    "subs {r}, #1",
                    "bne 2b",
                    r = out(reg) _,
                    options(nostack, nomem),
                );
            }
        })
    }

    /// Instructions in the self-check block of [`Meter::check`].
    pub const KNOWN_BLOCK: u32 = 2 + 2 * 500;
}
