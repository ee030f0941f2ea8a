//! The rules a planned configuration must keep (`docs/model.md` §6.3, joint limits of the default
//! scene): joint limits, every joint on the robot's side of the ground line, the left tip left of
//! the right tip, a closable loop, a stable equilibrium with a margin, and no two links crossing.
//!
//! The smooth rules are slacks `h(q) ≥ 0` with exact gradients, for the planner's barrier; link
//! crossing is checked directly. A grasp may add an obstacle: the object's outline, which every
//! spring link (a capsule of radius [`LINK_RADIUS`]) must stay outside.

use flexloop_model::mechanism::{closest_on_segment, LoopGeometry, Mechanism, Point, LINK_RADIUS};
use flexloop_model::statics::{Equilibrium, Sensitivity};
use nalgebra::DVector;

/// Limits of the planner beyond the scene's joint limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerLimits {
    /// Smallest allowed eigenvalue of the reduced Hessian `Zᵀ H_L Z`, N·m/rad: how far from a
    /// snap-through instability a plan must stay.
    pub stability_margin: f64,
    /// Smallest allowed height of every joint above the ground line, m.
    pub ground_clearance: f64,
    /// Largest allowed height of the elastic joints, m: an object's face, so that the spring
    /// part closes on it from below instead of folding through it. `None`: no ceiling.
    pub ceiling: Option<f64>,
    /// Largest torque an actuated joint may have to hold, N·m (the drive's limit: a plan the
    /// motors cannot hold is not a plan). `None`: unlimited.
    pub actuator_torque: Option<f64>,
    /// An object's outline the spring links must stay outside (robot frame). `None`: none.
    pub obstacle: Option<Obstacle>,
}

/// A regular polygon in the robot's frame: an object's outline (the octagon, the square
/// sponge), which the planner keeps the spring links outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre, m.
    pub center: Point,
    /// Distance from the centre to a vertex, m.
    pub circumradius: f64,
    /// Number of sides (at least 3).
    pub sides: usize,
    /// Direction of the first vertex from the centre, rad.
    pub angle: f64,
    /// A spring link the rule leaves out: the one whose contact with the object the main
    /// target itself places (0-based).
    pub exempt_link: Option<usize>,
}

impl Obstacle {
    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> Vec<Point> {
        (0..self.sides)
            .map(|k| {
                let a = self.angle + std::f64::consts::TAU * k as f64 / self.sides as f64;
                self.center + Point::new(a.cos(), a.sin()) * self.circumradius
            })
            .collect()
    }

    /// The same outline with its faces moved in by `depth` m (out where negative).
    pub fn inset(&self, depth: f64) -> Obstacle {
        let apothem = self.circumradius * (std::f64::consts::PI / self.sides as f64).cos();
        Obstacle {
            circumradius: self.circumradius * (apothem - depth) / apothem,
            ..*self
        }
    }

    /// Whether `p` lies inside the outline of vertices `v`.
    fn contains(v: &[Point], p: Point) -> bool {
        (0..v.len()).all(|i| {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            (b - a).perp(&(p - a)) > 0.0
        })
    }

    /// The distance from segment `p q` to the outline and the closest point's parameter `t`
    /// along the segment and the unit direction from the outline to it; `None` if the segment
    /// touches or enters the outline.
    fn distance(&self, p: Point, q: Point) -> Option<(f64, f64, Point)> {
        let v = self.vertices();
        if Self::contains(&v, p) || Self::contains(&v, q) {
            return None;
        }
        let mut best: Option<(f64, f64, Point)> = None;
        for i in 0..v.len() {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            let (d, t, on_segment, on_edge) = segment_distance(p, q, a, b);
            if d <= 1e-12 {
                return None;
            }
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, t, (on_segment - on_edge) / d));
            }
        }
        best
    }
}

/// The distance between segments `p q` and `a b`: (distance, parameter along `p q`, the closest
/// points on each).
fn segment_distance(p: Point, q: Point, a: Point, b: Point) -> (f64, f64, Point, Point) {
    // A segment pair's closest points: the closest of the four end-to-segment distances, unless
    // the segments cross.
    let crosses = {
        let side = |x: Point, y: Point, z: Point| (y - x).perp(&(z - x));
        side(p, q, a) * side(p, q, b) < 0.0 && side(a, b, p) * side(a, b, q) < 0.0
    };
    if crosses {
        return (0.0, 0.0, p, p);
    }
    let mut best = (f64::INFINITY, 0.0, p, a);
    for (t, s) in [
        (0.0, closest_on_segment(a, b, p)),
        (1.0, closest_on_segment(a, b, q)),
        (closest_on_segment(p, q, a), 0.0),
        (closest_on_segment(p, q, b), 1.0),
    ] {
        let x = p + (q - p) * t;
        let y = a + (b - a) * s;
        let d = (x - y).norm();
        if d < best.0 {
            best = (d, t, x, y);
        }
    }
    best
}

