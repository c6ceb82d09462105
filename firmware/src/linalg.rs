//! The controller's fixed-size linear algebra: nalgebra's stack-allocated `SMatrix`/`SVector`
//! (no_std, `libm`), plus the pinned scalar functions.
//!
//! Host and target round the same way: nalgebra's products of statically sized matrices are
//! plain loops of f32 multiplies and adds in a fixed order, never `mul_add`, and with static
//! shapes the host's `std` feature does not switch them to matrixmultiply (it does that for
//! `Dyn` shapes only). The step uses `A * x` (`gemv`: y = sum_j A[:, j] x_j, column by column,
//! i.e. each entry summed in index order, one multiply-accumulate per term) and not `A.tr_mul`
//! or `dot` (8 partial sums for long vectors, pairwise for 4): the gains are 1 x N rows, and
//! the matrices that enter transposed (the training matrix, the network's weights) are stored
//! transposed. That keeps the sums in the order of the hand-written loops this replaced
//! (the controller's outputs did not change by a bit) and is the cheaper form on the
//! Cortex-M4F (`vmla` chains). Measured on the target (PIL, instructions per coordinated step):
//! the first port (weights untransposed, `tr_mul`/`dot`/`norm_squared`) cost 412 more (3,313
//! vs 2,901; lqg, without the weight update, 1,652 vs 1,452), nalgebra's strided matrix
//! iterator (`m.iter()`) another 1,216, so sums and loops run over `as_slice()`. The one
//! `tr_mul` left (M-hat r in the adaptation) is a dot of two terms, the same sum.
//! Runtime-indexed `m[(i, j)]` is avoided on the step path: whole-matrix operations and zipped
//! iterators have no bounds checks left.

pub use nalgebra::{ArrayStorage, SMatrix, SVector};

/// An R x C f32 matrix (column-major storage).
pub type Mat<const R: usize, const C: usize> = SMatrix<f32, R, C>;
/// An N-vector of f32.
pub type Vector<const N: usize> = SVector<f32, N>;
/// A 1 x N row of f32 (a gain row: `(row * x)[0]` is the sum in index order, by `gemv`).
pub type Row<const N: usize> = SMatrix<f32, 1, N>;

/// `x - x_r` with x_r = [r, 0, 0, 0]: a rigid state [x, theta, xdot, thetadot] about the cart
/// set-point r. The rigid cart-pendulum is translation-invariant in x (x enters no force), so
/// regulating x to r is regulating `x - x_r` to zero with the same gains. Exact at r = 0
/// (x - 0 is x, also for -0).
#[inline]
pub fn about_setpoint(x: Vector<4>, r: f32) -> Vector<4> {
    let mut e = x;
    e.x -= r;
    e
}

/// `e + x_r`, back to absolute coordinates; nothing is added at r = 0, so a regulation run
/// (r = 0) keeps every bit it had before set-points existed (-0 + 0 would be +0).
#[inline]
pub fn from_setpoint(e: Vector<4>, r: f32) -> Vector<4> {
    let mut x = e;
    if r != 0.0 {
        x.x += r;
    }
    x
}

/// A matrix from its rows, in a `const` context (the generated coefficients): `rows[i][j]` is
/// entry (i, j); nalgebra stores columns, so this transposes into the column-major storage.
pub const fn mat<const R: usize, const C: usize>(rows: [[f32; C]; R]) -> Mat<R, C> {
    let mut cols = [[0.0f32; R]; C];
    let mut i = 0;
    while i < R {
        let mut j = 0;
        while j < C {
            cols[j][i] = rows[i][j];
            j += 1;
        }
        i += 1;
    }
    SMatrix::from_array_storage(ArrayStorage(cols))
}

/// A vector from its entries, in a `const` context.
pub const fn vector<const N: usize>(v: [f32; N]) -> Vector<N> {
    SMatrix::from_array_storage(ArrayStorage([v]))
}

/// A row from its entries, in a `const` context.
pub const fn row<const N: usize>(v: [f32; N]) -> Row<N> {
    mat([v])
}

