//! The paper's claims (Figs. 3 and 4), checked on the real closed loop: the nonlinear flexible
//! plant, the designed controller, the network. A regression in any of them fails here.

use fip_host_sim::design::codegen::coefficients;
use fip_host_sim::design::{Design, DesignConfig, ProcessNoise};
use fip_host_sim::params::Params;
use fip_host_sim::plant::PlantKind;
use fip_host_sim::sim::closed_loop::{self, RunResult, Scenario};
use fip_host_sim::sim::linear_loop::max_real_part;
use fip_host_sim::sim::paper::cut_pct;
use fip_shared::ControllerMode;

fn scenario(mode: ControllerMode, plant: PlantKind, params: &Params, theta0_deg: f64) -> Scenario {
    Scenario {
        mode,
        plant,
        params: params.clone(),
        theta0_rad: theta0_deg.to_radians(),
        duration_s: 10.0,
        stop_on_divergence: true,
        events: Default::default(),
    }
}

fn run(mode: ControllerMode, plant: PlantKind, params: &Params, theta0_deg: f64) -> RunResult {
    let scn = scenario(mode, plant, params, theta0_deg);
    let mut link = scn.in_process_link();
    let r = closed_loop::run(&scn, &mut link).expect("run");
    assert!(r.link_error.is_none());
    r
}

/// A 10 degree run on the flexible plant of `params` with a controller designed now, on the
/// nominal plant, with `config`.
fn run_designed(mode: ControllerMode, config: &DesignConfig, params: &Params) -> RunResult {
    let design = Design::new(&Params::nominal(), config).expect("design");
    let scn = scenario(mode, PlantKind::Flexible, params, 10.0);
    closed_loop::run(&scn, &mut scn.in_process_link_with(coefficients(&design))).expect("run")
}

#[test]
fn fig3_rigid_model_lqg_is_stable_on_the_rigid_plant_and_unstable_on_the_flexible_one() {
    let p = Params::nominal();
    let rigid_re = max_real_part(&p, PlantKind::Rigid, ControllerMode::Lqg).unwrap();
    let flex_re = max_real_part(&p, PlantKind::Flexible, ControllerMode::Lqg).unwrap();
    assert!(
        rigid_re < 0.0,
        "LQG on the rigid plant: largest real part {rigid_re} 1/s"
    );
    assert!(
        flex_re > 0.0,
        "LQG on the flexible plant: largest real part {flex_re} 1/s"
    );

    let rigid = run(ControllerMode::Lqg, PlantKind::Rigid, &p, 10.0);
    assert!(!rigid.report.diverged, "rigid plant: {}", rigid.one_line());
    let flex = run(ControllerMode::Lqg, PlantKind::Flexible, &p, 10.0);
    assert!(flex.report.diverged, "flexible plant: {}", flex.one_line());
}

/// Sum of squared theta errors against the reference model over [t0, t1) (rad^2).
fn theta_err2(r: &RunResult, t0: f64, t1: f64) -> f64 {
    r.rows
        .iter()
        .filter(|row| row.t_s >= t0 && row.t_s < t1)
        .map(|row| (row.theta_rad - row.ctrl.expect("closed loop").theta_ref_rad).powi(2))
        .sum()
}

/// Fig. 4: the network cuts the cart and the angle errors at the same acceleration level. The
/// paper's claim is "at least 30 %"; these bounds pin the figures measured here (2026-12-17:
/// x cut 70.3 %, theta cut 33.2 %, y3 rms +7.3 %) within a stated margin, so a regression that
/// still clears the paper's floor fails: x cut >= 65 %, theta cut >= 30 %, y3 rms within
/// +-10 % of the decentralized loop's.
#[test]
fn fig4_the_network_cuts_the_rigid_body_errors_at_the_same_acceleration_level() {
    let p = Params::nominal();
    let re = max_real_part(&p, PlantKind::Flexible, ControllerMode::Decentralized).unwrap();
    assert!(
        re < 0.0,
        "decentralized linear loop: largest real part {re} 1/s"
    );
    let dec = run(ControllerMode::Decentralized, PlantKind::Flexible, &p, 10.0);
    let coord = run(ControllerMode::Coordinated, PlantKind::Flexible, &p, 10.0);
    assert!(!dec.report.diverged, "decentralized: {}", dec.one_line());
    assert!(!coord.report.diverged, "coordinated: {}", coord.one_line());
    let x_cut = cut_pct(dec.report.rms_x_err_m, coord.report.rms_x_err_m);
    let th_cut = cut_pct(dec.report.rms_theta_err_rad, coord.report.rms_theta_err_rad);
    let y3_change = (coord.report.rms_y3_m_s2 / dec.report.rms_y3_m_s2 - 1.0) * 100.0;
    println!("fig4: x cut {x_cut:.2} %, theta cut {th_cut:.2} %, y3 rms change {y3_change:+.2} %");
    assert!(x_cut >= 65.0, "x error cut {x_cut:.1} % (measured 70.3 %)");
    assert!(
        th_cut >= 30.0,
        "theta error cut {th_cut:.1} % (measured 33.2 %)"
    );
    assert!(
        y3_change.abs() <= 10.0,
        "y3 rms changed by {y3_change:.1} % (measured +7.3 %)"
    );
}

