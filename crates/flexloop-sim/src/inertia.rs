//! Two corrections to rapier's multibody step that keep an undamped spring part's energy:
//! its velocity-product (Coriolis and centripetal) forces treated explicitly, and the kinetic
//! energy that the loop closure's velocity projection removes given back.
//!
//! **Velocity-product forces.**
//! Rapier integrates a multibody's free motion linearly implicitly in its velocity-product
//! forces `c(q, v)`: it solves `(M + dt C′) a = f − c(v)` with `C′ = ∂c/∂v`, which is
//! `M a = f − c(v + dt a)` to first order. That damps an undamped oscillation at a rate
//! proportional to `dt` and to the squared amplitude (about half of the 5 % that the spring
//! part released from a 0.58 N load on P3 lost in 10 s at 1 ms, with or without the loop's
//! internal force). Adding the generalised force `dt C′(v) â`, with `â`
//! the last step's free acceleration, turns the solve back into `M a = f − c(v)` up to
//! `O(dt²)`: the explicit (symplectic Euler) treatment of the velocity-product forces.
//!
//! A multibody of revolute joints in the plane is all this needs: link `i` (centre of mass
//! `p_i`, mass `m_i`) hangs from the joints `j ∈ P(i)` on its path from the root, joint `j` at
//! `o_j` with generalised velocity `u_j`, and `Ω_j` is the angular velocity of the link that
//! joint `j` turns. With `u̇ = 0` the centre of mass accelerates by
//! `a_i = −Σ_{j∈P(i)} u_j [Ω_j (p_i − o_j) + Σ_{k∈P(i), k after j} u_k (p_i − o_k)]`
//! and `c_m = Σ_{i: m∈P(i)} m_i ⊥(p_i − o_m) · a_i` (in the plane a link's angular
//! acceleration has no velocity-product part). `c` is quadratic in `u`, so
//! `C′(v) x = c(v + x) − c(v) − c(x)`.
//!
//! **Closure projection.** The closing joint keeps the loop's two ends together at the
//! velocity level: each step it removes the velocity's component that would pull `J_Ne` apart,
//! measured at the new configuration. After a step along the old tangent that component is
//! `O(dt v² κ)` (κ the closure manifold's curvature), and removing it costs `½ v_nᵀ M v_n`:
//! again a damping proportional to `dt` and to the squared amplitude (the other half of the
//! 5 %, and most of the loss at stiffer configurations). [`LoopInertia::correct`] removes the
//! normal component `v_n = M⁻¹Jᵀ(J M⁻¹ Jᵀ)⁻¹ J v` itself before the step and scales the
//! remaining, tangential velocity so that `½ vᵀ M v` is unchanged, `M` the multibody's mass
//! matrix at its present pose and `J` the relative velocity of the closing joint's anchors.
//!
//! **Momentum form** (experimental, off: [`crate::SimRobot::set_momentum_form`]). The corrected
//! step `M(qₙ)(v′ − vₙ) = dt [f − c(qₙ, vₙ)]` is symplectic Euler only while `M` is constant.
//! For `H = ½ pᵀ M(q)⁻¹ p + U` symplectic Euler steps the momentum `p = M v`:
//! `pₙ₊₁ = pₙ + dt [f(qₙ) + ½ vᵀ (∂M/∂q) v]`, `qₙ₊₁ = qₙ + dt M(qₙ)⁻¹ pₙ₊₁`, `v` in the
//! bracket being `M(qₙ)⁻¹ pₙ₊₁`, the step's new velocity (Lagrange's `M v̇ + c = f` with
//! `c = Ṁ v − ½ vᵀ (∂M/∂q) v`). With it on, [`LoopInertia::correct`] applies
//! `τ = ∂T/∂q(v*) + c(v*) − dt² c(â)`, `v* = vₙ + dt â`, in place of `dt C′(v) â`; rapier's
//! `(M + dt C′(vₙ)) a = f + τ − c(vₙ)` is then `M(qₙ) a = f + ½ v*ᵀ (∂M/∂q) v* + O(dt²)`, so
//! `M(qₙ) v′ = pₙ₊₁`, and rapier moves `q` with `v′`. [`LoopInertia::carry_momentum`] then
//! sets `vₙ₊₁ = M(qₙ₊₁)⁻¹ M(qₙ) v′` (and the bodies' velocities with it); the next step's
//! closure projection, M-weighted, is the momentum projection. Measured it takes away the
//! configuration-dependent drift but gains about 6 % over 10 s at 1 ms at every configuration
//! (docs/simulation.md, "How the step keeps the energy"), so the velocity form stays the
//! default.

