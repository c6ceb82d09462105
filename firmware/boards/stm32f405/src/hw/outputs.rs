//! The actuator outputs (board hook): u1 as TIM3 CH1 PWM on PA6 with its sign on PA7, u2 as TIM4
//! CH1 PWM on PB6 with its sign on PB7. Duty = |u| / full scale, clipped at 100 %; zero output
//! is duty 0 (the reset state). [`force_zero`] needs no ownership: the fatal handlers call it.

use stm32f4::stm32f405 as pac;

/// PWM period in timer clocks (20 kHz at 84 MHz).
pub const PWM_PERIOD: u16 = 4200;
/// u1 full scale (V): the amplifier's +-10 V input.
pub const U1_FULL_SCALE_V: f32 = 10.0;
/// u2 full scale (N).
pub const U2_FULL_SCALE_N: f32 = 1.0;

/// Address of TIM3's CCR1 (u1 magnitude): the QEMU monitor reads it with `xp /1wx`.
pub const U1_CCR_ADDR: u32 = 0x4000_0434;
/// Address of TIM4's CCR1 (u2 magnitude).
pub const U2_CCR_ADDR: u32 = 0x4000_0834;

/// The two outputs, owned.
pub struct Outputs {
    tim3: pac::TIM3,
    tim4: pac::TIM4,
}

fn duty(u: f32, full_scale: f32) -> u16 {
    // `as` saturates (NaN gives 0): no panic path.
    let d = (u.abs() / full_scale * PWM_PERIOD as f32) as u32;
    d.min(PWM_PERIOD as u32) as u16
}

impl Outputs {
    /// PWM mode 1 on channel 1 of both timers, at zero.
    pub fn new(tim3: pac::TIM3, tim4: pac::TIM4, gpioa: &pac::GPIOA, gpiob: &pac::GPIOB) -> Self {
        // SAFETY (bits): PA6 AF2 (TIM3_CH1), PA7 output; PB6 AF2 (TIM4_CH1), PB7 output.
        gpioa
            .afrl()
            .modify(|r, w| unsafe { w.bits((r.bits() & !(0xF << 24)) | (2 << 24)) });
        gpioa
            .moder()
            .modify(|r, w| unsafe { w.bits((r.bits() & !(0xF << 12)) | (0b0110 << 12)) });
        gpiob
            .afrl()
            .modify(|r, w| unsafe { w.bits((r.bits() & !(0xF << 24)) | (2 << 24)) });
        gpiob
            .moder()
            .modify(|r, w| unsafe { w.bits((r.bits() & !(0xF << 12)) | (0b0110 << 12)) });
        tim3.arr().write(|w| w.arr().set(PWM_PERIOD));
        tim4.arr().write(|w| w.arr().set(PWM_PERIOD));
        // SAFETY (bits): OC1M = 0b110 (PWM mode 1), OC1PE (preload).
        tim3.ccmr1_output()
            .write(|w| unsafe { w.bits(0b110 << 4 | 1 << 3) });
        tim4.ccmr1_output()
            .write(|w| unsafe { w.bits(0b110 << 4 | 1 << 3) });
        tim3.ccer().write(|w| w.cc1e().set_bit());
        tim4.ccer().write(|w| w.cc1e().set_bit());
        tim3.ccr1().write(|w| w.ccr().set(0));
        tim4.ccr1().write(|w| w.ccr().set(0));
        tim3.cr1().write(|w| w.cen().set_bit());
        tim4.cr1().write(|w| w.cen().set_bit());
        Self { tim3, tim4 }
    }

    /// Drives u1 (V) and u2 (N).
    pub fn set(&mut self, u1_v: f32, u2_n: f32) {
        self.tim3
            .ccr1()
            .write(|w| w.ccr().set(duty(u1_v, U1_FULL_SCALE_V)));
        self.tim4
            .ccr1()
            .write(|w| w.ccr().set(duty(u2_n, U2_FULL_SCALE_N)));
        // SAFETY: GPIO BSRR writes are atomic set/reset of one pin each.
        let (a, b) = unsafe { (&*pac::GPIOA::ptr(), &*pac::GPIOB::ptr()) };
        a.bsrr()
            .write(|w| unsafe { w.bits(if u1_v < 0.0 { 1 << 7 } else { 1 << (7 + 16) }) });
        b.bsrr()
            .write(|w| unsafe { w.bits(if u2_n < 0.0 { 1 << 7 } else { 1 << (7 + 16) }) });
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
