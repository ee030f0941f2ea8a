//! Free rigid objects: boxes and regular polygonal prisms (seen edge-on in the plane).

use super::SimError;
use flexloop_model::mechanism::Point;
pub use flexloop_scene::ObjectShape;
use rapier2d_f64::prelude::*;

/// The rapier collider of an object's shape.
pub fn collider(shape: &ObjectShape) -> Result<ColliderBuilder, SimError> {
    match *shape {
        ObjectShape::Box { width, height } => {
            Ok(ColliderBuilder::cuboid(0.5 * width, 0.5 * height))
        }
        ObjectShape::RegularPolygon {
            sides,
            circumradius,
        } => {
            let points: Vec<Vector> = (0..sides)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / sides as f64;
                    Vector::new(circumradius * a.cos(), circumradius * a.sin())
                })
                .collect();
            ColliderBuilder::convex_hull(&points).ok_or_else(|| {
                SimError::Build(format!(
                    "a {sides}-sided polygon of radius {circumradius} m has no convex hull"
                ))
            })
        }
    }
}

/// Inserts a free object of uniform density with the given mass; returns its body. `friction`
/// is the object's coefficient against the links: its collider combines by rapier's `Min`
/// rule (which outranks the links' default `Average`), so a contact with a link takes the
/// smaller of the two coefficients, the object's whenever the links' is at least as large.
pub fn insert_object(
    world: &mut PhysicsWorld,
    shape: &ObjectShape,
    position: Point,
    angle: f64,
    mass: f64,
    friction: f64,
) -> Result<RigidBodyHandle, SimError> {
    let body = RigidBodyBuilder::dynamic()
        .translation(Vector::new(position.x, position.y))
        .rotation(angle)
        .can_sleep(false);
    let collider = collider(shape)?
        .density(mass / shape.area())
        .friction(friction)
        .friction_combine_rule(CoefficientCombineRule::Min);
    Ok(world.insert(body, collider).0)
}
