//! A held grasp against the analytic model: the contact forces a robot's spring part carries,
//! applied to the model where they act, must bend the model's centre control point as far as the
//! simulated one is bent. The same numbers give the centre's contact stiffness in the grasp
//! (normal force over deflection) beside the plan's `K₃`.
//!
//! For each robot: the model's unloaded shape at the robot's measured actuator angles (so the
//! servos' own give is not counted as bending), then its shape under every measured link–object
//! contact force, each as a point load on the spring link it touches at the point it touches
//! (a normal force through a capsule's surface acts through its centre line). The deflection is
//! the centre point's displacement from the unloaded shape along the squeeze axis (the robot's
//! +y), in the simulation (tracked point) and in the model (loaded shape).

use flexloop_model::mechanism::{
    closest_on_segment, ControlPoint, ControlPointId, LoopGeometry, Mechanism, Point,
};
use flexloop_model::statics::{
    control_point_stiffness, solve, Equilibrium, PointLoad, SolveOptions, Start, StaticsError,
    StiffnessMethod,
};
use flexloop_rig::{ContactForce, RobotSnapshot};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// One robot's centre control point under its grasp contacts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CentreLoad {
    /// The simulated centre point's deflection from the unloaded shape along the squeeze axis
    /// (away from the object), m.
    pub deflection_m: f64,
    /// The model's deflection under the same contact forces, m.
    pub model_deflection_m: f64,
    /// The contact forces' total component against the squeeze axis, N.
    pub normal_force_n: f64,
    /// The unloaded shape's probe stiffness at the centre point along the squeeze axis, N/m:
    /// the plan's `K₃` at the measured actuator angles.
    pub planned_stiffness_n_per_m: f64,
}

impl CentreLoad {
    /// The simulated deflection over the model's: 1 where simulation and model agree.
    pub fn deflection_ratio(&self) -> Option<f64> {
        (self.model_deflection_m.abs() > 0.0).then(|| self.deflection_m / self.model_deflection_m)
    }

    /// The centre's contact stiffness in the grasp, normal force over deflection, N/m.
    pub fn contact_stiffness_n_per_m(&self) -> Option<f64> {
        (self.deflection_m.abs() > 0.0).then(|| self.normal_force_n / self.deflection_m)
    }
}

/// Where along the spring part a world point lies: (spring link, fraction along it, distance
/// from its centre line), over the snapshot's elastic joints.
fn on_spring_link(robot: &RobotSnapshot, at: Point) -> Option<(usize, f64, f64)> {
    let joints = &robot.spring_part;
    (0..joints.len().saturating_sub(1))
        .map(|k| {
            let (a, b) = (joints[k], joints[k + 1]);
            let t = closest_on_segment(a, b, at);
            (k, t, (at - (a + (b - a) * t)).norm())
        })
        .min_by(|x, y| x.2.total_cmp(&y.2))
}

/// The shortest distance from `at` to the actuator chains' links, m.
fn from_actuator_links(robot: &RobotSnapshot, at: Point) -> f64 {
    [&robot.left_chain, &robot.right_chain]
        .iter()
        .flat_map(|chain| chain.windows(2))
        .map(|w| {
            let t = closest_on_segment(w[0], w[1], at);
            (at - (w[0] + (w[1] - w[0]) * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The model `mech` at actuator angles `q`, unloaded and under `loads` (at `mech`'s control
/// points): the unloaded equilibrium, and how far the loads move control point `centre` toward
/// the robot's −y (the squeeze axis reversed), m.
pub fn deflection_under(
    mech: &Mechanism,
    centre: ControlPoint,
    q: &[f64],
    loads: &[PointLoad],
) -> Result<(Equilibrium, f64), StaticsError> {
    let options = SolveOptions::default();
    let free = solve(mech, q, Start::Scratch, &[], &options)?;
    let bent = solve(mech, q, Start::Warm(&free.theta), loads, &options)?;
    let height = |eq: &Equilibrium| {
        LoopGeometry::new(&mech.spring, eq.tips, &eq.theta)
            .point_position(centre)
            .y
    };
    let deflection = height(&free) - height(&bent);
    Ok((free, deflection))
}

/// Robot `robot`'s centre point `main` under `contacts` (forces on the object, world
/// frame; this robot's are taken), from `snapshot`'s robot. `None` when the robot touches
/// nothing, or touches with an actuator link (a load the spring part's model does not carry).
pub fn centre_load(
    mech: &Mechanism,
    main: ControlPointId,
    robot: usize,
    snapshot: &RobotSnapshot,
    contacts: &[ContactForce],
) -> Result<Option<CentreLoad>, StaticsError> {
    let place = snapshot.placement;
    let mine: Vec<&ContactForce> = contacts.iter().filter(|c| c.robot == robot).collect();
    if mine.is_empty() {
        return Ok(None);
    }
    let mut loaded = mech.clone();
    let mut loads = Vec::with_capacity(mine.len());
    for c in &mine {
        let Some((link, fraction, off)) = on_spring_link(snapshot, c.position) else {
            return Ok(None);
        };
        if from_actuator_links(snapshot, c.position) < off {
            return Ok(None);
        }
        loads.push(PointLoad {
            point: ControlPointId::at_index(loaded.control_points.len()),
            // The force on the robot is the opposite of the force on the object.
            force: place.rotate_to_local(-c.force),
        });
        loaded.control_points.push(ControlPoint { link, fraction });
    }
    let centre = mech.control_points[main.index()];
    let (free, model_deflection_m) =
        deflection_under(&loaded, centre, &snapshot.actuator_angles, &loads)?;
    let unloaded = LoopGeometry::new(&mech.spring, free.tips, &free.theta).point_position(centre);
    let tracked = place.to_local(snapshot.control_points[main.index()]);
    // The squeeze axis is the robot's +y; a deflection is a displacement toward −y.
    let normal_force_n = loads.iter().map(|l| -l.force.y).sum();
    let stiffness = control_point_stiffness(mech, &free, StiffnessMethod::Exact)?;
    let planned_stiffness_n_per_m = stiffness[main.index()]
        .probe(Vector2::new(0.0, 1.0))
        .unwrap_or(f64::INFINITY);
    Ok(Some(CentreLoad {
        deflection_m: unloaded.y - tracked.y,
        model_deflection_m,
        normal_force_n,
        planned_stiffness_n_per_m,
    }))
}
