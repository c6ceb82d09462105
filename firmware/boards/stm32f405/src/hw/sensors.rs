//! The rig build's own sensors (feature `rig`; pins from [`crate::pins`]), read at the control
//! tick into a [`RawReading`] (`fip_firmware::sensors` turns counts and ADC LSBs into the
//! simulator's units):
//! - the cart encoder on TIM8 (PC6/PC7) and the pendulum encoder on TIM1 (PA8/PA9), each the
//!   HAL's [`Qei`] (encoder mode 3: both edges of both channels, 4 counts a line), 16-bit
//!   counters extended in software ([`EncoderCount`]), with an input filter of 8 samples at the
//!   timer clock;
//! - the tip accelerometer (ADXL335 X, ratiometric) on ADC1 IN10 (PC0): one 12-bit conversion a
//!   tick, started by software. ADC clock APB2 / 4 = 21 MHz on silicon; 84 sampling clocks (the
//!   part's 32 kOhm output charges the ADC's sample capacitor from its filter capacitor) plus 12:
//!   4.6 us, waited for at most [`EOC_POLLS`] polls.
//!
//! Under QEMU (netduinoplus2) TIM1 and TIM8 are not modelled (they read 0: both encoders stay at
//! their zero, and QEMU's timers have no encoder mode anyway), and the ADC converts when its data
//! register is read after a software start, without ever setting EOC: the `qemu` build reads
//! DR without the wait. QEMU's value grows by 7 a conversion (12-bit wrap), which the tests use
//! to show that each tick took a new reading.

use super::gpio::SensorPins;
use fip_firmware::sensors::{EncoderCount, RawReading, ReadSensors};
use stm32f4::stm32f405 as pac;
use stm32f4xx_hal::hal_02::Qei as _;
use stm32f4xx_hal::qei::Qei;

/// At most this many polls of EOC for one conversion (about 4 CPU cycles a poll: 8,000 cycles,
/// 48 us at 168 MHz, ten times the conversion). A conversion that does not end in time keeps
/// the previous reading and is counted ([`RigSensors::adc_timeouts`]).
#[cfg(not(feature = "qemu"))]
pub const EOC_POLLS: u32 = 2_000;

/// The encoders' timers and the accelerometer's ADC, owned.
pub struct RigSensors {
    cart: Qei<pac::TIM8>,
    angle: Qei<pac::TIM1>,
    adc: pac::ADC1,
    cart_count: EncoderCount,
    angle_count: EncoderCount,
    accel_raw: u16,
    adc_timeouts: u32,
    /// Held: the accelerometer's pin stays analog while the sensors live (the encoders' pins
    /// are the [`Qei`]s').
    _accel: stm32f4xx_hal::gpio::PC0<stm32f4xx_hal::gpio::Analog>,
}

/// The encoders' input filter on both channels of `tim`: IC1F/IC2F = 0b0011, fCK_INT with N = 8
/// (RM0090's table), which the HAL's `Qei` does not set: it writes CCMR1 whole at its set-up, so
/// this comes after it.
fn input_filter(tim: &pac::tim1::RegisterBlock) {
    // SAFETY (bits): a digital filter value of RM0090's table, which the PAC leaves as a plain
    // 4-bit field.
    tim.ccmr1_input()
        .modify(|_, w| unsafe { w.ic1f().bits(0b0011).ic2f().bits(0b0011) });
}

impl RigSensors {
    /// Clocks, both encoder timers and the ADC on `pins` (their modes set by
    /// [`super::gpio::Pins::take`]); the encoders zeroed where they stand.
    pub fn new(
        cart: pac::TIM8,
        angle: pac::TIM1,
        adc: pac::ADC1,
        adc_common: &pac::ADC_COMMON,
        rcc: &mut pac::RCC,
        pins: SensorPins,
    ) -> Self {
        rcc.apb2enr().modify(|_, w| w.adc1en().set_bit());
        // The HAL's encoder interface: the timer's clock enabled and reset, both channels as
        // inputs, encoder mode 3, the full 16-bit range, counting.
        let cart = Qei::new(cart, pins.cart, rcc);
        let angle = Qei::new(angle, pins.angle, rcc);
        // SAFETY: the two timers' register blocks, owned by the Qeis above; only CCMR1's filter
        // fields change, the Qeis never write CCMR1 again.
        unsafe {
            input_filter(&*pac::TIM8::ptr());
            input_filter(&*pac::TIM1::ptr());
        }
        adc_common.ccr().modify(|_, w| w.adcpre().div4());
        adc.cr1().write(|w| w.res().twelve_bit());
        adc.smpr1().write(|w| w.smp10().cycles84());
        // One conversion in the sequence (L = 0), of channel 10.
        adc.sqr1().write(|w| w.l().set(0));
        // SAFETY (bits): SQ1 takes a channel number 0-18; the PAC leaves it unchecked.
        adc.sqr3().write(|w| unsafe { w.sq1().bits(ACCEL_CHANNEL) });
        adc.cr2().write(|w| w.adon().enabled());
        let mut s = Self {
            cart,
            angle,
            adc,
            cart_count: EncoderCount::default(),
            angle_count: EncoderCount::default(),
            accel_raw: fip_firmware::sensors::ACCEL_ZERO_LSB,
            adc_timeouts: 0,
            _accel: pins.accel,
        };
        s.zero();
        s
    }

    /// Conversions that did not end within [`EOC_POLLS`] (each kept the previous reading).
    pub fn adc_timeouts(&self) -> u32 {
        self.adc_timeouts
    }

    fn convert(&mut self) -> u16 {
        self.adc.cr2().modify(|_, w| w.swstart().set_bit());
        #[cfg(not(feature = "qemu"))]
        {
            let mut polls = 0;
            while self.adc.sr().read().eoc().is_not_complete() {
                polls += 1;
                if polls >= EOC_POLLS {
                    self.adc_timeouts = self.adc_timeouts.wrapping_add(1);
                    return self.accel_raw;
                }
            }
        }
        self.adc.dr().read().data().bits() & 0x0FFF
    }
}

/// ADC1's input channel of the accelerometer (PC0 is ADC123_IN10).
const ACCEL_CHANNEL: u8 = 10;

impl ReadSensors for RigSensors {
    fn read(&mut self) -> RawReading {
        let (cart, angle) = (self.cart.count(), self.angle.count());
        self.accel_raw = self.convert();
        RawReading {
            cart_counts: self.cart_count.update(cart),
            angle_counts: self.angle_count.update(angle),
            accel_raw: self.accel_raw,
        }
    }

    fn zero(&mut self) {
        self.cart_count = EncoderCount::zeroed_at(self.cart.count());
        self.angle_count = EncoderCount::zeroed_at(self.angle.count());
    }
}
