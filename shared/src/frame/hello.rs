//! The `Hello` kind: what a board says when it starts ([`Hello`]): which board, its line rate,
//! its output stage's full scale ([`OutputFullScale`]), why it started ([`reset_cause`]) and
//! which clock it runs on ([`clock_source`]). The host checks a configuration against the full
//! scale before it sends it; the board refuses one above it anyway.

use super::fields::{Reader, Writer};

/// Boards that answer on the link.
pub mod board {
    /// QEMU mps2-an386 (CMSDK UART, no control timer): the instruction-metering image.
    pub const MPS2_AN386: u32 = 1;
    /// STM32F405 (QEMU netduinoplus2, or silicon): RTIC, TIM2 at 500 Hz, USART1.
    pub const STM32F405: u32 = 2;
    /// The STM32F405's rig build: it reads its own encoders and accelerometer at the tick,
    /// sends each reading (a `Sample`) before the period's command, and refuses samples from
    /// the host.
    pub const STM32F405_RIG: u32 = 3;
}

/// The largest output the board's output stage delivers: |u1| (V) and |u2| (N). A limit
/// above it would clip in the hardware without the controller knowing, so a configuration
/// whose limit exceeds it is refused. Infinite on a board without an output stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OutputFullScale {
    /// |u1| at 100 % duty (V).
    pub u1_v: f32,
    /// |u2| at 100 % duty (N).
    pub u2_n: f32,
}

impl OutputFullScale {
    /// A board without an output stage (the metering image): nothing clips.
    pub const NONE: Self = Self {
        u1_v: f32::INFINITY,
        u2_n: f32::INFINITY,
    };
}

/// Bits of [`Hello::reset_cause`]: what the reset flags said at start (0: not known, e.g.
/// under QEMU, which does not model them). Several may be set at once (a power-on also sets
/// the pin flag on an STM32).
pub mod reset_cause {
    /// Power-on or power-down reset.
    pub const POWER_ON: u32 = 1 << 0;
    /// The reset pin (NRST), a debugger's reset included.
    pub const PIN: u32 = 1 << 1;
    /// A software reset (SYSRESETREQ).
    pub const SOFTWARE: u32 = 1 << 2;
    /// The independent watchdog.
    pub const WATCHDOG: u32 = 1 << 3;
    /// The window watchdog.
    pub const WINDOW_WATCHDOG: u32 = 1 << 4;
    /// A low-power management reset.
    pub const LOW_POWER: u32 = 1 << 5;
    /// A brown-out reset (supply below the BOR threshold).
    pub const BROWN_OUT: u32 = 1 << 6;
    /// Every bit with its name, for messages.
    pub const NAMES: [(u32, &str); 7] = [
        (POWER_ON, "power-on"),
        (PIN, "pin"),
        (SOFTWARE, "software"),
        (WATCHDOG, "watchdog"),
        (WINDOW_WATCHDOG, "window watchdog"),
        (LOW_POWER, "low-power"),
        (BROWN_OUT, "brown-out"),
    ];
}

/// Codes of [`Hello::clock`].
pub mod clock_source {
    /// The core runs on the clock it came up with (QEMU, whose RCC is not modelled; the
    /// metering image).
    pub const RESET_CLOCK: u32 = 0;
    /// The crystal (HSE) through the PLL: the board's intended clock.
    pub const HSE_PLL: u32 = 1;
    /// The crystal did not start within its bounded wait: the internal RC oscillator (HSI,
    /// about 1 % accurate) through the PLL to the same frequency.
    pub const HSI_PLL_FALLBACK: u32 = 2;
}

/// What a board says when it starts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hello {
    /// The board (a code of [`board`]).
    pub board: u32,
    /// The line rate the target's UART is set to (baud).
    pub uart_baud: u32,
    /// The output stage's full scale.
    pub full_scale: OutputFullScale,
    /// Why the board started (bits of [`reset_cause`]).
    pub reset_cause: u32,
    /// The clock it runs on (a code of [`clock_source`]).
    pub clock: u32,
}

/// Hello: board, baud, u1 and u2 full scale (f32), reset cause, clock source.
pub(super) const HELLO_LEN: usize = 6 * 4;

impl Hello {
    pub(super) fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.board);
        w.u32(self.uart_baud);
        w.f32(self.full_scale.u1_v);
        w.f32(self.full_scale.u2_n);
        w.u32(self.reset_cause);
        w.u32(self.clock);
    }

    pub(super) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            board: r.u32(),
            uart_baud: r.u32(),
            full_scale: OutputFullScale {
                u1_v: r.f32(),
                u2_n: r.f32(),
            },
            reset_cause: r.u32(),
            clock: r.u32(),
        }
    }
}
