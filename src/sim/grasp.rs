//! The grasp protocol of the paper's experiment (Sec. 4): two prototypes facing each other close
//! on an object with a stiffness distribution, hold it, and a pull force ramped along a
//! direction measures how much the grasp bears before the object slips.
//!
//! Protocol: both robots plan (flexibility planner, the scene's distribution) a configuration
//! whose centre control point sits `squeeze` past the object's face, and a start configuration
//! `approach` further back; they settle at the start, move their servo targets linearly to the
//! grasp over `close_time`, hold for `hold_time`, then a force on the object grows at `pull_rate`
//! along `pull_direction` until the object has slipped `slip_distance` relative to the pads (the
//! midpoint of the two centre control points) or the force reaches `pull_max`.

use super::contacts::{contact_force, deepest_penetration, object_colliders, point_contacts};
use super::{insert_object, ObjectShape, Placement, SimError, Simulation, Sponge, SpongeSpec};
use crate::control::{Planner, StiffnessTarget};
use crate::mechanism::Point;
use crate::scene::Scene;
use rapier2d_f64::prelude::*;
use serde::Serialize;

/// The object of a grasp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GraspObject {
    /// A deformable sponge cube (lattice).
    Sponge(SpongeSpec),
    /// A rigid regular octagonal prism, flats facing the robots.
    Octagon {
        /// Circumradius, m.
        circumradius: f64,
        /// Mass, kg.
        mass: f64,
        /// Friction against the links.
        friction: f64,
    },
}

/// Where gravity acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setting {
    /// Robots on a table: gravity into the table, the object's sliding friction on it in the plane.
    Table,
    /// Gravity along −y in the plane.
    Vertical,
}

/// A grasp experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspSpec {
    /// The object.
    pub object: GraspObject,
    /// Friction coefficient of the object on the table.
    pub table_friction: f64,
    /// Table or vertical.
    pub setting: Setting,
    /// Stiffness targets both robots plan for.
    pub targets: Vec<StiffnessTarget>,
    /// Main control point, 0-based.
    pub main_point: usize,
    /// Distance between the ground lines, m.
    pub gap: f64,
    /// Offset of the object's centre from the middle between the robots, m.
    pub object_offset: Point,
    /// Push past first contact, m.
    pub squeeze: f64,
    /// Start distance back from the grasp, m.
    pub approach: f64,
    /// Closing time, s.
    pub close_time: f64,
    /// Holding time, s.
    pub hold_time: f64,
    /// Pull direction (unit).
    pub pull_direction: Point,
    /// Pull ramp, N/s.
    pub pull_rate: f64,
    /// Largest pull, N.
    pub pull_max: f64,
    /// Slip that ends the grasp, m.
    pub slip_distance: f64,
}

impl GraspSpec {
    /// Half the object's extent toward the robots, m.
    pub fn half_height(&self) -> f64 {
        match self.object {
            GraspObject::Sponge(s) => 0.5 * s.side,
            GraspObject::Octagon { circumradius, .. } => {
                circumradius * (std::f64::consts::PI / 8.0).cos()
            }
        }
    }
}

/// Contact of one control point's link with the object.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PointContact {
    /// Robot, from 0 (lower) .
    pub robot: usize,
    /// Control point, counted from 1.
    pub point: usize,
    /// Contact force magnitude, N.
    pub force_n: f64,
    /// Deepest contact point (world), m; `null` without contact.
    pub position: Option<[f64; 2]>,
}

/// What a grasp run measured.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GraspMetrics {
    /// Whether both robots held the object at the end of the hold.
    pub held: bool,
    /// The largest pull force borne before the object slipped `slip_distance`, N.
    pub grasp_margin_n: f64,
    /// Whether the pull reached its maximum without slip (the margin is then a lower bound).
    pub margin_capped: bool,
    /// Slip of the object relative to the pads at the end of the pull, m.
    pub slip_m: f64,
    /// Total normal squeeze (sum of contact forces of the lower robot) at the end of the hold, N.
    pub squeeze_force_n: f64,
    /// Deepest penetration between a link and the object at the end of the hold, m.
    pub penetration_m: f64,
    /// Sponge compression along the squeeze axis at the end of the hold, m (0 for rigid objects).
    pub compression_m: f64,
    /// Number of control points in contact at the end of the hold (both robots).
    pub contact_points: usize,
    /// How many of the two robots touched the object at the end of the hold.
    pub touching: usize,
    /// Contact per control point at the end of the hold.
    pub contacts: Vec<PointContact>,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Steps taken.
    pub steps: u64,
}

