//! Conservation and balance laws of the nonlinear model: with friction, back-EMF and damping off
//! and no input the energy and the horizontal momentum are conserved over a large swing; with
//! inputs (and every loss on) dE/dt = F1 xd + F2 . v_tip - qd^T C qd; and y3 is the tip's
//! acceleration along b2, checked against a finite difference of the tip position.

use fip_host_sim::plant::integrator::{Rk4, StateVec, MAX_STATE};
use fip_host_sim::plant::model::MAX_DOF;
use fip_host_sim::plant::{Input, Method, Model, Plant, PlantKind};
use fip_host_sim::Params;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn lossless() -> Params {
    let mut p = Params::nominal();
    p.actuator.a2_ns_m = 0.0;
    p.cart.friction_ns_m = 0.0;
    p.beam.damping_ratio = 0.0;
    p
}

/// Largest |E - E0| (J), |p - p0| (kg m/s), kinetic energy (J), cart momentum (kg m/s), swing
/// (rad) and |thd| (rad/s) over 3 s of free motion from the given start.
struct Drift {
    de: f64,
    dp: f64,
    e0: f64,
    t_max: f64,
    p_scale: f64,
    swing: f64,
    thd_max: f64,
    substeps: usize,
}

fn drift(kind: PlantKind, theta0: f64, bend_j: f64, method: Method, substeps: usize) -> Drift {
    let mut p = lossless();
    p.integrator.method = method;
    p.integrator.substeps_per_period = substeps;
    let mut plant = Plant::new(&p, kind).unwrap();
    let m = plant.model().clone();
    let dof = m.dof();
    let mut pos = vec![0.0; dof];
    let mut vel = vec![0.0; dof];
    pos[1] = theta0;
    vel[0] = 0.3;
    // Each mode bent to `bend_j` of strain energy (1/2 omega^2 q^2, mass-normalised modes).
    for i in 0..m.n {
        pos[2 + i] = (2.0 * bend_j).sqrt() / m.omega_rad_s[i];
    }
    plant.set_state(&pos, &vel);
    let o0 = plant.observe();
    let mut d = Drift {
        de: 0.0,
        dp: 0.0,
        e0: o0.energy_j,
        t_max: 0.0,
        p_scale: 0.0,
        swing: 0.0,
        thd_max: 0.0,
        substeps: plant.substeps(),
    };
    let zero = vec![0.0; dof];
    for _ in 0..1500 {
        plant.advance();
        let o = plant.observe();
        let (pos, _) = plant.pos_vel();
        d.t_max = d.t_max.max(o.energy_j - m.energy_j(pos, &zero));
        d.p_scale = d.p_scale.max((m.m_total_kg * o.xdot_m_s).abs());
        d.swing = d.swing.max((o.theta_rad - theta0).abs());
        d.thd_max = d.thd_max.max(o.thetadot_rad_s.abs());
        d.de = d.de.max((o.energy_j - d.e0).abs());
        d.dp = d.dp.max((o.momentum_x_kg_m_s - o0.momentum_x_kg_m_s).abs());
    }
    d
}

/// The brief's case at the automatic step: a tilted start (the cart pushed at 0.3 m/s), no input,
/// a swing over the bottom and back; the beam is excited by the swing itself.
fn check_conservation(kind: PlantKind, theta0: f64) {
    let d = drift(kind, theta0, 0.0, Params::nominal().integrator.method, 0);
    // Relative to the smaller of |E0| and the largest kinetic energy of the swing.
    let rel_e = d.de / d.e0.abs().min(d.t_max);
    let rel_p = d.dp / d.p_scale;
    println!(
        "{kind:?}: {} sub-steps, swing {:.2} rad, max |thd| {:.1} rad/s, E0 {:.4} J, T_max {:.4} J, \
         |dE| {:.3e} J (rel {rel_e:.2e}), |dp| {:.3e} (rel {rel_p:.2e} of {:.3})",
        d.substeps, d.swing, d.thd_max, d.e0, d.t_max, d.de, d.dp, d.p_scale
    );
    assert!(d.swing > 2.0, "not a large swing: {}", d.swing);
    assert!(rel_e < 1e-6, "energy drift {rel_e:e}");
    assert!(rel_p < 1e-6, "momentum drift {rel_p:e}");
}

