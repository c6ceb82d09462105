//! Scenarios beyond the initial tilt: a cart set-point step (`--setpoint T_S:X_M`) and a tip
//! impulse (`--disturbance T_S:IMPULSE_NS`). The set-point travels in every sample
//! (`SensorSample::cart_setpoint_m`), the impulse is the plant's, so `run`, `hil` and `pil` run
//! the same scenario: their run.csv files are byte-identical. Bad specs are refused naming the
//! option.

use fip_host_sim::cli::common::{Disturbance, ScenarioArgs, SetpointStep};
use fip_host_sim::sim::closed_loop::{self, Events, RunResult, Scenario};
use fip_shared::ControllerMode;
use fip_tests::{host_sim, host_sim_ok, out_dir, summary};
use std::path::Path;

/// The scenario of the README's figure: upright at rest (no tilt, so only the event moves the
/// loop), nominal plant, 20 s.
fn scenario(mode: ControllerMode, events: Events) -> Scenario {
    let args = ScenarioArgs {
        theta0_deg: 0.0,
        duration: 20.0,
        disturbance: events.disturbance,
        setpoint: events.setpoint,
        out: std::env::temp_dir(),
        ..Default::default()
    };
    Scenario::from_args(mode, &args).unwrap()
}

fn run(scn: &Scenario) -> RunResult {
    closed_loop::run(scn, &mut scn.in_process_link()).unwrap()
}

const STEP: SetpointStep = SetpointStep { t_s: 1.0, x_m: 0.2 };

/// A 0.2 m set-point step at 1 s: with every controller that stays stable on the flexible plant
/// the cart goes to the set-point and stays there with the pendulum up. Measured (this test
/// prints it): settling into the 5 % band 1.60 s after the step, overshoot 3.1-3.4 %, and
/// from 3 s after the step on |x - r| <= 1.8 mm (decentralized), 4.7 mm (coordinated),
/// 5.2 mm (integral): the encoders' quantisation limit cycle, which the adaptation enlarges.
/// Asserted with margin: settled within 2.5 s, then |x - r| < 8 mm and |theta| < 0.3 deg;
/// a controller that ignored the set-point would leave the cart at 0 (200 mm off).
#[test]
fn a_setpoint_step_settles_at_the_setpoint_with_the_pendulum_up() {
    for mode in [
        ControllerMode::Coordinated,
        ControllerMode::Decentralized,
        ControllerMode::Integral,
    ] {
        let scn = scenario(
            mode,
            Events {
                setpoint: Some(STEP),
                ..Events::NONE
            },
        );
        let r = run(&scn);
        assert!(!r.report.diverged, "{mode:?}: {}", r.one_line());
        let sp = r.events.as_ref().unwrap().setpoint.as_ref().unwrap();
        let late: Vec<_> = r
            .rows
            .iter()
            .filter(|row| row.t_s >= STEP.t_s + 3.0)
            .collect();
        let worst_x = late
            .iter()
            .fold(0.0f64, |m, row| m.max((row.x_m - STEP.x_m).abs()));
        let worst_theta = late
            .iter()
            .fold(0.0f64, |m, row| m.max(row.theta_rad.abs()));
        println!(
            "{mode:?}: settling {:?} s, overshoot {:.2} %, undershoot {:.1} mm, from 3 s after \
             the step max |x - r| {:.2} mm, max |theta| {:.3} deg; rms x - x_ref {:.4} m",
            sp.settling_after_s,
            sp.overshoot_pct,
            sp.undershoot_m * 1e3,
            worst_x * 1e3,
            worst_theta.to_degrees(),
            r.report.rms_x_err_m
        );
        let settle = sp.settling_after_s.expect("settled");
        assert!(settle < 2.5, "{mode:?}: settling {settle} s");
        assert!(worst_x < 0.008, "{mode:?}: |x - r| up to {worst_x} m");
        assert!(worst_theta < 0.3f64.to_radians(), "{mode:?}: {worst_theta}");
        assert!(sp.overshoot_pct < 10.0, "{mode:?}: {}", sp.overshoot_pct);
        // The samples carried the set-point from the step on, and the reference model went
        // there too (the rms error against it stays small: the paper's error signals).
        assert!(r.rows.iter().all(|row| {
            row.setpoint_m == Some(if row.t_s >= STEP.t_s { STEP.x_m } else { 0.0 })
        }));
        let x_ref = r.rows.last().unwrap().ctrl.unwrap().x_ref_m;
        assert!((x_ref - STEP.x_m).abs() < 1e-4, "{mode:?}: x_ref {x_ref}");
        assert!(r.report.rms_x_err_m < 0.005, "{mode:?}");
    }
}

