//! Fixed-size f32 helpers on arrays (row-major). Loops with constant bounds over `[T; N]`
//! cannot index out of bounds; the order of the sums is fixed (no fma), so host and target
//! round the same way.

/// An R x C matrix, row-major.
pub type Mat<const R: usize, const C: usize> = [[f32; C]; R];

/// m x.
#[inline]
pub fn mat_vec<const R: usize, const C: usize>(m: &Mat<R, C>, x: &[f32; C]) -> [f32; R] {
    let mut y = [0.0f32; R];
    for i in 0..R {
        let mut acc = 0.0f32;
        for j in 0..C {
            acc += m[i][j] * x[j];
        }
        y[i] = acc;
    }
    y
}

/// x' m (a row vector times a matrix).
#[inline]
pub fn vec_mat<const R: usize, const C: usize>(x: &[f32; R], m: &Mat<R, C>) -> [f32; C] {
    let mut y = [0.0f32; C];
    for i in 0..R {
        for j in 0..C {
            y[j] += x[i] * m[i][j];
        }
    }
    y
}

/// Sum of squares of all entries (squared Frobenius norm).
#[inline]
pub fn sum_sq<const R: usize, const C: usize>(m: &Mat<R, C>) -> f32 {
    let mut acc = 0.0f32;
    for row in m {
        for v in row {
            acc += v * v;
        }
    }
    acc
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
