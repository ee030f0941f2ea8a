//! A deformable sponge block: a square lattice of small bodies (square cells, rotation locked) joined by linear
//! springs and dashpots along the edges and diagonals of every cell.
//!
//! With edge springs `k1` and diagonal springs `k2 = k1/2` the lattice is isotropic in the plane,
//! with plane-stress constants `C11 = k1 + k2 = 3 k1/2`, `C12 = C66 = k2`: Poisson ratio
//! `ν = C12/C11 = 1/3` and 2D Young's modulus `E_2D = C11 (1 − ν²) = 4 k1 / 3`, independent of
//! the lattice spacing. A block of depth `d` of a material of modulus `E` has `E_2D = E d`, so
//! `k1 = 3 E d / 4`. The lattice's ν is fixed at 1/3, close to the 0.2-0.35 of flexible PU foam;
//! a scene's Poisson ratio is checked against it. Measured (`tests/sponge_elasticity.rs`, the
//! block squeezed between frictionless plates): the grasp scenes' 6 × 6 lattice gives back E
//! within 3.6 % and ν 0.290; 4 × 4 gives E within 6 % but ν 0.266, because its outline's edge
//! springs count fully though each belongs to one cell; 8 × 8 gives E within 3 % and ν 0.30.
//!
//! A lattice rather than rapier's soft bodies: its elastic constants map in closed form, its
//! contacts with the robot's links are ordinary rigid contacts whose forces flexloop reads per
//! collider pair, and its springs are applied once per step like the coil springs (symplectic,
//! stable while `ω dt < 2`; `ω` grows with the node count: about 5 400 rad/s for a 4 × 4 lattice
//! of a 50 mm cube, 1.35 at 0.25 ms, and 8 100 rad/s at 6 × 6, 1.0 at the grasp scenes' 0.125 ms).
//!
//! rapier 0.36's own soft bodies ([`rapier_soft_block`]: linear triangles, corotational) were
//! measured the same way and are the better elastic block: E within 3.3 % and ν 0.305 at 4 × 4
//! particles, E within 1.2 % at 8 × 8 (which collapsed under a 2 % squeeze at 0.25 ms). They
//! are not used because they cannot be grasped: rapier's soft-body contacts have no path to
//! multibody links (its soft contact solver never reads a multibody's mass matrix), and in the
//! same test a plate on a multibody joint pressed onto the soft block passed through it and
//! shot it away, where the same plate as a free body held at 2 % strain. Every robot link is a
//! multibody link.

use super::SimError;
use flexloop_model::mechanism::Point;
pub use flexloop_scene::SpongeSpec;
use rapier2d_f64::prelude::*;

/// Collision group of sponge nodes: they do not collide with each other.
pub const SPONGE_GROUP: Group = Group::GROUP_2;

/// A spring of the lattice.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LatticeSpring {
    a: usize,
    b: usize,
    rest: f64,
    stiffness: f64,
    damping: f64,
}

/// A sponge in the world.
#[derive(Debug, Clone)]
pub struct Sponge {
    /// The spec it was built from.
    pub spec: SpongeSpec,
    /// Node bodies, row by row from the bottom left.
    pub nodes: Vec<RigidBodyHandle>,
    springs: Vec<LatticeSpring>,
    /// Mass of one node, kg.
    pub node_mass: f64,
}

