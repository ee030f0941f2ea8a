//! Equilibrium of the spring part with the actuators held: the constrained minimum of the
//! spring energy (Eq. 1) under loop closure (`docs/model.md` §3).
//!
//! The default solver is a feasible-point Newton method on the KKT system: every iterate closes
//! the loop (restored by minimum-norm Gauss–Newton steps), the step solves the reduced Newton
//! system `(Zᵀ H_L Z) d = −Zᵀ∇E` in the null space `Z` of the closure Jacobian, and an Armijo line
//! search on the energy keeps it a descent method. Where the reduced Hessian is not positive
//! definite its eigenvalues are replaced by their magnitudes, so the method moves away from
//! saddles and ends on a local minimum. The paper's gradient projection (Eq. 4) is the second,
//! selectable solver (`gradient_projection.rs`).

use super::linalg::{least_squares_multipliers, null_space_basis};
use super::{gradient_projection, PointLoad, StaticsError};
use crate::mechanism::{wrap_angle, LoopGeometry, Mechanism, Point, Tips};
use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Which algorithm finds the equilibrium.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SolverKind {
    /// Feasible-point Newton on the KKT system with a line search (default).
    #[default]
    Newton,
    /// The paper's gradient projection, Eq. 4: `θ̇ = h (I − G⁺G)(−∇E)`.
    GradientProjection,
}

/// What kind of stationary point the Newton solver looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Target {
    /// A local minimum of the energy (a physical, stable rest shape). Default.
    #[default]
    Minimum,
    /// The nearest stationary point, stable or not (plain Newton on the KKT conditions): used to
    /// find and study unstable equilibria.
    Stationary,
}

/// Settings of an equilibrium solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Algorithm.
    pub solver: SolverKind,
    /// Minimum or any stationary point (Newton only).
    pub target: Target,
    /// Convergence: reduced-gradient norm `‖Zᵀ∇E‖ / k_max` (rad) at most this.
    pub tolerance: f64,
    /// Iteration cap; reaching it is a [`StaticsError::NotConverged`].
    pub max_iterations: usize,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            solver: SolverKind::Newton,
            target: Target::Minimum,
            tolerance: 1e-12,
            max_iterations: 200,
        }
    }
}

impl SolveOptions {
    /// The paper's gradient projection with an iteration cap large enough for 1e-12.
    pub fn gradient_projection() -> Self {
        SolveOptions {
            solver: SolverKind::GradientProjection,
            max_iterations: 2_000_000,
            ..SolveOptions::default()
        }
    }
}

/// Where a solve starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start<'a> {
    /// From an arch of the spring part bulging toward +y (away from the ground).
    Scratch,
    /// From the free elastic angles of a previous state (continuation); falls back to the arch
    /// if that state cannot be brought to close for the new actuator angles.
    Warm(&'a [f64]),
}

/// A solved equilibrium of the spring part.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// Actuator angles, rad (left chain first).
    pub q: Vec<f64>,
    /// The chain tips the spring part hangs between.
    pub tips: Tips,
    /// Free elastic angles `θE1..θE(Ne−1)`, rad.
    pub theta: Vec<f64>,
    /// All elastic angles `θE1..θENe`, rad.
    pub theta_e: Vec<f64>,
    /// Closure multipliers `λ` of `L = E − f·p + λ·c` (the internal force the loop carries), N.
    /// By `∇E + Gᵀλ = 0`, `−λ` is the force the right tip exerts on the spring part.
    pub internal_force: Point,
    /// Spring energy `E`, J (external loads' work not included).
    pub energy: f64,
    /// Iterations the solver took.
    pub iterations: usize,
    /// Final reduced-gradient norm `‖Zᵀ∇(E − f·p)‖ / k_max`, rad.
    pub reduced_gradient: f64,
    /// Smallest eigenvalue of the reduced Hessian `Zᵀ H_L Z`, N·m/rad (> 0: stable).
    pub min_reduced_eigenvalue: f64,
    /// Whether the equilibrium is stable (`Zᵀ H_L Z` positive definite, judged as
    /// `λ_min > 1e-9 · k_max`).
    pub stable: bool,
    /// The external loads the equilibrium carries.
    pub loads: Vec<PointLoad>,
}

