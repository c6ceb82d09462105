//! The linearised sampled closed loop: the flexible (or rigid) plant about upright, sampled with
//! ZOH at d, closed by the controller's linear part. Its eigenvalues say whether a case is stable
//! for every small tilt, which a single nonlinear run cannot.

use crate::design::{linalg::zoh, Design, DesignConfig};
use crate::params::Params;
use crate::plant::{Plant, PlantKind};
use fip_shared::{ControllerMode, SAMPLE_PERIOD_S};
use nalgebra::DMatrix;

/// Largest real part (1/s) of the closed loop's eigenvalues, as continuous-time equivalents
/// s = ln(z)/d of the sampled loop's eigenvalues z, with the controller the firmware runs (designed
/// on the nominal plant, whatever `params` the plant has).
pub fn max_real_part(
    params: &Params,
    plant: PlantKind,
    mode: ControllerMode,
) -> anyhow::Result<f64> {
    let design = Design::new(&Params::nominal(), &DesignConfig::default())?;
    max_real_part_with(params, plant, mode, &design)
}

/// [`max_real_part`] with the controller of `design`.
///
/// The loop, with the sensed y_k = C x_k + D u_{k-1} (the accelerometer sees the input held
/// since the previous sample), the controller x_c' = A_c x_c + B_c y, u = C_c x_c + D_c y and the
/// plant x' = Phi x + Gamma u, has the state [x, x_c, u_{k-1}].
pub fn max_real_part_with(
    params: &Params,
    plant: PlantKind,
    mode: ControllerMode,
    design: &Design,
) -> anyhow::Result<f64> {
    max_real_part_observer(params, plant, mode, design, false)
}

/// [`max_real_part_with`] with the error observer as printed in Section VI
/// (`printed_observer`) or fixed (the firmware's default). For `coordinated` the network is
/// linearised about its initial weights M = 0, N = 0, where it is exactly the `integral` law
/// with gain Gamma_M HIDDEN / 4 (every hidden neuron gets the same update there, so the ten act
/// as one) and N does not enter the linear loop at all.
pub fn max_real_part_observer(
    params: &Params,
    plant: PlantKind,
    mode: ControllerMode,
    design: &Design,
    printed_observer: bool,
) -> anyhow::Result<f64> {
    let lin = Plant::linearize(params, plant)?;
    let (ac, bc, cc, dc) = design.controller_discrete_ss_with(mode, printed_observer);
    let (phi, gamma) = zoh(&lin.a, &lin.b, SAMPLE_PERIOD_S);
    Ok(max_real_of_loop(
        &phi, &gamma, &lin.c, &lin.d, &ac, &bc, &cc, &dc,
    ))
}

/// The largest continuous-equivalent real part of the sampled loop described above.
pub fn max_real_of_loop(
    phi: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    ac: &DMatrix<f64>,
    bc: &DMatrix<f64>,
    cc: &DMatrix<f64>,
    dc: &DMatrix<f64>,
) -> f64 {
    let (n, nc, m) = (phi.nrows(), ac.nrows(), gamma.ncols());
    // u_k = Cc xc + Dc C x + Dc D u_{k-1}
    let u_x = dc * c;
    let u_u = dc * d;
    let mut a = DMatrix::<f64>::zeros(n + nc + m, n + nc + m);
    // x_{k+1} = Phi x + Gamma u_k
    a.view_mut((0, 0), (n, n)).copy_from(&(phi + gamma * &u_x));
    a.view_mut((0, n), (n, nc)).copy_from(&(gamma * cc));
    a.view_mut((0, n + nc), (n, m)).copy_from(&(gamma * &u_u));
    // xc_{k+1} = Ac xc + Bc (C x + D u_{k-1})
    a.view_mut((n, 0), (nc, n)).copy_from(&(bc * c));
    a.view_mut((n, n), (nc, nc)).copy_from(ac);
    a.view_mut((n, n + nc), (nc, m)).copy_from(&(bc * d));
    // the held input becomes u_k
    a.view_mut((n + nc, 0), (m, n)).copy_from(&u_x);
    a.view_mut((n + nc, n), (m, nc)).copy_from(cc);
    a.view_mut((n + nc, n + nc), (m, m)).copy_from(&u_u);
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm().ln() / SAMPLE_PERIOD_S)
        .fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scalar_loop_has_the_textbook_pole() {
        // x' = x + u (continuous a = 1 sampled exactly), u = -k x with D = 0: z = e^d - k (e^d - 1).
        let dt = SAMPLE_PERIOD_S;
        let phi = DMatrix::from_element(1, 1, dt.exp());
        let gamma = DMatrix::from_element(1, 1, dt.exp() - 1.0);
        let c = DMatrix::from_element(1, 1, 1.0);
        let d = DMatrix::zeros(1, 1);
        let empty = DMatrix::zeros(0, 0);
        let k = 3.0;
        let dc = DMatrix::from_element(1, 1, -k);
        let got = max_real_of_loop(
            &phi,
            &gamma,
            &c,
            &d,
            &empty,
            &DMatrix::zeros(0, 1),
            &DMatrix::zeros(1, 0),
            &dc,
        );
        let z: f64 = dt.exp() - k * (dt.exp() - 1.0);
        // The held-input state adds a pole at z = 0 (ln 0 = -inf), which never is the largest.
        assert!((got - z.ln() / dt).abs() < 1e-9, "{got} vs {}", z.ln() / dt);
    }
}