impl Default for PlannerLimits {
    fn default() -> Self {
        PlannerLimits {
            stability_margin: 0.01,
            ground_clearance: 0.0,
            ceiling: None,
            actuator_torque: None,
            obstacle: None,
        }
    }
}

/// One smooth rule `value ≥ 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Slack {
    /// What the rule is, e.g. `joint L1 lower limit`, `stability margin`.
    pub name: String,
    /// The slack; negative means violated.
    pub value: f64,
    /// Its natural scale (rad, m or N·m/rad): a slack below [`BINDING_SHARE`] of it counts as
    /// binding.
    pub scale: f64,
    /// `d value / dq`.
    pub gradient: DVector<f64>,
}

impl Slack {
    /// Whether the rule is active at the solution (slack under [`BINDING_SHARE`] of its scale).
    pub fn is_binding(&self) -> bool {
        self.value < BINDING_SHARE * self.scale
    }
}

/// The share of its scale below which a slack counts as binding (1 %).
pub const BINDING_SHARE: f64 = 0.01;

/// The natural scale of the rules on lengths (heights above ground, below the ceiling, a link
/// outside the object), m: a centimetre, about a tenth of a link.
const LENGTH_SCALE: f64 = 0.01;

/// Every smooth rule at an equilibrium with its sensitivities.
pub fn slacks(
    mech: &Mechanism,
    limits: &PlannerLimits,
    eq: &Equilibrium,
    sens: &Sensitivity,
) -> Vec<Slack> {
    let nq = eq.q.len();
    let nl = mech.left.joint_count();
    let mut out = Vec::new();
    let names = mech.actuated_joint_names();
    let bounds: Vec<(f64, f64)> = mech.left.limits().chain(mech.right.limits()).collect();
    for (j, ((name, &(lo, hi)), &q)) in names.iter().zip(&bounds).zip(&eq.q).enumerate() {
        let mut e = DVector::zeros(nq);
        e[j] = 1.0;
        out.push(Slack {
            name: format!("joint {name} lower limit"),
            value: q - lo,
            scale: 1.0,
            gradient: e.clone(),
        });
        out.push(Slack {
            name: format!("joint {name} upper limit"),
            value: hi - q,
            scale: 1.0,
            gradient: -e,
        });
    }
    // Actuator chain joints above the ground (elbows and tips).
    if let Ok((lp, rp)) = mech.chain_poses(&eq.q) {
        for (side, chain, pose, offset) in [("L", &mech.left, &lp, 0), ("R", &mech.right, &rp, nl)]
        {
            for m in 1..pose.joints.len() {
                let jac = chain.joint_jacobian(pose, m);
                let mut g = DVector::zeros(nq);
                for i in 0..chain.joint_count() {
                    g[offset + i] = jac[(1, i)];
                }
                out.push(Slack {
                    name: format!("joint after link {side}{m} above ground"),
                    value: pose.joints[m].y - limits.ground_clearance,
                    scale: LENGTH_SCALE,
                    gradient: g,
                });
            }
        }
    }
    // Elastic joints J_2..J_(Ne−1) above the ground.
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let joints = geo.joint_positions();
    let psi = geo.link_directions();
    for (i, joint) in joints.iter().enumerate().take(joints.len() - 1).skip(1) {
        // y of J_(i+1) = A_y + Σ_(k<i) s_k sin ψ_k.
        let mut g = DVector::from_fn(nq, |j, _| sens.tip_a[(1, j)]);
        for (k, (s, p)) in mech.spring.link_lengths.iter().zip(psi).enumerate().take(i) {
            for j in 0..nq {
                g[j] += s * p.cos() * sens.link_directions[(k, j)];
            }
        }
        if let Some(c) = limits.ceiling {
            out.push(Slack {
                name: format!("elastic joint J{} below the ceiling", i + 1),
                value: c - joint.y,
                scale: LENGTH_SCALE,
                gradient: -g.clone(),
            });
        }
        out.push(Slack {
            name: format!("elastic joint J{} above ground", i + 1),
            value: joint.y - limits.ground_clearance,
            scale: LENGTH_SCALE,
            gradient: g,
        });
    }
    if let Some(obstacle) = &limits.obstacle {
        out.extend(obstacle_slacks(mech, obstacle, eq, sens, &joints, psi));
    }
    let chord = eq.tips.b - eq.tips.a;
    out.push(Slack {
        name: "left tip left of right tip".into(),
        value: chord.x,
        scale: LENGTH_SCALE,
        gradient: DVector::from_fn(nq, |j, _| sens.tip_b[(0, j)] - sens.tip_a[(0, j)]),
    });
    let d = chord.norm();
    out.push(Slack {
        name: "tips within the spring part's reach".into(),
        value: mech.spring_reach() - d,
        scale: LENGTH_SCALE,
        gradient: DVector::from_fn(nq, |j, _| {
            let dc = Point::new(
                sens.tip_b[(0, j)] - sens.tip_a[(0, j)],
                sens.tip_b[(1, j)] - sens.tip_a[(1, j)],
            );
            -chord.dot(&dc) / d
        }),
    });
    out.push(Slack {
        name: "stability margin".into(),
        value: eq.min_reduced_eigenvalue - limits.stability_margin,
        scale: mech.spring.max_rate(),
        gradient: sens.min_eigenvalue.clone(),
    });
    if let Some(limit) = limits.actuator_torque {
        if let Some(torques) = holding_torques(mech, eq, sens) {
            for ((name, tau), grad) in names.iter().zip(torques.0).zip(torques.1) {
                out.push(Slack {
                    name: format!("joint {name} torque below {limit:.3} N·m"),
                    value: limit - tau,
                    scale: limit,
                    gradient: -grad.clone(),
                });
                out.push(Slack {
                    name: format!("joint {name} torque above −{limit:.3} N·m"),
                    value: limit + tau,
                    scale: limit,
                    gradient: grad,
                });
            }
        }
    }
    out
}