/// The first 0.5 s of angle error (the flexible transient after the release) is the same with
/// and without the network (no slow adaptation acts that fast), so it bounds the cut: even with
/// no angle error at all after 0.5 s the cut could not exceed 1 - sqrt(E_early / E_total).
#[test]
fn the_first_half_second_of_angle_error_is_common_to_both_loops_and_bounds_the_cut() {
    let p = Params::nominal();
    let dec = run(ControllerMode::Decentralized, PlantKind::Flexible, &p, 10.0);
    let coord = run(ControllerMode::Coordinated, PlantKind::Flexible, &p, 10.0);
    let (dec_early, coord_early) = (theta_err2(&dec, 0.0, 0.5), theta_err2(&coord, 0.0, 0.5));
    assert!(
        (coord_early / dec_early - 1.0).abs() < 0.02,
        "first 0.5 s: {coord_early} vs {dec_early} rad^2"
    );
    let dec_total = theta_err2(&dec, 0.0, f64::INFINITY);
    let bound = 100.0 * (1.0 - (dec_early / dec_total).sqrt());
    let th_cut = cut_pct(dec.report.rms_theta_err_rad, coord.report.rms_theta_err_rad);
    assert!(
        th_cut < bound,
        "cut {th_cut:.1} % within the bound {bound:.1} %"
    );
}

/// The angle cut depends on the estimator, which the paper does not give: with process noise
/// on every rigid state (W = 1e5 I4, the earlier default) the same architecture cuts it by
/// only about 26 %, short of 30 %; with the default (noise on the u1 channel, W/V = 1e3) by
/// more than 30 %. And the default's window is narrow: at W/V = 3e3 a 30 % softer beam
/// already makes the decentralized loop diverge. `host-sim paper` prints the whole grid.
#[test]
fn the_angle_cut_depends_on_the_estimator_structure() {
    let cut = |config: &DesignConfig| {
        let nominal = Params::nominal();
        let dec = run_designed(ControllerMode::Decentralized, config, &nominal);
        let coord = run_designed(ControllerMode::Coordinated, config, &nominal);
        assert!(!dec.report.diverged && !coord.report.diverged, "{config:?}");
        cut_pct(dec.report.rms_theta_err_rad, coord.report.rms_theta_err_rad)
    };
    let states = DesignConfig {
        process_noise: ProcessNoise::States,
        w: 1e5,
        ..DesignConfig::default()
    };
    let states_cut = cut(&states);
    // Measured 26.0 %: within 3 points, and short of the 30 % the default clears.
    assert!(
        (23.0..29.0).contains(&states_cut),
        "W = 1e5 I4: theta cut {states_cut:.1} % (measured 26.0 %)"
    );
    println!("W = 1e5 I4: theta cut {states_cut:.2} %");
    let default_cut = cut(&DesignConfig::default());
    println!("default: theta cut {default_cut:.2} %");
    assert!(default_cut >= 30.0, "default: theta cut {default_cut:.1} %");

    let mut soft = Params::nominal();
    soft.beam.ei_nm2 *= 0.7;
    let wider = DesignConfig {
        w: 3e3,
        ..DesignConfig::default()
    };
    let r = run_designed(ControllerMode::Decentralized, &wider, &soft);
    assert!(r.report.diverged, "W/V = 3e3 on EI x0.7: {}", r.one_line());
}

/// Away from the nominal case (5 to 15 degrees, beam stiffness and tip mass off by 30 %) the
/// network never lets the loop diverge, and keeps cutting the cart error by what was measured
/// (2026-12-17) less 5 points: 33.9 % at 5 degrees, 67.8-71.1 % elsewhere. (The angle cut is reported by `host-sim paper`; it shrinks at small tilts,
/// where the part of the angle error the network removes, the nonlinear one, is small.)
#[test]
fn away_from_nominal_the_network_never_diverges_and_keeps_cutting_the_cart_error() {
    let nominal = Params::nominal();
    // (case, x cut measured in %).
    let measured = [
        ("5 deg", 33.9),
        ("15 deg", 70.2),
        ("EI x0.7", 70.1),
        ("tip mass x0.7", 71.1),
        ("EI x1.3", 70.3),
        ("tip mass x1.3", 67.8),
    ];
    const MARGIN_POINTS: f64 = 5.0;
    let mut cases: Vec<(String, Params, f64)> = [5.0, 15.0]
        .into_iter()
        .map(|d| (format!("{d} deg"), nominal.clone(), d))
        .collect();
    for f in [0.7, 1.3] {
        let mut p = nominal.clone();
        p.beam.ei_nm2 *= f;
        cases.push((format!("EI x{f}"), p, 10.0));
        let mut p = nominal.clone();
        p.tip.mass_kg *= f;
        cases.push((format!("tip mass x{f}"), p, 10.0));
    }
    assert_eq!(cases.len(), measured.len());
    for (name, p, theta0) in cases {
        let was = measured
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .unwrap_or_else(|| panic!("no measured figure for {name}"));
        let dec = run(
            ControllerMode::Decentralized,
            PlantKind::Flexible,
            &p,
            theta0,
        );
        let coord = run(ControllerMode::Coordinated, PlantKind::Flexible, &p, theta0);
        assert!(
            !dec.report.diverged,
            "{name}: decentralized {}",
            dec.one_line()
        );
        assert!(
            !coord.report.diverged,
            "{name}: coordinated {}",
            coord.one_line()
        );
        let x_cut = cut_pct(dec.report.rms_x_err_m, coord.report.rms_x_err_m);
        println!("{name}: x cut {x_cut:.2} % (measured {was} %)");
        assert!(
            x_cut >= was - MARGIN_POINTS,
            "{name}: x error cut {x_cut:.1} %, measured {was} % less {MARGIN_POINTS} points"
        );
    }
}
