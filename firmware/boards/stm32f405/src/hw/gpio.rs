//! The board's pins in their modes, through `stm32f4xx-hal`'s typed GPIO, as the pin plan
//! ([`crate::pins`]) says: [`Pins::take`] splits each port once (the HAL enables and resets
//! it) and turns each planned pin into its alternate function (the number from the plan), its
//! analog input or its push-pull output. The drivers take the typed pins they need, so a pin
//! that was not put in its mode cannot be handed to one.
//!
//! Three checks hold the pins to the plan: the HAL's own alternate-function table (`IntoAf`)
//! refuses at compile time a pin that lacks the function the plan gives it; the `const`
//! assertions below tie each typed pin (port and number) to its plan entry; and
//! `tests/pin_plan.rs` checks the plan against ST's data (`stm32-metapac`). QEMU's
//! netduinoplus2 does not model the GPIO mux: there the writes are ignored.

use crate::pins::{self, PinUse};
use stm32f4::stm32f405 as pac;
use stm32f4xx_hal::gpio::{self, Alternate, GpioExt, Output, PushPull};

/// Whether plan entry `plan` is pin `n` of port `port`.
const fn is(plan: PinUse, port: char, n: u8) -> bool {
    plan.port == port && plan.pin == n
}

const _: () = assert!(is(pins::LINK_TX, 'B', 6) && is(pins::LINK_RX, 'B', 7));
const _: () = assert!(is(pins::U1_PWM, 'A', 6) && is(pins::U1_SIGN, 'A', 7));
const _: () = assert!(is(pins::U2_PWM, 'B', 8) && is(pins::U2_SIGN, 'B', 9));
const _: () = assert!(is(pins::CART_A, 'C', 6) && is(pins::CART_B, 'C', 7));
const _: () = assert!(is(pins::ANGLE_A, 'A', 8) && is(pins::ANGLE_B, 'A', 9));
const _: () = assert!(is(pins::ACCEL, 'C', 0));

/// The alternate function of a plan entry (0 for one without: the plan's own test refuses that
/// for an AF pin).
const fn af(plan: PinUse) -> u8 {
    plan.af_field()
}

/// USART1's pins.
pub struct LinkPins {
    /// TX, [`pins::LINK_TX`].
    pub tx: gpio::PB6<Alternate<{ af(pins::LINK_TX) }>>,
    /// RX, [`pins::LINK_RX`].
    pub rx: gpio::PB7<Alternate<{ af(pins::LINK_RX) }>>,
}

/// The actuator outputs' pins.
pub struct OutputPins {
    /// u1 magnitude, TIM3 CH1 ([`pins::U1_PWM`]).
    pub u1_pwm: gpio::PA6<Alternate<{ af(pins::U1_PWM) }>>,
    /// u1 sign ([`pins::U1_SIGN`]).
    pub u1_sign: gpio::PA7<Output<PushPull>>,
    /// u2 magnitude, TIM4 CH3 ([`pins::U2_PWM`]).
    pub u2_pwm: gpio::PB8<Alternate<{ af(pins::U2_PWM) }>>,
    /// u2 sign ([`pins::U2_SIGN`]).
    pub u2_sign: gpio::PB9<Output<PushPull>>,
}

/// The rig build's sensor pins.
#[cfg(feature = "rig")]
pub struct SensorPins {
    /// Cart encoder A and B, TIM8 CH1/CH2 ([`pins::CART_A`], [`pins::CART_B`]).
    pub cart: (
        gpio::PC6<Alternate<{ af(pins::CART_A) }>>,
        gpio::PC7<Alternate<{ af(pins::CART_B) }>>,
    ),
    /// Pendulum encoder A and B, TIM1 CH1/CH2 ([`pins::ANGLE_A`], [`pins::ANGLE_B`]).
    pub angle: (
        gpio::PA8<Alternate<{ af(pins::ANGLE_A) }>>,
        gpio::PA9<Alternate<{ af(pins::ANGLE_B) }>>,
    ),
    /// The accelerometer, ADC1 IN10 ([`pins::ACCEL`]).
    pub accel: gpio::PC0<gpio::Analog>,
}

/// Every pin of the plan, in its mode.
pub struct Pins {
    /// The link's.
    pub link: LinkPins,
    /// The outputs'.
    pub outputs: OutputPins,
    /// The sensors' (the `rig` build).
    #[cfg(feature = "rig")]
    pub sensors: SensorPins,
}

impl Pins {
    /// Splits the ports the plan uses and puts each planned pin in its mode; the sign outputs
    /// start low (positive) and the PWM pins at the timers' reset state (duty 0).
    pub fn take(
        gpioa: pac::GPIOA,
        gpiob: pac::GPIOB,
        gpioc: pac::GPIOC,
        rcc: &mut pac::RCC,
    ) -> Self {
        let a = gpioa.split(rcc);
        let b = gpiob.split(rcc);
        #[cfg(feature = "rig")]
        let c = gpioc.split(rcc);
        #[cfg(not(feature = "rig"))]
        let _ = gpioc;
        Self {
            link: LinkPins {
                tx: b.pb6.into_alternate(),
                rx: b.pb7.into_alternate(),
            },
            outputs: OutputPins {
                u1_pwm: a.pa6.into_alternate(),
                u1_sign: a.pa7.into_push_pull_output(),
                u2_pwm: b.pb8.into_alternate(),
                u2_sign: b.pb9.into_push_pull_output(),
            },
            #[cfg(feature = "rig")]
            sensors: SensorPins {
                cart: (c.pc6.into_alternate(), c.pc7.into_alternate()),
                angle: (a.pa8.into_alternate(), a.pa9.into_alternate()),
                accel: c.pc0.into_analog(),
            },
        }
    }
}
