//! The actuator outputs (board hook, pins from [`crate::pins`]): u1 as TIM3 CH1 PWM on PA6 with
//! its sign on PA7, u2 as TIM4 CH3 PWM on PB8 with its sign on PB9. Duty = |u| / full scale, clipped at 100 %; zero output
//! is duty 0 (the reset state). [`force_zero`] needs no ownership: the fatal handlers call it.

use super::gpio::OutputPins;
use stm32f4::stm32f405 as pac;
use stm32f4xx_hal::gpio::PinState;

/// PWM period in timer clocks (20 kHz at 84 MHz).
pub const PWM_PERIOD: u16 = 4200;
/// u1 full scale (V): the amplifier's +-10 V input.
pub const U1_FULL_SCALE_V: f32 = 10.0;
/// u2 full scale (N).
pub const U2_FULL_SCALE_N: f32 = 1.0;

/// Address of TIM3's CCR1 (u1 magnitude): the QEMU monitor reads it with `xp /1wx`.
pub const U1_CCR_ADDR: u32 = 0x4000_0434;
/// Address of TIM4's CCR3 (u2 magnitude).
pub const U2_CCR_ADDR: u32 = 0x4000_083C;

/// The two outputs, owned.
pub struct Outputs {
    tim3: pac::TIM3,
    tim4: pac::TIM4,
    pins: OutputPins,
}

fn duty(u: f32, full_scale: f32) -> u16 {
    // `as` saturates (NaN gives 0): no panic path.
    let d = (u.abs() / full_scale * PWM_PERIOD as f32) as u32;
    d.min(PWM_PERIOD as u32) as u16
}

impl Outputs {
    /// PWM mode 1 on TIM3 channel 1 and TIM4 channel 3, at zero, on the pins `pins` (their
    /// modes set by [`super::gpio::Pins::take`]).
    pub fn new(tim3: pac::TIM3, tim4: pac::TIM4, pins: OutputPins) -> Self {
        tim3.arr().write(|w| w.arr().set(PWM_PERIOD));
        tim4.arr().write(|w| w.arr().set(PWM_PERIOD));
        // PWM mode 1, the compare register preloaded (taken at the next update).
        tim3.ccmr1_output()
            .write(|w| w.oc1m().pwm_mode1().oc1pe().enabled());
        tim4.ccmr2_output()
            .write(|w| w.oc3m().pwm_mode1().oc3pe().enabled());
        tim3.ccer().write(|w| w.cc1e().set_bit());
        tim4.ccer().write(|w| w.cc3e().set_bit());
        tim3.ccr1().write(|w| w.ccr().set(0));
        tim4.ccr3().write(|w| w.ccr().set(0));
        tim3.cr1().write(|w| w.cen().set_bit());
        tim4.cr1().write(|w| w.cen().set_bit());
        Self { tim3, tim4, pins }
    }

    /// Drives u1 (V) and u2 (N).
    pub fn set(&mut self, u1_v: f32, u2_n: f32) {
        self.tim3
            .ccr1()
            .write(|w| w.ccr().set(duty(u1_v, U1_FULL_SCALE_V)));
        self.tim4
            .ccr3()
            .write(|w| w.ccr().set(duty(u2_n, U2_FULL_SCALE_N)));
        // The HAL's BSRR writes: an atomic set or reset of one pin each.
        self.pins.u1_sign.set_state(PinState::from(u1_v < 0.0));
        self.pins.u2_sign.set_state(PinState::from(u2_n < 0.0));
    }
}

/// Both outputs to zero, whoever owns them: the panic and HardFault handlers' first act.
pub fn force_zero() {
    // SAFETY: single writes of 0 to the two compare registers; a half-done owner's write can
    // only be followed by this one (the handlers never return).
    unsafe {
        core::ptr::write_volatile(U1_CCR_ADDR as *mut u32, 0);
        core::ptr::write_volatile(U2_CCR_ADDR as *mut u32, 0);
    }
}
