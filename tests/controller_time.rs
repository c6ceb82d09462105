//! The controller's time logic (issue: samples checked against the period grid): one late
//! sample, one lost frame, a 20 ms gap and a 1 s gap, open loop on synthetic samples and closed
//! loop on the nonlinear flexible plant; and the settings that must be refused.

use fip_firmware::settings::{Limit, SettingsError};
use fip_firmware::{Config, Controller, ControllerMode};
use fip_host_sim::params::Params;
use fip_host_sim::plant::{Plant, PlantKind};
use fip_shared::frame::ControllerSettings;
use fip_shared::{status, ActuatorCommand};
use fip_tests::sine_sample as sample;

fn held(c: &ActuatorCommand) -> bool {
    c.status & status::SAFE_HOLD != 0
}

/// One late sample: exactly one refusal (held), and the next sample, on the grid, is taken.
#[test]
fn one_late_sample_costs_one_refusal() {
    for mode in ControllerMode::ALL {
        let mut c = Controller::new(mode);
        let out: Vec<_> = (0..600)
            .map(|k| {
                let mut s = sample(k);
                if k == 300 {
                    s.t_us += 1200; // 1.2 ms late, past the 0.5 ms tolerance
                }
                c.step(&s)
            })
            .collect();
        assert!(held(&out[300]), "{mode:?}");
        assert_eq!(
            (out[300].u1_v, out[300].u2_n),
            (out[299].u1_v, out[299].u2_n)
        );
        assert!(
            out[301..].iter().all(|o| !held(o)),
            "{mode:?}: a second refusal"
        );
        let f = out[599].telemetry.faults;
        assert_eq!((f.time_jump, f.total()), (1, 1), "{mode:?}");
    }
}

/// One lost frame: no refusal at all, and the output comes back to the run that lost nothing
/// (the estimators coasted over the missing period; the closed-loop effect is measured in
/// `coasting_over_lost_periods_measures_better_than_skipping_them`).
#[test]
fn one_lost_frame_is_no_fault() {
    for mode in ControllerMode::ALL {
        let (mut clean, mut lossy) = (Controller::new(mode), Controller::new(mode));
        let (mut a, mut b) = (ActuatorCommand::default(), ActuatorCommand::default());
        for k in 0..1500 {
            a = clean.step(&sample(k));
            if k == 300 {
                continue;
            }
            b = lossy.step(&sample(k));
            assert!(!held(&b), "{mode:?} at {k}");
        }
        assert_eq!(b.telemetry.faults.total(), 0);
        let d = (a.u1_v - b.u1_v).abs();
        assert!(
            d < 0.01 * a.u1_v.abs() + 1e-3,
            "{mode:?}: {} vs {}",
            a.u1_v,
            b.u1_v
        );
    }
}

/// A 20 ms gap (10 periods, within the 25-period hold): accepted without a refusal, the
/// estimators coast; a 1 s gap: accepted, and the estimators restart from the measurement
/// exactly like a fresh controller's (u_ad aside: the network keeps its weights).
#[test]
fn gaps_of_20_ms_and_1_s() {
    let gap = |periods: u32| {
        let mut c = Controller::new(ControllerMode::Coordinated);
        for k in 0..300 {
            c.step(&sample(k));
        }
        let s = sample(300 + periods);
        (
            c.step(&s),
            Controller::new(ControllerMode::Decentralized).step(&s),
        )
    };
    let (after_20ms, fresh) = gap(10);
    assert!(!held(&after_20ms));
    assert_eq!(after_20ms.telemetry.faults.total(), 0);
    assert!(
        (after_20ms.u1_v + after_20ms.telemetry.u_ad1 - fresh.u1_v).abs() > 1e-3,
        "a 20 ms gap must not restart the estimators"
    );
    let (after_1s, fresh) = gap(500);
    assert!(!held(&after_1s));
    assert_eq!(after_1s.telemetry.faults.total(), 0);
    assert!((after_1s.u1_v + after_1s.telemetry.u_ad1 - fresh.u1_v).abs() < 1e-4);
}