use nalgebra::{DMatrix, DVector, DVectorView};
use rapier2d_f64::prelude::*;

/// The parts of a robot's multibody that its corrections need, fixed once it is built: the
/// link tree, masses and inertias, and the two bodies the closing joint joins.
#[derive(Debug, Clone, Default)]
pub(crate) struct LoopInertia {
    /// Each link's body.
    bodies: Vec<RigidBodyHandle>,
    /// Each link's parent link; `None` for the root.
    parents: Vec<Option<usize>>,
    /// Each link's generalised coordinate (its joint's dof); `None` for the 0-dof root.
    dofs: Vec<Option<usize>>,
    /// For each link, the joints on its path from the root (its own last), as (the link the
    /// joint turns, that joint's dof).
    paths: Vec<Vec<(usize, usize)>>,
    /// Mass of each link, kg.
    masses: Vec<f64>,
    /// Rotational inertia of each link about its centre of mass, kg·m².
    inertias: Vec<f64>,
    /// The links the closing joint joins (the last spring link and the right tip link).
    ends: (usize, usize),
    /// The links children first (deepest paths first), for the composite bodies' sums.
    upward: Vec<usize>,
    ndofs: usize,
    /// `M(qₙ)` of the step under way (with armature, kinematic dofs out), for
    /// [`LoopInertia::carry_momentum`].
    mass_before: Option<DMatrix<f64>>,
    /// Whether the step is corrected to the momentum form (see the module documentation,
    /// "Momentum form"); off by default.
    pub(crate) momentum_form: bool,
}

/// The pose-dependent part: joint positions, centres of mass, which dofs are kinematic.
struct TreePose {
    /// World position of each link's joint (the body's origin), m.
    joints: Vec<Vector>,
    /// World centre of mass of each link, m.
    centres: Vec<Vector>,
    /// Whether each dof is kinematic (prescribed: it takes no force, keeps its velocity).
    kinematic: Vec<bool>,
}

impl LoopInertia {
    /// The tree of `mb`, whose non-root joints must be 1-dof revolute joints with their second
    /// frame at their body's origin (as flexloop builds them); `last` and `tip` are the bodies
    /// the closing joint joins. `None` if either is not in `mb`.
    pub(crate) fn new(
        mb: &Multibody,
        bodies: &RigidBodySet,
        last: RigidBodyHandle,
        tip: RigidBodyHandle,
    ) -> Option<LoopInertia> {
        let mut out = LoopInertia {
            ndofs: mb.ndofs(),
            ..LoopInertia::default()
        };
        for link in mb.links() {
            let body = &bodies[link.rigid_body_handle()];
            out.bodies.push(link.rigid_body_handle());
            out.dofs
                .push((link.joint().ndofs() == 1).then(|| link.assembly_id()));
            out.masses.push(body.mass());
            out.inertias
                .push(body.mass_properties().effective_angular_inertia());
            out.parents.push(link.parent_id());
        }
        for i in 0..out.bodies.len() {
            let mut path = Vec::new();
            let mut at = Some(i);
            while let Some(l) = at {
                if let Some(d) = out.dofs[l] {
                    path.push((l, d));
                }
                at = out.parents[l];
            }
            path.reverse();
            out.paths.push(path);
        }
        let find = |h| out.bodies.iter().position(|&b| b == h);
        out.ends = (find(last)?, find(tip)?);
        out.upward = (0..out.bodies.len()).collect();
        out.upward
            .sort_by_key(|&i| std::cmp::Reverse(out.paths[i].len()));
        Some(out)
    }

    fn pose(&self, mb: &Multibody, bodies: &RigidBodySet) -> TreePose {
        let mut kinematic = vec![false; self.ndofs];
        for link in mb.links() {
            if link.joint().ndofs() == 1 {
                kinematic[link.assembly_id()] = link.joint().kinematic;
            }
        }
        let (joints, centres) = self
            .bodies
            .iter()
            .map(|&h| {
                let b = &bodies[h];
                let pose = b.position();
                (
                    pose.translation,
                    pose.transform_point(b.local_center_of_mass()),
                )
            })
            .unzip();
        TreePose {
            joints,
            centres,
            kinematic,
        }
    }
}