/// Every spring link's clearance from the obstacle, `d − r ≥ 0` (`d` the distance from the
/// link's centre line to the outline, `r` the link's radius), with its gradient
/// `n · dx/dq`: `n` the unit direction from the outline to the link's closest point `x`, which
/// moves with the link's two joints, `x = (1 − t) J_k + t J_(k+1)`. A link already touching or
/// inside gives a slack of −r (infeasible).
fn obstacle_slacks(
    mech: &Mechanism,
    obstacle: &Obstacle,
    eq: &Equilibrium,
    sens: &Sensitivity,
    joints: &[Point],
    psi: &[f64],
) -> Vec<Slack> {
    let nq = eq.q.len();
    // dJ_i/dq for every elastic joint: J_1 = A, J_(i+1) = J_i + s_i (cos ψ_i, sin ψ_i).
    let mut grads: Vec<(DVector<f64>, DVector<f64>)> = Vec::with_capacity(joints.len());
    let mut gx = DVector::from_fn(nq, |j, _| sens.tip_a[(0, j)]);
    let mut gy = DVector::from_fn(nq, |j, _| sens.tip_a[(1, j)]);
    grads.push((gx.clone(), gy.clone()));
    for (k, (s, p)) in mech.spring.link_lengths.iter().zip(psi).enumerate() {
        for j in 0..nq {
            let dpsi = sens.link_directions[(k, j)];
            gx[j] -= s * p.sin() * dpsi;
            gy[j] += s * p.cos() * dpsi;
        }
        grads.push((gx.clone(), gy.clone()));
    }
    (0..mech.spring.link_lengths.len())
        .filter(|&k| obstacle.exempt_link != Some(k))
        .map(|k| {
            let name = format!("spring link S{} outside the object", k + 1);
            match obstacle.distance(joints[k], joints[k + 1]) {
                Some((d, t, n)) => {
                    let (ax, ay) = &grads[k];
                    let (bx, by) = &grads[k + 1];
                    let gradient =
                        (ax * (1.0 - t) + bx * t) * n.x + (ay * (1.0 - t) + by * t) * n.y;
                    Slack {
                        name,
                        value: d - LINK_RADIUS,
                        scale: LENGTH_SCALE,
                        gradient,
                    }
                }
                None => Slack {
                    name,
                    value: -LINK_RADIUS,
                    scale: LENGTH_SCALE,
                    gradient: DVector::zeros(nq),
                },
            }
        })
        .collect()
}

