//! The beam's modal frequencies against references nobody here wrote: the exact frequency
//! equation of a clamped-free beam with a tip mass and tip inertia (Karnovsky and Lebed 7.5.3,
//! as the textbook prints it), solved here by its own bracketing and bisection, and Greenhill's
//! self-buckling load.

use fip_host_sim::plant::{linear, Model};
use fip_host_sim::Params;
use nalgebra::DMatrix;

/// The textbook's frequency equation, written out as printed.
fn freq_eq(l: f64, mu: f64, j: f64) -> f64 {
    let (c, s, ch, sh) = (l.cos(), l.sin(), l.cosh(), l.sinh());
    1.0 + c * ch + mu * l * (c * sh - s * ch) - j * l.powi(3) * (s * ch + c * sh)
        + mu * j * l.powi(4) * (1.0 - c * ch)
}

/// The first `count` roots, scanning in steps of 0.001 and bisecting 100 times.
fn exact_lambdas(mu: f64, j: f64, count: usize) -> Vec<f64> {
    let mut out = Vec::new();
    let mut a = 1e-4;
    while out.len() < count {
        let b = a + 1e-3;
        if freq_eq(a, mu, j).signum() != freq_eq(b, mu, j).signum() {
            let (mut lo, mut hi) = (a, b);
            for _ in 0..100 {
                let m = 0.5 * (lo + hi);
                if freq_eq(m, mu, j).signum() == freq_eq(lo, mu, j).signum() {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            out.push(0.5 * (lo + hi));
        }
        a = b;
        assert!(a < 100.0, "roots not found");
    }
    out
}

fn params_with(mu: f64, j: f64) -> Params {
    let mut p = Params::nominal();
    let (ra, l) = (p.beam.mass_per_length_kg_m, p.beam.length_m);
    p.tip.mass_kg = mu * ra * l;
    p.tip.inertia_kgm2 = j * ra * l.powi(3);
    p.beam.modes = 4;
    p
}

#[test]
fn the_reference_itself_gives_the_textbook_values() {
    assert!((exact_lambdas(0.0, 0.0, 1)[0] - 1.875104).abs() < 1e-6);
    assert!((exact_lambdas(1.0, 0.0, 1)[0] - 1.247917).abs() < 1e-6);
}

#[test]
fn clamped_frequencies_match_the_exact_equation() {
    for (mu, j) in [
        (0.0, 0.0),
        (0.1, 0.0),
        (0.5, 0.0),
        (0.1 / 0.12, 0.0), // the nominal plant
        (1.0, 0.0),
        (5.0, 0.0),
        (1.0, 0.01),
        (0.5, 0.1),
    ] {
        let p = params_with(mu, j);
        let model = Model::flexible(&p).unwrap();
        let hz = linear::clamped_modes_hz(&model).unwrap();
        let w0 = (p.beam.ei_nm2 / (p.beam.mass_per_length_kg_m * p.beam.length_m.powi(4))).sqrt();
        let exact: Vec<f64> = exact_lambdas(mu, j, 4)
            .iter()
            .map(|l| l * l * w0 / (2.0 * std::f64::consts::PI))
            .collect();
        let rel = |i: usize| (hz[i] - exact[i]).abs() / exact[i];
        println!("mu {mu:.3} j {j}: model {hz:?} exact {exact:?}");
        assert!(rel(0) < 1e-3, "mu {mu} j {j}: first mode off by {}", rel(0));
        assert!(
            rel(1) < 1e-2,
            "mu {mu} j {j}: second mode off by {}",
            rel(1)
        );
        assert!(
            rel(2) < 1e-2 && rel(3) < 1e-2,
            "mu {mu} j {j}: higher modes {hz:?} vs {exact:?}"
        );
    }
}

/// Smallest eigenvalue of the linearised q stiffness K - g G (N/m).
fn min_q_stiffness(p: &Params) -> f64 {
    let model = Model::flexible(p).unwrap();
    let n = model.n;
    let kg = DMatrix::from_fn(n, n, |i, j| model.k[i][j] - p.gravity_m_s2 * model.gg[i][j]);
    kg.symmetric_eigenvalues().min()
}

#[test]
fn greenhill_self_buckling() {
    // Mt = 0: K - gG loses positive definiteness at rhoA g L^3 / EI = 7.837.
    let mut p = Params::nominal();
    p.tip.mass_kg = 0.0;
    p.tip.inertia_kgm2 = 0.0;
    p.beam.modes = 6;
    let (ra, l, g) = (p.beam.mass_per_length_kg_m, p.beam.length_m, p.gravity_m_s2);
    let at = |gamma: f64| {
        let mut q = p.clone();
        q.beam.ei_nm2 = ra * g * l.powi(3) / gamma;
        min_q_stiffness(&q)
    };
    assert!(
        at(7.837 * 0.99) > 0.0,
        "must be stable just below Greenhill's load"
    );
    assert!(
        at(7.837 * 1.01) < 0.0,
        "must buckle just above Greenhill's load"
    );
    let (mut lo, mut hi) = (7.0, 9.0);
    for _ in 0..60 {
        let m = 0.5 * (lo + hi);
        if at(m) > 0.0 {
            lo = m;
        } else {
            hi = m;
        }
    }
    let critical = 0.5 * (lo + hi);
    println!("critical rhoA g L^3 / EI = {critical}");
    assert!(
        (critical - 7.837).abs() / 7.837 < 1e-3,
        "critical load {critical}"
    );
}