impl TreePose {
    /// `x` (a generalised vector) with its kinematic dofs' entries zero.
    fn free(&self, x: DVectorView<'_, f64>) -> Vec<f64> {
        x.iter()
            .zip(&self.kinematic)
            .map(|(&x, &k)| if k { 0.0 } else { x })
            .collect()
    }
}

impl LoopInertia {
    /// Applies both corrections for the coming step of length `dt`: the closure's tangent
    /// energy to the multibody's generalised velocity, then the velocity-product correction
    /// `dt C′(v) â` as joint torques on the bodies (`â` the last step's free acceleration). A
    /// torque `τ` on a joint's link and `−τ` on its parent is the generalised force `τ` on that
    /// joint's coordinate alone. `at` is the closing joint's world position.
    pub(crate) fn correct(
        &mut self,
        mb: &mut Multibody,
        bodies: &mut RigidBodySet,
        at: Vector,
        dt: f64,
    ) {
        self.mass_before = None;
        if mb.ndofs() != self.ndofs {
            return;
        }
        let pose = self.pose(mb, bodies);
        let mass = self.free_mass_matrix(mb, &pose);
        self.restore_tangent_energy(mb, &pose, &mass, at);
        let v = pose.free(mb.generalized_velocity());
        let a = pose.free(mb.generalized_acceleration());
        if v.iter().chain(&a).any(|x| !x.is_finite()) {
            return;
        }
        if self.momentum_form {
            self.momentum_force(bodies, &pose, &v, &a, dt);
            self.mass_before = Some(mass);
            return;
        }
        let sum: Vec<f64> = v.iter().zip(&a).map(|(p, q)| p + q).collect();
        let (cs, cv, ca) = (
            self.velocity_product(&pose, &sum),
            self.velocity_product(&pose, &v),
            self.velocity_product(&pose, &a),
        );
        let tau: Vec<f64> = (0..self.ndofs)
            // C′(v) â = c(v + â) − c(v) − c(â), c being quadratic.
            .map(|d| dt * (cs[d] - cv[d] - ca[d]))
            .collect();
        self.apply_generalised(bodies, &pose, &tau);
    }

    /// `τ` as joint torques on the bodies: a torque `τ` on a joint's link and `−τ` on its
    /// parent is the generalised force `τ` on that joint's coordinate alone. Kinematic dofs
    /// take none.
    fn apply_generalised(&self, bodies: &mut RigidBodySet, pose: &TreePose, tau: &[f64]) {
        for l in 0..self.bodies.len() {
            let Some(d) = self.dofs[l] else { continue };
            if pose.kinematic[d] {
                continue;
            }
            bodies[self.bodies[l]].add_torque(tau[d], false);
            if let Some(parent) = self.parents[l] {
                bodies[self.bodies[parent]].add_torque(-tau[d], false);
            }
        }
    }

    /// See the module documentation, "Momentum form": the generalised force
    /// `τ = ∂T/∂q(v*) + c(v*) − dt² c(â)`, `v* = vₙ + dt â`, after which rapier's
    /// `(M + dt C′(vₙ)) a = f + τ − c(vₙ)` is `M a = f + ½ v*ᵀ (∂M/∂q) v* + O(dt²)`
    /// (`c` is quadratic: `c(v*) = c(vₙ) + dt C′(vₙ) â + dt² c(â)`).
    fn momentum_force(
        &self,
        bodies: &mut RigidBodySet,
        pose: &TreePose,
        v: &[f64],
        a: &[f64],
        dt: f64,
    ) {
        let predicted: Vec<f64> = v.iter().zip(a).map(|(v, a)| v + dt * a).collect();
        let (g, cp, ca) = (
            self.kinetic_gradient(pose, &predicted),
            self.velocity_product(pose, &predicted),
            self.velocity_product(pose, a),
        );
        let tau: Vec<f64> = (0..self.ndofs)
            .map(|d| g[d] + cp[d] - dt * dt * ca[d])
            .collect();
        self.apply_generalised(bodies, pose, &tau);
    }

