//! Bad input never corrupts the state: every refused sample holds a defined output, is counted
//! by cause, and the controller recovers; outputs saturate at the configured limits; the
//! network's weights stay bounded under a long adversarial training signal.

use fip_firmware::adaptation::{self, AdaptationCoeffs};
use fip_firmware::coefficients::COEFFICIENTS;
use fip_firmware::shlnn::{self, Weights};
use fip_firmware::{Config, Controller, ControllerMode, GuardConfig, SensorSample};
use fip_shared::status;
use fip_tests::sine_sample as sample;

/// Runs the clean sequence and one with `bad` replacing sample `at`; returns both outputs.
fn with_fault(
    mode: ControllerMode,
    at: u32,
    bad: impl Fn(SensorSample) -> Vec<SensorSample>,
) -> (
    Vec<fip_firmware::ActuatorCommand>,
    Vec<fip_firmware::ActuatorCommand>,
) {
    let mut clean = Controller::new(mode);
    let mut faulty = Controller::new(mode);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for k in 0..1500 {
        a.push(clean.step(&sample(k)));
        if k == at {
            for s in bad(sample(k)) {
                b.push(faulty.step(&s));
            }
        } else {
            b.push(faulty.step(&sample(k)));
        }
    }
    (a, b)
}

fn check_fault(name: &str, bad: impl Fn(SensorSample) -> Vec<SensorSample>, counter: usize) {
    for mode in ControllerMode::ALL {
        let (clean, faulty) = with_fault(mode, 500, &bad);
        let held = faulty
            .iter()
            .position(|c| c.status & status::SAFE_HOLD != 0)
            .unwrap_or_else(|| panic!("{name} {mode:?}: no safe hold"));
        let c = &faulty[held];
        // The safe output is the last good command, and the fault is counted by cause.
        assert_eq!(
            (c.u1_v, c.u2_n),
            (faulty[held - 1].u1_v, faulty[held - 1].u2_n),
            "{name}"
        );
        let f = c.telemetry.faults;
        let counts = [f.non_finite, f.out_of_range, f.time_jump, f.time_repeat];
        assert_eq!(counts.iter().sum::<u32>(), 1, "{name} {mode:?}: {f:?}");
        assert_eq!(counts[counter], 1, "{name} {mode:?}: {f:?}");
        for v in [c.u1_v, c.u2_n] {
            assert!(v.is_finite());
        }
        // Recovery: the next samples are accepted, and the outputs come back to the clean run
        // (one period of state was skipped: the difference decays).
        let last = faulty.last().unwrap();
        assert_eq!(last.status & status::SAFE_HOLD, 0);
        let (e_end, s_end) = (
            (last.u1_v - clean.last().unwrap().u1_v).abs(),
            clean.last().unwrap().u1_v.abs().max(1e-3),
        );
        assert!(
            e_end < 0.05 * s_end + 1e-3,
            "{name} {mode:?}: no recovery: {e_end} against {s_end}"
        );
        assert!(
            faulty[held + 2].status & status::SAFE_HOLD == 0,
            "{name}: not recovered"
        );
    }
}

#[test]
fn nan_is_held_counted_and_recovered() {
    check_fault(
        "NaN",
        |mut s| {
            s.y2_rad = f32::NAN;
            vec![s]
        },
        0,
    );
}

#[test]
fn infinity_is_held_counted_and_recovered() {
    check_fault(
        "inf",
        |mut s| {
            s.y3_m_s2 = f32::NEG_INFINITY;
            vec![s]
        },
        0,
    );
}

#[test]
fn out_of_range_is_held_counted_and_recovered() {
    check_fault(
        "range",
        |mut s| {
            s.y1_m = 3.0;
            vec![s]
        },
        1,
    );
}

#[test]
fn time_jump_is_held_counted_and_recovered() {
    // Samples lost: sample 500 arrives 20 ms late (the ones between never came); the timeline
    // continues from it, so the controller must accept the next on-time sample.
    for mode in ControllerMode::ALL {
        let mut clean = Controller::new(mode);
        let mut c = Controller::new(mode);
        let shifted = |k: u32| {
            let mut s = sample(k);
            if k >= 500 {
                s.t_us += 20_000;
            }
            s
        };
        let mut out = Vec::new();
        let mut reference = Vec::new();
        for k in 0..1500 {
            out.push(c.step(&shifted(k)));
            reference.push(clean.step(&sample(k)));
        }
        let h = &out[500];
        assert!(h.status & status::SAFE_HOLD != 0, "{mode:?}");
        assert_eq!((h.u1_v, h.u2_n), (out[499].u1_v, out[499].u2_n));
        assert_eq!(h.telemetry.faults.time_jump, 1);
        assert_eq!(h.telemetry.faults.total(), 1);
        assert!(
            out[501..].iter().all(|o| o.status & status::SAFE_HOLD == 0),
            "{mode:?}"
        );
        let (a, b) = (out[1499].u1_v, reference[1499].u1_v);
        assert!(
            (a - b).abs() < 0.05 * b.abs() + 1e-3,
            "{mode:?}: {a} vs {b}"
        );
    }
}

