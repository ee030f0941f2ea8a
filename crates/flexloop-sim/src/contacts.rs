//! Contacts between the robots' links and the objects, read off rapier's narrow phase: forces
//! per robot and per control point, penetration, and every contact point with its force (for
//! drawing). A contact impulse is one solver substep's; divided by the substep's length it is the
//! force.

use super::Simulation;
use flexloop_model::mechanism::Point;
pub use flexloop_rig::{ContactForce, PointContact};
use rapier2d_f64::prelude::*;

/// Every contact point between a robot link and an object that carries force, with that force.
pub fn contact_forces(sim: &Simulation) -> Vec<ContactForce> {
    let dt = sim.substep();
    let mut out = Vec::new();
    for (robot, r) in sim.robots.iter().enumerate() {
        for (c, pair) in link_object_pairs(sim, r.all_links()) {
            // The manifold normal points from collider1 to collider2; the impulse pushes
            // collider2 along it.
            let link_first = pair.collider1 == c;
            let sign = if link_first { 1.0 } else { -1.0 };
            let link_pose = sim.world.colliders[c].position();
            for m in pair.solver_manifolds() {
                let n = Point::new(m.data.normal.x, m.data.normal.y) * sign;
                for pt in m.points.iter().filter(|pt| pt.data.impulse > 0.0) {
                    let local = if link_first { pt.local_p1 } else { pt.local_p2 };
                    let w = link_pose.transform_point(local);
                    out.push(ContactForce {
                        robot,
                        position: Point::new(w.x, w.y),
                        force: n * (pt.data.impulse / dt),
                    });
                }
            }
        }
    }
    out
}

pub(crate) fn object_colliders(sim: &Simulation) -> Vec<ColliderHandle> {
    let mut out = Vec::new();
    for (_, h) in &sim.objects {
        out.extend(sim.world.bodies[*h].colliders().iter().copied());
    }
    for s in &sim.sponges {
        for &h in &s.nodes {
            out.extend(sim.world.bodies[h].colliders().iter().copied());
        }
    }
    out
}

/// Every contact pair between a collider of `links` and an object's collider, with the link's
/// collider.
fn link_object_pairs(
    sim: &Simulation,
    links: impl IntoIterator<Item = RigidBodyHandle>,
) -> impl Iterator<Item = (ColliderHandle, &ContactPair)> {
    let objects = object_colliders(sim);
    let link_colliders: Vec<ColliderHandle> = links
        .into_iter()
        .flat_map(|l| sim.world.bodies[l].colliders().iter().copied())
        .collect();
    link_colliders.into_iter().flat_map(move |c| {
        objects
            .iter()
            .filter_map(|&o| sim.world.narrow_phase.contact_pair(c, o))
            .map(move |pair| (c, pair))
            .collect::<Vec<_>>()
    })
}

/// Contact force between a robot's links (or one spring link) and the object, N.
pub(crate) fn contact_force(sim: &Simulation, robot: usize, spring_link: Option<usize>) -> f64 {
    let r = &sim.robots[robot];
    let links: Vec<RigidBodyHandle> = match spring_link {
        Some(k) => vec![r.spring_links[k]],
        None => r.all_links(),
    };
    let total: Vector = link_object_pairs(sim, links)
        .map(|(_, pair)| pair.total_impulse())
        .sum();
    total.length() / sim.substep()
}

/// Contact force and deepest contact point per control point of every robot.
pub(crate) fn point_contacts(sim: &Simulation) -> Vec<PointContact> {
    let mut out = Vec::new();
    for (robot, r) in sim.robots.iter().enumerate() {
        for k in 0..r.mechanism.control_points.len() {
            let link = r.mechanism.control_points[k].link;
            let mut position = None;
            let mut deepest = f64::INFINITY;
            for (c, pair) in link_object_pairs(sim, [r.spring_links[link]]) {
                if let Some((_, contact)) = pair.find_deepest_contact() {
                    if contact.dist < deepest {
                        deepest = contact.dist;
                        let local = if pair.collider1 == c {
                            contact.local_p1
                        } else {
                            contact.local_p2
                        };
                        let p = sim.world.colliders[c].position().transform_point(local);
                        position = Some([p.x, p.y]);
                    }
                }
            }
            out.push(PointContact {
                robot,
                point: k + 1,
                force_n: contact_force(sim, robot, Some(link)),
                position,
            });
        }
    }
    out
}

/// Deepest penetration of any link into an object, m.
pub(crate) fn deepest_penetration(sim: &Simulation) -> f64 {
    sim.robots
        .iter()
        .flat_map(|r| link_object_pairs(sim, r.all_links()))
        .filter_map(|(_, pair)| pair.find_deepest_contact())
        .fold(0.0, |depth: f64, (_, contact)| depth.max(-contact.dist))
}