/// A beam bent at the start (1 mJ in each mode) swings much harder (|thd| about 18 rad/s, past
/// the first clamped frequency): the drift is then larger at the automatic step, and it must be
/// the integrator's alone, shrinking at RK4's order as the step is halved.
#[test]
fn drift_of_a_bent_start_is_the_integrators() {
    let d10 = drift(PlantKind::Flexible, 0.5, 1e-3, Method::Rk4, 10);
    let d20 = drift(PlantKind::Flexible, 0.5, 1e-3, Method::Rk4, 20);
    let d40 = drift(PlantKind::Flexible, 0.5, 1e-3, Method::Rk4, 40);
    let rel = |d: &Drift| d.de / d.e0;
    println!(
        "bent start, max |thd| {:.1} rad/s: rel |dE| {:.2e} (10 sub-steps), {:.2e} (20), {:.2e} (40)",
        d10.thd_max,
        rel(&d10),
        rel(&d20),
        rel(&d40)
    );
    assert!(rel(&d10) / rel(&d20) > 16.0 && rel(&d20) / rel(&d40) > 16.0);
    assert!(rel(&d40) < 1e-7);
}

/// Free swing from 37 degrees for 2.5 s (over the bottom: |thd| up to about 8 rad/s), lossless,
/// with the default integrator and with the reference one (`params/reference-rk4-10.toml`):
/// the energy drift stays below 1e-6 of E0 for both, on the nominal 3-mode plant and with 8 modes.
#[test]
fn energy_drift_of_a_37_degree_swing() {
    let reference = fip_host_sim::bench::plant::with_reference_integrator(&lossless());
    for (name, base) in [("default", lossless()), ("rk4-10", reference)] {
        for modes in [3, 8] {
            let mut p = base.clone();
            p.beam.modes = modes;
            let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
            plant.reset(37f64.to_radians());
            let e0 = plant.observe().energy_j;
            let (mut de, mut thd_max) = (0.0f64, 0.0f64);
            let (mut swing, ev0) = (0.0f64, plant.evaluations());
            for _ in 0..1250 {
                plant.advance();
                let o = plant.observe();
                de = de.max((o.energy_j - e0).abs());
                thd_max = thd_max.max(o.thetadot_rad_s.abs());
                swing = swing.max((o.theta_rad - 37f64.to_radians()).abs());
            }
            let rel = de / e0.abs();
            println!(
                "{name}, {modes} modes, {} steps/period ({:.1} evaluations): swing {swing:.2} rad, \
                 max |thd| {thd_max:.1} rad/s, E0 {e0:.4} J, max |dE|/E0 {rel:.2e}",
                plant.substeps(),
                (plant.evaluations() - ev0) as f64 / 1250.0
            );
            assert!(swing > 1.2, "not a swing over the bottom: {swing}");
            assert!(rel < 1e-6, "{name}, {modes} modes: energy drift {rel:e}");
        }
    }
}

#[test]
fn energy_and_momentum_conserved_flexible() {
    check_conservation(PlantKind::Flexible, 0.5);
}

#[test]
fn energy_and_momentum_conserved_rigid() {
    check_conservation(PlantKind::Rigid, 0.5);
}

