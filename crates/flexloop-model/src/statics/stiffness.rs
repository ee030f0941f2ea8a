//! Output compliance and stiffness at the control points (`docs/model.md` §4).
//!
//! Exact: `C_k = J_k Z (Zᵀ H_L Z)⁻¹ Zᵀ J_kᵀ`, with `H_L` the Hessian of the Lagrangian including
//! the internal-force term `λ·∇²c`; `K_k = C_k⁻¹` where `C_k` has full rank.

use super::equilibrium::lagrangian_hessian;
use super::linalg::{null_space_basis, sym2_eigenvalues, to_matrix2};
use super::{Equilibrium, StaticsError};
use crate::mechanism::{ControlPointId, LoopGeometry, Mechanism, Point};
use nalgebra::{DMatrix, Matrix2, Vector2};

/// How the stiffness is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StiffnessMethod {
    /// The exact compliance of the constrained equilibrium, internal-force term included.
    #[default]
    Exact,
    /// The paper's Eq. 12, `K_i = (J_iᵀ)⁺ diag(k) ΔΘ (J_i ΔΘ)⁻¹`, which drops the internal force.
    ///
    /// Read in the free elastic angles: `diag(k)` is the spring Hessian `∇²E` there, and the two
    /// columns of `ΔΘ` are the closure-respecting responses to unit forces along x and y with
    /// the internal-force term left out, `ΔΘ = Z (Zᵀ∇²E Z)⁻¹ Zᵀ J_iᵀ`. The reported compliance is
    /// `K_i⁻¹`, or `J_i ΔΘ` at points where `K_i` does not exist. A comparison mode only.
    PaperEq12,
}

/// Compliance and stiffness at one control point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointStiffness {
    /// The control point.
    pub point: ControlPointId,
    /// Position, m.
    pub position: Point,
    /// Compliance `C_k = ∂p_k/∂f`, m/N.
    pub compliance: Matrix2<f64>,
    /// Stiffness `K_k = C_k⁻¹`, N/m; `None` where `C_k` is rank-deficient (a point that can
    /// only swing on a circle about a chain tip, or a singular shape).
    pub stiffness: Option<Matrix2<f64>>,
}

impl PointStiffness {
    /// Probe stiffness along `n` (N/m); see [`probe_stiffness`].
    pub fn probe(&self, n: Vector2<f64>) -> Option<f64> {
        probe_stiffness(&self.compliance, n)
    }
}

/// Probe stiffness `s(n) = 1 / (nᵀ C n)` along direction `n` (normalised here), N/m: what a
/// frictionless gauge tip pushing along `n` measures. `None` when the point does not yield
/// along `n` at all (`nᵀCn` at roundoff level of `tr C`): infinitely stiff.
pub fn probe_stiffness(compliance: &Matrix2<f64>, n: Vector2<f64>) -> Option<f64> {
    let n = n.normalize();
    let c = (n.transpose() * compliance * n)[(0, 0)];
    let scale = compliance.trace().abs();
    if c.is_nan() || c <= 1e-13 * scale {
        return None;
    }
    Some(1.0 / c)
}

/// Compliance and stiffness at every control point of a stable equilibrium.
pub fn control_point_stiffness(
    mech: &Mechanism,
    eq: &Equilibrium,
    method: StiffnessMethod,
) -> Result<Vec<PointStiffness>, StaticsError> {
    if !eq.stable {
        return Err(StaticsError::Unstable {
            min_eigenvalue: eq.min_reduced_eigenvalue,
        });
    }
    let singular = || StaticsError::singular(mech, &eq.tips);
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let z = null_space_basis(&geo.closure_jacobian()).ok_or_else(singular)?;
    let hessian = match method {
        StiffnessMethod::Exact => {
            lagrangian_hessian(mech, &eq.tips, &eq.theta, &eq.loads, eq.internal_force)
        }
        StiffnessMethod::PaperEq12 => geo.energy_hessian(),
    };
    let reduced = z.transpose() * &hessian * &z;
    let reduced_inv = reduced.cholesky().ok_or(StaticsError::Unstable {
        min_eigenvalue: eq.min_reduced_eigenvalue,
    })?;
    // W = Z (Zᵀ H Z)⁻¹ Zᵀ: the compliance of the free angles under closure.
    let w = &z * reduced_inv.solve(&z.transpose());
    let last_link = mech.spring.free_count() - 1;
    let points = mech.control_points.iter().enumerate().map(|(index, &cp)| {
        let j = geo.point_jacobian(cp);
        let response = &w * j.transpose(); // ΔΘ, n × 2
        let jd = to_matrix2(&(&j * &response));
        let symmetric = 0.5 * (jd + jd.transpose());
        // A point on the first or last spring link hangs from a fixed tip: rank 1 by structure.
        let full_rank = cp.link != 0 && cp.link != last_link && {
            let (lo, hi) = sym2_eigenvalues(&symmetric);
            lo > 1e-9 * hi
        };
        let (compliance, stiffness) = match method {
            StiffnessMethod::Exact => (symmetric, full_rank.then(|| inverse2(&symmetric))),
            StiffnessMethod::PaperEq12 => {
                if full_rank {
                    let k12 = paper_eq12(&j, &hessian, &response, &jd);
                    match k12 {
                        Some(k) => (inverse2(&k), Some(k)),
                        None => (jd, None),
                    }
                } else {
                    (jd, None)
                }
            }
        };
        PointStiffness {
            point: ControlPointId::at_index(index),
            position: geo.point_position(cp),
            compliance,
            stiffness,
        }
    });
    Ok(points.collect())
}

/// Eq. 12: `K = (Jᵀ)⁺ diag(k) ΔΘ (J ΔΘ)⁻¹` with `(Jᵀ)⁺ = (J Jᵀ)⁻¹ J`.
fn paper_eq12(
    j: &DMatrix<f64>,
    spring_hessian: &DMatrix<f64>,
    response: &DMatrix<f64>,
    jd: &Matrix2<f64>,
) -> Option<Matrix2<f64>> {
    let jjt = to_matrix2(&(j * j.transpose())).try_inverse()?;
    let torque = to_matrix2(&(j * (spring_hessian * response)));
    Some(jjt * torque * jd.try_inverse()?)
}

fn inverse2(m: &Matrix2<f64>) -> Matrix2<f64> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det
}
