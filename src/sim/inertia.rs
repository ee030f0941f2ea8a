//! The velocity-product (Coriolis and centripetal) forces of a robot's multibody, and the
//! correction that makes rapier's step treat them explicitly.
//!
//! Rapier integrates a multibody's free motion linearly implicitly in its velocity-product
//! forces `c(q, v)`: it solves `(M + dt C′) a = f − c(v)` with `C′ = ∂c/∂v`, which is
//! `M a = f − c(v + dt a)` to first order. That damps an undamped oscillation at a rate
//! proportional to `dt` and to the squared amplitude: the spring part released from a 0.58 N
//! load on P3 loses 1.2 % of its oscillation energy in 10 s at 0.25 ms and 4.7 % at 1 ms, with
//! or without the loop's internal force. Adding the generalised force `dt C′(v) â`, with `â`
//! the last step's free acceleration, turns the solve back into `M a = f − c(v)` up to
//! `O(dt²)`: the symplectic Euler step that conserves the oscillation energy.
//!
//! A multibody of revolute joints in the plane is all this needs: link `i` (centre of mass
//! `p_i`, mass `m_i`) hangs from the joints `j ∈ P(i)` on its path from the root, joint `j` at
//! `o_j` with generalised velocity `u_j`, and `Ω_j` is the angular velocity of the link that
//! joint `j` turns. With `u̇ = 0` the centre of mass accelerates by
//! `a_i = −Σ_{j∈P(i)} u_j [Ω_j (p_i − o_j) + Σ_{k∈P(i), k after j} u_k (p_i − o_k)]`
//! and `c_m = Σ_{i: m∈P(i)} m_i ⊥(p_i − o_m) · a_i` (in the plane a link's angular
//! acceleration has no velocity-product part). `c` is quadratic in `u`, so
//! `C′(v) x = c(v + x) − c(v) − c(x)`.

use nalgebra::{DMatrix, DVector};
use rapier2d_f64::prelude::*;

/// One link of the multibody as the velocity-product forces see it.
#[derive(Debug, Clone, Copy)]
struct TreeLink {
    /// Index of the parent link in [`RevoluteTree::links`]; `None` for the root.
    parent: Option<usize>,
    /// The link's generalised coordinate (its joint's dof), `None` for the 0-dof root.
    dof: Option<usize>,
    /// Its body.
    body: RigidBodyHandle,
}

/// A snapshot of a multibody of revolute joints: link tree, joint positions and centres of
/// mass, masses.
#[derive(Debug, Clone)]
pub(crate) struct RevoluteTree {
    links: Vec<TreeLink>,
    /// World position of each link's joint (the body's origin), m.
    joints: Vec<Vector>,
    /// World centre of mass of each link, m.
    centres: Vec<Vector>,
    /// Mass of each link, kg.
    masses: Vec<f64>,
    /// Rotational inertia of each link about its centre of mass, kg·m².
    inertias: Vec<f64>,
    /// Which dofs are kinematic (prescribed; they take no force and keep their velocity).
    kinematic: Vec<bool>,
    ndofs: usize,
}

impl RevoluteTree {
    /// The tree of `mb` at the bodies' present poses. Every non-root joint must be a 1-dof
    /// revolute joint whose second frame sits at its body's origin (as flexloop builds them).
    pub(crate) fn new(mb: &Multibody, bodies: &RigidBodySet) -> RevoluteTree {
        let ndofs = mb.ndofs();
        let mut kinematic = vec![false; ndofs];
        let mut links = Vec::with_capacity(mb.num_links());
        let (mut joints, mut centres) = (Vec::new(), Vec::new());
        let (mut masses, mut inertias) = (Vec::new(), Vec::new());
        for link in mb.links() {
            let dof = (link.joint().ndofs() == 1).then(|| link.assembly_id());
            if let Some(d) = dof {
                kinematic[d] = link.joint().kinematic;
            }
            let body = &bodies[link.rigid_body_handle()];
            let pose = body.position();
            links.push(TreeLink {
                parent: link.parent_id(),
                dof,
                body: link.rigid_body_handle(),
            });
            joints.push(pose.translation);
            centres.push(pose.transform_point(body.local_center_of_mass()));
            masses.push(body.mass());
            inertias.push(body.mass_properties().effective_angular_inertia());
        }
        RevoluteTree {
            links,
            joints,
            centres,
            masses,
            inertias,
            kinematic,
            ndofs,
        }
    }