#[test]
fn energy_and_momentum_conserved_eight_modes() {
    let mut p = lossless();
    p.beam.modes = 8;
    let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
    plant.reset(0.5);
    let e0 = plant.observe().energy_j;
    let mut de = 0.0f64;
    let mut dp = 0.0f64;
    let mut scale = 0.0f64;
    for _ in 0..1500 {
        plant.advance();
        let o = plant.observe();
        de = de.max((o.energy_j - e0).abs());
        dp = dp.max(o.momentum_x_kg_m_s.abs());
        scale = scale.max((plant.model().m_total_kg * o.xdot_m_s).abs());
    }
    println!(
        "8 modes, {} sub-steps: |dE|/E0 {:.2e}, |dp| rel {:.2e}",
        plant.substeps(),
        de / e0,
        dp / scale
    );
    assert!(de / e0 < 1e-6 && dp / scale < 1e-6);
}

/// A random state of moderate size: angles within +-1 rad, modal coordinates of a few mm.
/// Inputs within the rig's range: u1 in +-10 V, u2 in +-2 N.
fn random_input(rng: &mut ChaCha8Rng) -> Input {
    Input {
        u1_v: rng.gen_range(-10.0..10.0),
        u2_n: rng.gen_range(-2.0..2.0),
        ..Default::default()
    }
}

fn random_state(rng: &mut ChaCha8Rng, dof: usize) -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
    let mut pos = [0.0; MAX_DOF];
    let mut vel = [0.0; MAX_DOF];
    pos[0] = rng.gen_range(-0.3..0.3);
    pos[1] = rng.gen_range(-1.0..1.0);
    vel[0] = rng.gen_range(-1.0..1.0);
    vel[1] = rng.gen_range(-3.0..3.0);
    for i in 2..dof {
        let amp = 0.002 / (i - 1) as f64;
        pos[i] = rng.gen_range(-amp..amp);
        vel[i] = rng.gen_range(-0.1..0.1);
    }
    (pos, vel)
}

/// Tip position from docs/model.md's geometry, written here apart from the model.
fn tip(m: &Model, pos: &[f64]) -> [f64; 2] {
    let w: f64 = (0..m.n).map(|i| m.phi_tip[i] * pos[2 + i]).sum();
    let (s, c) = pos[1].sin_cos();
    [pos[0] + m.length_m * s + w * c, m.length_m * c - w * s]
}

fn b2(m: &Model, pos: &[f64]) -> [f64; 2] {
    let beta: f64 = (0..m.n).map(|i| m.dphi_tip[i] * pos[2 + i]).sum();
    [(pos[1] + beta).cos(), -(pos[1] + beta).sin()]
}

fn models() -> Vec<Model> {
    let mut p = Params::nominal();
    p.cart.friction_ns_m = 5.4;
    p.beam.damping_ratio = 0.02;
    p.tip.inertia_kgm2 = 2e-4;
    let mut out = vec![Model::flexible(&p).unwrap(), Model::rigid(&p)];
    p.beam.modes = 6;
    out.push(Model::flexible(&p).unwrap());
    out
}

