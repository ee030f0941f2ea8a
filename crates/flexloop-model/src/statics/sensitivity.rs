//! Exact sensitivities of an equilibrium to the actuator angles, by implicit differentiation of
//! the KKT system `∇θ L = 0, c = 0` (`L = E − Σ f·p + λ·c`).
//!
//! The actuators act on the spring part only through the tip frame `τ = (A, φ, B, ρ)`. Every
//! geometric quantity depends on `φ` exactly as on `θE1` (the link directions are
//! `ψ_k = φ + Σ_(i≤k) θ_i`), the energy only through `θENe = wrap(ρ + π − ψ_(Ne−1))`; `A` and `B`
//! enter only the closure and the point positions (translations), `ρ` only `θENe`. So
//! `K [dθ; dλ] = −[∂∇θL/∂τ; ∂c/∂τ]` with `K = [[H_L, Gᵀ], [G, 0]]` has the right-hand sides
//! `φ: [H_L e_1 − k_1 e_1; G e_1]`, `ρ: [−k_Ne 1; 0]`, `A: [0; I]`, `B: [0; −I]`, chained with the tip
//! Jacobians of the actuator chains. The compliance derivative follows from
//! `d(K⁻¹) = −K⁻¹ dK K⁻¹`, whose upper-left block is `dW` for `W = Z (Zᵀ H_L Z)⁻¹ Zᵀ`.

use super::equilibrium::lagrangian_hessian;
use super::linalg::{gram, null_space_basis, to_matrix2};
use super::{Equilibrium, StaticsError};
use crate::mechanism::{LoopGeometry, Mechanism, Point};
use nalgebra::{DMatrix, DVector, Matrix2, SymmetricEigen};

/// Derivatives of an equilibrium with respect to every actuator angle `q_j`.
#[derive(Debug, Clone)]
pub struct Sensitivity {
    /// `dθ/dq` of the free elastic angles (n × nq), rad/rad.
    pub theta: DMatrix<f64>,
    /// `dθENe/dq` of the last elastic angle (nq), rad/rad.
    pub theta_last: DVector<f64>,
    /// `dλ/dq` of the internal force (2 × nq), N/rad.
    pub internal_force: DMatrix<f64>,
    /// Per control point, `dp_k/dq` (2 × nq), m/rad.
    pub positions: Vec<DMatrix<f64>>,
    /// Per control point and actuator, `dC_k/dq_j`, (m/N)/rad (empty for points not asked for).
    pub compliances: Vec<Vec<Matrix2<f64>>>,
    /// `dλ_min/dq` of the smallest reduced-Hessian eigenvalue (nq), (N·m/rad)/rad.
    pub min_eigenvalue: DVector<f64>,
    /// The compliance `C_k` of every control point at the equilibrium, m/N.
    pub compliance: Vec<Matrix2<f64>>,
    /// `dψ/dq` of the spring link directions (n × nq), rad/rad.
    pub link_directions: DMatrix<f64>,
    /// `dA/dq` of the left tip (2 × nq), m/rad.
    pub tip_a: DMatrix<f64>,
    /// `dB/dq` of the right tip (2 × nq), m/rad.
    pub tip_b: DMatrix<f64>,
}

/// Computes the sensitivities of a solved equilibrium, with compliance derivatives at every
/// control point.
pub fn sensitivity(mech: &Mechanism, eq: &Equilibrium) -> Result<Sensitivity, StaticsError> {
    let all: Vec<usize> = (0..mech.control_points.len()).collect();
    sensitivity_for(mech, eq, &all)
}

