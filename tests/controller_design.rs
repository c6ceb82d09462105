//! The design against the firmware: the checked-in coefficients are what the design emits, the
//! f32 firmware implements the f64 design model, and the linear closed-loop analysis hooks.

use fip_firmware::{Config, Controller, ControllerMode, ObserverVariant, SensorSample};
use fip_host_sim::design::{codegen, linalg, linear, Design, DesignConfig};
use fip_host_sim::Params;

fn design() -> Design {
    Design::new(&Params::nominal(), &DesignConfig::default()).unwrap()
}

/// Fails when regenerating from the nominal parameters would change the checked-in module.
/// Update with: `cargo run -p fip-host-sim -- design --emit firmware/src/coefficients.rs`.
#[test]
fn coefficients_are_up_to_date() {
    let checked_in = include_str!("../firmware/src/coefficients.rs");
    let fresh = codegen::emit(&design());
    assert!(
        fresh == checked_in,
        "firmware/src/coefficients.rs is stale: run `host-sim design --emit {}`",
        codegen::COEFFICIENTS_PATH
    );
}

/// A pseudo-random disturbance in [-0.5, 0.5) (xorshift), the same for every run.
fn noise() -> impl FnMut() -> f64 {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

/// Closes the loop on the rigid model (f64) from a 10 degree tilt, with an input disturbance
/// and measurement noise (so the tracking error and the training signal are not zero); the
/// controller is `ctl(y) -> u`. Returns u per period.
fn rigid_run(
    d: &Design,
    n: usize,
    mut ctl: impl FnMut(u32, [f64; 3]) -> [f64; 2],
) -> Vec<[f64; 2]> {
    let rm = &d.rigid;
    let mut x = [0.0, 0.1745, 0.0, 0.0];
    let mut u_prev = [0.0; 2];
    let mut nz = noise();
    let mut out = Vec::new();
    for k in 0..n {
        let y3 = (0..4).map(|j| rm.c3[(0, j)] * x[j]).sum::<f64>()
            + rm.d3[(0, 0)] * u_prev[0]
            + rm.d3[(0, 1)] * u_prev[1];
        let y = [x[0] + 1e-4 * nz(), x[1] + 1e-3 * nz(), y3 + 0.1 * nz()];
        let u = ctl(k as u32, y);
        let w = [2.0 * nz() + (k as f64 * 0.01).sin(), 0.3 * nz()];
        let mut xn = [0.0; 4];
        for i in 0..4 {
            xn[i] = (0..4).map(|j| rm.ad[(i, j)] * x[j]).sum::<f64>()
                + rm.bd[(i, 0)] * (u[0] + w[0])
                + rm.bd[(i, 1)] * (u[1] + w[1]);
        }
        x = xn;
        u_prev = u;
        out.push(u);
    }
    out
}

/// The firmware (f32) computes the design's linear controller (f64 mirror in
/// `design::linear`) for every linear mode and both observer variants, each closing its own
/// loop on the rigid model (the controller alone is open-loop unstable, +3.45 1/s, so open-loop
/// comparisons would only measure that).
#[test]
fn firmware_matches_the_f64_design_model() {
    let d = design();
    for mode in [
        ControllerMode::Lqg,
        ControllerMode::Decentralized,
        ControllerMode::Integral,
    ] {
        for variant in [ObserverVariant::Fixed, ObserverVariant::Printed] {
            let cfg = Config {
                observer: variant,
                ..Config::default()
            };
            let mut fw = Controller::with_config(mode, cfg);
            let u_fw = rigid_run(&d, 5000, |k, y| {
                let c = fw.step(&SensorSample {
                    seq: k,
                    t_us: k as u64 * 2000,
                    y1_m: y[0] as f32,
                    y2_rad: y[1] as f32,
                    y3_m_s2: y[2] as f32,
                    ..Default::default()
                });
                [c.u1_v as f64, c.u2_n as f64]
            });
            let lin = linear::LinearController::new(&d, mode, variant == ObserverVariant::Printed);
            let mut s = vec![0.0; linear::NS];
            let u_lin = rigid_run(&d, 5000, |k, y| {
                let y = [y[0] as f32 as f64, y[1] as f32 as f64, y[2] as f32 as f64];
                if k == 0 {
                    (s[0], s[1], s[5], s[6]) = (y[0], y[1], y[0], y[1]);
                }
                let (next, out) = lin.step(&s, y, [0.0; 2]);
                s = next;
                out.u
            });
            if mode == ControllerMode::Integral && variant == ObserverVariant::Printed {
                // The printed observer turns the adaptation into positive feedback (design:
                // closed-loop eigenvalue +0.83 1/s): on the f32 firmware too, the rigid plant
                // leaves the guard's range within 40 s, which the fixed observer never does.
                for (v, expect_diverge) in [
                    (ObserverVariant::Printed, true),
                    (ObserverVariant::Fixed, false),
                ] {
                    let cfg = Config {
                        observer: v,
                        ..Config::default()
                    };
                    let mut fw = Controller::with_config(mode, cfg);
                    let mut held = false;
                    rigid_run(&d, 20_000, |k, y| {
                        let c = fw.step(&SensorSample {
                            seq: k,
                            t_us: k as u64 * 2000,
                            y1_m: y[0] as f32,
                            y2_rad: y[1] as f32,
                            y3_m_s2: y[2] as f32,
                            ..Default::default()
                        });
                        held |= c.status & fip_shared::status::SAFE_HOLD != 0;
                        [c.u1_v as f64, c.u2_n as f64]
                    });
                    assert_eq!(held, expect_diverge, "{v:?}: diverged = {held}");
                }
                continue;
            }
            let mut worst = [0.0f64; 2];
            let mut scale = [0.0f64; 2];
            for (a, b) in u_fw.iter().zip(&u_lin) {
                for i in 0..2 {
                    worst[i] = worst[i].max((a[i] - b[i]).abs());
                    scale[i] = scale[i].max(b[i].abs());
                }
            }
            for i in 0..2 {
                assert!(
                    worst[i] <= 1e-3 * scale[i] + 1e-6,
                    "{mode:?} {variant:?} u{}: |f32 - f64| up to {} (output up to {})",
                    i + 1,
                    worst[i],
                    scale[i]
                );
            }
            eprintln!("{mode:?} {variant:?}: worst {worst:?} of {scale:?}");
        }
    }
}

/// `controller_discrete_ss` closes the loop on the rigid model with the same eigenvalues as the
/// step-function closed loop (an independent assembly), and is stable.
#[test]
fn controller_state_space_closes_a_stable_rigid_loop() {
    let d = design();
    let rm = &d.rigid;
    for mode in [ControllerMode::Lqg, ControllerMode::Decentralized] {
        let (ac, bc, cc, dc) = d.controller_discrete_ss(mode);
        assert_eq!(bc.ncols(), 3);
        assert_eq!(cc.nrows(), 2);
        // Plant x (4), held u (2), controller: y = [C x; c3 x + d3 u_prev].
        let nc = ac.nrows();
        let n = 6 + nc;
        let mut cy = linalg::Mat::zeros(3, 6);
        cy.view_mut((0, 0), (2, 4)).copy_from(&rm.c);
        cy.view_mut((2, 0), (1, 4)).copy_from(&rm.c3);
        cy.view_mut((2, 4), (1, 2)).copy_from(&rm.d3);
        let mut a = linalg::Mat::zeros(n, n);
        let u_of_p = &dc * &cy; // 2x6
        a.view_mut((0, 0), (4, 4)).copy_from(&rm.ad);
        let bu = &rm.bd * &u_of_p;
        let mut top = a.view((0, 0), (4, 6)).into_owned();
        top += &bu;
        a.view_mut((0, 0), (4, 6)).copy_from(&top);
        a.view_mut((0, 6), (4, nc)).copy_from(&(&rm.bd * &cc));
        a.view_mut((4, 0), (2, 6)).copy_from(&u_of_p);
        a.view_mut((4, 6), (2, nc)).copy_from(&cc);
        a.view_mut((6, 0), (nc, 6)).copy_from(&(&bc * &cy));
        a.view_mut((6, 6), (nc, nc)).copy_from(&ac);
        let rho = linalg::spectral_radius(&a);
        assert!(rho < 1.0, "{mode:?}: spectral radius {rho}");
        // The same loop assembled by the probing code (with more, decoupled states): the
        // slowest eigenvalue agrees.
        let (full, ..) = linear::rigid_closed_loop(&d, mode, false);
        let rho_full = linalg::spectral_radius(&full);
        assert!((rho - rho_full).abs() < 1e-9, "{rho} vs {rho_full}");
    }
}

/// `host-sim design --json` carries the keys the issue promises, as arrays of rows of the
/// right shapes.
#[test]
fn design_json_has_the_promised_keys() {
    let j = design().to_json();
    let shape = |path: &[&str]| -> (usize, usize) {
        let mut v = &j;
        for p in path {
            v = v.get(p).unwrap_or_else(|| panic!("missing key {path:?}"));
        }
        let rows = v
            .as_array()
            .unwrap_or_else(|| panic!("{path:?} is not an array"));
        (rows.len(), rows[0].as_array().map_or(0, |r| r.len()))
    };
    assert_eq!(shape(&["rigid_model", "ad"]), (4, 4));
    assert_eq!(shape(&["rigid_model", "bd"]), (4, 2));
    assert_eq!(shape(&["rigid_model", "c"]), (2, 4));
    assert_eq!(shape(&["lqr", "q"]), (4, 4));
    assert_eq!(shape(&["lqr", "r"]), (1, 1));
    assert_eq!(shape(&["lqr", "k"]), (1, 4));
    assert_eq!(shape(&["kalman", "w"]), (4, 4));
    assert_eq!(shape(&["kalman", "v"]), (2, 2));
    assert_eq!(shape(&["kalman", "l"]), (4, 2));
    assert!(j["kalman"]["form"]
        .as_str()
        .unwrap()
        .contains("current estimate"));
    assert_eq!(shape(&["reference_model", "a"]), (8, 8));
    assert_eq!(shape(&["reference_model", "b"]), (8, 2));
    assert_eq!(shape(&["reference_model", "c"]), (3, 8));
    assert_eq!(shape(&["observer", "k"]), (4, 2));
    assert_eq!(shape(&["lyapunov_p"]), (9, 9));
    assert_eq!(shape(&["h_hat"]), (2, 2));
    assert!(j["acceleration_filter"]["a"].as_f64().unwrap() > 0.9);
}

/// The design JSON's 8-state `reference_model` (eq. (7): the rigid plant and the prediction of
/// the LQG closing it, input y_d) and the 4-state form the firmware runs
/// (`firmware_coefficients.reference`: x_m(k+1) = Acl (x_m - x_r) + x_r) are one model, as
/// docs/protocol.md says: started with the LQG's prediction at x_m(0) - x_r and a constant
/// y_d = [r, 0], the 8-state x_m is the 4-state x_m at every step, for r = 0 and r != 0. A
/// wrong block in either form, or a wrong start, separates them at once.
#[test]
fn the_8_state_reference_model_is_the_4_state_one_the_firmware_runs() {
    let j = design().to_json();
    let mat = |v: &serde_json::Value| -> nalgebra::DMatrix<f64> {
        let rows: Vec<Vec<f64>> = v
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect();
        nalgebra::DMatrix::from_fn(rows.len(), rows[0].len(), |i, k| rows[i][k])
    };
    let (a, b, c) = (
        mat(&j["reference_model"]["a"]),
        mat(&j["reference_model"]["b"]),
        mat(&j["reference_model"]["c"]),
    );
    let fw = codegen::coefficients_json(&codegen::coefficients(&design()));
    let acl = mat(&fw["reference"]["acl"]);
    let x0 = nalgebra::DVector::from_column_slice(&[0.01, 10f64.to_radians(), 0.0, 0.0]);
    for r in [0.0, 0.12] {
        let xr = nalgebra::DVector::from_column_slice(&[r, 0.0, 0.0, 0.0]);
        let yd = nalgebra::DVector::from_column_slice(&[r, 0.0]);
        let mut z = nalgebra::DVector::zeros(8);
        z.rows_mut(0, 4).copy_from(&x0);
        z.rows_mut(4, 4).copy_from(&(&x0 - &xr));
        let mut xm = x0.clone();
        for k in 0..3000 {
            let eight = z.rows(0, 4).into_owned();
            let err = (&eight - &xm).amax();
            assert!(
                err < 1e-5,
                "r = {r}, step {k}: 8-state {eight} vs 4-state {xm}"
            );
            // The outputs agree too (x_m, theta_m).
            let y = &c * &z;
            assert!((y[0] - xm[0]).abs() < 1e-5 && (y[1] - xm[1]).abs() < 1e-5);
            z = &a * &z + &b * &yd;
            xm = &acl * (&xm - &xr) + &xr;
        }
        assert!((xm[0] - r).abs() < 1e-3, "r = {r}: x_m after 6 s {xm}");
    }
}