    /// After the step: `vₙ₊₁ = M(qₙ₊₁)⁻¹ M(qₙ) v′`, the momentum `pₙ₊₁ = M(qₙ) v′` of rapier's
    /// step carried to the new pose; the links' body velocities follow.
    pub(crate) fn carry_momentum(&mut self, mb: &mut Multibody, bodies: &mut RigidBodySet) {
        let Some(before) = self.mass_before.take() else {
            return;
        };
        if mb.ndofs() != self.ndofs {
            return;
        }
        let pose = self.pose(mb, bodies);
        let after = self.free_mass_matrix(mb, &pose);
        let v = DVector::from_vec(pose.free(mb.generalized_velocity()));
        if v.iter().any(|x| !x.is_finite()) {
            return;
        }
        let Some(chol) = after.clone().cholesky() else {
            return;
        };
        let new = chol.solve(&(&before * &v));
        let delta: Vec<f64> = (0..self.ndofs)
            .map(|d| {
                if pose.kinematic[d] {
                    0.0
                } else {
                    new[d] - v[d]
                }
            })
            .collect();
        let mut gv = mb.generalized_velocity_mut();
        for d in 0..self.ndofs {
            gv[d] += delta[d];
        }
        // Each link's body: Δω_i = Σ_{j∈P(i)} Δu_j, Δṗ_i = Σ_{j∈P(i)} Δu_j ⊥(p_i − o_j).
        for (i, path) in self.paths.iter().enumerate() {
            let (mut dw, mut dp) = (0.0, Vector::ZERO);
            for &(j, d) in path {
                dw += delta[d];
                dp += delta[d] * (pose.centres[i] - pose.joints[j]).perp();
            }
            let b = &mut bodies[self.bodies[i]];
            let (w, lin) = (b.angvel() + dw, b.linvel() + dp);
            b.set_angvel(w, false);
            b.set_linvel(lin, false);
        }
    }

    /// The kinetic energy's gradient at fixed generalised velocity `u`,
    /// `∂T/∂q_k = ½ uᵀ (∂M/∂q_k) u = Σ_{i: k∈P(i)} m_i ṗ_i · ∂ṗ_i/∂q_k` (a link's angular
    /// velocity does not depend on `q`). Turning joint `k` turns everything after it about
    /// `o_k`, so `∂(p_i − o_j)/∂q_k = ⊥(p_i − o_max(j,k))` and
    /// `∂ṗ_i/∂q_k = −[Ω_k (p_i − o_k) + Σ_{j∈P(i), j after k} u_j (p_i − o_j)]`, with
    /// `Ω_k = Σ_{j up to k} u_j` and `ṗ_i = Σ_{j∈P(i)} u_j ⊥(p_i − o_j)`.
    fn kinetic_gradient(&self, pose: &TreePose, u: &[f64]) -> Vec<f64> {
        let mut g = vec![0.0; self.ndofs];
        for (i, path) in self.paths.iter().enumerate() {
            let p = pose.centres[i];
            let velocity: Vector = path
                .iter()
                .map(|&(j, d)| u[d] * (p - pose.joints[j]).perp())
                .sum();
            let weighted = self.masses[i] * velocity;
            let mut omega: f64 = path.iter().map(|&(_, d)| u[d]).sum();
            let mut after = Vector::ZERO;
            for &(k, d) in path.iter().rev() {
                let r = p - pose.joints[k];
                g[d] -= weighted.dot(omega * r + after);
                after += u[d] * r;
                omega -= u[d];
            }
        }
        g
    }

    /// The velocity-product generalised forces `c(u)` at generalised velocity `u`.
    fn velocity_product(&self, pose: &TreePose, u: &[f64]) -> Vec<f64> {
        let mut c = vec![0.0; self.ndofs];
        for (i, path) in self.paths.iter().enumerate() {
            let p = pose.centres[i];
            // Ω_j = Σ_{k up to j} u_k, and Σ_{k after j} u_k (p_i − o_k), both taken from the
            // link back to the root.
            let mut omega: f64 = path.iter().map(|&(_, d)| u[d]).sum();
            let mut after = Vector::ZERO;
            let mut acc = Vector::ZERO;
            for &(j, d) in path.iter().rev() {
                let r = p - pose.joints[j];
                acc -= u[d] * (omega * r + after);
                after += u[d] * r;
                omega -= u[d];
            }
            let weighted = self.masses[i] * acc;
            for &(m, d) in path {
                c[d] += (p - pose.joints[m]).perp().dot(weighted);
            }
        }
        c
    }

