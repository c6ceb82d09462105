//! The controller's fixed-size linear algebra: nalgebra's stack-allocated `SMatrix`/`SVector`
//! (no_std, `libm`), plus the pinned scalar functions.
//!
//! Host and target round the same way: nalgebra's products of statically sized matrices are
//! plain loops of f32 multiplies and adds in a fixed order, never `mul_add`, and with static
//! shapes the host's `std` feature does not switch them to matrixmultiply (it does that for
//! `Dyn` shapes only). The step uses `A * x` (`gemv`: y = sum_j A[:, j] x_j, column by column,
//! i.e. each entry summed in index order, one multiply-accumulate per term) and not `A.tr_mul`
//! or `dot` (8 partial sums for long vectors, pairwise for 4): matrices that multiply from the
//! left in a row-vector product (the gain rows, the training matrix, the network's weights) are
//! stored transposed. That keeps the sums in the order of the hand-written loops this replaced
//! (the controller's outputs did not change by a bit) and is the cheaper form on the
//! Cortex-M4F (`vmla` chains; `tr_mul` cost about 400 more instructions per coordinated step).
//! Runtime-indexed `m[(i, j)]` is avoided on the step path: whole-matrix operations and zipped
//! iterators have no bounds checks left.

pub use nalgebra::{ArrayStorage, SMatrix, SVector};

/// An R x C f32 matrix (column-major storage).
pub type Mat<const R: usize, const C: usize> = SMatrix<f32, R, C>;
/// An N-vector of f32.
pub type Vector<const N: usize> = SVector<f32, N>;
/// A 1 x N row of f32 (a gain row: `(row * x)[0]` is the sum in index order, by `gemv`).
pub type Row<const N: usize> = SMatrix<f32, 1, N>;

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
/// `dot` (another rounding), and its strided matrix iterator (`m.iter()`) cost about 1,000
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
#[inline]
pub fn exp(x: f32) -> f32 {
    libm::expf(x)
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
