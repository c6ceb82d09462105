//! Property-based fuzzing of the controller's input guard and settings (`fip_firmware`), through
//! its public API (`Controller::step`, `missing_sample`, `configure`, `set_mode`):
//!
//! - samples with NaN, infinities, 1e30, subnormals, signed zeros and random bits in any field,
//!   time jumps forward and back, repeats of seq or time, random sequence numbers, lost periods;
//! - settings frames with any limits (NaN, inf, 0, negative, subnormal, huge), any tolerance,
//!   hold limit, observer code and flags, applied between samples; mode switches.
//!
//! Never a panic; every command's u1 and u2 finite and within the limits in force when it was
//! made; every telemetry value finite; a refused configuration leaves the one in force; an
//! accepted one reads back through the wire form unchanged.
//!
//! Cases per property: `PROPTEST_CASES` (default 10,000); failures are kept in
//! `tests/proptest-regressions/fuzz_controller.txt`.

use fip_firmware::settings::{config_from_settings, settings_of, validate};
use fip_firmware::{ActuatorCommand, Controller, ControllerMode, SensorSample};
use fip_shared::frame::ControllerSettings;
use fip_tests::fuzz::{config, uniform_f32};
use proptest::prelude::*;

/// An f32 of the kinds that break arithmetic, or an ordinary one of about `scale`.
fn nasty(scale: f32) -> BoxedStrategy<f32> {
    prop_oneof![
        6 => uniform_f32(-1.0, 1.0).prop_map(move |v| v * scale),
        1 => Just(f32::NAN),
        1 => any::<u32>().prop_map(|b| f32::from_bits(b | 0x7F80_0001)), // NaN payloads
        1 => prop_oneof![Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
        1 => prop_oneof![Just(1e30f32), Just(-1e30f32), Just(f32::MAX), Just(f32::MIN)],
        1 => (1u32..0x0080_0000, any::<bool>())
            .prop_map(|(m, neg)| f32::from_bits(m | if neg { 1 << 31 } else { 0 })), // subnormals
        1 => prop_oneof![Just(0.0f32), Just(-0.0f32), Just(f32::MIN_POSITIVE)],
        1 => any::<u32>().prop_map(f32::from_bits),
    ]
    .boxed()
}

/// What happens before a step.
#[derive(Clone, Debug)]
enum Event {
    /// A sample, its seq and time derived from the previous one as `Timing` says.
    Sample {
        timing: Timing,
        y: [f32; 3],
        setpoint: f32,
    },
    /// A period without a sample (free-running target).
    Missing,
    /// A settings frame.
    Configure(ControllerSettings),
    /// A mode switch.
    Mode(ControllerMode),
}

#[derive(Clone, Debug)]
enum Timing {
    /// Next on the grid.
    Next,
    /// `n` periods on (frames lost).
    Lost(u32),
    /// Same seq, same time.
    Repeat,
    /// Next seq, time off the grid by `dt_us`.
    Off(i64),
    /// Anything at all.
    Random(u32, u64),
}

fn timing() -> BoxedStrategy<Timing> {
    prop_oneof![
        12 => Just(Timing::Next),
        2 => (1u32..400).prop_map(Timing::Lost),
        2 => Just(Timing::Repeat),
        2 => prop_oneof![-5_000i64..5_000, any::<i64>()].prop_map(Timing::Off),
        1 => (any::<u32>(), any::<u64>()).prop_map(|(s, t)| Timing::Random(s, t)),
    ]
    .boxed()
}

fn settings() -> BoxedStrategy<ControllerSettings> {
    let limit = |typical: f32| {
        prop_oneof![
            4 => Just(typical),
            2 => uniform_f32(0.01, 10.0).prop_map(move |f| f * typical),
            3 => nasty(typical),
        ]
    };
    (
        (
            limit(10.0),
            limit(1.0),
            limit(1.0),
            limit(1.6),
            limit(5000.0),
        ),
        prop_oneof![4 => 0u64..1000, 1 => any::<u64>()],
        prop_oneof![4 => 0u32..300, 1 => any::<u32>()],
        prop_oneof![4 => 0u32..2, 1 => any::<u32>()],
        prop_oneof![4 => 0u32..8, 1 => any::<u32>()],
    )
        .prop_map(
            |((u1, u2, y1, y2, y3), tol, hold, observer, flags)| ControllerSettings {
                u1_max_v: u1,
                u2_max_n: u2,
                observer,
                y1_max_m: y1,
                y2_max_rad: y2,
                y3_max_m_s2: y3,
                time_tolerance_us: tol,
                hold_limit: hold,
                flags,
            },
        )
        .boxed()
}

fn event() -> BoxedStrategy<Event> {
    prop_oneof![
        20 => (timing(), nasty(0.2), nasty(0.3), nasty(20.0), prop_oneof![8 => Just(0.0f32), 1 => nasty(0.2)])
            .prop_map(|(timing, y1, y2, y3, setpoint)| Event::Sample { timing, y: [y1, y2, y3], setpoint }),
        2 => Just(Event::Missing),
        1 => settings().prop_map(Event::Configure),
        1 => prop::sample::select(ControllerMode::ALL.to_vec()).prop_map(Event::Mode),
    ]
    .boxed()
}

/// Checks one command against the limits in force.
fn check(
    c: &ActuatorCommand,
    ctrl: &Controller,
    what: impl Fn() -> String,
) -> Result<(), TestCaseError> {
    let cfg = ctrl.config();
    prop_assert!(
        c.u1_v.is_finite() && c.u1_v.abs() <= cfg.u1_max_v,
        "{}: u1 {} with |u1| <= {}",
        what(),
        c.u1_v,
        cfg.u1_max_v
    );
    prop_assert!(
        c.u2_n.is_finite() && c.u2_n.abs() <= cfg.u2_max_n,
        "{}: u2 {} with |u2| <= {}",
        what(),
        c.u2_n,
        cfg.u2_max_n
    );
    let t = &c.telemetry;
    for (name, v) in [
        ("x_ref_m", t.x_ref_m),
        ("theta_ref_rad", t.theta_ref_rad),
        ("y3_ref_m_s2", t.y3_ref_m_s2),
        ("u_ad1", t.u_ad1),
        ("u_ad2", t.u_ad2),
        ("norm_m", t.norm_m),
        ("norm_n", t.norm_n),
    ] {
        prop_assert!(v.is_finite(), "{}: telemetry {} = {}", what(), name, v);
    }
    Ok(())
}

fn run(
    mode: ControllerMode,
    initial: ControllerSettings,
    events: &[Event],
) -> Result<(), TestCaseError> {
    let mut ctrl = Controller::new(mode);
    let mut events = events.to_vec();
    events.insert(0, Event::Configure(initial));
    let (mut seq, mut t_us) = (0u32, 0u64);
    for (k, e) in events.iter().enumerate() {
        match e {
            Event::Sample {
                timing,
                y,
                setpoint,
            } => {
                match *timing {
                    Timing::Next => (seq, t_us) = (seq.wrapping_add(1), t_us.wrapping_add(2000)),
                    Timing::Lost(n) => {
                        seq = seq.wrapping_add(n + 1);
                        t_us = t_us.wrapping_add(2000 * u64::from(n + 1));
                    }
                    Timing::Repeat => {}
                    Timing::Off(dt) => {
                        seq = seq.wrapping_add(1);
                        t_us = t_us.wrapping_add(2000).wrapping_add_signed(dt);
                    }
                    Timing::Random(s, t) => (seq, t_us) = (s, t),
                }
                let s = SensorSample {
                    seq,
                    t_us,
                    y1_m: y[0],
                    y2_rad: y[1],
                    y3_m_s2: y[2],
                    cart_setpoint_m: *setpoint,
                    ..Default::default()
                };
                let c = ctrl.step(&s);
                check(&c, &ctrl, || format!("event {k}: step of {s:?}"))?;
            }
            Event::Missing => {
                let c = ctrl.missing_sample();
                check(&c, &ctrl, || format!("event {k}: missing sample"))?;
            }
            Event::Configure(s) => {
                let before = *ctrl.config();
                match ctrl.configure(s) {
                    Ok(()) => {
                        let now = *ctrl.config();
                        prop_assert_eq!(validate(&now), Ok(()));
                        prop_assert_eq!(config_from_settings(&settings_of(&now)), Ok(now));
                        prop_assert_eq!(settings_of(&now), *s);
                    }
                    Err(e) => {
                        prop_assert_eq!(*ctrl.config(), before, "refused ({:?}) yet changed", e);
                        prop_assert_eq!(config_from_settings(s).err(), Some(e));
                    }
                }
            }
            Event::Mode(m) => ctrl.set_mode(*m),
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config("fuzz_controller"))]

    #[test]
    fn any_samples_and_settings_give_finite_commands_within_the_limits(
        mode in prop::sample::select(ControllerMode::ALL.to_vec()),
        initial in settings(),
        events in prop::collection::vec(event(), 1..60),
    ) {
        run(mode, initial, &events)?;
    }
}

/// Found by the property above (kept in tests/proptest-regressions/fuzz_controller.txt too): a
/// command made under |u1| <= 1000 V, held over a refused sample after a configuration lowered
/// the limit to 10 V, went out at 54 V. The held command now obeys the limits in force.
#[test]
fn a_command_held_after_the_limits_were_lowered_obeys_the_new_ones() {
    let wide = ControllerSettings {
        u1_max_v: 1000.0,
        u2_max_n: 1000.0,
        ..settings_of(&fip_firmware::Config::default())
    };
    let narrow = ControllerSettings {
        u1_max_v: 10.0,
        u2_max_n: 1.0,
        hold_limit: 1,
        ..wide
    };
    let mut c = Controller::new(ControllerMode::Lqg);
    c.configure(&wide).unwrap();
    let s = |seq: u32, y2: f32, y3: f32| SensorSample {
        seq,
        t_us: u64::from(seq) * 2000,
        y2_rad: y2,
        y3_m_s2: y3,
        ..Default::default()
    };
    let first = c.step(&s(1, 0.289, 0.0));
    assert!(
        first.u1_v.abs() > 10.0,
        "the case needs a large first command: {first:?}"
    );
    c.configure(&narrow).unwrap();
    // Out of range (|y3| > 5000): refused, the last command held.
    let held = c.step(&s(2, 0.0, 5000.0005));
    assert_eq!(held.status, fip_shared::status::SAFE_HOLD);
    assert_eq!(held.u1_v, 10.0f32.copysign(first.u1_v), "{held:?}");
}

/// Found by the property above too: a configuration with an angle range of 3.4e38 rad was
/// accepted, and a sample at that angle made the reference model's y3 infinite. The guard's
/// ranges are now bounded (`settings::MAX_RANGE`), so no configuration switches the range
/// check off.
#[test]
fn a_range_that_would_switch_the_check_off_is_refused() {
    use fip_firmware::settings::MAX_RANGE;
    let base = settings_of(&fip_firmware::Config::default());
    let mut c = Controller::new(ControllerMode::Lqg);
    for (i, wide) in [
        ControllerSettings {
            y1_max_m: MAX_RANGE[0] * 1.01,
            ..base
        },
        ControllerSettings {
            y2_max_rad: f32::MAX,
            ..base
        },
        ControllerSettings {
            y3_max_m_s2: 1e30,
            ..base
        },
    ]
    .iter()
    .enumerate()
    {
        assert!(c.configure(wide).is_err(), "range {i} accepted: {wide:?}");
    }
    let widest = ControllerSettings {
        y1_max_m: MAX_RANGE[0],
        y2_max_rad: MAX_RANGE[1],
        y3_max_m_s2: MAX_RANGE[2],
        ..base
    };
    c.configure(&widest).unwrap();
    let s = SensorSample {
        seq: 1,
        t_us: 2000,
        y2_rad: MAX_RANGE[1],
        y3_m_s2: MAX_RANGE[2],
        ..Default::default()
    };
    let cmd = c.step(&s);
    assert!(
        cmd.u1_v.is_finite() && cmd.telemetry.y3_ref_m_s2.is_finite(),
        "{cmd:?}"
    );
}