    /// The dofs on the path from the root to link `i`, root first.
    fn path(&self, i: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut at = Some(i);
        while let Some(l) = at {
            if self.links[l].dof.is_some() {
                out.push(l);
            }
            at = self.links[l].parent;
        }
        out.reverse();
        out
    }

    /// The velocity-product generalised forces `c(u)` at generalised velocity `u`
    /// (kinematic dofs count as still).
    fn velocity_product(&self, u: &[f64], paths: &[Vec<usize>]) -> Vec<f64> {
        let speed = |l: usize| {
            self.links[l]
                .dof
                .map_or(0.0, |d| if self.kinematic[d] { 0.0 } else { u[d] })
        };
        // Ω of every link, parents first (links are stored in tree order).
        let mut omega = vec![0.0; self.links.len()];
        for l in 0..self.links.len() {
            let parent = self.links[l].parent.map_or(0.0, |p| omega[p]);
            omega[l] = parent + speed(l);
        }
        let mut c = vec![0.0; self.ndofs];
        for (i, path) in paths.iter().enumerate() {
            let p = self.centres[i];
            // Σ_{k after j} u_k (p_i − o_k), accumulated from the link back to the root.
            let mut after = Vector::ZERO;
            let mut acc = Vector::ZERO;
            for &j in path.iter().rev() {
                let r = p - self.joints[j];
                acc -= speed(j) * (omega[j] * r + after);
                after += speed(j) * r;
            }
            let weighted = self.masses[i] * acc;
            for &m in path {
                if let Some(d) = self.links[m].dof {
                    c[d] += (p - self.joints[m]).perp().dot(weighted);
                }
            }
        }
        c
    }

    /// `C′(v) x`, the derivative of the velocity-product forces at `v` along `x`.
    fn velocity_product_derivative(&self, v: &[f64], x: &[f64]) -> Vec<f64> {
        let paths: Vec<Vec<usize>> = (0..self.links.len()).map(|i| self.path(i)).collect();
        let sum: Vec<f64> = v.iter().zip(x).map(|(a, b)| a + b).collect();
        let (cs, cv, cx) = (
            self.velocity_product(&sum, &paths),
            self.velocity_product(v, &paths),
            self.velocity_product(x, &paths),
        );
        cs.iter()
            .zip(&cv)
            .zip(&cx)
            .map(|((s, a), b)| s - a - b)
            .collect()
    }
}

/// Adds to the bodies of `mb` the torques whose generalised force is `dt C′(v) â`, with `v`
/// the multibody's generalised velocity and `â` its last free acceleration, undoing the
/// numerical damping of rapier's linearly implicit velocity-product term (see the module
/// documentation). A torque `τ` on a joint's link and `−τ` on its parent is the generalised
/// force `τ` on that joint's coordinate alone.
pub(crate) fn add_velocity_product_correction(mb: &Multibody, bodies: &mut RigidBodySet, dt: f64) {
    let tree = RevoluteTree::new(mb, bodies);
    let v: Vec<f64> = mb.generalized_velocity().iter().copied().collect();
    let a: Vec<f64> = mb
        .generalized_acceleration()
        .iter()
        .enumerate()
        .map(|(d, &x)| if tree.kinematic[d] { 0.0 } else { x })
        .collect();
    if a.iter().any(|x| !x.is_finite()) || v.iter().any(|x| !x.is_finite()) {
        return;
    }
    let correction = tree.velocity_product_derivative(&v, &a);
    for link in &tree.links {
        let (Some(d), Some(parent)) = (link.dof, link.parent) else {
            continue;
        };
        let tau = dt * correction[d];
        if tau == 0.0 || tree.kinematic[d] {
            continue;
        }
        bodies[link.body].add_torque(tau, false);
        bodies[tree.links[parent].body].add_torque(-tau, false);
    }
}

impl RevoluteTree {
    /// Index of the link whose body is `body`.
    fn link_of(&self, body: RigidBodyHandle) -> Option<usize> {
        self.links.iter().position(|l| l.body == body)
    }