#[test]
fn early_sample_is_a_jump_too() {
    let mut c = Controller::new(ControllerMode::Coordinated);
    c.step(&sample(0));
    let mut s = sample(1);
    s.t_us = 500; // 1.5 ms early
    let h = c.step(&s);
    assert!(h.status & status::SAFE_HOLD != 0);
    assert_eq!(h.telemetry.faults.time_jump, 1);
}

#[test]
fn time_repeat_is_held_counted_and_recovered() {
    check_fault(
        "repeat",
        |s| {
            let mut again = s;
            again.y1_m += 0.3;
            vec![s, again]
        },
        3,
    );
}

#[test]
fn long_outage_goes_to_zero_and_restarts_from_the_next_good_sample() {
    let cfg = Config {
        guard: GuardConfig {
            hold_limit: 5,
            ..GuardConfig::default()
        },
        ..Config::default()
    };
    let mut c = Controller::with_config(ControllerMode::Coordinated, cfg);
    for k in 0..100 {
        c.step(&sample(k));
    }
    let mut out = Vec::new();
    for k in 100..110 {
        let mut s = sample(k);
        s.y1_m = f32::NAN;
        out.push(c.step(&s));
    }
    assert!(out.iter().all(|o| o.status & status::SAFE_HOLD != 0));
    assert!(out[4].u1_v != 0.0, "held for hold_limit samples");
    assert_eq!(
        (out[9].u1_v, out[9].u2_n),
        (0.0, 0.0),
        "zero beyond hold_limit"
    );
    // The next good sample restarts the estimators from the measurement, like step 0: the same
    // u1 as a fresh controller seeing that sample first (u_ad aside, the network is kept).
    let s = sample(110);
    let back = c.step(&s);
    let fresh = Controller::new(ControllerMode::Decentralized).step(&s);
    assert_eq!(back.status & status::SAFE_HOLD, 0);
    assert!((back.u1_v + back.telemetry.u_ad1 - fresh.u1_v).abs() < 1e-4);
    assert_eq!(back.telemetry.faults.non_finite, 10);
}

#[test]
fn outputs_saturate_at_the_configured_limits() {
    // A 10 degree start needs about 33 V: a 10 V limit binds and is flagged.
    let cfg = Config {
        u1_max_v: 10.0,
        u2_max_n: 0.5,
        ..Config::default()
    };
    let mut limited = Controller::with_config(ControllerMode::Decentralized, cfg);
    let mut free = Controller::new(ControllerMode::Decentralized);
    let mut s = sample(0);
    s.y2_rad = 0.1745;
    s.y3_m_s2 = 30.0;
    let a = limited.step(&s);
    let b = free.step(&s);
    assert!(b.u1_v.abs() > 10.0 && b.u2_n.abs() > 0.5, "{b:?}");
    assert_eq!(a.u1_v, 10.0f32.copysign(b.u1_v));
    assert_eq!(a.u2_n, 0.5f32.copysign(b.u2_n));
    assert!(a.status & status::SATURATED != 0);
    assert_eq!(b.status & status::SATURATED, 0);
    // The limit is runtime-settable.
    let mut cfg2 = *limited.config();
    cfg2.u1_max_v = 1000.0;
    cfg2.u2_max_n = 1000.0;
    limited.set_config(cfg2).unwrap();
    let mut s1 = sample(1);
    s1.y2_rad = 0.17;
    assert_eq!(limited.step(&s1).status & status::SATURATED, 0);
}

/// The law itself under a huge, sign-alternating training signal and large inputs for 10^6
/// steps: the Frobenius bounds hold at every step and nothing becomes non-finite.
#[test]
fn weights_stay_bounded_under_an_adversarial_training_signal() {
    let c: AdaptationCoeffs = COEFFICIENTS.adaptation;
    let mut w = Weights::default();
    let mut clipped = 0u32;
    let mut x = 1u32;
    for k in 0..1_000_000u32 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let v = (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
        let y = [[v, -v, 1000.0 * v], [0.4, 1.5, -4000.0], [v, v, v]];
        let mu = shlnn::input_vector(&y, [100.0 * v, -100.0]);
        let f = shlnn::forward(&w, &mu);
        let sign = if (k / 5000) % 2 == 0 { 1.0 } else { -1.0 };
        let out = adaptation::update(&c, &mut w, &f, &mu, [sign * 1e4, -sign * 3e4 * v]);
        if out.clipped {
            clipped += 1;
        }
        assert!(
            out.norm_m <= c.m_max * 1.0001 && out.norm_n <= c.n_max * 1.0001,
            "k = {k}"
        );
        assert!(f.u_ad.iter().all(|u| u.is_finite()));
    }
    assert!(
        clipped > 0,
        "the bound was never reached: the test did not test it"
    );
}