/// The closed loop on the nonlinear flexible plant from 10 degrees, coordinated, with frames
/// lost for `lost` periods from t = 1 s (the plant holds the last command, as its ZOH does):
/// the rms of the angle's deviation from the loss-free run over 1-3 s, with and without coasting.
fn deviation_after_loss(lost: u32, coast: bool) -> f64 {
    let params = Params::nominal();
    let cfg = Config {
        coast_unmeasured: coast,
        ..Config::default()
    };
    let run = |drop: bool| -> Vec<f64> {
        let mut plant = Plant::new(&params, PlantKind::Flexible).unwrap();
        plant.reset(10f64.to_radians());
        let mut c = Controller::with_config(ControllerMode::Coordinated, cfg);
        let mut theta = Vec::new();
        let mut u = (0.0, 0.0);
        for k in 0..1500u32 {
            let s = plant.sample(k);
            if !(drop && (500..500 + lost).contains(&k)) {
                let cmd = c.step(&s);
                u = (cmd.u1_v as f64, cmd.u2_n as f64);
            }
            plant.apply(u.0, u.1);
            theta.push(plant.observe().theta_rad);
            plant.advance();
        }
        theta
    };
    let (clean, lossy) = (run(false), run(true));
    let window = 500..1500;
    let n = window.len() as f64;
    (window.map(|k| (clean[k] - lossy[k]).powi(2)).sum::<f64>() / n).sqrt()
}

#[test]
fn coasting_over_lost_periods_measures_better_than_skipping_them() {
    for lost in [1, 5, 10] {
        let (coast, skip) = (
            deviation_after_loss(lost, true),
            deviation_after_loss(lost, false),
        );
        println!("{lost} lost periods: theta deviation rms {coast:.3e} rad coasting, {skip:.3e} skipping");
        assert!(
            coast < skip,
            "{lost} lost: coast {coast:e} vs skip {skip:e}"
        );
    }
}

#[test]
fn settings_that_would_switch_the_safety_off_are_refused_and_the_previous_kept() {
    let mut c = Controller::with_config(
        ControllerMode::Decentralized,
        Config {
            u1_max_v: 10.0,
            ..Config::default()
        },
    );
    let good = *c.config();
    for bad in [f32::NAN, -10.0, 0.0, f32::INFINITY] {
        let r = c.set_config(Config {
            u1_max_v: bad,
            ..good
        });
        assert_eq!(r, Err(SettingsError::BadLimit(Limit::U1)), "{bad}");
        let r = c.set_config(Config {
            u2_max_n: bad,
            ..good
        });
        assert_eq!(r, Err(SettingsError::BadLimit(Limit::U2)), "{bad}");
    }
    let wire = fip_firmware::settings::settings_of(&good);
    assert_eq!(
        c.configure(&ControllerSettings {
            observer: 7,
            ..wire
        }),
        Err(SettingsError::UnknownObserver(7))
    );
    // The wire form of a valid configuration is taken as it is.
    assert_eq!(c.configure(&wire), Ok(()));
    assert_eq!(c.settings_refused(), 9);
    assert_eq!(*c.config(), good, "the previous settings stay");
    // And they are the ones in force: a 10 degree start (33 V asked) is clipped at 10 V.
    let mut s = sample(0);
    s.y2_rad = 0.1745;
    let cmd = c.step(&s);
    assert_eq!(cmd.u1_v.abs(), 10.0);
    assert!(cmd.status & status::SATURATED != 0);
    // A controller created with bad settings runs the (valid) default and counts it.
    let d = Controller::with_config(
        ControllerMode::Coordinated,
        Config {
            u1_max_v: f32::NAN,
            ..Config::default()
        },
    );
    assert_eq!((*d.config(), d.settings_refused()), (Config::default(), 1));
}

/// A free-running target's periods without a sample: the last command held, zero beyond the
/// hold limit, and the estimators restart from the next sample.
#[test]
fn missing_samples_hold_then_zero() {
    let mut c = Controller::new(ControllerMode::Coordinated);
    let mut last = ActuatorCommand::default();
    for k in 0..100 {
        last = c.step(&sample(k));
    }
    let limit = c.config().guard.hold_limit;
    for i in 1..=limit + 2 {
        let h = c.missing_sample();
        assert!(held(&h));
        assert_eq!(h.seq, last.seq);
        if i <= limit {
            assert_eq!((h.u1_v, h.u2_n), (last.u1_v, last.u2_n), "period {i}");
        } else {
            assert_eq!((h.u1_v, h.u2_n), (0.0, 0.0), "period {i}");
        }
    }
    let s = sample(100);
    let back = c.step(&s);
    let fresh = Controller::new(ControllerMode::Decentralized).step(&s);
    assert!(!held(&back));
    assert!((back.u1_v + back.telemetry.u_ad1 - fresh.u1_v).abs() < 1e-4);
}
