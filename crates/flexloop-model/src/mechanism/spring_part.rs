//! The spring part: elastic joints `J_1..J_Ne` with torsional coil springs, joined by spring
//! links, from the left chain tip `A` to the right chain tip `B`.
//!
//! Coordinates: the first `Ne − 1` elastic angles `θ = (θE1..θE(Ne−1))` are free; the last,
//! `θENe = wrap((ρ_Nr + π) − ψ_(Ne−1))`, follows from them (`docs/model.md` §2). The
//! closure constraint `c(θ) = A + Σ s_k u(ψ_k) − B = 0` leaves `Ne − 3` degrees of freedom.

use super::{wrap_angle, ControlPoint, Point, Tips};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::PI;

/// Parameters of the spring part.
#[derive(Debug, Clone, PartialEq)]
pub struct SpringPart {
    /// Spring link lengths `s_1..s_(Ne−1)`, m.
    pub link_lengths: Vec<f64>,
    /// Spring rates `k_1..k_Ne`, N·m/rad.
    pub spring_rates: Vec<f64>,
    /// Rest angles `θ0_1..θ0_Ne`, rad.
    pub rest_angles: Vec<f64>,
    /// Spring link masses, kg (used by the simulation).
    pub link_masses: Vec<f64>,
    /// Spring link moments of inertia about their centres, kg·m² (used by the simulation).
    pub link_inertias: Vec<f64>,
    /// Viscous damping of every elastic joint, N·m·s/rad (used by the simulation).
    pub joint_damping: f64,
}

impl SpringPart {
    /// Number of elastic joints `Ne`.
    pub fn joint_count(&self) -> usize {
        self.spring_rates.len()
    }

    /// Number of free elastic angles (`Ne − 1`).
    pub fn free_count(&self) -> usize {
        self.link_lengths.len()
    }

    /// The largest spring rate, N·m/rad: the scale of gradient tolerances (`k·rad`).
    pub fn max_rate(&self) -> f64 {
        self.spring_rates.iter().copied().fold(0.0, f64::max)
    }
}

/// Everything about the loop's shape at one set of free elastic angles `θ`: link directions,
/// closure, energy and their derivatives. Built once per evaluation and queried.
#[derive(Debug, Clone)]
pub struct LoopGeometry<'a> {
    spring: &'a SpringPart,
    tips: Tips,
    theta: &'a [f64],
    /// Absolute spring link directions `ψ_1..ψ_(Ne−1)`.
    psi: Vec<f64>,
    /// Unit vectors `u(ψ_k) = (cos ψ_k, sin ψ_k)`.
    u: Vec<Point>,
    /// Last elastic angle `θENe`.
    theta_last: f64,
}

impl<'a> LoopGeometry<'a> {
    /// Evaluates the loop for free elastic angles `theta` (length `Ne − 1`).
    pub fn new(spring: &'a SpringPart, tips: Tips, theta: &'a [f64]) -> Self {
        debug_assert_eq!(theta.len(), spring.free_count());
        let mut psi = Vec::with_capacity(theta.len());
        let mut u = Vec::with_capacity(theta.len());
        let mut dir = tips.phi; // ψ1 = φ_Nl + θE1, ψk = ψ(k−1) + θEk
        for &t in theta {
            dir += t;
            psi.push(dir);
            u.push(Point::new(dir.cos(), dir.sin()));
        }
        let theta_last = wrap_angle(tips.rho + PI - dir);
        LoopGeometry {
            spring,
            tips,
            theta,
            psi,
            u,
            theta_last,
        }
    }

    /// Number of free angles.
    pub fn n(&self) -> usize {
        self.theta.len()
    }

    /// Absolute spring link directions `ψ_k`, rad.
    pub fn link_directions(&self) -> &[f64] {
        &self.psi
    }

    /// All elastic joint angles `θE1..θENe`, rad.
    pub fn theta_e(&self) -> Vec<f64> {
        let mut all = self.theta.to_vec();
        all.push(self.theta_last);
        all
    }

    /// Elastic joint positions `J_1..J_Ne` as reached from `A` along the spring links (the last
    /// equals `B` when the loop is closed).
    pub fn joint_positions(&self) -> Vec<Point> {
        let mut p = self.tips.a;
        let mut out = Vec::with_capacity(self.n() + 1);
        out.push(p);
        for (u, s) in self.u.iter().zip(&self.spring.link_lengths) {
            p += *s * u;
            out.push(p);
        }
        out
    }