/// The torques the actuated joints hold at the equilibrium ([`flexloop_model::statics::actuator_torques`])
/// and their gradients `dτ_j/dq`, by the chain rule through the torque's formula:
///
/// Left chain: `τ_j = J_A[:,j]·λ − k_1 (θE1 − θ⁰_1)`; right chain:
/// `τ_j = −J_B[:,j]·λ + k_Ne (θENe − θ⁰_Ne)`, with the tip Jacobians' columns
/// `J[:,j] = ẑ × (tip − p_j)` and so `∂J[:,j]/∂q_i = −(tip − p_max(i,j))` within a chain. The
/// equilibrium's response enters through `dλ/dq`, `dθE1/dq` and `dθENe/dq`.
pub fn holding_torques(
    mech: &Mechanism,
    eq: &Equilibrium,
    sens: &Sensitivity,
) -> Option<(Vec<f64>, Vec<DVector<f64>>)> {
    let torques = flexloop_model::statics::actuator_torques(mech, eq).ok()?;
    let (lp, rp) = mech.chain_poses(&eq.q).ok()?;
    let nq = eq.q.len();
    let nl = mech.left.joint_count();
    let s = &mech.spring;
    let last = s.joint_count() - 1;
    let lam = eq.internal_force;
    let dlam = |i: usize| Point::new(sens.internal_force[(0, i)], sens.internal_force[(1, i)]);
    // d/dq of the end springs' twists k_1(θE1 − θ⁰_1) (left) and k_Ne(θENe − θ⁰_Ne) (right).
    let dtwist_left: Vec<f64> = (0..nq)
        .map(|i| s.spring_rates[0] * sens.theta[(0, i)])
        .collect();
    let dtwist_right: Vec<f64> = (0..nq)
        .map(|i| s.spring_rates[last] * sens.theta_last[i])
        .collect();
    let mut grads = Vec::with_capacity(nq);
    for (chain, pose, offset, sign, dtwist) in [
        (&mech.left, &lp, 0, 1.0, &dtwist_left),
        (&mech.right, &rp, nl, -1.0, &dtwist_right),
    ] {
        let jac = chain.tip_jacobian(pose);
        let tip = *pose.joints.last()?;
        let n = chain.joint_count();
        for j in 0..n {
            let column = Point::new(jac[(0, j)], jac[(1, j)]);
            grads.push(DVector::from_fn(nq, |i, _| {
                let dcolumn = if (offset..offset + n).contains(&i) {
                    -(tip - pose.joints[(i - offset).max(j)])
                } else {
                    Point::zeros()
                };
                sign * (dcolumn.dot(&lam) + column.dot(&dlam(i)) - dtwist[i])
            }));
        }
    }
    Some((torques, grads))
}

/// The first pair of links that cross, if any (links named `L1`, `S3`, `R2`, ...).
pub fn crossing_links(mech: &Mechanism, eq: &Equilibrium) -> Option<(String, String)> {
    let (lp, rp) = mech.chain_poses(&eq.q).ok()?;
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let mut links: Vec<(String, Point, Point)> = Vec::new();
    for (i, w) in lp.joints.windows(2).enumerate() {
        links.push((format!("L{}", i + 1), w[0], w[1]));
    }
    for (i, w) in geo.joint_positions().windows(2).enumerate() {
        links.push((format!("S{}", i + 1), w[0], w[1]));
    }
    for (i, w) in rp.joints.windows(2).enumerate() {
        links.push((format!("R{}", i + 1), w[0], w[1]));
    }
    let count = links.len();
    for a in 0..count {
        for b in a + 1..count {
            let (na, a0, a1) = &links[a];
            let (nb, b0, b1) = &links[b];
            let shares = |p: &Point| (p - b0).norm() < 1e-12 || (p - b1).norm() < 1e-12;
            if shares(a0) || shares(a1) {
                continue;
            }
            if segments_cross(*a0, *a1, *b0, *b1) {
                return Some((na.clone(), nb.clone()));
            }
        }
    }
    None
}

fn segments_cross(p: Point, p2: Point, q: Point, q2: Point) -> bool {
    let cross = |a: Point, b: Point| a.x * b.y - a.y * b.x;
    let r = p2 - p;
    let s = q2 - q;
    let denom = cross(r, s);
    if denom.abs() < 1e-15 {
        return false;
    }
    let t = cross(q - p, s) / denom;
    let u = cross(q - p, r) / denom;
    (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)
}
