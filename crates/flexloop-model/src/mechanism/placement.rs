//! Where a robot's mechanism frame sits in a world of several robots.

use super::Point;

/// Where a robot's mechanism frame sits in the world: origin and rotation (rad). A robot facing
/// down from y = 0.40 m is `Placement { origin: (0, 0.40), angle: π }`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// World position of the mechanism frame's origin, m.
    pub origin: Point,
    /// Rotation of the mechanism frame, rad.
    pub angle: f64,
}

impl Default for Placement {
    fn default() -> Self {
        Placement {
            origin: Point::zeros(),
            angle: 0.0,
        }
    }
}

impl Placement {
    /// Mechanism-frame point to world.
    pub fn to_world(&self, p: Point) -> Point {
        self.origin + self.rotate_to_world(p)
    }

    /// World point to mechanism frame.
    pub fn to_local(&self, p: Point) -> Point {
        self.rotate_to_local(p - self.origin)
    }

    /// Mechanism-frame direction (a force, an axis) to world.
    pub fn rotate_to_world(&self, v: Point) -> Point {
        let (s, c) = self.angle.sin_cos();
        Point::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// World direction to mechanism frame.
    pub fn rotate_to_local(&self, v: Point) -> Point {
        let (s, c) = self.angle.sin_cos();
        Point::new(c * v.x + s * v.y, -s * v.x + c * v.y)
    }
}