/// One evaluation of the loop at a closed `θ`: the quantities a Newton step needs.
pub(crate) struct Evaluation {
    /// Energy less the loads' work, J.
    pub merit: f64,
    /// Spring energy, J.
    pub energy: f64,
    /// Least-squares closure multipliers, N.
    pub multipliers: Point,
    /// Closure Jacobian `G`.
    pub closure_jacobian: DMatrix<f64>,
    /// Projected gradient `(I − G⁺G)∇(E − f·p) = ∇(E − f·p) + Gᵀλ`; its norm equals the
    /// reduced-gradient norm `‖Zᵀ∇‖` for any orthonormal null-space basis `Z`.
    pub projected_gradient: DVector<f64>,
}

impl Evaluation {
    /// `‖Zᵀ∇(E − f·p)‖`, N·m.
    pub fn reduced_gradient_norm(&self) -> f64 {
        self.projected_gradient.norm()
    }
}

/// Solves for the equilibrium at actuator angles `q`.
pub fn solve(
    mech: &Mechanism,
    q: &[f64],
    start: Start<'_>,
    loads: &[PointLoad],
    options: &SolveOptions,
) -> Result<Equilibrium, StaticsError> {
    for load in loads {
        if mech.control_point(load.point).is_none() {
            return Err(StaticsError::NoSuchControlPoint {
                index: load.point.number(),
                count: mech.control_points.len(),
            });
        }
    }
    let tips = mech.tips(q)?;
    check_reach(mech, &tips)?;
    let theta = initial_closed_state(mech, &tips, start)?;
    let (theta, iterations) = match options.solver {
        SolverKind::Newton => newton(mech, &tips, theta, loads, options)?,
        SolverKind::GradientProjection => {
            gradient_projection::run(mech, &tips, theta, loads, options)?
        }
    };
    finish(mech, q, tips, theta, iterations, loads)
}

/// Fails unless the tips are strictly closer than the spring part's reach.
fn check_reach(mech: &Mechanism, tips: &Tips) -> Result<(), StaticsError> {
    let distance = (tips.b - tips.a).norm();
    let reach = mech.spring_reach();
    if distance >= reach * (1.0 - 1e-12) {
        return Err(StaticsError::CannotClose { distance, reach });
    }
    Ok(())
}

fn initial_closed_state(
    mech: &Mechanism,
    tips: &Tips,
    start: Start<'_>,
) -> Result<Vec<f64>, StaticsError> {
    if let Start::Warm(prev) = start {
        if prev.len() != mech.spring.free_count() {
            return Err(StaticsError::WrongStateLength {
                expected: mech.spring.free_count(),
                got: prev.len(),
            });
        }
        if let Some(t) = restore_closure(mech, tips, prev.to_vec()) {
            return Ok(t);
        }
    }
    let arch = arch_guess(mech, tips);
    restore_closure(mech, tips, arch).ok_or(StaticsError::ClosureFailed {
        distance: (tips.b - tips.a).norm(),
        reach: mech.spring_reach(),
    })
}

