//! The pin plan of the STM32F405RG (LQFP64): every pin the board uses, with the peripheral
//! signal and the alternate function it takes. The board code puts its pins in their modes from
//! these constants through the HAL's typed GPIO (`hw/gpio.rs`, which ties each typed pin to
//! its entry and whose alternate-function table refuses at compile time a function the pin
//! lacks); `tests/pin_plan.rs` checks the plan against ST's pin and alternate-function data as
//! the `stm32-metapac` crate ships it, and checks that docs/firmware.md shows this table. Built
//! on the host too (constants only).
//!
//! Why these pins: TIM2 (the control tick) and TIM5 (the clock) are taken, so the two encoders
//! need TIM1 and TIM8; TIM1's CH1/CH2 exist on this package only as PA8/PA9, so the link's
//! USART1 moves to its other pair, PB6/PB7, and u2's PWM from TIM4 CH1 (PB6) to TIM4 CH3 (PB8).

/// One pin's job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PinUse {
    /// What the board does with it (the docs' first column).
    pub role: &'static str,
    /// GPIO port letter (`'A'` for PA6).
    pub port: char,
    /// Pin number in its port (0 to 15).
    pub pin: u8,
    /// The peripheral (as ST and `stm32-metapac` name it), or `"GPIO"` for a plain output.
    pub peripheral: &'static str,
    /// Its signal (`"TX"`, `"CH1"`, `"IN10"`; `"OUT"` for a plain output).
    pub signal: &'static str,
    /// The alternate function number, `None` for an analog input or a plain output.
    pub af: Option<u8>,
    /// Whether every build uses it (`false`: a sensor, used by the `rig` build only).
    pub all_builds: bool,
}

impl PinUse {
    /// The AFR field's value: the alternate function, 0 where there is none.
    pub const fn af_field(&self) -> u8 {
        match self.af {
            Some(n) => n,
            None => 0,
        }
    }
}

/// USART1 TX, the link to the host (2 Mbaud 8N1).
pub const LINK_TX: PinUse = PinUse {
    role: "link TX",
    port: 'B',
    pin: 6,
    peripheral: "USART1",
    signal: "TX",
    af: Some(7),
    all_builds: true,
};
/// USART1 RX.
pub const LINK_RX: PinUse = PinUse {
    role: "link RX",
    port: 'B',
    pin: 7,
    peripheral: "USART1",
    signal: "RX",
    af: Some(7),
    all_builds: true,
};
/// u1 magnitude: TIM3 CH1 PWM (duty = |u1| / 10 V).
pub const U1_PWM: PinUse = PinUse {
    role: "u1 magnitude (amplifier, +-10 V)",
    port: 'A',
    pin: 6,
    peripheral: "TIM3",
    signal: "CH1",
    af: Some(2),
    all_builds: true,
};
/// u1 sign (high: negative).
pub const U1_SIGN: PinUse = PinUse {
    role: "u1 sign",
    port: 'A',
    pin: 7,
    peripheral: "GPIO",
    signal: "OUT",
    af: None,
    all_builds: true,
};
/// u2 magnitude: TIM4 CH3 PWM (duty = |u2| / 1 N).
pub const U2_PWM: PinUse = PinUse {
    role: "u2 magnitude (thruster, +-1 N)",
    port: 'B',
    pin: 8,
    peripheral: "TIM4",
    signal: "CH3",
    af: Some(2),
    all_builds: true,
};
/// u2 sign (high: negative).
pub const U2_SIGN: PinUse = PinUse {
    role: "u2 sign",
    port: 'B',
    pin: 9,
    peripheral: "GPIO",
    signal: "OUT",
    af: None,
    all_builds: true,
};
/// Cart encoder A: TIM8 in encoder mode.
pub const CART_A: PinUse = PinUse {
    role: "cart encoder A",
    port: 'C',
    pin: 6,
    peripheral: "TIM8",
    signal: "CH1",
    af: Some(3),
    all_builds: false,
};
/// Cart encoder B.
pub const CART_B: PinUse = PinUse {
    role: "cart encoder B",
    port: 'C',
    pin: 7,
    peripheral: "TIM8",
    signal: "CH2",
    af: Some(3),
    all_builds: false,
};
/// Pendulum encoder A: TIM1 in encoder mode.
pub const ANGLE_A: PinUse = PinUse {
    role: "pendulum encoder A",
    port: 'A',
    pin: 8,
    peripheral: "TIM1",
    signal: "CH1",
    af: Some(1),
    all_builds: false,
};
/// Pendulum encoder B.
pub const ANGLE_B: PinUse = PinUse {
    role: "pendulum encoder B",
    port: 'A',
    pin: 9,
    peripheral: "TIM1",
    signal: "CH2",
    af: Some(1),
    all_builds: false,
};
/// Tip accelerometer (ADXL335 X output, ratiometric): ADC1 channel 10.
pub const ACCEL: PinUse = PinUse {
    role: "tip accelerometer (ADXL335 X)",
    port: 'C',
    pin: 0,
    peripheral: "ADC1",
    signal: "IN10",
    af: None,
    all_builds: false,
};

/// The whole plan, in the docs' order.
pub const PLAN: [PinUse; 11] = [
    LINK_TX, LINK_RX, U1_PWM, U1_SIGN, U2_PWM, U2_SIGN, CART_A, CART_B, ANGLE_A, ANGLE_B, ACCEL,
];