    /// The Jacobian of a point fixed on link `link`, at world position `x`: column `d` is the
    /// point's velocity per unit velocity of dof `d`, `⊥(x − o_j)` for the joints on its path.
    fn point_jacobian(&self, link: usize, x: Vector) -> Vec<Vector> {
        let mut out = vec![Vector::ZERO; self.ndofs];
        for j in self.path(link) {
            if let Some(d) = self.links[j].dof {
                out[d] = (x - self.joints[j]).perp();
            }
        }
        out
    }
}

/// Gives back the kinetic energy that the loop closure's velocity projection is about to take
/// away, by turning the velocity into the closure's tangent space at its present length.
///
/// The closing joint keeps the two ends of the loop together at the velocity level: each step
/// it removes the velocity's component that would pull `J_Ne` apart, measured at the new
/// configuration. After a step along the old tangent that component is `O(dt v² κ)` (κ the
/// closure manifold's curvature), and removing it costs `½ v_nᵀ M v_n`: a numerical damping
/// proportional to `dt` and to the squared amplitude. Here the normal component
/// `v_n = M⁻¹Jᵀ(J M⁻¹ Jᵀ)⁻¹ J v` is removed first and the remaining, tangential velocity
/// scaled so that `½ vᵀ M v` is unchanged. `M` is the multibody's mass matrix at its present
/// pose (with the dofs' armature; kinematic dofs are left out and keep their velocity), `J`
/// the relative velocity of the closing joint's two anchors, on `last` and `tip`, at world
/// point `at`.
pub(crate) fn restore_closure_tangent_energy(
    mb: &mut Multibody,
    bodies: &RigidBodySet,
    last: RigidBodyHandle,
    tip: RigidBodyHandle,
    at: Vector,
) {
    let tree = RevoluteTree::new(mb, bodies);
    let (Some(a), Some(b)) = (tree.link_of(last), tree.link_of(tip)) else {
        return;
    };
    let free: Vec<usize> = (0..tree.ndofs).filter(|&d| !tree.kinematic[d]).collect();
    let n = free.len();
    if n == 0 {
        return;
    }
    // Column c of each link's Jacobians over the free dofs (angular: 1 on its path).
    let column = |d: usize| free.iter().position(|&f| f == d);
    let mut mass = DMatrix::<f64>::zeros(n, n);
    for i in 0..tree.links.len() {
        let path: Vec<usize> = tree
            .path(i)
            .into_iter()
            .filter_map(|j| tree.links[j].dof.and_then(column))
            .collect();
        let lin = tree.point_jacobian(i, tree.centres[i]);
        let lin: Vec<Vector> = free.iter().map(|&d| lin[d]).collect();
        for &r in &path {
            for &c in &path {
                mass[(r, c)] += tree.masses[i] * lin[r].dot(lin[c]) + tree.inertias[i];
            }
        }
    }
    for (c, &d) in free.iter().enumerate() {
        mass[(c, c)] += mb.armature()[d];
    }
    let Some(chol) = mass.clone().cholesky() else {
        return;
    };
    let (ja, jb) = (tree.point_jacobian(a, at), tree.point_jacobian(b, at));
    let mut jac = DMatrix::<f64>::zeros(2, n);
    for (c, &d) in free.iter().enumerate() {
        let col = ja[d] - jb[d];
        jac[(0, c)] = col.x;
        jac[(1, c)] = col.y;
    }
    let v = DVector::from_iterator(n, free.iter().map(|&d| mb.generalized_velocity()[d]));
    let minv_jt = chol.solve(&jac.transpose()); // M⁻¹ Jᵀ
    let Some(gram_inv) = (&jac * &minv_jt).try_inverse() else {
        return;
    };
    let apart = &jac * &v; // J v
    let normal = &minv_jt * (&gram_inv * &apart); // v_n
    let total_energy = 0.5 * v.dot(&(&mass * &v));
    let normal_energy = 0.5 * apart.dot(&(&gram_inv * &apart));
    let tangential_energy = total_energy - normal_energy;
    if !(tangential_energy > 0.0 && normal_energy >= 0.0) {
        return;
    }
    let tangent = (&v - normal) * (total_energy / tangential_energy).sqrt();
    let mut gv = mb.generalized_velocity_mut();
    for (c, &d) in free.iter().enumerate() {
        gv[d] = tangent[c];
    }
}