/// With both events each response is measured up to the other: a step followed by an impulse
/// reports the step as the step-only run does (identical until the impulse), and the impulse
/// its own peak.
#[test]
fn each_events_response_ends_at_the_other_event() {
    let kick = Disturbance {
        t_s: 10.0,
        impulse_ns: 0.01,
    };
    let alone = run(&scenario(
        ControllerMode::Coordinated,
        Events {
            setpoint: Some(STEP),
            ..Events::NONE
        },
    ));
    let both = run(&scenario(
        ControllerMode::Coordinated,
        Events {
            setpoint: Some(STEP),
            disturbance: Some(kick),
        },
    ));
    let (a, b) = (
        alone.events.unwrap().setpoint.unwrap(),
        both.events.as_ref().unwrap().setpoint.clone().unwrap(),
    );
    assert_eq!(a.overshoot_pct, b.overshoot_pct);
    assert_eq!(a.settling_after_s, b.settling_after_s);
    assert!(b.overshoot_pct < 10.0, "{}", b.overshoot_pct);
    let d = both.events.unwrap().disturbance.unwrap();
    assert!(d.peak_abs_x_dev_m > 0.05, "{}", d.peak_abs_x_dev_m);
}

/// A set-point of 0 is regulation: every row is the one of the run without a set-point (the
/// controller's shift to x_r is exact at r = 0), only the extra column differs.
#[test]
fn a_zero_setpoint_is_bit_identical_to_regulation() {
    let tilt = |setpoint| {
        let args = ScenarioArgs {
            duration: 3.0,
            setpoint,
            out: std::env::temp_dir(),
            ..Default::default()
        };
        Scenario::from_args(ControllerMode::Coordinated, &args).unwrap()
    };
    let a = run(&tilt(None));
    let b = run(&tilt(Some(SetpointStep { t_s: 0.5, x_m: 0.0 })));
    assert_eq!(a.rows.len(), b.rows.len());
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        assert_eq!(rb.setpoint_m, Some(0.0));
        let rb = fip_host_sim::report::csv::Row {
            setpoint_m: None,
            ..*rb
        };
        assert_eq!(*ra, rb, "t = {}", ra.t_s);
    }
}

/// The controller is translation-invariant: samples shifted by c along the track with the
/// set-point c give the commands of the unshifted samples with set-point 0 (to the f32
/// rounding of y1 + c), in every mode; with the shift but without the set-point they do not
/// (the cart is then c off its set-point and the LQG pushes it back: u1 differs by volts).
/// Measured over 2000 periods (c = 0.15 m): |du1| <= 8.8e-5 V, |du2| <= 7.4e-6 N in every mode;
/// 7.3 V apart without the set-point.
#[test]
fn the_controller_is_translation_invariant_in_the_cart_position() {
    use fip_firmware::Controller;
    let c = 0.15f32;
    for mode in ControllerMode::ALL {
        let (mut a, mut b, mut off) = (
            Controller::new(mode),
            Controller::new(mode),
            Controller::new(mode),
        );
        let mut worst = (0.0f32, 0.0f32);
        let mut apart = 0.0f32;
        for k in 0..2000 {
            let s = fip_tests::sine_sample(k);
            let shifted = fip_shared::SensorSample {
                y1_m: s.y1_m + c,
                ..s
            };
            let ua = a.step(&s);
            let ub = b.step(&fip_shared::SensorSample {
                cart_setpoint_m: c,
                ..shifted
            });
            let uo = off.step(&shifted);
            assert_eq!(ua.status, ub.status, "{mode:?} k {k}");
            worst.0 = worst.0.max((ua.u1_v - ub.u1_v).abs());
            worst.1 = worst.1.max((ua.u2_n - ub.u2_n).abs());
            apart = apart.max((ua.u1_v - uo.u1_v).abs());
            assert!(
                (ub.telemetry.x_ref_m - c - ua.telemetry.x_ref_m).abs() < 1e-5,
                "{mode:?} k {k}: the reference model is shifted with the set-point"
            );
        }
        println!(
            "{mode:?}: max |du1| {:.2e} V, |du2| {:.2e} N; without the set-point {apart:.2} V",
            worst.0, worst.1
        );
        assert!(worst.0 < 1e-3 && worst.1 < 1e-4, "{mode:?}: {worst:?}");
        assert!(apart > 1.0, "{mode:?}: {apart}");
    }
}