#[test]
fn power_balance_with_inputs() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for m in models() {
        let dof = m.dof();
        for _ in 0..200 {
            let (pos, vel) = random_state(&mut rng, dof);
            // With a tip disturbance force as well: the power balance covers it.
            let u = Input {
                tip_n: rng.gen_range(-2.0..2.0),
                ..random_input(&mut rng)
            };
            let mut acc = [0.0; MAX_DOF];
            m.accelerations(&pos, &vel, u, &mut acc);
            // dE/dt along the motion, by central differences with Richardson extrapolation.
            let shifted = |t: f64| {
                let (mut p, mut v) = (pos, vel);
                for i in 0..dof {
                    p[i] += t * vel[i];
                    v[i] += t * acc[i];
                }
                (p, v)
            };
            let central = |eps: f64| {
                let ((pp, vp), (pm, vm)) = (shifted(eps), shifted(-eps));
                (m.energy_j(&pp, &vp) - m.energy_j(&pm, &vm)) / (2.0 * eps)
            };
            let eps = 1e-5;
            let de_dt = (4.0 * central(0.5 * eps) - central(eps)) / 3.0;
            let ((pp, _), (pm, _)) = (shifted(eps), shifted(-eps));
            // F1 xd + F2 . v_tip - qd^T C qd, with v_tip from the geometry above.
            let f1 = m.a1_n_per_v * u.u1_v - m.cart_damping_ns_m * vel[0];
            // Tip velocity: the position's derivative along p + t vel (exact to O(eps^2) and
            // far below the tolerance for this smooth map).
            let (tp, tm) = (tip(&m, &pp), tip(&m, &pm));
            let v_tip = [(tp[0] - tm[0]) / (2.0 * eps), (tp[1] - tm[1]) / (2.0 * eps)];
            let n2 = b2(&m, &pos);
            // The thruster's -ka u2 b2 and the disturbance's +tip_n b2.
            let f_tip = u.tip_n - m.ka * u.u2_n;
            let f2 = [f_tip * n2[0], f_tip * n2[1]];
            let mut damping = 0.0;
            for i in 0..m.n {
                for j in 0..m.n {
                    damping += vel[2 + i] * m.c[i][j] * vel[2 + j];
                }
            }
            let power = f1 * vel[0] + f2[0] * v_tip[0] + f2[1] * v_tip[1] - damping;
            let scale =
                f1.abs() * vel[0].abs() + f_tip.abs() * (v_tip[0].hypot(v_tip[1])) + damping + 1.0;
            assert!(
                (de_dt - power).abs() < 1e-6 * scale,
                "n = {}: dE/dt {de_dt} vs power {power}",
                m.n
            );
            assert!((power - m.power_w(&pos, &vel, u)).abs() < 1e-6 * scale);
        }
    }
}

#[test]
fn y3_is_the_tip_acceleration_along_b2() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for m in models() {
        let dof = m.dof();
        for _ in 0..200 {
            let (pos, vel) = random_state(&mut rng, dof);
            let u = random_input(&mut rng);
            let mut acc = [0.0; MAX_DOF];
            let y3 = m.accelerations(&pos, &vel, u, &mut acc);
            // Second derivative of the tip position along p(t) = pos + t vel + t^2/2 acc.
            // (Central second differences at h and h/2, Richardson-extrapolated.)
            let path = |t: f64| {
                let mut p = pos;
                for i in 0..dof {
                    p[i] += t * vel[i] + 0.5 * t * t * acc[i];
                }
                tip(&m, &p)
            };
            let second = |h: f64| {
                let (a, o, b) = (path(-h), path(0.0), path(h));
                [
                    (a[0] - 2.0 * o[0] + b[0]) / (h * h),
                    (a[1] - 2.0 * o[1] + b[1]) / (h * h),
                ]
            };
            let h = 2e-5;
            let (d1, d2) = (second(h), second(0.5 * h));
            let acc_tip = [(4.0 * d2[0] - d1[0]) / 3.0, (4.0 * d2[1] - d1[1]) / 3.0];
            let n2 = b2(&m, &pos);
            let along = acc_tip[0] * n2[0] + acc_tip[1] * n2[1];
            let scale = acc_tip[0].hypot(acc_tip[1]) + 1.0;
            assert!(
                (y3 - along).abs() < 1e-5 * scale,
                "n = {}: y3 {y3} vs {along}",
                m.n
            );
        }
    }
}

#[test]
fn y3_senses_gravity_when_set() {
    let mut p = Params::nominal();
    let plain = Model::flexible(&p).unwrap();
    p.sensors.accel_senses_gravity = true;
    let with_g = Model::flexible(&p).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..50 {
        let (pos, vel) = random_state(&mut rng, plain.dof());
        let mut acc = [0.0; MAX_DOF];
        let u = Input::default();
        let d = with_g.accelerations(&pos, &vel, u, &mut acc)
            - plain.accelerations(&pos, &vel, u, &mut acc);
        let n2 = b2(&plain, &pos);
        // The accelerometer senses a - g_vec with g_vec = (0, -g): the extra term is g . b2 (-1).
        assert!((d - p.gravity_m_s2 * n2[1]).abs() < 1e-12, "{d}");
    }
}