/// One row of the time series (every 10 ms).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SeriesRow {
    /// Time, s.
    pub time_s: f64,
    /// Phase: settle, close, hold, pull.
    pub phase: &'static str,
    /// Pull force, N.
    pub pull_n: f64,
    /// Object centre, m.
    pub object_x_m: f64,
    /// Object centre, m.
    pub object_y_m: f64,
    /// Slip relative to the pads since the pull began, m.
    pub slip_m: f64,
    /// Contact force of the lower robot on the object, N.
    pub lower_contact_n: f64,
    /// Contact force of the upper robot on the object, N.
    pub upper_contact_n: f64,
}

/// A stiffness target of the grasp plan and what the plan achieves (analytically, before contact).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlannedStiffness {
    /// Control point, counted from 1.
    pub point: usize,
    /// Target probe stiffness, N/m.
    pub target_n_per_m: f64,
    /// Achieved probe stiffness, N/m.
    pub achieved_n_per_m: Option<f64>,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct GraspRun {
    /// The grasp plan's probe-stiffness targets and achieved values.
    pub planned_stiffness: Vec<PlannedStiffness>,
    /// Summary metrics.
    pub metrics: GraspMetrics,
    /// Time series.
    pub series: Vec<SeriesRow>,
    /// The scene at the end of the hold, as geometry to draw.
    pub hold_frame: crate::viz::Frame,
}

/// The object in the world.
enum Body {
    Rigid(RigidBodyHandle),
    Soft(usize),
}

/// Runs the grasp protocol of a scene.
pub fn run_grasp(scene: &Scene, spec: &GraspSpec) -> Result<GraspRun, SimError> {
    run_grasp_observed(scene, spec, &mut |_, _| {})
}

/// What an observer of a grasp run sees every 10 ms: the world and the row just recorded.
pub type GraspObserver<'a> = dyn FnMut(&Simulation, &SeriesRow) + 'a;