    /// The multibody's mass matrix without armature, by composite bodies (`O(n²)` for `n`
    /// links, where summing each link's `Jᵀ m J` is `O(n³)` on a deep chain). Joints `r` and
    /// `c`, `r` on the path to `c`, share the links of `c`'s subtree `T(c)`:
    /// `M_rc = Σ_{i∈T(c)} [m_i (p_i − o_r)·(p_i − o_c) + I_i]`
    /// `     = S₂(c) − S₁(c)·(o_r + o_c) + S₀(c) o_r·o_c`,
    /// with the subtree sums `S₀ = Σ m_i`, `S₁ = Σ m_i p_i`, `S₂ = Σ (m_i |p_i|² + I_i)`.
    fn mass_matrix(&self, pose: &TreePose) -> DMatrix<f64> {
        let n = self.ndofs;
        let links = self.bodies.len();
        let (mut s0, mut s1, mut s2) = (
            vec![0.0; links],
            vec![Vector::ZERO; links],
            vec![0.0; links],
        );
        for i in 0..links {
            let p = pose.centres[i];
            s0[i] = self.masses[i];
            s1[i] = self.masses[i] * p;
            s2[i] = self.masses[i] * p.length_squared() + self.inertias[i];
        }
        for &i in &self.upward {
            if let Some(parent) = self.parents[i] {
                s0[parent] += s0[i];
                let moment = s1[i];
                s1[parent] += moment;
                s2[parent] += s2[i];
            }
        }
        let mut mass = DMatrix::<f64>::zeros(n, n);
        for (c, path) in self.paths.iter().enumerate() {
            let Some(dc) = self.dofs[c] else { continue };
            let oc = pose.joints[c];
            for &(r, dr) in path {
                let or = pose.joints[r];
                let m = s2[c] - s1[c].dot(or + oc) + s0[c] * or.dot(oc);
                mass[(dr, dc)] = m;
                mass[(dc, dr)] = m;
            }
        }
        mass
    }

    /// The mass matrix with armature, a kinematic dof's row and column those of the identity
    /// (it does not move with the others).
    fn free_mass_matrix(&self, mb: &Multibody, pose: &TreePose) -> DMatrix<f64> {
        let mut mass = self.mass_matrix(pose);
        for d in 0..self.ndofs {
            mass[(d, d)] += mb.armature()[d];
            if pose.kinematic[d] {
                mass.row_mut(d).fill(0.0);
                mass.column_mut(d).fill(0.0);
                mass[(d, d)] = 1.0;
            }
        }
        mass
    }

    /// See the module documentation, "Closure projection". Kinematic dofs keep their velocity.
    fn restore_tangent_energy(
        &self,
        mb: &mut Multibody,
        pose: &TreePose,
        mass: &DMatrix<f64>,
        at: Vector,
    ) {
        let n = self.ndofs;
        let mut jac = DMatrix::<f64>::zeros(2, n);
        for (end, sign) in [(self.ends.0, 1.0), (self.ends.1, -1.0)] {
            for &(j, d) in &self.paths[end] {
                let col = sign * (at - pose.joints[j]).perp();
                jac[(0, d)] += col.x;
                jac[(1, d)] += col.y;
            }
        }
        for d in 0..n {
            if pose.kinematic[d] {
                jac.column_mut(d).fill(0.0);
            }
        }
        let v = DVector::from_vec(pose.free(mb.generalized_velocity()));
        let total_energy = 0.5 * v.dot(&(mass * &v));
        let Some(chol) = mass.clone().cholesky() else {
            return;
        };
        let minv_jt = chol.solve(&jac.transpose()); // M⁻¹ Jᵀ
        let Some(gram_inv) = (&jac * &minv_jt).try_inverse() else {
            return;
        };
        let apart = &jac * &v; // J v
        let normal = &minv_jt * (&gram_inv * &apart); // v_n
        let normal_energy = 0.5 * apart.dot(&(&gram_inv * &apart));
        let tangential_energy = total_energy - normal_energy;
        if !(tangential_energy > 0.0 && normal_energy >= 0.0) {
            return;
        }
        let scale = (total_energy / tangential_energy).sqrt();
        let mut gv = mb.generalized_velocity_mut();
        for d in (0..n).filter(|&d| !pose.kinematic[d]) {
            gv[d] = (v[d] - normal[d]) * scale;
        }
    }
}
