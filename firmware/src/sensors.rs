//! Where a period's sample comes from ([`SensorSource`]) and the conversions of a board's own
//! sensor readings into a [`SensorSample`] in the simulator's units and resolutions
//! (host-sim's `plant/sensors.rs` and `params/nominal.toml`).
//!
//! Two sources: [`LinkSamples`], the sample the host sent over the link (PIL, HIL: the plant is
//! simulated), and [`HardwareSamples`], the sample the board reads from its encoders and its
//! accelerometer at the control tick (a rig; the host only configures the board and logs).
//!
//! - Encoders (IP02 resolutions, quadrature counted x4): the cart at [`CART_M_PER_COUNT`], the
//!   pendulum at [`ANGLE_RAD_PER_COUNT`] (4096 counts a revolution). A count n becomes
//!   `(n as f64 * step) as f32`: the very f32 the simulator's quantised encoder gives for a
//!   position on count n (`quantize(x, step)` = n x step in f64, then rounded to f32), so a
//!   sample in counts and a sample in metres are the same bits.
//! - Accelerometer: an Analog Devices ADXL335 on the tip, its X axis along the tip normal b2,
//!   powered from the ADC's 3.3 V reference: ratiometric, 0 g at half the supply and VS / 10
//!   per g, so one LSB of the 12-bit ADC is 10 / 4096 g (2.44 mg, [`ACCEL_M_S2_PER_LSB`])
//!   whatever the supply. Range +-3 g guaranteed (+-3.6 g typical) of the ADC's +-5 g; noise
//!   150 ug/sqrt(Hz) on X, about 2.4 mg (0.023 m/s^2) rms over a 250 Hz bandwidth (the
//!   simulator's `sensors.accel_noise_m_s2` to reproduce it). The simulator has no accelerometer
//!   quantisation: the board adds the ADC's 2.44 mg step.

use crate::SensorSample;

/// Cart encoder: metres per count (`sensors.cart_m_per_count` of the nominal parameters).
pub const CART_M_PER_COUNT: f64 = 22.7485e-6;
/// Pendulum encoder: radians per count, 2 pi / 4096 (`sensors.angle_rad_per_count`).
pub const ANGLE_RAD_PER_COUNT: f64 = 0.0015339807878856412;
/// ADC counts of 0 g (half of the 12-bit range: ratiometric).
pub const ACCEL_ZERO_LSB: u16 = 2048;
/// g per ADC count: (VS / 4096) / (VS / 10 per g).
pub const ACCEL_G_PER_LSB: f64 = 10.0 / 4096.0;
/// Standard gravity (m/s^2).
pub const G_M_S2: f64 = 9.806_65;
/// m/s^2 per ADC count (0.0239 m/s^2).
pub const ACCEL_M_S2_PER_LSB: f32 = (ACCEL_G_PER_LSB * G_M_S2) as f32;

/// The cart position of encoder count `n` (m), as the simulator's quantised encoder gives it.
pub fn cart_m(n: i32) -> f32 {
    (f64::from(n) * CART_M_PER_COUNT) as f32
}

/// The pendulum angle of encoder count `n` (rad), as the simulator's quantised encoder gives it.
pub fn angle_rad(n: i32) -> f32 {
    (f64::from(n) * ANGLE_RAD_PER_COUNT) as f32
}

/// The tip acceleration of ADC reading `raw` (m/s^2; 12-bit, higher bits ignored).
pub fn accel_m_s2(raw: u16) -> f32 {
    (f32::from(raw & 0x0FFF) - f32::from(ACCEL_ZERO_LSB)) * ACCEL_M_S2_PER_LSB
}

/// What a board's sensors read at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RawReading {
    /// Cart encoder, counts from its zero at start.
    pub cart_counts: i32,
    /// Pendulum encoder, counts from its zero at start (the pendulum upright).
    pub angle_counts: i32,
    /// Accelerometer, ADC counts.
    pub accel_raw: u16,
}

impl RawReading {
    /// The sample of period `seq` at `t_us` this reading gives (no set-point: the board
    /// regulates to 0).
    pub fn sample(&self, seq: u32, t_us: u64) -> SensorSample {
        SensorSample {
            seq,
            t_us,
            y1_m: cart_m(self.cart_counts),
            y2_rad: angle_rad(self.angle_counts),
            y3_m_s2: accel_m_s2(self.accel_raw),
            ..SensorSample::default()
        }
    }
}

/// A 16-bit hardware encoder counter (a timer's CNT in encoder mode) extended to a signed
/// count from its zero: each reading adds the wrapped difference from the one before, which is
/// right while the counter moves less than 32,768 counts between two readings (at one reading a
/// period: 8 pendulum revolutions or 0.75 m of cart travel in 2 ms, far beyond the rig).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EncoderCount {
    last_raw: u16,
    count: i32,
}

impl EncoderCount {
    /// Zero at the counter's value `raw`.
    pub fn zeroed_at(raw: u16) -> Self {
        Self {
            last_raw: raw,
            count: 0,
        }
    }

    /// The count at the counter's value `raw`.
    pub fn update(&mut self, raw: u16) -> i32 {
        // Two's complement: the wrapped difference read as i16 is the signed step.
        let step = raw.wrapping_sub(self.last_raw) as i16;
        self.last_raw = raw;
        self.count = self.count.wrapping_add(i32::from(step));
        self.count
    }
}

/// Where the sample of a period comes from.
pub trait SensorSource {
    /// The sample for period `seq` (taken at `t_us`), if there is a new one.
    fn sample(&mut self, seq: u32, t_us: u64) -> Option<SensorSample>;
    /// A new run starts (its first sample is `seq` 0): a source with encoders zeroes them
    /// here, with the pendulum held upright and the cart at its centre.
    fn start(&mut self) {}
}

