//! Study tool for the adaptation gains (the evidence in `DesignConfig`'s doc comment): runs
//! decentralized, coordinated and integral on the nominal flexible plant for 10 s from each
//! tilt and prints their metrics and the cuts of coordinated and integral against
//! decentralized.
//!
//! `cargo run --release -p fip-host-sim --example tune_probe -- [GAMMA_M_X [INTEGRAL_X
//! [R1_X [GAMMA_N_X]]]]` scales Gamma_M, the integral baseline's gain, the u1 column of the
//! training matrix (r1) and Gamma_N of the generated coefficients (default 1 each).
//! Environment: `TH=5,10,15` tilts (deg), `NOQ=1` turns encoder quantisation off,
//! `U1MAX=10` sets the u1 limit (V), `AW=freeze` freezes the adaptation while saturated,
//! `NOLQG=1` turns the LQG's observer-based anti-windup off.

use anyhow::{Context, Result};
use fip_firmware::{coefficients::COEFFICIENTS, AntiWindup, Controller};
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_host_sim::sim::link::InProcess;
use fip_host_sim::{params::Params, plant::PlantKind};
use fip_shared::ControllerMode;

fn main() -> Result<()> {
    let scales: Vec<f32> = std::env::args()
        .skip(1)
        .map(|s| {
            s.parse()
                .with_context(|| format!("scale {s:?} is not a number"))
        })
        .collect::<Result<_>>()?;
    let scale = |i: usize| scales.get(i).copied().unwrap_or(1.0);
    let mut p = Params::nominal();
    if std::env::var_os("NOQ").is_some() {
        p.sensors.quantize = false;
    }
    if let Ok(v) = std::env::var("U1MAX") {
        p.limits.u1_max_v = v.parse().context("U1MAX (V)")?;
    }
    let tilts: Vec<f64> = match std::env::var("TH") {
        Ok(s) => s
            .split(',')
            .map(|x| x.parse().with_context(|| format!("tilt {x:?}")))
            .collect::<Result<_>>()?,
        Err(_) => vec![5.0, 10.0, 15.0],
    };
    let mut c = COEFFICIENTS;
    c.adaptation.gamma_m *= scale(0);
    c.integral.gain *= scale(1);
    // r1's column of P B-bar H-hat: row 0 of the stored transpose.
    c.observer.training_t.row_mut(0).scale_mut(scale(2));
    c.adaptation.gamma_n *= scale(3);
    for th in tilts {
        let mut res = Vec::new();
        for mode in [
            ControllerMode::Decentralized,
            ControllerMode::Coordinated,
            ControllerMode::Integral,
        ] {
            let scn = Scenario {
                mode,
                plant: PlantKind::Flexible,
                params: p.clone(),
                theta0_rad: th.to_radians(),
                duration_s: 10.0,
                stop_on_divergence: true,
                events: Default::default(),
            };
            let mut cfg = scn.controller_config();
            if std::env::var("AW").as_deref() == Ok("freeze") {
                cfg.anti_windup = AntiWindup::Freeze;
            }
            cfg.lqg_sees_applied_u1 = std::env::var_os("NOLQG").is_none();
            let mut link = InProcess {
                controller: Controller::with_coefficients(mode, cfg, c),
            };
            res.push(closed_loop::run(&scn, &mut link)?.report);
        }
        let (d, co, i) = (&res[0], &res[1], &res[2]);
        println!(
            "th0={th} rms x / theta / y3: dec {:.4} {:.4} {:.3} | coord {:.4} {:.4} {:.3} | \
             int {:.4} {:.4} {:.3}",
            d.rms_x_err_m,
            d.rms_theta_err_rad,
            d.rms_y3_m_s2,
            co.rms_x_err_m,
            co.rms_theta_err_rad,
            co.rms_y3_m_s2,
            i.rms_x_err_m,
            i.rms_theta_err_rad,
            i.rms_y3_m_s2
        );
        let cut = |a: f64, b: f64| 100.0 * (a - b) / a;
        for (name, r) in [("coord", co), ("integ", i)] {
            println!(
                "th0={th} {name}: x cut {:.1} %, theta cut {:.1} %, y3 {:+.1} %, diverged {}",
                cut(d.rms_x_err_m, r.rms_x_err_m),
                cut(d.rms_theta_err_rad, r.rms_theta_err_rad),
                -cut(d.rms_y3_m_s2, r.rms_y3_m_s2),
                r.diverged
            );
        }
    }
    Ok(())
}