/// As [`sensitivity`], with compliance derivatives only at the control points listed (0-based);
/// `compliances[k]` is empty for the others. Everything else is computed for all points.
pub fn sensitivity_for(
    mech: &Mechanism,
    eq: &Equilibrium,
    compliance_points: &[usize],
) -> Result<Sensitivity, StaticsError> {
    let singular = || StaticsError::singular(mech, &eq.tips);
    let n = eq.theta.len();
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let g = geo.closure_jacobian();
    let h = lagrangian_hessian(mech, &eq.tips, &eq.theta, &eq.loads, eq.internal_force);
    let mut kkt = DMatrix::zeros(n + 2, n + 2);
    kkt.view_mut((0, 0), (n, n)).copy_from(&h);
    kkt.view_mut((0, n), (n, 2)).copy_from(&g.transpose());
    kkt.view_mut((n, 0), (2, n)).copy_from(&g);
    let kinv = kkt.try_inverse().ok_or_else(singular)?;
    let w = kinv.view((0, 0), (n, n)).into_owned();
    let m = kinv.view((0, n), (n, 2)).into_owned();

    // Right-hand sides for τ = (Ax, Ay, φ, Bx, By, ρ).
    let k_last = mech.spring.spring_rates[n];
    let mut rhs = DMatrix::zeros(n + 2, 6);
    rhs[(n, 0)] = 1.0;
    rhs[(n + 1, 1)] = 1.0;
    // φ moves the geometry as θE1 does, but the energy only through θENe:
    // ∂∇θL/∂φ = H_L e_1 − k_1 e_1.
    rhs.view_mut((0, 2), (n, 1)).copy_from(&h.column(0));
    rhs[(0, 2)] -= mech.spring.spring_rates[0];
    rhs.view_mut((n, 2), (2, 1)).copy_from(&g.column(0));
    rhs[(n, 3)] = -1.0;
    rhs[(n + 1, 4)] = -1.0;
    for i in 0..n {
        rhs[(i, 5)] = -k_last;
    }
    let dsol_dtau = -(&kinv * rhs);

    // Tip frame Jacobian dτ/dq (6 × nq).
    let (lp, rp) = mech.chain_poses(&eq.q)?;
    let (nl, nr) = (mech.left.joint_count(), mech.right.joint_count());
    let nq = nl + nr;
    let ja = mech.left.tip_jacobian(&lp);
    let jb = mech.right.tip_jacobian(&rp);
    let mut dtau = DMatrix::zeros(6, nq);
    for j in 0..nl {
        dtau[(0, j)] = ja[(0, j)];
        dtau[(1, j)] = ja[(1, j)];
        dtau[(2, j)] = 1.0;
    }
    for j in 0..nr {
        dtau[(3, nl + j)] = jb[(0, j)];
        dtau[(4, nl + j)] = jb[(1, j)];
        dtau[(5, nl + j)] = 1.0;
    }
    let dsol = dsol_dtau * &dtau;
    let dtheta = dsol.rows(0, n).into_owned();
    let dlambda = dsol.rows(n, 2).into_owned();
    // θENe = wrap(ρ + π − φ − Σθ).
    let theta_last = DVector::from_fn(nq, |j, _| {
        dtau[(5, j)] - dtau[(2, j)] - dtheta.column(j).sum()
    });

    // Smallest reduced-Hessian eigenpair, as a null-space vector w = Z v.
    let z = null_space_basis(&g).ok_or_else(singular)?;
    let eig = SymmetricEigen::new(z.transpose() * &h * &z);
    let (imin, lmin) =
        eig.eigenvalues
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, f64::INFINITY),
                |a, (i, v)| if v < a.1 { (i, v) } else { a },
            );
    let wv = &z * eig.eigenvectors.column(imin);
    // ν with Gᵀν = −(H w − λ w) (exact, since H w − λ w lies in the row space of G).
    let resid = &h * &wv - lmin * &wv;
    let gr = &g * &resid;
    let nu = -(gram(&g).try_inverse().ok_or_else(singular)? * Point::new(gr[0], gr[1]));

    let jacobians: Vec<DMatrix<f64>> = mech
        .control_points
        .iter()
        .map(|&cp| geo.point_jacobian(cp))
        .collect();
    let compliance: Vec<Matrix2<f64>> = jacobians
        .iter()
        .map(|j| to_matrix2(&(j * &w * j.transpose())))
        .collect();
    let mut positions = vec![DMatrix::zeros(2, nq); mech.control_points.len()];
    let mut compliances = vec![Vec::with_capacity(nq); mech.control_points.len()];
    let mut min_eigenvalue = DVector::zeros(nq);
    let mut link_directions = DMatrix::zeros(n, nq);
    for j in 0..nq {
        let dphi = dtau[(2, j)];
        let da = Point::new(dtau[(0, j)], dtau[(1, j)]);
        let mut dpsi = Vec::with_capacity(n);
        let mut acc = dphi;
        for i in 0..n {
            acc += dtheta[(i, j)];
            dpsi.push(acc);
            link_directions[(i, j)] = acc;
        }
        let dl = Point::new(dlambda[(0, j)], dlambda[(1, j)]);
        let dg = geo.closure_jacobian_derivative(&dpsi);
        let mut dh = geo.closure_hessian_weighted_derivative(eq.internal_force, dl, &dpsi);
        for load in &eq.loads {
            dh -= geo.point_hessian_weighted_derivative(
                mech.control_points[load.point.index()],
                load.force,
                &dpsi,
            );
        }
        let dw = -(&w * &dh * &w + &w * dg.transpose() * m.transpose() + &m * &dg * &w);
        for (k, &cp) in mech.control_points.iter().enumerate() {
            let dp = da + geo.point_position_derivative(cp, &dpsi);
            positions[k][(0, j)] = dp.x;
            positions[k][(1, j)] = dp.y;
            if !compliance_points.contains(&k) {
                continue;
            }
            let jk = &jacobians[k];
            let djk = geo.point_jacobian_derivative(cp, &dpsi);
            let dc =
                &djk * &w * jk.transpose() + jk * &dw * jk.transpose() + jk * &w * djk.transpose();
            compliances[k].push(to_matrix2(&dc));
        }
        let dgw = &dg * &wv;
        min_eigenvalue[j] =
            (wv.transpose() * &dh * &wv)[(0, 0)] + 2.0 * nu.dot(&Point::new(dgw[0], dgw[1]));
    }
    Ok(Sensitivity {
        theta: dtheta,
        theta_last,
        internal_force: dlambda,
        positions,
        compliances,
        min_eigenvalue,
        compliance,
        link_directions,
        tip_a: dtau.rows(0, 2).into_owned(),
        tip_b: dtau.rows(3, 2).into_owned(),
    })
}