impl Sponge {
    /// Builds the lattice: `nodes × nodes` square cells of side `side / nodes` whose outer surface
    /// is the block's.
    pub fn build(world: &mut PhysicsWorld, spec: SpongeSpec) -> Result<Sponge, SimError> {
        let n = spec.nodes;
        if n < 2 {
            return Err(SimError::Build(
                "a sponge needs at least 2 nodes per side".into(),
            ));
        }
        let spacing = spec.side / n as f64;
        let radius = 0.5 * spacing;
        let mass = flexloop_scene::GraspObject::Sponge(spec).mass();
        let node_mass = mass / (n * n) as f64;
        let inertia = 0.5 * node_mass * radius * radius;
        let groups = InteractionGroups::new(
            SPONGE_GROUP,
            Group::ALL.difference(SPONGE_GROUP),
            InteractionTestMode::And,
        );
        let origin = spec.center - Point::new(0.5 * spec.side - radius, 0.5 * spec.side - radius);
        let mut nodes = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let p = origin + Point::new(i as f64 * spacing, j as f64 * spacing);
                // Square cells whose rotation is locked: the block keeps flat faces (a lattice of
                // balls presents a row of bumps that narrow pads slip off).
                let body = RigidBodyBuilder::dynamic()
                    .translation(Vector::new(p.x, p.y))
                    .can_sleep(false)
                    .lock_rotations()
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        node_mass,
                        inertia,
                    ));
                let collider = ColliderBuilder::cuboid(radius, radius)
                    .density(0.0)
                    .friction(spec.friction)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(groups);
                nodes.push(world.insert(body, collider).0);
            }
        }
        // k1 = 3 E_2D / 4 for the lattice between the outer nodes' centres, which spans
        // (n − 1)/n of the block (the balls' radii are rigid): E_2D,lattice = E d (n − 1)/n.
        let k1 = 0.75 * spec.youngs_modulus * spec.depth * (n - 1) as f64 / n as f64;
        let k2 = 0.5 * k1;
        // Dashpot of an edge spring between two nodes of reduced mass m/2.
        let c1 = 2.0 * spec.damping_ratio * (k1 * 0.5 * node_mass).sqrt();
        let c2 = 2.0 * spec.damping_ratio * (k2 * 0.5 * node_mass).sqrt();
        let id = |i: usize, j: usize| j * n + i;
        let mut springs = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let mut add = |a: usize, b: usize, rest: f64, stiffness: f64, damping: f64| {
                    springs.push(LatticeSpring {
                        a,
                        b,
                        rest,
                        stiffness,
                        damping,
                    })
                };
                if i + 1 < n {
                    add(id(i, j), id(i + 1, j), spacing, k1, c1);
                }
                if j + 1 < n {
                    add(id(i, j), id(i, j + 1), spacing, k1, c1);
                }
                if i + 1 < n && j + 1 < n {
                    let d = spacing * std::f64::consts::SQRT_2;
                    add(id(i, j), id(i + 1, j + 1), d, k2, c2);
                    add(id(i + 1, j), id(i, j + 1), d, k2, c2);
                }
            }
        }
        Ok(Sponge {
            spec,
            nodes,
            springs,
            node_mass,
        })
    }

    /// Adds the lattice forces for the next step (the nodes' forces must have been reset).
    pub fn apply_forces(&self, world: &mut PhysicsWorld) {
        for s in &self.springs {
            let (pa, va) = {
                let b = &world.bodies[self.nodes[s.a]];
                (b.translation(), b.linvel())
            };
            let (pb, vb) = {
                let b = &world.bodies[self.nodes[s.b]];
                (b.translation(), b.linvel())
            };
            let d = pb - pa;
            let len = d.length();
            if len <= 0.0 {
                continue;
            }
            let u = d / len;
            let rate = (vb - va).dot(u);
            let f = u * (s.stiffness * (len - s.rest) + s.damping * rate);
            world.bodies[self.nodes[s.a]].add_force(f, false);
            world.bodies[self.nodes[s.b]].add_force(-f, false);
        }
    }

    /// Centre of mass of the nodes, m.
    pub fn centroid(&self, world: &PhysicsWorld) -> Point {
        let mut c = Point::zeros();
        for &h in &self.nodes {
            let t = world.bodies[h].translation();
            c += Point::new(t.x, t.y);
        }
        c / self.nodes.len() as f64
    }

    /// The block's best-fit rotation from its rest lattice, counter-clockwise, rad: the angle
    /// `atan2(Σ r⁰ × r, Σ r⁰ · r)` over the nodes' offsets `r` from the centroid and their rest
    /// offsets `r⁰`.
    pub fn rotation(&self, world: &PhysicsWorld) -> f64 {
        let c = self.centroid(world);
        let (mut cross, mut dot) = (0.0, 0.0);
        for (k, &h) in self.nodes.iter().enumerate() {
            let t = world.bodies[h].translation();
            let r = Point::new(t.x, t.y) - c;
            let r0 = self.rest_offset(k);
            cross += r0.x * r.y - r0.y * r.x;
            dot += r0.dot(&r);
        }
        cross.atan2(dot)
    }

    /// Node `k`'s offset from the block's centre in the rest lattice, m.
    fn rest_offset(&self, k: usize) -> Point {
        let n = self.spec.nodes;
        let spacing = self.spec.side / n as f64;
        let at = |i: usize| (i as f64 + 0.5) * spacing - 0.5 * self.spec.side;
        Point::new(at(k % n), at(k / n))
    }

    /// Forces on the nodes that make a torque `torque` N·m about the centroid and no net force:
    /// `F_k = τ ⊥r_k / Σ |r|²` (the nodes cannot take torques: their rotation is locked).
    pub fn twist_forces(&self, world: &PhysicsWorld, torque: f64) -> Vec<(RigidBodyHandle, Point)> {
        let c = self.centroid(world);
        let offsets: Vec<Point> = self
            .nodes
            .iter()
            .map(|&h| {
                let t = world.bodies[h].translation();
                Point::new(t.x, t.y) - c
            })
            .collect();
        let polar: f64 = offsets.iter().map(|r| r.norm_squared()).sum();
        if polar <= 0.0 {
            return Vec::new();
        }
        self.nodes
            .iter()
            .zip(&offsets)
            .map(|(&h, r)| (h, Point::new(-r.y, r.x) * (torque / polar)))
            .collect()
    }

    /// Outer extent of the block along a unit direction (node spread plus the node diameter), m.
    pub fn extent(&self, world: &PhysicsWorld, direction: Point) -> f64 {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &h in &self.nodes {
            let t = world.bodies[h].translation();
            let s = Point::new(t.x, t.y).dot(&direction);
            lo = lo.min(s);
            hi = hi.max(s);
        }
        hi - lo + self.spec.side / self.spec.nodes as f64
    }
}