    /// Closure residual `c(θ) = A + Σ s_k u(ψ_k) − B`, m.
    pub fn closure_residual(&self) -> Point {
        let mut p = self.tips.a - self.tips.b;
        for (u, s) in self.u.iter().zip(&self.spring.link_lengths) {
            p += *s * u;
        }
        p
    }

    /// Closure Jacobian `G = ∂c/∂θ` (2 × n): column i is `Σ_(k≥i) s_k u'(ψ_k)`.
    pub fn closure_jacobian(&self) -> DMatrix<f64> {
        self.partial_sum_jacobian(self.n(), 1.0)
    }

    /// Column i: `Σ_(k = i..=last) w_k u'(ψ_k)`, `w_k = s_k`, except `w_last = last_weight·s_last`.
    fn partial_sum_jacobian(&self, upto: usize, last_weight: f64) -> DMatrix<f64> {
        let n = self.n();
        let mut j = DMatrix::zeros(2, n);
        let mut acc = Point::zeros();
        for k in (0..upto).rev() {
            let w = self.weight(k, upto, last_weight);
            // u'(ψ) = (−sin ψ, cos ψ)
            acc += w * Point::new(-self.u[k].y, self.u[k].x);
            j[(0, k)] = acc.x;
            j[(1, k)] = acc.y;
        }
        j
    }

    fn weight(&self, k: usize, upto: usize, last_weight: f64) -> f64 {
        let s = self.spring.link_lengths[k];
        if k + 1 == upto {
            last_weight * s
        } else {
            s
        }
    }

    /// `Σ_i f_i ∂²x_i/∂θ∂θ` for the point `x = A + Σ_(k<upto) w_k u(ψ_k)`:
    /// entry (i, j) is `−Σ_(k ≥ max(i,j), k<upto) w_k f·u(ψ_k)`.
    fn partial_sum_hessian(&self, upto: usize, last_weight: f64, f: Point) -> DMatrix<f64> {
        let n = self.n();
        let mut suffix = vec![0.0; n + 1];
        for k in (0..n).rev() {
            let term = if k < upto {
                -self.weight(k, upto, last_weight) * f.dot(&self.u[k])
            } else {
                0.0
            };
            suffix[k] = suffix[k + 1] + term;
        }
        DMatrix::from_fn(n, n, |i, j| suffix[i.max(j)])
    }

    /// `Σ_i λ_i ∇²c_i`: the internal-force term of the Lagrangian Hessian.
    pub fn closure_hessian_weighted(&self, lambda: Point) -> DMatrix<f64> {
        self.partial_sum_hessian(self.n(), 1.0, lambda)
    }

    /// Spring energy `E = Σ ½ k_i (θEi − θ0_i)²` (Eq. 1), J.
    pub fn energy(&self) -> f64 {
        self.deflections()
            .zip(&self.spring.spring_rates)
            .map(|(d, k)| 0.5 * k * d * d)
            .sum()
    }

