//! The STM32F405 board layer: clocks, the link USART, the control timer and the free-running
//! clock, the actuator outputs, the watchdog, the stack meter, and the fatal-event handlers
//! that put the outputs to zero first. The controller and the link protocol are not here: they
//! are `fip_firmware` (`Controller`, `service::Service`), safe and host-tested.
//!
//! What is QEMU-specific (feature `qemu`, netduinoplus2): no RCC/flash set-up (QEMU does not
//! model them: polling HSERDY or PLLRDY never ends), timers clocked at 1 GHz, TIM5 as the
//! instruction meter (with `-icount shift=0` one instruction is 1 ns; DWT is not modelled).
//! On silicon: HSE [`clocks::HSE_HZ`] through the PLL to 168 MHz, 5 flash wait states, APB1
//! 42 MHz (timers 84 MHz), APB2 84 MHz, DWT's cycle counter as the meter.
//!
//! Board hooks (the pins: [`pins`], the STM32F405RG's LQFP64 plan, checked against ST's data):
//! - link: USART1, PB6 TX / PB7 RX (AF7), 2 Mbaud 8N1 (BRR 42 at 84 MHz);
//! - u1 (cart amplifier, +-10 V full scale): TIM3 CH1 PWM on PA6 (duty = |u1| / 10 V), sign on
//!   PA7; u2 (tip thruster): TIM4 CH3 PWM on PB8 (duty = |u2| / [`outputs::U2_FULL_SCALE_N`]),
//!   sign on PB9; zero output = duty 0, which is also the state after reset;
//! - encoders and accelerometer (the `rig` build only, [`sensors`]): TIM8 (cart, PC6/PC7) and
//!   TIM1 (pendulum, PA8/PA9) in encoder mode, ADC1 IN10 (PC0) for the tip accelerometer, read
//!   at the tick in the place of a received sample; the other builds take their samples from
//!   the link;
//! - pins: put in their modes through `stm32f4xx-hal`'s typed GPIO ([`gpio`]), checked against
//!   the plan at compile time;
//! - watchdog: IWDG through the HAL, 56 ms, fed by every control tick (QEMU does not model it:
//!   the writes are ignored there).
#![cfg_attr(target_os = "none", no_std)]

pub mod pins;

#[cfg(target_os = "none")]
pub use hw::*;

#[cfg(target_os = "none")]
mod hw {
    pub mod build;
    pub mod clocks;
    pub mod gpio;
    mod handlers;
    pub mod link;
    pub mod outputs;
    #[cfg(feature = "rig")]
    pub mod sensors;
    // Shared with the mps2-an386 image.
    #[path = "../../../../src/bin/common/stack.rs"]
    pub mod stack;
    pub mod timers;
    pub mod watchdog;
}
