//! Stiffness targets of the flexibility controller and their log-stiffness residuals
//! (`mechanics.md`, "Flexibility control": least squares in log-stiffness, so 10 N/m and
//! 1000 N/m weigh alike).

use crate::mechanism::Point;
use nalgebra::{Matrix2, Vector2};

/// A desired stiffness at one control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StiffnessTarget {
    /// Probe stiffness `s(n) = 1/(nᵀCn)` along a unit direction, N/m.
    Probe {
        /// Control point, 0-based.
        point: usize,
        /// Unit direction of the probe.
        direction: Vector2<f64>,
        /// Desired probe stiffness, N/m.
        stiffness: f64,
        /// Weight of the target in the least squares.
        weight: f64,
    },
    /// A full 2 × 2 stiffness matrix, N/m (symmetric positive definite).
    Matrix {
        /// Control point, 0-based.
        point: usize,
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
    /// The control point it applies to, 0-based.
    pub fn point(&self) -> usize {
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

/// Probe compliance `nᵀCn` (m/N) and its derivative for a compliance derivative `dC`.
pub fn probe_compliance(c: &Matrix2<f64>, n: Point) -> f64 {
    (n.transpose() * c * n)[(0, 0)]
}