/// The samples the host sends over the link: the newest one received, taken once.
#[derive(Clone, Copy, Debug, Default)]
pub struct LinkSamples {
    newest: Option<SensorSample>,
}

impl LinkSamples {
    /// A sample arrived (it replaces one not yet taken).
    pub fn offer(&mut self, s: SensorSample) {
        self.newest = Some(s);
    }

    /// Whether a sample waits.
    pub fn is_waiting(&self) -> bool {
        self.newest.is_some()
    }

    /// Forgets a waiting sample (a new run).
    pub fn clear(&mut self) {
        self.newest = None;
    }
}

impl SensorSource for LinkSamples {
    /// The newest received sample, whatever `seq` and `t_us` (the host numbers it).
    fn sample(&mut self, _seq: u32, _t_us: u64) -> Option<SensorSample> {
        self.newest.take()
    }
}

/// A board's sensors, read at the tick.
pub trait ReadSensors {
    /// Reads the encoders and the accelerometer now.
    fn read(&mut self) -> RawReading;
    /// Takes the encoders' present positions as their zero.
    fn zero(&mut self);
}

/// The samples a board reads from its own sensors ([`ReadSensors`]): one every period.
pub struct HardwareSamples<R: ReadSensors> {
    sensors: R,
}

impl<R: ReadSensors> HardwareSamples<R> {
    /// Samples from `sensors`.
    pub fn new(sensors: R) -> Self {
        Self { sensors }
    }

    /// The sensors read.
    pub fn sensors(&self) -> &R {
        &self.sensors
    }
}

impl<R: ReadSensors> SensorSource for HardwareSamples<R> {
    fn sample(&mut self, seq: u32, t_us: u64) -> Option<SensorSample> {
        Some(self.sensors.read().sample(seq, t_us))
    }

    fn start(&mut self) {
        self.sensors.zero();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_accelerometer_scale_is_the_parts_ratiometric_one() {
        // 2.44 mg a count: 0 g at mid-scale, +1 g 409.6 counts above it.
        assert_eq!(accel_m_s2(ACCEL_ZERO_LSB), 0.0);
        let one_g = accel_m_s2(ACCEL_ZERO_LSB + 410);
        assert!((one_g - 9.806_65).abs() < 0.024, "{one_g}");
        assert!((accel_m_s2(0) + 5.0 * 9.806_65).abs() < 1e-3);
        assert!((ACCEL_M_S2_PER_LSB - 0.023_942_017).abs() < 1e-8);
        // Bits above the 12-bit result are ignored.
        assert_eq!(accel_m_s2(0xF000 | 2048), 0.0);
    }

    #[test]
    fn the_encoders_give_the_simulators_resolutions() {
        assert_eq!(angle_rad(4096), core::f32::consts::TAU);
        assert_eq!(angle_rad(-1024), -core::f32::consts::FRAC_PI_2);
        // The 0.814 m track in counts fits an i16 with room to spare.
        assert!(0.407 / CART_M_PER_COUNT < f64::from(i16::MAX));
        assert_eq!(cart_m(0), 0.0);
    }

    struct Fixed(RawReading);
    impl ReadSensors for Fixed {
        fn read(&mut self) -> RawReading {
            self.0
        }
        fn zero(&mut self) {}
    }

    #[test]
    fn an_encoder_count_follows_the_counter_across_its_wrap_both_ways() {
        let mut e = EncoderCount::zeroed_at(65_530);
        assert_eq!(e.update(65_530), 0);
        // Up through the wrap: 65,530 -> 4 is 10 counts.
        assert_eq!(e.update(4), 10);
        assert_eq!(e.update(1_004), 1_010);
        // Down through it again and below the zero.
        assert_eq!(e.update(65_000), 1_010 - 1_004 - 536);
        // Many revolutions in small steps: the count keeps growing past 16 bits.
        let mut e = EncoderCount::zeroed_at(0);
        let mut raw = 0u16;
        for _ in 0..100 {
            raw = raw.wrapping_add(30_000);
            e.update(raw);
        }
        assert_eq!(e.update(raw), 3_000_000);
        // The largest step read as a step: 32,767 either way.
        let mut e = EncoderCount::zeroed_at(0);
        assert_eq!(e.update(32_767), 32_767);
        let mut e = EncoderCount::zeroed_at(0);
        assert_eq!(e.update(32_769), -32_767);
    }

    #[test]
    fn both_sources_give_a_sample_and_the_link_gives_each_once() {
        let mut link = LinkSamples::default();
        assert_eq!(link.sample(0, 0), None);
        let s = SensorSample {
            seq: 9,
            y2_rad: 0.1,
            ..Default::default()
        };
        link.offer(s);
        assert!(link.is_waiting());
        assert_eq!(link.sample(1, 2), Some(s));
        assert_eq!(link.sample(1, 2), None);
        let raw = RawReading {
            cart_counts: -100,
            angle_counts: 12,
            accel_raw: 2048 + 7,
        };
        let mut hw = HardwareSamples::new(Fixed(raw));
        let got = hw.sample(3, 6_000).unwrap();
        assert_eq!((got.seq, got.t_us), (3, 6_000));
        assert_eq!(got.y1_m, cart_m(-100));
        assert_eq!(got.y2_rad, angle_rad(12));
        assert_eq!(got.y3_m_s2, 7.0 * ACCEL_M_S2_PER_LSB);
        assert_eq!(hw.sample(4, 8_000).unwrap().seq, 4, "one every period");
    }
}