/// rapier's own soft body of the block `spec` describes (`spec.nodes` particles per side,
/// corotational linear triangles, material Poisson ratio `poisson`, critically damped), centred
/// at `spec.center`, for the comparison in the module documentation. Plane stress is passed
/// through rapier's plane-strain Lamé parameters (`ν* = ν/(1+ν)`, `E* = E (1+2ν)/(1+ν)²`), the
/// 2D modulus is `E* × depth`, and the contact skin is 0.1 mm. It cannot touch a robot (see
/// the module documentation).
pub fn rapier_soft_block(
    world: &mut PhysicsWorld,
    spec: &SpongeSpec,
    poisson: f64,
) -> SoftBodyHandle {
    const SKIN: f64 = 1e-4;
    let nu = poisson;
    let plane_strain_nu = nu / (1.0 + nu);
    let plane_strain_e = spec.youngs_modulus * (1.0 + 2.0 * nu) / ((1.0 + nu) * (1.0 + nu));
    let mass = flexloop_scene::GraspObject::Sponge(*spec).mass();
    let surface = ColliderBuilder::ball(SKIN)
        .friction(spec.friction)
        .friction_combine_rule(CoefficientCombineRule::Min);
    let builder = SoftBodyBuilder::grid(
        Vector::new(spec.center.x, spec.center.y),
        Vector::splat(0.5 * spec.side),
        spec.nodes,
        spec.nodes,
    )
    .cell_model(SoftBodyCellModel::Corotational)
    .material(SoftBodyMaterial {
        young_modulus: plane_strain_e * spec.depth,
        poisson_ratio: plane_strain_nu,
        ..Default::default()
    })
    .particle_radius(SKIN)
    .surface_collider(surface)
    .can_sleep(false)
    .mass(mass);
    world.integration_parameters.soft_bodies.max_extra_substeps = 0;
    world.insert_soft_body(builder)
}
