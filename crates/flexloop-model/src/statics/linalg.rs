//! Small dense linear-algebra helpers shared by the solvers and the stiffness computation.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// Orthonormal basis `Z` (n × (n − 2)) of the null space of a 2 × n Jacobian `G` (closure, or a
/// control point's),
/// from the full Householder QR of `Gᵀ`. `None` when `G` has rank below 2 (a singular, e.g.
/// stretched, loop), judged by `|R_22| ≤ 1e-12 · |R_11|`.
pub fn null_space_basis(g: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = g.ncols();
    let qr = g.transpose().qr();
    let r = qr.r();
    let r11 = r[(0, 0)].abs();
    let r22 = r[(1, 1)].abs();
    if r11 == 0.0 || r22 <= 1e-12 * r11 {
        return None;
    }
    // Qᵀ applied to the identity gives the full n × n Qᵀ; its last rows span the complement.
    let mut qt = DMatrix::<f64>::identity(n, n);
    qr.q_tr_mul(&mut qt);
    Some(qt.rows(2, n - 2).transpose())
}

/// Least-squares multipliers `λ = −(G Gᵀ)⁻¹ G g` of `g + Gᵀλ = 0`.
pub fn least_squares_multipliers(g: &DMatrix<f64>, grad: &DVector<f64>) -> Option<Vector2<f64>> {
    let ggt = gram(g);
    let rhs = g * grad;
    let inv = ggt.try_inverse()?;
    Some(-(inv * Vector2::new(rhs[0], rhs[1])))
}

/// `G Gᵀ` as a 2 × 2 matrix.
pub fn gram(g: &DMatrix<f64>) -> Matrix2<f64> {
    let m = g * g.transpose();
    Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
}

/// Eigenvalues of a symmetric 2 × 2 matrix, ascending.
pub fn sym2_eigenvalues(m: &Matrix2<f64>) -> (f64, f64) {
    let a = m[(0, 0)];
    let d = m[(1, 1)];
    let b = 0.5 * (m[(0, 1)] + m[(1, 0)]);
    let mean = 0.5 * (a + d);
    let rad = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean - rad, mean + rad)
}

/// Converts the top-left 2 × 2 of a dense matrix.
pub fn to_matrix2(m: &DMatrix<f64>) -> Matrix2<f64> {
    Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
}