/// The whole controller in coordinated mode fed adversarial (in-range, wildly varying) samples
/// for 200 s: weights bounded, outputs finite, clipping flagged.
#[test]
fn controller_stays_bounded_on_adversarial_samples() {
    let mut c = Controller::new(ControllerMode::Coordinated);
    let mut x = 7u32;
    let mut flagged = false;
    let m_max = COEFFICIENTS.adaptation.m_max;
    let n_max = COEFFICIENTS.adaptation.n_max;
    for k in 0..100_000u32 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let v = (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
        let s = SensorSample {
            seq: k,
            t_us: k as u64 * 2000,
            y1_m: 0.8 * v,
            y2_rad: if (k / 3000) % 2 == 0 { 1.5 } else { -1.5 },
            y3_m_s2: 4000.0 * v,
            ..Default::default()
        };
        let cmd = c.step(&s);
        flagged |= cmd.status & status::WEIGHTS_CLIPPED != 0;
        assert!(cmd.u1_v.is_finite() && cmd.u2_n.is_finite());
        assert!(cmd.telemetry.norm_m <= m_max * 1.0001);
        assert!(cmd.telemetry.norm_n <= n_max * 1.0001);
    }
    assert!(flagged, "the bound never bound: the test did not test it");
}

/// The 10 V amplifier limit on u1 from a 10 degree start (33 V asked): with the LQG's
/// observer-based anti-windup (its Kalman filter predicts with the u1 really applied) the
/// network cuts the x error against decentralized, as without limits. Without it, how badly the
/// filter winds up depends on the estimator: with the default (noise on the u1 channel) hardly
/// at all (coordinated 0.0129 m vs 0.0128 m with the fix), with the earlier W = 1e5 I4 the
/// coordinated loop ends up several times worse than decentralized; that is checked here.
#[test]
fn ten_volt_limit_does_not_wind_up_the_coordinated_loop() {
    use fip_host_sim::design::{codegen, Design, DesignConfig, ProcessNoise};
    use fip_host_sim::plant::PlantKind;
    use fip_host_sim::sim::closed_loop::{self, Scenario};
    use fip_host_sim::sim::link::InProcess;
    let mut p = fip_host_sim::params::Params::nominal();
    p.limits.u1_max_v = 10.0;
    let rms_x = |mode: ControllerMode, lqg_aw: bool, design: &DesignConfig| -> f64 {
        let scn = Scenario {
            mode,
            plant: PlantKind::Flexible,
            params: p.clone(),
            theta0_rad: 10f64.to_radians(),
            duration_s: 10.0,
            stop_on_divergence: true,
            events: Default::default(),
        };
        let mut cfg = scn.controller_config();
        cfg.lqg_sees_applied_u1 = lqg_aw;
        let coeffs = codegen::coefficients(
            &Design::new(&fip_host_sim::params::Params::nominal(), design).unwrap(),
        );
        let mut link = InProcess::with_coefficients(mode, cfg, coeffs);
        let r = closed_loop::run(&scn, &mut link).unwrap();
        assert!(!r.report.diverged, "{mode:?} diverged");
        r.report.rms_x_err_m
    };
    let default = DesignConfig::default();
    let dec = rms_x(ControllerMode::Decentralized, true, &default);
    let coord = rms_x(ControllerMode::Coordinated, true, &default);
    assert!(
        coord < 0.8 * dec,
        "coordinated {coord} m vs decentralized {dec} m"
    );
    let states = DesignConfig {
        process_noise: ProcessNoise::States,
        w: 1e5,
        ..DesignConfig::default()
    };
    let coord = rms_x(ControllerMode::Coordinated, true, &states);
    let dec = rms_x(ControllerMode::Decentralized, true, &states);
    assert!(
        coord < 0.8 * dec,
        "W = 1e5 I4 with the anti-windup: coordinated {coord} m vs decentralized {dec} m"
    );
    let coord_windup = rms_x(ControllerMode::Coordinated, false, &states);
    let dec_windup = rms_x(ControllerMode::Decentralized, false, &states);
    assert!(
        coord_windup > 2.0 * dec_windup,
        "W = 1e5 I4 without the LQG's anti-windup: {coord_windup} m vs {dec_windup} m"
    );
}
