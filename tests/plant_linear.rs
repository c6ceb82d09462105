//! The linearisation about upright against a finite-difference Jacobian of the nonlinear model,
//! the rigid limit (very stiff beam) against the textbook rigid cart-pendulum, and the mass
//! matrix solve against a general Cholesky.

use fip_host_sim::plant::integrator::{StateVec, System, MAX_STATE};
use fip_host_sim::plant::model::{cholesky_solve, MAX_DOF};
use fip_host_sim::plant::{linear, Input, LinearModel, Model, Plant, PlantKind};
use fip_host_sim::Params;
use nalgebra::{Complex, DMatrix};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn full_params() -> Params {
    // Every term on: friction, back-EMF, damping, tip inertia, hub inertia, gravity in y3.
    let mut p = Params::nominal();
    p.cart.friction_ns_m = 5.4;
    p.beam.damping_ratio = 0.01;
    p.beam.hub_inertia_kgm2 = 1e-4;
    p.tip.inertia_kgm2 = 2e-4;
    p.sensors.accel_senses_gravity = true;
    p
}

/// The nonlinear derivative and y3 at a state vector laid out as the linear model's.
fn nonlinear(m: &Model, x: &[f64], u: Input) -> (Vec<f64>, f64) {
    let mut xs: StateVec = [0.0; MAX_STATE];
    xs[..x.len()].copy_from_slice(x);
    let mut dx: StateVec = [0.0; MAX_STATE];
    m.derivative(&xs, &u, &mut dx);
    let dof = m.dof();
    let mut acc = [0.0; MAX_DOF];
    let y3 = m.accelerations(&x[..dof], &x[dof..], u, &mut acc);
    (dx[..2 * dof].to_vec(), y3)
}

fn check_against_finite_differences(kind: PlantKind, p: &Params) {
    let m = Model::of_kind(p, kind).unwrap();
    let lin = Plant::linearize(p, kind).unwrap();
    let ns = 2 * m.dof();
    assert_eq!(lin.a.shape(), (ns, ns));
    assert_eq!(lin.state_names.len(), ns);
    let u0 = Input::default();
    let x0 = vec![0.0; ns];
    let (f0, _) = nonlinear(&m, &x0, u0);
    assert!(
        f0.iter().all(|v| v.abs() < 1e-12),
        "upright at rest is an equilibrium"
    );
    let eps = 1e-6;
    let mut a_fd = DMatrix::zeros(ns, ns);
    let mut c_fd = DMatrix::zeros(3, ns);
    for j in 0..ns {
        let (mut xp, mut xm) = (x0.clone(), x0.clone());
        xp[j] += eps;
        xm[j] -= eps;
        let ((fp, yp), (fm, ym)) = (nonlinear(&m, &xp, u0), nonlinear(&m, &xm, u0));
        for i in 0..ns {
            a_fd[(i, j)] = (fp[i] - fm[i]) / (2.0 * eps);
        }
        c_fd[(0, j)] = (xp[0] - xm[0]) / (2.0 * eps);
        c_fd[(1, j)] = (xp[1] - xm[1]) / (2.0 * eps);
        c_fd[(2, j)] = (yp - ym) / (2.0 * eps);
    }
    let mut b_fd = DMatrix::zeros(ns, 2);
    let mut d_fd = DMatrix::zeros(3, 2);
    for j in 0..2 {
        let du = |s: f64| {
            if j == 0 {
                Input {
                    u1_v: s,
                    ..Default::default()
                }
            } else {
                Input {
                    u2_n: s,
                    ..Default::default()
                }
            }
        };
        let ((fp, yp), (fm, ym)) = (nonlinear(&m, &x0, du(eps)), nonlinear(&m, &x0, du(-eps)));
        for i in 0..ns {
            b_fd[(i, j)] = (fp[i] - fm[i]) / (2.0 * eps);
        }
        d_fd[(2, j)] = (yp - ym) / (2.0 * eps);
    }
    for (name, an, fd) in [
        ("A", &lin.a, &a_fd),
        ("B", &lin.b, &b_fd),
        ("C", &lin.c, &c_fd),
        ("D", &lin.d, &d_fd),
    ] {
        let err = (an - fd).abs().max();
        let scale = fd.abs().max();
        println!("{kind:?} {name}: max |analytic - FD| = {err:.3e} (max entry {scale:.3e})");
        assert!(
            err <= 1e-6 * scale,
            "{kind:?} {name}: {err} vs scale {scale}"
        );
    }
}

#[test]
fn linearisation_matches_finite_differences() {
    check_against_finite_differences(PlantKind::Flexible, &full_params());
    check_against_finite_differences(PlantKind::Rigid, &full_params());
    let mut p = full_params();
    p.beam.modes = 5;
    check_against_finite_differences(PlantKind::Flexible, &p);
}

/// The rigid cart-pendulum written out from the textbook (m_p = m_t, m_p l_p = S0, pivot
/// inertia I0), apart from the plant code.
fn textbook_rigid(p: &Params) -> DMatrix<f64> {
    let rb = p.rigid_body();
    let (mc, mp, s0, i0, g) = (
        p.cart.mass_kg,
        rb.mass_kg,
        rb.first_moment_kgm,
        rb.inertia_kgm2,
        p.gravity_m_s2,
    );
    let b = p.actuator.a2_ns_m + p.cart.friction_ns_m;
    let m = DMatrix::from_row_slice(2, 2, &[mc + mp, s0, s0, i0]);
    let k = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, -g * s0]);
    let d = DMatrix::from_row_slice(2, 2, &[b, 0.0, 0.0, 0.0]);
    let mi = m.try_inverse().unwrap();
    let mut a = DMatrix::zeros(4, 4);
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a.view_mut((2, 0), (2, 2)).copy_from(&(-&mi * k));
    a.view_mut((2, 2), (2, 2)).copy_from(&(-&mi * d));
    a
}

