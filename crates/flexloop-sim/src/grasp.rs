//! The world of a grasp scene: two robots facing each other across the gap, the object between
//! them (a sponge lattice or a rigid octagon), and, on a table, the object's sliding friction.
//! The grasp protocol itself is an experiment (`experiment::grasp`) that drives this world
//! through the rig port.

use super::contacts::object_colliders;
use super::{insert_object, ObjectShape, SimError, Simulation, Sponge};
use flexloop_model::mechanism::{Placement, Point};
use flexloop_scene::{GraspObject, GraspSpec, Scene, Setting};
use rapier2d_f64::prelude::*;

/// Names of the two robots of a grasp scene.
pub const GRASP_ROBOTS: [&str; 2] = ["lower", "upper"];

/// The placements of the two robots of a grasp: the lower one at the origin, the upper one
/// `gap` above it, facing down.
pub fn grasp_placements(spec: &GraspSpec) -> [Placement; 2] {
    [
        Placement::default(),
        Placement {
            origin: Point::new(0.0, spec.gap),
            angle: std::f64::consts::PI,
        },
    ]
}

/// Builds the world of a grasp scene with both robots at rest holding `q_start`. Fails if the
/// object overlaps a robot before anything moves.
pub fn build_grasp_world(
    scene: &Scene,
    spec: &GraspSpec,
    q_start: &[f64],
) -> Result<Simulation, SimError> {
    let mech = &scene.mechanism;
    let mut sim = Simulation::new(scene.simulation);
    let g = flexloop_scene::STANDARD_GRAVITY;
    if spec.setting == Setting::Vertical {
        sim.world.gravity = Vector::new(0.0, -g);
    }
    for p in grasp_placements(spec) {
        sim.add_robot(mech, &scene.drive, p, q_start)?;
    }
    // A link-object contact takes the smaller coefficient (Min rule): the links must not be
    // the slipperier side, or the material's value would not be the one simulated.
    let object_friction = spec.object.friction();
    if scene.simulation.link_friction < object_friction {
        return Err(SimError::Build(format!(
            "{}: link_friction = {} is below the object's friction on links ({}); contacts would take the links' value. Set [simulation] link_friction to at least {}",
            scene.path.display(),
            scene.simulation.link_friction,
            object_friction,
            object_friction
        )));
    }
    let center = Point::new(0.0, 0.5 * spec.gap) + spec.object_offset;
    match spec.object {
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
                sim.table_friction.push((h, spec.table_friction_force()));
            }
            sim.objects.push(("octagon".into(), h));
        }
    };
    check_no_overlap(&sim)?;
    Ok(sim)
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