/// The sum of squares of the entries in storage order (the squared Frobenius norm), one by
/// one over the contiguous storage: nalgebra's `norm_squared` goes through its 8-way unrolled
/// `dot` (another rounding), and its strided matrix iterator (`m.iter()`) cost 1,084
/// instructions per coordinated step more on the target than the slice.
#[inline]
pub fn sum_sq<const R: usize, const C: usize>(m: &Mat<R, C>) -> f32 {
    m.as_slice().iter().fold(0.0, |acc, v| acc + v * v)
}

/// The pinned square root (libm, correctly rounded on host and target).
#[inline]
pub fn sqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// The pinned exponential (libm's software expf: the same bits on host and target).
///
/// libm against micromath (`micromath::F32(x).exp()`, feature `micromath-exp`), measured with
/// both on host and target (PIL run.csv byte-identical to the in-process run either way):
///
/// | | libm `expf` (this) | micromath `F32::exp` |
/// |---|---|---|
/// | instructions per step, coordinated (mean / max, PIL paper run) | 2,917.4 / 3,036 | 3,695.6 / 3,696 |
/// | instructions per step, lqg (mean / max; N-hat = 0, so z = 0) | 1,473.4 / 1,488 | 1,293.4 / 1,308 |
/// | plain image text | 18,960 B | 18,856 B |
/// | coordinated, 10 deg: rms x err / theta err / y3 | 0.00718 m / 0.00177 rad / 0.455 m/s^2 | 0.00731 m / 0.00178 rad / 0.420 m/s^2 |
/// | paper cuts vs decentralized, x / theta / y3 change | 70.3 / 33.2 / +7.3 % | 69.7 / 32.8 / -1.0 % |
/// | coordinated-10v vs decentralized-10v | 39.8 / 0.2 / -35.3 % | 39.5 / 0.1 / -11.1 % |
/// | ||M-hat|| at 1 / 2 / 5 / 10 s | 7.657e-3 / 8.480e-3 / 1.753e-3 / 3.236e-3 | 7.657e-3 / 8.480e-3 / 1.460e-3 / 3.243e-3 |
/// | ||N-hat|| at 1 / 5 / 10 s | 1.232e-4 / 1.143e-4 / 1.485e-4 | 1.232e-4 / 1.137e-4 / 1.115e-4 |
///
/// micromath's exp returns 1 at once for x = 0 (the lqg and decentralized modes, whose network
/// stays at N-hat = 0), 18 instructions a call less; for x != 0 (the coordinated step) it costs
/// about 78 instructions a call more than libm (a 4-term series with four divisions after a
/// range reduction by fract/trunc), i.e. +27 % per coordinated step, and it is accurate to about
/// 1e-3 instead of an ulp. The weights follow the libm run to 5-6 digits for the first 2 s and
/// drift apart after (||M-hat|| 17 % off at 5 s, u1 up to 1.3 V apart), which moves the
/// y3 figures of the table by up to 38 % (the coordinated-10v y3 rms 0.240 -> 0.330 m/s^2).
/// libm is faster where the exp matters and correct to an ulp: it stays the implementation.
#[cfg(not(feature = "micromath-exp"))]
#[inline]
pub fn exp(x: f32) -> f32 {
    libm::expf(x)
}

/// The exponential from micromath (feature `micromath-exp`), called as `micromath::F32(x).exp()`
/// so that std's `f32::exp` cannot shadow it on the host: the same bits on host and target.
#[cfg(feature = "micromath-exp")]
#[inline]
pub fn exp(x: f32) -> f32 {
    micromath::F32(x).exp().0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mat_takes_rows_and_stores_columns() {
        const M: Mat<2, 3> = mat([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(M[(0, 2)], 3.0);
        assert_eq!(M[(1, 0)], 4.0);
        assert_eq!(M.as_slice(), &[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        assert_eq!(M * vector([1.0, 0.0, -1.0]), vector([-2.0, -2.0]));
    }
}