/// Integrates `model` from (pos, vel) for `steps` RK4 steps of `h` with `u` held, returning the
/// trajectory of states.
fn trajectory(
    m: &Model,
    pos: &[f64],
    vel: &[f64],
    u: Input,
    h: f64,
    steps: usize,
) -> Vec<StateVec> {
    let dof = m.dof();
    let mut x: StateVec = [0.0; MAX_STATE];
    x[..dof].copy_from_slice(&pos[..dof]);
    x[dof..2 * dof].copy_from_slice(&vel[..dof]);
    let mut rk = Rk4::default();
    let mut out = vec![x];
    for _ in 0..steps {
        rk.step(m, &mut x, &u, h);
        out.push(x);
    }
    out
}

#[test]
fn y3_matches_a_finite_difference_of_the_integrated_tip_velocity() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for m in models() {
        let dof = m.dof();
        for _ in 0..20 {
            let (pos, vel) = random_state(&mut rng, dof);
            let u = random_input(&mut rng);
            let h = 1e-6;
            let traj = trajectory(&m, &pos, &vel, u, h, 2);
            let v = |x: &StateVec| m.tip_velocity(&x[..dof], &x[dof..2 * dof]);
            let (v0, v2) = (v(&traj[0]), v(&traj[2]));
            let a_tip = [(v2[0] - v0[0]) / (2.0 * h), (v2[1] - v0[1]) / (2.0 * h)];
            let mid = &traj[1];
            let mut acc = [0.0; MAX_DOF];
            let y3 = m.accelerations(&mid[..dof], &mid[dof..2 * dof], u, &mut acc);
            let n2 = b2(&m, &mid[..dof]);
            let along = a_tip[0] * n2[0] + a_tip[1] * n2[1];
            assert!(
                (y3 - along).abs() < 1e-5 * (1.0 + a_tip[0].hypot(a_tip[1])),
                "n = {}: y3 {y3} vs d(v_tip)/dt . b2 {along}",
                m.n
            );
        }
    }
}

#[test]
fn energy_change_equals_the_work_of_the_inputs_and_losses_over_a_run() {
    // With every loss on and the inputs held piecewise (ZOH, changing every 2 ms), the energy
    // gained over 0.5 s equals the integral of F1 xd + F2 . v_tip - qd^T C qd.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for m in models() {
        let dof = m.dof();
        let mut pos = [0.0; MAX_DOF];
        pos[1] = 0.2;
        let vel = [0.0; MAX_DOF];
        let e_start = m.energy_j(&pos, &vel);
        let (mut p, mut v) = (pos, vel);
        let (mut work, mut gross) = (0.0, 0.0);
        let h = 2e-5;
        for _ in 0..250 {
            let u = Input {
                u1_v: rng.gen_range(-5.0..5.0),
                u2_n: rng.gen_range(-1.0..1.0),
                ..Default::default()
            };
            let traj = trajectory(&m, &p, &v, u, h, 100);
            // Simpson's rule over the period's 100 steps.
            let power: Vec<f64> = traj
                .iter()
                .map(|x| m.power_w(&x[..dof], &x[dof..2 * dof], u))
                .collect();
            for k in (0..100).step_by(2) {
                work += h / 3.0 * (power[k] + 4.0 * power[k + 1] + power[k + 2]);
                gross += h / 3.0 * (power[k].abs() + 4.0 * power[k + 1].abs() + power[k + 2].abs());
            }
            let last = traj[100];
            p[..dof].copy_from_slice(&last[..dof]);
            v[..dof].copy_from_slice(&last[dof..2 * dof]);
        }
        let de = m.energy_j(&p, &v) - e_start;
        println!(
            "n = {}: dE {de:.6e} J, work {work:.6e} J, gross {gross:.3e} J",
            m.n
        );
        assert!(
            (de - work).abs() < 1e-6 * gross,
            "n = {}: dE {de} vs work {work}",
            m.n
        );
    }
}