/// The spring part as a circular arc from `A` to `B` (links as chords), bulging toward +y:
/// it closes by construction whenever `|B − A|` is less than the reach.
pub fn arch_guess(mech: &Mechanism, tips: &Tips) -> Vec<f64> {
    let s = &mech.spring.link_lengths;
    let chord = tips.b - tips.a;
    let d = chord.norm();
    let alpha = chord.y.atan2(chord.x);
    let s_max = s.iter().copied().fold(0.0, f64::max);
    // Φ(t) = Σ 2 asin(s_k t / 2) with curvature t = 1/R; chord(t) = 2 sin(Φ/2) / t.
    let total_angle = |t: f64| s.iter().map(|&sk| 2.0 * (0.5 * sk * t).asin()).sum::<f64>();
    let chord_of = |t: f64| {
        if t == 0.0 {
            mech.spring_reach()
        } else {
            2.0 * (0.5 * total_angle(t)).sin() / t
        }
    };
    let (mut lo, mut hi) = (0.0, 2.0 / s_max);
    if chord_of(hi) <= d {
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if chord_of(mid) > d {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    let t = 0.5 * (lo + hi);
    let half: Vec<f64> = s.iter().map(|&sk| (0.5 * sk * t).asin()).collect();
    let phi_total: f64 = 2.0 * half.iter().sum::<f64>();
    // Bulge to the side of A→B whose normal points to +y.
    let side = if chord.x >= 0.0 { 1.0 } else { -1.0 };
    let mut psi = alpha + side * (0.5 * phi_total - half[0]);
    let mut theta = Vec::with_capacity(s.len());
    let mut prev = tips.phi;
    for k in 0..s.len() {
        if k > 0 {
            psi -= side * (half[k - 1] + half[k]);
        }
        theta.push(wrap_angle(psi - prev));
        prev = psi;
    }
    theta
}

/// Brings `θ` back onto the closure manifold by minimum-norm Gauss–Newton steps
/// `θ ← θ − Gᵀ(GGᵀ)⁻¹ c`. `None` if it does not converge (the loop cannot be closed from here).
pub fn restore_closure(mech: &Mechanism, tips: &Tips, mut theta: Vec<f64>) -> Option<Vec<f64>> {
    let tol = closure_tolerance(mech);
    for _ in 0..40 {
        let geo = LoopGeometry::new(&mech.spring, *tips, &theta);
        let c = geo.closure_residual();
        if !c.x.is_finite() || !c.y.is_finite() {
            return None;
        }
        if c.norm() <= tol {
            return Some(theta);
        }
        let g = geo.closure_jacobian();
        let ggt = super::linalg::gram(&g);
        let y = ggt.try_inverse()? * c;
        for (i, t) in theta.iter_mut().enumerate() {
            *t -= g[(0, i)] * y.x + g[(1, i)] * y.y;
        }
    }
    None
}

/// Closure residual accepted as closed, m: roundoff level of the link sum.
pub(crate) fn closure_tolerance(mech: &Mechanism) -> f64 {
    1e-14 * mech.spring_reach().max(1e-3)
}

/// Evaluates energy, gradient and multipliers at a closed `θ`. `None` at a singular loop.
pub(crate) fn evaluate(
    mech: &Mechanism,
    tips: &Tips,
    theta: &[f64],
    loads: &[PointLoad],
) -> Option<Evaluation> {
    let geo = LoopGeometry::new(&mech.spring, *tips, theta);
    let energy = geo.energy();
    let mut gradient = geo.energy_gradient();
    let mut merit = energy;
    for load in loads {
        let cp = mech.control_points[load.point.index()];
        merit -= load.force.dot(&geo.point_position(cp));
        gradient -=
            geo.point_jacobian(cp).transpose() * DVector::from_column_slice(load.force.as_slice());
    }
    let g = geo.closure_jacobian();
    let multipliers = least_squares_multipliers(&g, &gradient)?;
    let projected_gradient =
        gradient + g.transpose() * DVector::from_column_slice(multipliers.as_slice());
    Some(Evaluation {
        merit,
        energy,
        multipliers,
        closure_jacobian: g,
        projected_gradient,
    })
}

/// Hessian of the Lagrangian `L = E − Σ f·p + λ·c` at `θ`, including the internal-force term.
pub(crate) fn lagrangian_hessian(
    mech: &Mechanism,
    tips: &Tips,
    theta: &[f64],
    loads: &[PointLoad],
    multipliers: Point,
) -> DMatrix<f64> {
    let geo = LoopGeometry::new(&mech.spring, *tips, theta);
    let mut h = geo.energy_hessian() + geo.closure_hessian_weighted(multipliers);
    for load in loads {
        h -= geo.point_hessian_weighted(mech.control_points[load.point.index()], load.force);
    }
    h
}

fn newton(
    mech: &Mechanism,
    tips: &Tips,
    mut theta: Vec<f64>,
    loads: &[PointLoad],
    options: &SolveOptions,
) -> Result<(Vec<f64>, usize), StaticsError> {
    let k_max = mech.spring.max_rate();
    let singular = || StaticsError::singular(mech, tips);
    let mut ev = evaluate(mech, tips, &theta, loads).ok_or_else(singular)?;
    for iteration in 0..options.max_iterations {
        let rnorm = ev.reduced_gradient_norm() / k_max;
        if !rnorm.is_finite() {
            return Err(singular());
        }
        if rnorm <= options.tolerance {
            return Ok((theta, iteration));
        }
        let z = null_space_basis(&ev.closure_jacobian).ok_or_else(singular)?;
        let reduced_gradient = z.transpose() * &ev.projected_gradient;
        let h = lagrangian_hessian(mech, tips, &theta, loads, ev.multipliers);
        let hr = z.transpose() * &h * &z;
        let d = match options.target {
            Target::Minimum => match hr.clone().cholesky() {
                Some(chol) => -chol.solve(&reduced_gradient),
                None => {
                    // Not positive definite: Newton step with the reduced Hessian's eigenvalues
                    // replaced by their magnitudes, so the step still descends.
                    let eig = SymmetricEigen::new(hr);
                    let floor = 1e-8 * k_max;
                    let vt_r = eig.eigenvectors.transpose() * &reduced_gradient;
                    let scaled = DVector::from_fn(vt_r.len(), |i, _| {
                        -vt_r[i] / eig.eigenvalues[i].abs().max(floor)
                    });
                    &eig.eigenvectors * scaled
                }
            },
            Target::Stationary => hr.lu().solve(&(-&reduced_gradient)).ok_or_else(singular)?,
        };
        let mut step = &z * d;
        // Keep each step within half a radian so the closure restoration stays local.
        let norm = step.norm();
        if norm > 0.5 {
            step *= 0.5 / norm;
        }
        let slope = ev.projected_gradient.dot(&step);
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let trial: Vec<f64> = theta
                .iter()
                .zip(step.iter())
                .map(|(t, s)| t + alpha * s)
                .collect();
            if let Some(trial) = restore_closure(mech, tips, trial) {
                if let Some(tev) = evaluate(mech, tips, &trial, loads) {
                    let ok = match options.target {
                        Target::Minimum => {
                            let slack = 16.0 * f64::EPSILON * ev.merit.abs().max(ev.energy.abs());
                            tev.merit <= ev.merit + 1e-4 * alpha * slope + slack
                        }
                        Target::Stationary => {
                            tev.reduced_gradient_norm() < ev.reduced_gradient_norm() || alpha < 1e-3
                        }
                    };
                    if ok {
                        accepted = Some((trial, tev));
                        break;
                    }
                }
            }
            alpha *= 0.5;
        }
        match accepted {
            Some((t, e)) => {
                theta = t;
                ev = e;
            }
            None => {
                return Err(StaticsError::NotConverged {
                    iterations: iteration + 1,
                    reduced_gradient: rnorm,
                    tolerance: options.tolerance,
                })
            }
        }
    }
    Err(StaticsError::NotConverged {
        iterations: options.max_iterations,
        reduced_gradient: ev.reduced_gradient_norm() / k_max,
        tolerance: options.tolerance,
    })
}

/// Builds the reported equilibrium at a converged `θ`.
fn finish(
    mech: &Mechanism,
    q: &[f64],
    tips: Tips,
    theta: Vec<f64>,
    iterations: usize,
    loads: &[PointLoad],
) -> Result<Equilibrium, StaticsError> {
    let singular = || StaticsError::singular(mech, &tips);
    let ev = evaluate(mech, &tips, &theta, loads).ok_or_else(singular)?;
    let z = null_space_basis(&ev.closure_jacobian).ok_or_else(singular)?;
    let h = lagrangian_hessian(mech, &tips, &theta, loads, ev.multipliers);
    let hr = z.transpose() * &h * &z;
    let min_eig = SymmetricEigen::new(hr)
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let k_max = mech.spring.max_rate();
    let geo = LoopGeometry::new(&mech.spring, tips, &theta);
    Ok(Equilibrium {
        q: q.to_vec(),
        tips,
        theta_e: geo.theta_e(),
        theta,
        internal_force: ev.multipliers,
        energy: ev.energy,
        iterations,
        reduced_gradient: ev.reduced_gradient_norm() / k_max,
        min_reduced_eigenvalue: min_eig,
        stable: min_eig > 1e-9 * k_max,
        loads: loads.to_vec(),
    })
}

/// Torques the actuated joints must exert to hold an unloaded equilibrium, N·m (left chain
/// first). The spring part pushes the left tip with `−λ` and the right tip with `+λ` (the
/// closure multipliers), and its end springs twist the tip links: `+k_1(θE1 − θ0_1)` on the left
/// tip link, `−k_Ne(θENe − θ0_Ne)` on the right one; each actuator balances its chain's share.
pub fn actuator_torques(mech: &Mechanism, eq: &Equilibrium) -> Result<Vec<f64>, StaticsError> {
    let (lp, rp) = mech.chain_poses(&eq.q)?;
    let ja = mech.left.tip_jacobian(&lp);
    let jb = mech.right.tip_jacobian(&rp);
    let s = &mech.spring;
    let ne = s.joint_count() - 1;
    let twist_left = s.spring_rates[0] * (eq.theta_e[0] - s.rest_angles[0]);
    let twist_right = -s.spring_rates[ne] * (eq.theta_e[ne] - s.rest_angles[ne]);
    let lam = eq.internal_force;
    let left = (0..mech.left.joint_count())
        .map(|j| -(-(ja[(0, j)] * lam.x + ja[(1, j)] * lam.y) + twist_left));
    let right = (0..mech.right.joint_count())
        .map(|j| -((jb[(0, j)] * lam.x + jb[(1, j)] * lam.y) + twist_right));
    Ok(left.chain(right).collect())
}
