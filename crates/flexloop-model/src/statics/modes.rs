//! Small oscillations of the spring part about an equilibrium, with the actuators held: the
//! generalised eigenproblem `K_r x = ω² M_r x` of the reduced stiffness and mass matrices on the
//! closure manifold (`docs/model.md` §8).
//!
//! With the chain tips fixed, the free elastic angles `θ` move on the manifold `c(θ) = 0`;
//! `θ = θ* + Z s` to first order, `Z` an orthonormal basis of the null space of `G = ∂c/∂θ`.
//! The potential's second variation there is the Lagrangian Hessian `H_L = ∇²E + Σ λ_i ∇²c_i`
//! (the internal force's curvature term included), so `K_r = Zᵀ H_L Z`. The kinetic energy is
//! `½ θ̇ᵀ M(θ) θ̇`, `M = Σ_k m_k J_kᵀ J_k + I_k a_k a_kᵀ` over the spring links, `J_k` the
//! Jacobian of link k's centre (its midpoint) and `a_k` that of its direction `ψ_k`
//! (`∂ψ_k/∂θ_i = 1` for `i ≤ k`); `M_r = Zᵀ M Z`.

use super::{Equilibrium, StaticsError};
use crate::mechanism::{LoopGeometry, Mechanism, Point};
use nalgebra::{DMatrix, DVector};

/// One small-oscillation mode of the spring part.
#[derive(Debug, Clone, PartialEq)]
pub struct SpringPartMode {
    /// Natural frequency, Hz.
    pub frequency_hz: f64,
    /// Mode shape in the free elastic angles `δθ = Z x`, rad, normalised so `xᵀ M_r x = 1`.
    pub shape: DVector<f64>,
    /// The reduced coordinate direction `x` (M_r-normalised).
    pub reduced: DVector<f64>,
}

/// The spring part's joint-space mass matrix `M(θ)` over the free elastic angles, with the
/// actuators held (kg·m²).
pub fn spring_part_mass_matrix(mech: &Mechanism, eq: &Equilibrium) -> DMatrix<f64> {
    mass_matrix(
        &mech.spring,
        &LoopGeometry::new(&mech.spring, eq.tips, &eq.theta),
    )
}

fn mass_matrix(s: &crate::mechanism::SpringPart, geo: &LoopGeometry) -> DMatrix<f64> {
    let psi = geo.link_directions();
    let n = psi.len();
    let du = |k: usize| Point::new(-psi[k].sin(), psi[k].cos());
    let mut m = DMatrix::zeros(n, n);
    for k in 0..n {
        // Column i ≤ k of link k's centre Jacobian: Σ_(j=i..k−1) s_j u'(ψ_j) + ½ s_k u'(ψ_k).
        let mut col = vec![Point::zeros(); n];
        let mut acc = 0.5 * s.link_lengths[k] * du(k);
        for i in (0..=k).rev() {
            col[i] = acc;
            if i > 0 {
                acc += s.link_lengths[i - 1] * du(i - 1);
            }
        }
        for a in 0..=k {
            for b in 0..=k {
                m[(a, b)] += s.link_masses[k] * col[a].dot(&col[b]) + s.link_inertias[k];
            }
        }
    }
    m
}

/// The spring part's small-oscillation modes about the (unloaded) equilibrium `eq`, lowest
/// first, with the chain tips held where `eq` has them.
pub fn spring_part_modes(
    mech: &Mechanism,
    eq: &Equilibrium,
) -> Result<Vec<SpringPartMode>, StaticsError> {
    let s = &mech.spring;
    let geo = LoopGeometry::new(s, eq.tips, &eq.theta);
    let singular = || StaticsError::singular(mech, &eq.tips);
    let g = geo.closure_jacobian();
    let z = super::null_space_basis(&g).ok_or_else(singular)?;
    let h = geo.energy_hessian() + geo.closure_hessian_weighted(eq.internal_force);
    let kr = z.transpose() * h * &z;
    let mr = z.transpose() * mass_matrix(s, &geo) * &z;
    // M_r = L Lᵀ; A = L⁻¹ K_r L⁻ᵀ is symmetric with the same eigenvalues ω².
    let chol = mr.cholesky().ok_or_else(singular)?;
    let l = chol.l();
    let l_inv = l.clone().try_inverse().ok_or_else(singular)?;
    let a = &l_inv * kr * l_inv.transpose();
    let a = 0.5 * (&a + a.transpose());
    let eig = a.symmetric_eigen();
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    Ok(order
        .into_iter()
        .map(|i| {
            let w2 = eig.eigenvalues[i].max(0.0);
            let reduced = l_inv.transpose() * eig.eigenvectors.column(i);
            SpringPartMode {
                frequency_hz: w2.sqrt() / (2.0 * std::f64::consts::PI),
                shape: &z * &reduced,
                reduced,
            }
        })
        .collect())
}
