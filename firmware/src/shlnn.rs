//! The single-hidden-layer network of Section IV/VI: u_ad = M' sigma(N' mu), eq. (19), with 10
//! sigmoid hidden neurons.
//!
//! Input mu (12): [1, y1, y2, y3 at k, the same at k-1 and k-2, u1, u2 at k-1], as Section VI
//! builds it ("2 delayed values of y1, y2 and y3, as well as the inputs u"). The general mu of
//! (18) also lists u(t) and x_c: u(k) would be an algebraic loop (u depends on u_ad), so the
//! previous period's applied u is used; x_c (the LQG and filter states) is left out because
//! Section VI's mu leaves it out. (It is not redundant: x_c is an infinite-history filter state,
//! not a function of the three taps in mu.) Units are raw SI (m, rad, m/s^2, V, N).
//!
//! With the initial weights M(0) = 0, N(0) = 0 every hidden neuron gets the same update (the
//! update of N is proportional to M, which starts equal in every row), so the ten neurons act as
//! one: the network then works as integral action on the training signal (the `integral`
//! baseline matches it to about 2 %, see the README).

use crate::linalg::{exp, Mat, Vector};

/// Hidden neurons.
pub const HIDDEN: usize = 10;
/// Network inputs.
pub const INPUTS: usize = 12;
/// Network outputs [u_ad1 (V), u_ad2 (N)].
pub const OUTPUTS: usize = 2;

/// The network's weights (the adapted estimates M-hat, N-hat), stored transposed: both enter
/// the forward pass as M' and N' (u_ad = M' sigma, z = N' mu), and `A * x` is nalgebra's
/// cheap, in-order product (see [`crate::linalg`]). Column j of `n_t` is hidden neuron j's input
/// weights (row j of N-hat'), column j of `m_t` its output weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// M-hat' (OUTPUTS x HIDDEN): M-hat is HIDDEN x OUTPUTS.
    pub m_t: Mat<OUTPUTS, HIDDEN>,
    /// N-hat' (HIDDEN x INPUTS): N-hat is INPUTS x HIDDEN.
    pub n_t: Mat<HIDDEN, INPUTS>,
}

impl Default for Weights {
    /// M-hat(0) = 0, N-hat(0) = 0.
    fn default() -> Self {
        Self {
            m_t: Mat::zeros(),
            n_t: Mat::zeros(),
        }
    }
}

impl Weights {
    /// M-hat (HIDDEN x OUTPUTS), as the paper writes it.
    pub fn m(&self) -> Mat<HIDDEN, OUTPUTS> {
        self.m_t.transpose()
    }

    /// N-hat (INPUTS x HIDDEN), as the paper writes it.
    pub fn n(&self) -> Mat<INPUTS, HIDDEN> {
        self.n_t.transpose()
    }
}

/// One forward pass, with what the adaptation law needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forward {
    /// Hidden pre-activations N' mu.
    pub z: Vector<HIDDEN>,
    /// sigma(N' mu).
    pub sigma: Vector<HIDDEN>,
    /// Diagonal of the Jacobian sigma'(N' mu) = sigma (1 - sigma).
    pub dsigma: Vector<HIDDEN>,
    /// u_ad = M' sigma.
    pub u_ad: Vector<OUTPUTS>,
}

/// The logistic sigmoid 1/(1 + exp(-x)) through the pinned exp; 0 or 1 at the extremes.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// The input vector mu from y at k, k-1, k-2 (newest first) and u at k-1.
pub fn input_vector(y: &[[f32; 3]; 3], u_prev: [f32; 2]) -> Vector<INPUTS> {
    let [[a0, a1, a2], [b0, b1, b2], [c0, c1, c2]] = *y;
    Vector::from([
        1.0, a0, a1, a2, b0, b1, b2, c0, c1, c2, u_prev[0], u_prev[1],
    ])
}

/// The forward pass u_ad = M' sigma(N' mu).
pub fn forward(w: &Weights, mu: &Vector<INPUTS>) -> Forward {
    let z = w.n_t * mu;
    let sigma = z.map(sigmoid);
    let dsigma = sigma.map(|s| s * (1.0 - s));
    let u_ad = w.m_t * sigma;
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
        // libm's expf is within an ulp; micromath's exp within about 1e-3 relative.
        let tol = if cfg!(feature = "micromath-exp") {
            5e-4
        } else {
            1e-7
        };
        assert!((sigmoid(3f32.ln()) - 0.75).abs() < tol);
        assert_eq!(sigmoid(200.0), 1.0);
        assert_eq!(sigmoid(-200.0), 0.0);
    }

    #[test]
    fn forward_at_zero_input_weights_is_half_the_column_sums() {
        let mut w = Weights::default();
        for (j, mut col) in w.m_t.column_iter_mut().enumerate() {
            col[0] = j as f32;
            col[1] = 1.0;
        }
        assert_eq!(w.m()[(3, 0)], 3.0);
        let mu = input_vector(&[[0.1, 0.2, 0.3]; 3], [1.0, -1.0]);
        let f = forward(&w, &mu);
        assert_eq!(f.u_ad, Vector::from([22.5, 5.0]));
        assert_eq!(f.dsigma, Vector::<HIDDEN>::repeat(0.25));
        assert_eq!(mu[3], 0.3);
        assert_eq!(mu[9], 0.3);
        assert_eq!(mu[10], 1.0);
        assert_eq!(mu[0], 1.0);
        assert_eq!(mu[11], -1.0);
    }
}
