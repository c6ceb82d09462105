//! TIM2: the 500 Hz control tick. TIM5: a free-running 32-bit clock, widened to 64-bit ns, the
//! time base the tick is checked against, and (QEMU) the instruction meter. DWT's cycle counter
//! is the meter on silicon.

use super::clocks::TIMER_HZ;
use stm32f4::stm32f405 as pac;

/// TIM2 reload for 500 Hz. QEMU counts a period of ARR x (PSC + 1) timer clocks (ARR =
/// 2,000,000 at 1 GHz is 2.000000 ms, measured); silicon counts ARR + 1 (167,999 at 84 MHz).
#[cfg(feature = "qemu")]
pub const TICK_ARR: u32 = TIMER_HZ / fip_shared::SAMPLE_RATE_HZ;
/// TIM2 reload for 500 Hz (silicon: the period is ARR + 1 clocks).
#[cfg(not(feature = "qemu"))]
pub const TICK_ARR: u32 = TIMER_HZ / fip_shared::SAMPLE_RATE_HZ - 1;

/// The control timer.
pub struct Tick {
    tim: pac::TIM2,
}

impl Tick {
    /// Starts TIM2 at 500 Hz with its update interrupt (PSC stays 0; no EGR or CNT writes,
    /// which would shift every later period in QEMU).
    pub fn start(tim: pac::TIM2) -> Self {
        tim.arr().write(|w| w.arr().set(TICK_ARR));
        tim.dier().write(|w| w.uie().set_bit());
        tim.cr1().write(|w| w.cen().set_bit());
        Self { tim }
    }

    /// Clears the update flag at the start of a tick.
    pub fn acknowledge(&mut self) {
        self.tim.sr().write(|w| w.uif().clear());
    }

    /// Whether an update is pending: at entry to the TIM2 handler, whether it runs for a tick
    /// (and not because the receive interrupt pended it for a frame).
    pub fn update_pending(&self) -> bool {
        self.tim.sr().read().uif().bit_is_set()
    }

    /// Whether the next tick's update already happened (the work overran the period).
    pub fn overran(&self) -> bool {
        self.tim.sr().read().uif().bit_is_set()
    }
}

/// TIM5 counting the timer clock, widened in software (read at least every 4.29 s at 1 GHz:
/// the tick reads it every 2 ms).
pub struct Clock {
    tim: pac::TIM5,
    last: u32,
    ticks: u64,
}

impl Clock {
    /// Starts TIM5 free-running over the full 32 bits.
    pub fn start(tim: pac::TIM5) -> Self {
        tim.arr().write(|w| w.arr().set(u32::MAX));
        tim.cr1().write(|w| w.cen().set_bit());
        let last = tim.cnt().read().cnt().bits();
        Self {
            tim,
            last,
            ticks: 0,
        }
    }

    fn raw(&self) -> u32 {
        self.tim.cnt().read().cnt().bits()
    }

    /// Time since start (ns).
    pub fn now_ns(&mut self) -> u64 {
        let c = self.raw();
        self.ticks += u64::from(c.wrapping_sub(self.last));
        self.last = c;
        // Whole seconds and the remainder apart: ticks x 1e9 would overflow u64 after 18.4 s.
        let hz = u64::from(TIMER_HZ);
        self.ticks / hz * 1_000_000_000 + self.ticks % hz * 1_000_000_000 / hz
    }

    /// Runs `f`; returns the timer clocks it took, less the meter's own cost (QEMU with
    /// `-icount shift=0`: 1 GHz clocks = instructions).
    #[cfg(feature = "qemu")]
    pub fn measure_raw(&self, f: &mut dyn FnMut()) -> u32 {
        let a = self.raw();
        f();
        self.raw().wrapping_sub(a)
    }
}

/// The step meter: TIM5 clocks (= instructions) under QEMU, DWT cycles on silicon, minus the
/// cost of an empty measurement.
pub struct Meter {
    overhead: u32,
    #[cfg(not(feature = "qemu"))]
    _dwt: pac::DWT,
}

impl Meter {
    /// Calibrates on `clock` (QEMU) or enables the DWT cycle counter (silicon).
    #[cfg(feature = "qemu")]
    pub fn new(clock: &Clock) -> Self {
        let mut m = Self { overhead: 0 };
        m.overhead = (0..8)
            .map(|_| clock.measure_raw(&mut || {}))
            .min()
            .unwrap_or(0);
        m
    }

    /// Calibrates on `clock` (QEMU) or enables the DWT cycle counter (silicon).
    #[cfg(not(feature = "qemu"))]
    pub fn new(mut dcb: pac::DCB, mut dwt: pac::DWT) -> Self {
        dcb.enable_trace();
        dwt.enable_cycle_counter();
        let mut m = Self {
            overhead: 0,
            _dwt: dwt,
        };
        m.overhead = (0..8).map(|_| m.raw(&mut || {})).min().unwrap_or(0);
        m
    }

    #[cfg(not(feature = "qemu"))]
    fn raw(&self, f: &mut dyn FnMut()) -> u32 {
        let a = pac::DWT::cycle_count();
        f();
        pac::DWT::cycle_count().wrapping_sub(a)
    }

    /// What `f` cost.
    #[cfg(feature = "qemu")]
    pub fn measure(&self, clock: &Clock, f: &mut dyn FnMut()) -> u32 {
        clock.measure_raw(f).saturating_sub(self.overhead)
    }

    /// What `f` cost.
    #[cfg(not(feature = "qemu"))]
    pub fn measure(&self, _clock: &Clock, f: &mut dyn FnMut()) -> u32 {
        self.raw(f).saturating_sub(self.overhead)
    }
}