    fn deflections(&self) -> impl Iterator<Item = f64> + '_ {
        self.theta
            .iter()
            .chain(std::iter::once(&self.theta_last))
            .zip(&self.spring.rest_angles)
            .map(|(t, r)| t - r)
    }

    /// Spring torques `k_i (θEi − θ0_i)` of every elastic joint, N·m (Eq. 3).
    pub fn spring_torques(&self) -> Vec<f64> {
        self.deflections()
            .zip(&self.spring.spring_rates)
            .map(|(d, k)| k * d)
            .collect()
    }

    /// `∇E` with respect to the free angles: `k_i(θi − θ0_i) − k_Ne(θNe − θ0_Ne)`, since
    /// `∂θNe/∂θi = −1`.
    pub fn energy_gradient(&self) -> DVector<f64> {
        let torques = self.spring_torques();
        let last = torques[self.n()];
        DVector::from_fn(self.n(), |i, _| torques[i] - last)
    }

    /// `∇²E = diag(k_1..k_(Ne−1)) + k_Ne 1 1ᵀ`.
    pub fn energy_hessian(&self) -> DMatrix<f64> {
        let k = &self.spring.spring_rates;
        let last = k[self.n()];
        DMatrix::from_fn(
            self.n(),
            self.n(),
            |i, j| {
                if i == j {
                    k[i] + last
                } else {
                    last
                }
            },
        )
    }

    /// Position of a control point, m.
    pub fn point_position(&self, cp: ControlPoint) -> Point {
        let mut p = self.tips.a;
        for k in 0..cp.link {
            p += self.spring.link_lengths[k] * self.u[k];
        }
        p + cp.fraction * self.spring.link_lengths[cp.link] * self.u[cp.link]
    }

    /// Jacobian `J_k = ∂p_k/∂θ` of a control point (2 × n), without closure.
    pub fn point_jacobian(&self, cp: ControlPoint) -> DMatrix<f64> {
        self.partial_sum_jacobian(cp.link + 1, cp.fraction)
    }

    /// `Σ_i f_i ∇²p_i` for a control point: the Hessian of the load work `f·p`.
    pub fn point_hessian_weighted(&self, cp: ControlPoint, f: Point) -> DMatrix<f64> {
        self.partial_sum_hessian(cp.link + 1, cp.fraction, f)
    }

    /// Directional derivative of [`Self::closure_jacobian`] when the link directions change by
    /// `dpsi` (column i: `Σ_(k≥i) −s_k u(ψ_k) dψ_k`).
    pub fn closure_jacobian_derivative(&self, dpsi: &[f64]) -> DMatrix<f64> {
        self.partial_sum_jacobian_derivative(self.n(), 1.0, dpsi)
    }

    /// Directional derivative of [`Self::point_jacobian`] for link-direction changes `dpsi`.
    pub fn point_jacobian_derivative(&self, cp: ControlPoint, dpsi: &[f64]) -> DMatrix<f64> {
        self.partial_sum_jacobian_derivative(cp.link + 1, cp.fraction, dpsi)
    }

    fn partial_sum_jacobian_derivative(
        &self,
        upto: usize,
        last_weight: f64,
        dpsi: &[f64],
    ) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(2, self.n());
        let mut acc = Point::zeros();
        for k in (0..upto).rev() {
            // d u'(ψ) = −u(ψ) dψ
            acc -= self.weight(k, upto, last_weight) * dpsi[k] * self.u[k];
            j[(0, k)] = acc.x;
            j[(1, k)] = acc.y;
        }
        j
    }

    /// Directional derivative of `Σ_i f_i ∂²x_i/∂θ∂θ` (see [`Self::closure_hessian_weighted`])
    /// when the weights change by `df` and the link directions by `dpsi`.
    fn partial_sum_hessian_derivative(
        &self,
        upto: usize,
        last_weight: f64,
        f: Point,
        df: Point,
        dpsi: &[f64],
    ) -> DMatrix<f64> {
        let n = self.n();
        let mut suffix = vec![0.0; n + 1];
        for k in (0..n).rev() {
            let term = if k < upto {
                let du = Point::new(-self.u[k].y, self.u[k].x) * dpsi[k];
                -self.weight(k, upto, last_weight) * (df.dot(&self.u[k]) + f.dot(&du))
            } else {
                0.0
            };
            suffix[k] = suffix[k + 1] + term;
        }
        DMatrix::from_fn(n, n, |i, j| suffix[i.max(j)])
    }

    /// Directional derivative of [`Self::closure_hessian_weighted`] for multiplier change
    /// `dlambda` and link-direction change `dpsi`.
    pub fn closure_hessian_weighted_derivative(
        &self,
        lambda: Point,
        dlambda: Point,
        dpsi: &[f64],
    ) -> DMatrix<f64> {
        self.partial_sum_hessian_derivative(self.n(), 1.0, lambda, dlambda, dpsi)
    }

    /// Directional derivative of [`Self::point_hessian_weighted`] for a fixed force and
    /// link-direction change `dpsi`.
    pub fn point_hessian_weighted_derivative(
        &self,
        cp: ControlPoint,
        f: Point,
        dpsi: &[f64],
    ) -> DMatrix<f64> {
        self.partial_sum_hessian_derivative(cp.link + 1, cp.fraction, f, Point::zeros(), dpsi)
    }

    /// Directional derivative of a control point's position for link-direction changes `dpsi`
    /// (the chain tip `A` held).
    pub fn point_position_derivative(&self, cp: ControlPoint, dpsi: &[f64]) -> Point {
        let mut d = Point::zeros();
        for (k, (u, dp)) in self.u.iter().zip(dpsi).enumerate().take(cp.link + 1) {
            d += self.weight(k, cp.link + 1, cp.fraction) * dp * Point::new(-u.y, u.x);
        }
        d
    }
}
