//! What only a simulation can know about the world, offered by a simulated rig through the
//! [`WorldObserver`] port and absent on a real rig: the object's pose, the contacts, the spring
//! angles, the internal force, and snapshots of the whole scene as plain geometry for pictures.

use flexloop_model::mechanism::{Placement, Point};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One link–object contact: where, and the force on the object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ContactForce {
    /// The robot whose link touches, 0-based.
    pub robot: usize,
    /// Contact point, world frame, m.
    #[schemars(with = "[f64; 2]")]
    pub position: Point,
    /// Force on the object, world frame, N.
    #[schemars(with = "[f64; 2]")]
    pub force: Point,
}

/// Contact of one control point's link with the object.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct PointContact {
    /// Robot, from 0 (lower).
    pub robot: usize,
    /// Control point, counted from 1.
    pub point: usize,
    /// Contact force magnitude, N.
    pub force_n: f64,
    /// Deepest contact point (world), m; `null` without contact.
    pub position: Option<[f64; 2]>,
}

/// One robot as geometry, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RobotSnapshot {
    /// Its name (`lower`, `upper`, `robot0`, ..).
    pub name: String,
    /// Where its mechanism frame sits.
    #[serde(with = "placement_serde")]
    #[schemars(with = "placement_serde::Plain")]
    pub placement: Placement,
    /// The left actuator chain's joints from the ground pivot to the tip, m.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub left_chain: Vec<Point>,
    /// The right actuator chain's joints, m.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub right_chain: Vec<Point>,
    /// The spring part's elastic joints J1 .. JNe, m.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub spring_part: Vec<Point>,
    /// The control points P1 .., m.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub control_points: Vec<Point>,
    /// The servo targets, rad.
    pub targets: Vec<f64>,
    /// The true actuator angles, rad.
    pub actuator_angles: Vec<f64>,
    /// The elastic angles θE1..θENe, rad.
    pub elastic_angles: Vec<f64>,
    /// The internal force λ in the robot's frame, N.
    #[schemars(with = "[f64; 2]")]
    pub internal_force: Point,
}

/// An object as outlines, world frame (a sponge: one outline per lattice cell).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectSnapshot {
    /// Its name (`octagon`, `sponge`, ..).
    pub name: String,
    /// Closed outlines, m.
    #[schemars(with = "Vec<Vec<[f64; 2]>>")]
    pub outlines: Vec<Vec<Point>>,
}

/// The whole scene at one moment, as plain geometry: what pictures and viewers draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Snapshot {
    /// Time, s.
    pub time: f64,
    /// Simulation step.
    pub step: u64,
    /// The robots.
    pub robots: Vec<RobotSnapshot>,
    /// The objects.
    pub objects: Vec<ObjectSnapshot>,
    /// Link–object contacts.
    pub contacts: Vec<ContactForce>,
}

mod placement_serde {
    use flexloop_model::mechanism::{Placement, Point};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// A placement as the log writes it: `origin` `[x, y]` m, `angle` rad.
    #[derive(Serialize, Deserialize, schemars::JsonSchema)]
    #[schemars(rename = "Placement")]
    pub struct Plain {
        /// World position of the mechanism frame's origin, m.
        origin: [f64; 2],
        /// Rotation of the mechanism frame, rad.
        angle: f64,
    }

    pub fn serialize<S: Serializer>(p: &Placement, s: S) -> Result<S::Ok, S::Error> {
        Plain {
            origin: [p.origin.x, p.origin.y],
            angle: p.angle,
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Placement, D::Error> {
        let p = Plain::deserialize(d)?;
        Ok(Placement {
            origin: Point::new(p.origin[0], p.origin[1]),
            angle: p.angle,
        })
    }
}

/// The simulation's view of the world.
pub trait WorldObserver {
    /// The scene as geometry.
    fn snapshot(&self) -> Snapshot;
    /// Steps the simulation has taken.
    fn steps(&self) -> u64;
    /// Centre of the grasped object (a sponge's centroid), world frame, m.
    fn object_center(&self) -> Option<Point>;
    /// The object's orientation, counter-clockwise, rad (a deformable object's best-fit
    /// rotation from its rest shape): differences of it are the object's rotations.
    fn object_angle(&self) -> Option<f64>;
    /// The object's extent along `direction` (a sponge's compressed size), m.
    fn object_extent(&self, direction: Point) -> Option<f64>;
    /// The object's undeformed extent (a sponge's side; 0 for rigid objects), m.
    fn object_rest_extent(&self) -> Option<f64>;
    /// Every link–object contact with its force.
    fn contacts(&self) -> Vec<ContactForce>;
    /// The contact of each control point's link of every robot.
    fn point_contacts(&self) -> Vec<PointContact>;
    /// The total contact force of robot `robot` on the object, N.
    fn contact_force(&self, robot: usize) -> f64;
    /// The deepest penetration between a link and the object, m.
    fn deepest_penetration(&self) -> f64;
    /// The largest angular speed of any robot link, rad/s.
    fn largest_link_speed(&self) -> f64;
}