/// Runs the grasp protocol, calling `observer` at every recorded row (every 10 ms), e.g. to
/// stream the run to a viewer.
pub fn run_grasp_observed(
    scene: &Scene,
    spec: &GraspSpec,
    observer: &mut GraspObserver<'_>,
) -> Result<GraspRun, SimError> {
    let mech = &scene.mechanism;
    let hold_height = 0.5 * spec.gap - spec.half_height() - super::LINK_RADIUS;
    let plan_at = |y: f64| -> Result<crate::control::Plan, SimError> {
        // The spring part stays within 3 mm of the centre's height: it closes on the object
        // from below instead of folding through it.
        let limits = crate::control::PlannerLimits {
            ceiling: Some(y + 0.003),
            ..scene.planner_limits
        };
        let planner = Planner::new(mech, limits);
        let req = crate::control::PlanRequest {
            main_point: spec.main_point,
            main_target: Point::new(0.0, y),
            targets: spec.targets.clone(),
            tolerance: scene.tolerance,
        };
        planner
            .plan(&req)
            .map_err(|e| SimError::Build(format!("cannot plan the grasp: {e}")))
    };
    let grasp_plan = plan_at(hold_height + spec.squeeze)?;
    let planned_stiffness: Vec<PlannedStiffness> = grasp_plan
        .outcomes
        .iter()
        .filter_map(|o| match o.target {
            StiffnessTarget::Probe {
                point, stiffness, ..
            } => Some(PlannedStiffness {
                point: point + 1,
                target_n_per_m: stiffness,
                achieved_n_per_m: o.achieved_probe,
            }),
            StiffnessTarget::Matrix { .. } => None,
        })
        .collect();
    let q_grasp = grasp_plan.q;
    let q_start = plan_at(hold_height - spec.approach)?.q;

    let mut sim = Simulation::new(scene.simulation);
    let g = 9.81;
    if spec.setting == Setting::Vertical {
        sim.world.gravity = Vector::new(0.0, -g);
    }
    let placements = [
        Placement::default(),
        Placement {
            origin: Point::new(0.0, spec.gap),
            angle: std::f64::consts::PI,
        },
    ];
    for p in placements {
        sim.add_robot(mech, &scene.drive, p, &q_start)?;
    }
    let center = Point::new(0.0, 0.5 * spec.gap) + spec.object_offset;
    let body = match spec.object {
        GraspObject::Sponge(mut s) => {
            s.center = center;
            let sponge = Sponge::build(&mut sim.world, s)?;
            if spec.setting == Setting::Table {
                let f = spec.table_friction * sponge.node_mass * g;
                for &h in &sponge.nodes {
                    sim.table_friction.push((h, f));
                }
            }
            sim.sponges.push(sponge);
            Body::Soft(sim.sponges.len() - 1)
        }
        GraspObject::Octagon {
            circumradius,
            mass,
            friction,
        } => {
            let shape = ObjectShape::RegularPolygon {
                sides: 8,
                circumradius,
            };
            let h = insert_object(
                &mut sim.world,
                &shape,
                center,
                std::f64::consts::PI / 8.0,
                mass,
                friction,
            )?;
            if spec.setting == Setting::Table {
                sim.table_friction.push((h, spec.table_friction * mass * g));
            }
            sim.objects.push(("octagon".into(), h));
            Body::Rigid(h)
        }
    };
    check_no_overlap(&sim)?;

    let dt = sim.settings().timestep;
    let object_center = |sim: &Simulation| -> Point {
        match body {
            Body::Rigid(h) => {
                let t = sim.world.bodies[h].translation();
                Point::new(t.x, t.y)
            }
            Body::Soft(i) => sim.sponges[i].centroid(&sim.world),
        }
    };
    let pads = |sim: &Simulation| -> Point {
        let a = sim.robots[0].control_point_world(&sim.world, spec.main_point);
        let b = sim.robots[1].control_point_world(&sim.world, spec.main_point);
        0.5 * (a + b)
    };
    let mut series = Vec::new();
    let record = |sim: &Simulation,
                  phase: &'static str,
                  pull: f64,
                  slip: f64,
                  series: &mut Vec<SeriesRow>,
                  observer: &mut GraspObserver<'_>| {
        if sim.steps % ((0.01 / dt).round().max(1.0) as u64) == 0 {
            let c = object_center(sim);
            series.push(SeriesRow {
                time_s: sim.time,
                phase,
                pull_n: pull,
                object_x_m: c.x,
                object_y_m: c.y,
                slip_m: slip,
                lower_contact_n: contact_force(sim, 0, None),
                upper_contact_n: contact_force(sim, 1, None),
            });
            observer(sim, series.last().expect("just pushed"));
        }
    };
    // Settle at the start.
    let settle_steps = (0.3 / dt).round() as u64;
    for _ in 0..settle_steps {
        sim.step()?;
        record(&sim, "settle", 0.0, 0.0, &mut series, observer);
    }
    // Close.
    let close_steps = (spec.close_time / dt).round().max(1.0) as u64;
    for i in 1..=close_steps {
        let s = i as f64 / close_steps as f64;
        let q: Vec<f64> = q_start
            .iter()
            .zip(&q_grasp)
            .map(|(a, b)| a + s * (b - a))
            .collect();
        for r in &mut sim.robots {
            for (servo, &t) in r.servos.iter_mut().zip(&q) {
                servo.target = t;
            }
        }
        sim.step()?;
        record(&sim, "close", 0.0, 0.0, &mut series, observer);
    }
    let before_hold = object_center(&sim) - pads(&sim);
    for _ in 0..(spec.hold_time / dt).round() as u64 {
        sim.step()?;
        record(&sim, "hold", 0.0, 0.0, &mut series, observer);
    }
    let rel0 = object_center(&sim) - pads(&sim);
    let hold_slip = (rel0 - before_hold).norm();
    let contacts = point_contacts(&sim, mech.control_points.len());
    let mut hold_frame = crate::viz::Frame::from_simulation(&sim);
    hold_frame.add_stiffness_ellipses(&crate::viz::stiffness_ellipses(&sim));
    hold_frame.add_contact_forces(&super::contact_forces(&sim));
    for c in &contacts {
        if let (true, Some(p)) = (c.force_n > 1e-3, c.position) {
            hold_frame.discs.push(crate::viz::Disc {
                center: Point::new(p[0], p[1]),
                radius_px: 5.0,
                colour: crate::viz::frame::CONTACT_COLOUR,
            });
        }
    }
    let touching = [0, 1].map(|r| contact_force(&sim, r, None) > 1e-3);
    let held = touching[0] && touching[1] && hold_slip < spec.slip_distance;
    let squeeze_force = contact_force(&sim, 0, None);
    let penetration = deepest_penetration(&sim);
    let compression = match body {
        Body::Soft(i) => sim.sponges[i].spec.side - sim.sponges[i].extent(&sim.world, Point::y()),
        Body::Rigid(_) => 0.0,
    };

    // Pull.
    let mut margin = 0.0;
    let mut capped = false;
    let mut slip = 0.0;
    let mut pull: f64 = 0.0;
    if held {
        let overshoot = (0.5 / dt).round() as u64;
        let mut after_max = 0;
        loop {
            pull = (pull + spec.pull_rate * dt).min(spec.pull_max);
            let f = spec.pull_direction * pull;
            sim.external.clear();
            match body {
                Body::Rigid(h) => sim.external.push((h, f)),
                Body::Soft(i) => {
                    let share = f / sim.sponges[i].nodes.len() as f64;
                    let nodes = sim.sponges[i].nodes.clone();
                    sim.external.extend(nodes.into_iter().map(|h| (h, share)));
                }
            }
            sim.step()?;
            slip = (object_center(&sim) - pads(&sim) - rel0).norm();
            record(&sim, "pull", pull, slip, &mut series, observer);
            if slip > spec.slip_distance {
                break;
            }
            margin = pull;
            if pull >= spec.pull_max {
                after_max += 1;
                if after_max > overshoot {
                    capped = true;
                    break;
                }
            }
        }
        sim.external.clear();
    }
    Ok(GraspRun {
        metrics: GraspMetrics {
            held,
            grasp_margin_n: margin,
            margin_capped: capped,
            slip_m: slip,
            squeeze_force_n: squeeze_force,
            penetration_m: penetration,
            compression_m: compression,
            contact_points: contacts.iter().filter(|c| c.force_n > 1e-3).count(),
            touching: touching.iter().filter(|t| **t).count(),
            contacts,
            sim_time_s: sim.time,
            steps: sim.steps,
        },
        series,
        hold_frame,
        planned_stiffness,
    })
}

/// Fails if the object overlaps a robot before anything moves.
fn check_no_overlap(sim: &Simulation) -> Result<(), SimError> {
    let objects = object_colliders(sim);
    for (ri, r) in sim.robots.iter().enumerate() {
        for l in r.all_links() {
            for &c in sim.world.bodies[l].colliders() {
                let a = &sim.world.colliders[c];
                for &o in &objects {
                    let b = &sim.world.colliders[o];
                    let d = rapier2d_f64::parry::query::distance(
                        a.position(),
                        a.shape(),
                        b.position(),
                        b.shape(),
                    )
                    .map_or(f64::INFINITY, |d| d.distance);
                    if d <= 0.0 {
                        return Err(SimError::Build(format!(
                            "the object overlaps robot {} at the start; start the robots further back (a larger `approach`) or the object elsewhere",
                            ["lower", "upper"][ri.min(1)]
                        )));
                    }
                }
            }
        }
    }
    Ok(())
}
