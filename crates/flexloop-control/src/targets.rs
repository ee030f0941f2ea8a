//! Stiffness targets of the flexibility controller and their log-stiffness residuals
//! (`docs/model.md` §6.1: least squares in log-stiffness, so 10 N/m and
//! 1000 N/m weigh alike).

use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_model::statics::Sensitivity;
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// A desired stiffness at one control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StiffnessTarget {
    /// Probe stiffness `s(n) = 1/(nᵀCn)` along a unit direction, N/m.
    Probe {
        /// The control point.
        point: ControlPointId,
        /// Unit direction of the probe.
        direction: Vector2<f64>,
        /// Desired probe stiffness, N/m.
        stiffness: f64,
        /// Weight of the target in the least squares.
        weight: f64,
    },
    /// A full 2 × 2 stiffness matrix, N/m (symmetric positive definite).
    Matrix {
        /// The control point.
        point: ControlPointId,
        /// Desired stiffness matrix, N/m.
        stiffness: Matrix2<f64>,
        /// Weight of the target in the least squares.
        weight: f64,
    },
}

/// Directions along which a matrix target is compared: the three probe stiffnesses along x, y
/// and the diagonal fix a symmetric 2 × 2 compliance.
pub fn matrix_probe_directions() -> [Vector2<f64>; 3] {
    let d = std::f64::consts::FRAC_1_SQRT_2;
    [Vector2::x(), Vector2::y(), Vector2::new(d, d)]
}

impl StiffnessTarget {
    /// The control point it applies to.
    pub fn point(&self) -> ControlPointId {
        match *self {
            StiffnessTarget::Probe { point, .. } | StiffnessTarget::Matrix { point, .. } => point,
        }
    }

    /// The weight.
    pub fn weight(&self) -> f64 {
        match *self {
            StiffnessTarget::Probe { weight, .. } | StiffnessTarget::Matrix { weight, .. } => {
                weight
            }
        }
    }

    /// `(direction, desired probe stiffness)` pairs whose log residuals this target contributes.
    pub fn probes(&self) -> Vec<(Vector2<f64>, f64)> {
        match *self {
            StiffnessTarget::Probe {
                direction,
                stiffness,
                ..
            } => vec![(direction, stiffness)],
            StiffnessTarget::Matrix { stiffness, .. } => {
                let c = stiffness.try_inverse().unwrap_or_else(Matrix2::zeros);
                matrix_probe_directions()
                    .into_iter()
                    .map(|n| (n, 1.0 / (n.transpose() * c * n)[(0, 0)]))
                    .collect()
            }
        }
    }
}

/// Probe compliance `nᵀCn` (m/N); applied to `dC` it gives the derivative.
pub fn probe_compliance(c: &Matrix2<f64>, n: Point) -> f64 {
    (n.transpose() * c * n)[(0, 0)]
}

/// Weighted log-stiffness residuals `√w (ln s − ln s_d)` of every target and their Jacobian
/// with respect to the actuator angles: `d ln s = −nᵀ dC n / (nᵀ C n)`.
pub fn log_residuals(
    targets: &[StiffnessTarget],
    sens: &Sensitivity,
) -> (DVector<f64>, DMatrix<f64>) {
    let nq = sens.min_eigenvalue.len();
    let mut r = Vec::new();
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for t in targets {
        let sw = t.weight().sqrt();
        let k = t.point().index();
        for (n, desired) in t.probes() {
            let c = probe_compliance(&sens.compliance[k], n);
            r.push(sw * (-(c.ln()) - desired.ln()));
            rows.push(
                (0..nq)
                    .map(|j| -sw * probe_compliance(&sens.compliances[k][j], n) / c)
                    .collect(),
            );
        }
    }
    let m = r.len();
    (
        DVector::from_vec(r),
        DMatrix::from_fn(m, nq, |i, j| rows[i][j]),
    )
}
