//! Which of a robot's own links may touch each other.
//!
//! Every link is a capsule of radius `r` ([`LINK_RADIUS`]) along its joint-to-joint segment.
//! Links joined by a joint never collide (each joint disables contacts between its two bodies).
//! Two links further apart along the loop are separated by the arc `g` of the links between
//! them. When `g < 2r` their capsules overlap even with the loop straight: a permanent contact
//! that pushes the spring part apart, which is what a loop of 48 elastic joints on 250 mm
//! (5.3 mm links against 8 mm capsules) got. A continuous strip of half-thickness `r` brings two
//! of its sections within `2r` of each other only by a U-turn whose centreline radius is at
//! least `r`, an arc of at least `π r`; a finer cut of the same strip must not touch itself
//! sooner. So links separated by less than `π r` of arc do not collide; all other pairs, within
//! the robot, with other robots and with objects, do. The prototype's 50 mm links have no such
//! pair, and their worlds carry no filter.

use super::robot::{SimRobot, LINK_RADIUS};
use rapier2d_f64::prelude::*;
use std::collections::HashSet;

/// The shortest arc between two links of one robot that may touch, m: `π r`.
pub const SELF_CONTACT_ARC: f64 = std::f64::consts::PI * LINK_RADIUS;

/// The pairs of colliders kept from touching, as rapier's contact-pair hook (only colliders
/// that are in some pair ask it).
#[derive(Debug, Clone, Default)]
pub struct SelfContactFilter {
    excluded: HashSet<(ColliderHandle, ColliderHandle)>,
}

impl SelfContactFilter {
    /// Keeps robot `robot`'s links closer along its loop than [`SELF_CONTACT_ARC`] from
    /// touching: marks their colliders for the hook.
    pub fn add_robot(&mut self, world: &mut PhysicsWorld, robot: &SimRobot) {
        for (a, b) in robot.close_link_pairs(SELF_CONTACT_ARC) {
            let ca = world.bodies[a].colliders().to_vec();
            let cb = world.bodies[b].colliders().to_vec();
            for &x in &ca {
                for &y in &cb {
                    self.excluded.insert((x, y));
                    self.excluded.insert((y, x));
                }
            }
            for &c in ca.iter().chain(&cb) {
                if let Some(col) = world.colliders.get_mut(c) {
                    col.set_active_hooks(col.active_hooks() | ActiveHooks::FILTER_CONTACT_PAIRS);
                }
            }
        }
    }

    /// The number of excluded collider pairs.
    pub fn len(&self) -> usize {
        self.excluded.len() / 2
    }

    /// Whether no pair is excluded.
    pub fn is_empty(&self) -> bool {
        self.excluded.is_empty()
    }
}

impl PhysicsHooks for SelfContactFilter {
    fn filter_contact_pair(&self, context: &PairFilterContext) -> Option<SolverFlags> {
        if self
            .excluded
            .contains(&(context.collider1, context.collider2))
        {
            None
        } else {
            Some(SolverFlags::default())
        }
    }

    fn filter_intersection_pair(&self, _: &PairFilterContext) -> bool {
        true
    }
}