/// A 0.01 N s tip impulse at 1 s on the upright loop (a push toward +x at the tip). Measured
/// (printed): coordinated and integral alike swing the pendulum to 0.94 deg, move the cart
/// 93 mm to catch it, and are back within 10 % of the peak angle 6.3 s after the impulse;
/// decentralized (no adaptation) peaks at 1.2 deg and its cart runs 217 mm out on the slow
/// mode the paper's network is there to remove (-0.072 1/s), not back within 10 % by 19 s.
/// Asserted: every loop stays up; the adaptive ones decay (within 10 % of the peak by 9 s, at
/// the end |theta| < 0.1 deg and the cart within 8 mm of 0); decentralized's cart goes more
/// than twice as far; the opposite impulse gives the mirrored response.
#[test]
fn a_tip_impulse_is_rejected_and_its_response_decays() {
    let mut excursion = std::collections::HashMap::new();
    for mode in [
        ControllerMode::Coordinated,
        ControllerMode::Integral,
        ControllerMode::Decentralized,
    ] {
        let mut peaks = Vec::new();
        for j in [0.01, -0.01] {
            let scn = scenario(
                mode,
                Events {
                    disturbance: Some(Disturbance {
                        t_s: 1.0,
                        impulse_ns: j,
                    }),
                    ..Events::NONE
                },
            );
            let r = run(&scn);
            assert!(!r.report.diverged, "{mode:?}: {}", r.one_line());
            let dr = r.events.as_ref().unwrap().disturbance.as_ref().unwrap();
            let last = r.rows.last().unwrap();
            println!(
                "{mode:?} J = {j}: peak |theta| {:.3} deg, decay to 10 % in {:?} s, peak cart \
                 excursion {:.1} mm, final |theta| {:.4} deg, final x {:.2} mm",
                dr.peak_abs_theta_rad.to_degrees(),
                dr.theta_decay_after_s,
                dr.peak_abs_x_dev_m * 1e3,
                dr.final_abs_theta_rad.to_degrees(),
                last.x_m * 1e3
            );
            assert!(dr.peak_abs_theta_rad > 0.3f64.to_radians(), "{mode:?}");
            if mode == ControllerMode::Decentralized {
                assert!(
                    dr.final_abs_theta_rad < 0.5 * dr.peak_abs_theta_rad,
                    "{mode:?}"
                );
            } else {
                let decay = dr.theta_decay_after_s.expect("decays");
                assert!(decay < 9.0, "{mode:?}: {decay} s");
                assert!(dr.final_abs_theta_rad < 0.1f64.to_radians(), "{mode:?}");
                assert!(last.x_m.abs() < 0.008, "{mode:?}: x {}", last.x_m);
            }
            // Before the impulse nothing moved (upright at rest, no tilt).
            assert!(r
                .rows
                .iter()
                .filter(|row| row.t_s <= 1.0)
                .all(|row| row.theta_rad == 0.0 && row.x_m == 0.0));
            // The sign: a push toward +x bends the tip toward +x (the first row after the
            // pulse; the root angle need not follow at once).
            let first = r.rows.iter().find(|row| row.t_s > 1.0).unwrap();
            assert_eq!(first.tip_w_m.signum(), j.signum(), "{mode:?}");
            peaks.push(dr.peak_abs_theta_rad);
            excursion.insert((mode as u32, j > 0.0), dr.peak_abs_x_dev_m);
        }
        // Mirrored to within the encoders' quantisation (1.5 mrad).
        assert!((peaks[0] - peaks[1]).abs() < 2e-3, "{mode:?}: {peaks:?}");
    }
    for sign in [true, false] {
        let dec = excursion[&(ControllerMode::Decentralized as u32, sign)];
        let coord = excursion[&(ControllerMode::Coordinated as u32, sign)];
        assert!(dec > 2.0 * coord, "cart excursion {dec} vs {coord} m");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn csv(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("run.csv")).unwrap()
}

/// `hil` (lockstep) runs both scenarios as `run` does: byte-identical run.csv files; summary.json
/// records the events and their response; `rerun --check` repeats a scenario run to the byte.
#[test]
fn hil_lockstep_and_rerun_give_the_runs_run_csv_for_both_scenarios() {
    let d = out_dir("scenarios_hil");
    let (service, prefix) = fip_tests::unique_rig("scen");
    for (name, opt, spec) in [
        ("setpoint", "--setpoint", "0.5:0.15"),
        ("disturbance", "--disturbance", "0.5:0.02"),
    ] {
        let (r, h) = (d.join(format!("{name}-run")), d.join(format!("{name}-hil")));
        let common = [
            "--controller",
            "coordinated",
            "--theta0-deg",
            "3",
            "--duration",
            "2",
            opt,
            spec,
        ];
        let mut a = vec!["run"];
        a.extend(common);
        a.extend(["--out", s(&r)]);
        host_sim_ok(&a);
        let mut a = vec!["hil"];
        a.extend(common);
        a.extend([
            "--service",
            &service,
            "--iox-prefix",
            &prefix,
            "--out",
            s(&h),
        ]);
        host_sim_ok(&a);
        assert!(csv(&r) == csv(&h), "{name}: HIL run.csv differs from run's");
        let (jr, jh) = (summary(&r), summary(&h));
        assert_eq!(jh["link"], "hil");
        assert_eq!(jr["events"], jh["events"], "{name}");
        assert!(jr["events"][name].is_object(), "{name}: {jr:#}");
        // rerun repeats the recorded command line, the scenario options with it.
        let again = d.join(format!("{name}-again"));
        host_sim_ok(&["rerun", s(&r), "--out", s(&again), "--check"]);
        assert!(csv(&r) == csv(&again), "{name}: rerun differs");
    }
    assert!(
        fip_tests::iox_leftovers(&prefix).is_empty(),
        "shared memory left behind"
    );
    // The set-point column is in the set-point run's CSV only.
    let header = |dir: &Path| {
        String::from_utf8(csv(dir))
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_string()
    };
    assert!(header(&d.join("setpoint-run")).ends_with(",cart_setpoint_m"));
    assert!(!header(&d.join("disturbance-run")).contains("setpoint"));
}

/// Bad specs are refused before anything runs, naming the option and what is wrong.
#[test]
fn bad_scenario_specs_are_refused_naming_the_option() {
    let d = out_dir("scenarios_refused");
    let out = d.join("never");
    let refused = |opt: &str, spec: &str, words: &[&str]| {
        let o = host_sim(&[
            "run",
            "--controller",
            "coordinated",
            "--duration",
            "5",
            opt,
            spec,
            "--out",
            s(&out),
        ]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!o.status.success(), "{opt} {spec} was not refused");
        assert!(err.contains(opt), "{opt} {spec}: {err}");
        for w in words {
            assert!(err.contains(w), "{opt} {spec}: {w:?} not in {err}");
        }
        assert!(!out.join("run.csv").exists(), "{opt} {spec} ran");
    };
    refused("--setpoint", "6:0.1", &["time must lie in the run"]);
    refused("--setpoint", "-1:0.1", &["time must lie in the run"]);
    refused("--setpoint", "1:0.25", &["at most 0.2035 m", "track"]);
    refused("--setpoint", "1:nan", &["finite"]);
    refused("--setpoint", "1:inf", &["finite"]);
    refused("--setpoint", "1", &["T_S:X_M"]);
    refused("--setpoint", "a:0.1", &["not a number"]);
    refused("--disturbance", "5:0.01", &["time must lie in the run"]);
    refused("--disturbance", "1:nan", &["finite"]);
    refused("--disturbance", "1:2", &["within +-0.5 N s"]);
    refused("--disturbance", "0.01", &["T_S:IMPULSE_NS"]);
    // The sweep checks the same, before any run.
    let o = host_sim(&[
        "sweep",
        "--grid",
        "tip.mass_kg=0.05:0.1:2",
        "--duration",
        "2",
        "--setpoint",
        "3:0.1",
        "--out",
        s(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--setpoint"));
}

/// The sweep applies the scenario to every run and records it: the set-point's and the
/// impulse's columns in sweep.csv (only with them), the specs in summary.json.
#[test]
fn a_sweep_runs_every_point_with_the_scenario() {
    let sweep = |dir: &Path, opt: &str, spec: &str| -> (Vec<String>, Vec<Vec<String>>) {
        host_sim_ok(&[
            "sweep",
            "--grid",
            "tip.mass_kg=0.08:0.12:2",
            "--controllers",
            "decentralized,coordinated",
            "--theta0-deg",
            "0",
            "--duration",
            "4",
            opt,
            spec,
            "--jobs",
            "1",
            "--out",
            s(dir),
        ]);
        let text = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
        let mut lines = text
            .lines()
            .map(|l| l.split(',').map(String::from).collect());
        let header: Vec<String> = lines.next().unwrap();
        let rows: Vec<Vec<String>> = lines.collect();
        assert_eq!(rows.len(), 4);
        for r in &rows {
            assert_eq!(r.len(), header.len());
        }
        (header, rows)
    };
    let col = |h: &[String], name: &str| {
        h.iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("{name}: {h:?}"))
    };
    let d = out_dir("scenarios_sweep");
    let (sp, dist) = (d.join("setpoint"), d.join("disturbance"));
    let (h, rows) = sweep(&sp, "--setpoint", "0.5:0.1");
    assert!(!h.iter().any(|c| c.contains("decay")), "{h:?}");
    for r in &rows {
        assert_eq!(r[col(&h, "diverged")], "false", "{r:?}");
        let settle: f64 = r[col(&h, "settling_after_s")].parse().unwrap();
        assert!(settle < 2.5, "{r:?}");
        let rms: f64 = r[col(&h, "rms_x_setpoint_err_m")].parse().unwrap();
        assert!(rms > 0.0 && rms < 0.1, "{r:?}");
        let over: f64 = r[col(&h, "overshoot_pct")].parse().unwrap();
        assert!((0.0..10.0).contains(&over), "{r:?}");
    }
    assert_eq!(summary(&sp)["setpoint"]["x_m"], 0.1);
    assert!(summary(&sp)["disturbance"].is_null());
    let (h, rows) = sweep(&dist, "--disturbance", "0.5:0.005");
    assert!(!h.iter().any(|c| c.contains("setpoint")), "{h:?}");
    for r in &rows {
        assert_eq!(r[col(&h, "diverged")], "false", "{r:?}");
        let peak: f64 = r[col(&h, "disturbance_peak_abs_theta_rad")]
            .parse()
            .unwrap();
        assert!(peak > 0.001, "{r:?}");
    }
    assert_eq!(summary(&dist)["disturbance"]["impulse_ns"], 0.005);
}

/// PIL (lockstep, under QEMU, on both boards: the MPS2-AN386 image and the STM32F405 RTIC
/// image) runs a scenario as `run` does, to the byte: the set-point crosses the UART in every
/// Sample frame. All three on the STM32 board's rig (`params/stm32f405.toml`: limits at its
/// 10 V / 1 N full scale, which the board refuses to exceed).
#[test]
fn pil_gives_the_runs_run_csv_with_a_setpoint_and_an_impulse() {
    use fip_host_sim::firmware_image::locate_for;
    use fip_host_sim::pil::qemu::Machine;
    let d = out_dir("scenarios_pil");
    let params =
        fip_host_sim::firmware_image::workspace_root().join("host-sim/params/stm32f405.toml");
    let common = [
        "--params",
        s(&params),
        "--controller",
        "coordinated",
        "--theta0-deg",
        "3",
        "--duration",
        "2",
        "--setpoint",
        "0.3:0.1",
        "--disturbance",
        "1.2:-0.01",
    ];
    let r = d.join("run");
    let mut a = vec!["run"];
    a.extend(common);
    a.extend(["--out", s(&r)]);
    host_sim_ok(&a);
    for (board, machine) in [
        ("mps2-an386", Machine::Mps2An386),
        ("stm32f405", Machine::Stm32f405),
    ] {
        let elf = locate_for(machine, None).unwrap();
        let p = d.join(board);
        let mut a = vec!["pil", "--board", board];
        a.extend(common);
        a.extend(["--firmware", s(&elf), "--out", s(&p)]);
        let out = host_sim_ok(&a);
        println!("{out}");
        assert!(
            csv(&r) == csv(&p),
            "{board}: PIL run.csv differs from run's"
        );
        let j = summary(&p);
        assert_eq!(j["events"], summary(&r)["events"], "{board}");
        let bytes = j["uart_bytes_per_period"].as_u64().unwrap();
        assert!(
            bytes >= 35 + 59,
            "{board}: the Sample frame carries the set-point: {bytes} B"
        );
        assert!(j["uart_time_per_period_s"].as_f64().is_some(), "{board}");
    }
}
