//! The single-hidden-layer network of Section IV/VI: u_ad = M' sigma(N' mu), eq. (19), with 10
//! sigmoid hidden neurons.
//!
//! Input mu (12): [1, y1, y2, y3 at k, the same at k-1 and k-2, u1, u2 at k-1]. The paper's mu
//! (18) also lists u(t) and x_c: u(k) would be an algebraic loop (u depends on u_ad), so the
//! previous period's applied u is used; x_c (the LQG and filter states) is left out because it
//! is itself a linear function of the delayed outputs and inputs already in mu (as the prototype
//! did). Units are raw SI (m, rad, m/s^2, V, N).

use crate::linalg::{exp, Mat};

/// Hidden neurons.
pub const HIDDEN: usize = 10;
/// Network inputs.
pub const INPUTS: usize = 12;
/// Network outputs [u_ad1 (V), u_ad2 (N)].
pub const OUTPUTS: usize = 2;

/// The network's weights (the adapted estimates M-hat, N-hat).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Weights {
    /// Output weights M-hat (HIDDEN x OUTPUTS).
    pub m: Mat<HIDDEN, OUTPUTS>,
    /// Input weights N-hat (INPUTS x HIDDEN).
    pub n: Mat<INPUTS, HIDDEN>,
}

/// One forward pass, with what the adaptation law needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forward {
    /// Hidden pre-activations N' mu.
    pub z: [f32; HIDDEN],
    /// sigma(N' mu).
    pub sigma: [f32; HIDDEN],
    /// Diagonal of the Jacobian sigma'(N' mu) = sigma (1 - sigma).
    pub dsigma: [f32; HIDDEN],
    /// u_ad = M' sigma.
    pub u_ad: [f32; OUTPUTS],
}

/// The logistic sigmoid 1/(1 + exp(-x)) through the pinned exp; 0 or 1 at the extremes.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// The input vector mu from y at k, k-1, k-2 (newest first) and u at k-1.
pub fn input_vector(y: &[[f32; 3]; 3], u_prev: [f32; 2]) -> [f32; INPUTS] {
    let mut mu = [0.0f32; INPUTS];
    mu[0] = 1.0;
    for (lag, yk) in y.iter().enumerate() {
        for (j, v) in yk.iter().enumerate() {
            mu[1 + 3 * lag + j] = *v;
        }
    }
    mu[10] = u_prev[0];
    mu[11] = u_prev[1];
    mu
}

/// The forward pass u_ad = M' sigma(N' mu).
pub fn forward(w: &Weights, mu: &[f32; INPUTS]) -> Forward {
    let mut z = [0.0f32; HIDDEN];
    for i in 0..INPUTS {
        for j in 0..HIDDEN {
            z[j] += w.n[i][j] * mu[i];
        }
    }
    let mut sigma = [0.0f32; HIDDEN];
    let mut dsigma = [0.0f32; HIDDEN];
    let mut u_ad = [0.0f32; OUTPUTS];
    for j in 0..HIDDEN {
        let s = sigmoid(z[j]);
        sigma[j] = s;
        dsigma[j] = s * (1.0 - s);
        for o in 0..OUTPUTS {
            u_ad[o] += w.m[j][o] * s;
        }
    }
    Forward {
        z,
        sigma,
        dsigma,
        u_ad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_values() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!((sigmoid(3f32.ln()) - 0.75).abs() < 1e-7);
        assert_eq!(sigmoid(200.0), 1.0);
        assert_eq!(sigmoid(-200.0), 0.0);
    }

    #[test]
    fn forward_at_zero_input_weights_is_half_the_column_sums() {
        let mut w = Weights::default();
        for j in 0..HIDDEN {
            w.m[j] = [j as f32, 1.0];
        }
        let mu = input_vector(&[[0.1, 0.2, 0.3]; 3], [1.0, -1.0]);
        let f = forward(&w, &mu);
        assert_eq!(f.u_ad, [22.5, 5.0]);
        assert_eq!(f.dsigma, [0.25; HIDDEN]);
        assert_eq!(mu[0], 1.0);
        assert_eq!(mu[11], -1.0);
    }
}