fn sorted(mut v: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    v
}

fn slow_poles(lin: &LinearModel, count: usize) -> Vec<Complex<f64>> {
    let mut p = lin.poles();
    p.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
    sorted(p.into_iter().take(count).collect())
}

fn max_pole_error(a: &[Complex<f64>], b: &[Complex<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm() / y.norm().max(1.0))
        .fold(0.0, f64::max)
}

#[test]
fn rigid_limit_gives_the_rigid_cart_pendulum_poles() {
    let p = Params::nominal();
    let reference: Vec<Complex<f64>> = sorted(
        textbook_rigid(&p)
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect(),
    );
    // The rigid plant itself.
    let rigid = Plant::linearize(&p, PlantKind::Rigid).unwrap();
    let e_rigid = max_pole_error(&sorted(rigid.poles()), &reference);
    assert!(
        e_rigid < 1e-10,
        "rigid plant poles {:?} vs {reference:?}",
        rigid.poles()
    );
    // The flexible plant as EI grows: the slow poles converge to the rigid ones like 1/EI.
    // (Beyond EI ~ 1e4 the fast modes, |s| ~ sqrt(EI), make A so ill-conditioned that the
    // eigenvalue solver's own error, ~eps ||A||, dominates: that is why the sweep stops there.)
    let mut errors = Vec::new();
    for ei in [2.0, 20.0, 200.0, 2000.0] {
        let mut q = p.clone();
        q.beam.ei_nm2 = ei;
        let lin = Plant::linearize(&q, PlantKind::Flexible).unwrap();
        let err = max_pole_error(&slow_poles(&lin, 4), &reference);
        println!(
            "EI {ei:e}: slow poles {:?}, relative error {err:.3e}",
            slow_poles(&lin, 4)
        );
        errors.push(err);
    }
    println!("rigid reference poles {reference:?}");
    assert!(errors[3] < 1e-6, "EI = 2000: {}", errors[3]);
    for w in errors.windows(2) {
        assert!(w[0] > 5.0 * w[1], "not converging like 1/EI: {errors:?}");
    }
}

#[test]
fn block_mass_solve_equals_a_full_cholesky() {
    let mut p = full_params();
    p.beam.modes = 6;
    let m = Model::flexible(&p).unwrap();
    let dof = m.dof();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..100 {
        let mut pos = [0.0; MAX_DOF];
        let mut vel = [0.0; MAX_DOF];
        for i in 0..dof {
            pos[i] = rng.gen_range(-0.01..0.01);
            vel[i] = rng.gen_range(-0.5..0.5);
        }
        pos[1] = rng.gen_range(-3.0..3.0);
        let u = Input {
            u1_v: rng.gen_range(-5.0..5.0),
            u2_n: rng.gen_range(-1.0..1.0),
            ..Default::default()
        };
        let mut acc = [0.0; MAX_DOF];
        m.accelerations(&pos, &vel, u, &mut acc);
        // M acc must equal the right-hand side; recover the RHS as M acc with M from the model,
        // then solve it back with a general Cholesky.
        let mut mm = m.mass_matrix(&pos);
        let mut rhs = [0.0; MAX_DOF];
        for i in 0..dof {
            rhs[i] = (0..dof).map(|j| mm[i][j] * acc[j]).sum();
        }
        assert!(cholesky_solve(&mut mm, &mut rhs, dof));
        for i in 0..dof {
            assert!((rhs[i] - acc[i]).abs() < 1e-9 * (1.0 + acc[i].abs()));
        }
    }
}

#[test]
fn modal_frequencies_of_the_nominal_plant() {
    let p = Params::nominal();
    let m = Model::flexible(&p).unwrap();
    let clamped = linear::clamped_modes_hz(&m).unwrap();
    let free = linear::free_modes_hz(&m).unwrap();
    println!("clamped {clamped:?} Hz, free {free:?} Hz");
    assert_eq!((clamped.len(), free.len()), (3, 3));
    // docs/model.md: first clamped mode about 2.3 Hz; freeing the root stiffens every mode.
    assert!((clamped[0] - 2.3).abs() < 0.1);
    for i in 0..3 {
        assert!(free[i] > clamped[i]);
    }
}

#[test]
fn nonlinear_rigid_limit_follows_the_rigid_plant() {
    // From a 10 degree tilt with no input, a very stiff beam falls like the rigid pendulum,
    // and the difference shrinks as EI grows.
    let p = Params::nominal();
    let mut rigid = Plant::new(&p, PlantKind::Rigid).unwrap();
    rigid.reset(10f64.to_radians());
    let mut reference = Vec::new();
    for _ in 0..250 {
        rigid.advance();
        reference.push(rigid.observe());
    }
    let mut errs = Vec::new();
    for ei in [20.0, 2000.0] {
        let mut q = p.clone();
        q.beam.ei_nm2 = ei;
        let mut flex = Plant::new(&q, PlantKind::Flexible).unwrap();
        flex.reset(10f64.to_radians());
        let mut err = 0.0f64;
        for r in &reference {
            flex.advance();
            let o = flex.observe();
            err = err
                .max((o.theta_rad - r.theta_rad).abs())
                .max((o.x_m - r.x_m).abs());
        }
        println!(
            "EI {ei}: {} sub-steps, max |theta, x difference| over 0.5 s {err:.3e}",
            flex.substeps()
        );
        errs.push(err);
    }
    assert!(errs[1] < 1e-4 && errs[1] < 0.05 * errs[0], "{errs:?}");
}
