//! A picture of a simulation state as plain geometry: polylines and discs in world coordinates,
//! which the renderer draws. Building a frame needs no GPU.

use crate::mechanism::Point;
use crate::sim::Simulation;

/// An RGBA colour, 0..=255 per channel.
pub type Rgba = [u8; 4];

/// Link colour of the actuator chains.
pub const CHAIN_COLOUR: Rgba = [40, 70, 160, 255];
/// Link colour of the spring part.
pub const SPRING_COLOUR: Rgba = [200, 60, 40, 255];
/// Colour of control points.
pub const POINT_COLOUR: Rgba = [20, 20, 20, 255];
/// Colour of objects.
pub const OBJECT_COLOUR: Rgba = [60, 150, 70, 255];
/// Colour of contact points.
pub const CONTACT_COLOUR: Rgba = [230, 170, 0, 255];
/// Colour of stiffness ellipses.
pub const ELLIPSE_COLOUR: Rgba = [130, 50, 170, 255];
/// Background colour.
pub const BACKGROUND: Rgba = [255, 255, 255, 255];

/// A polyline.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// Vertices, m.
    pub points: Vec<Point>,
    /// Whether the last point joins the first.
    pub closed: bool,
    /// Line width, pixels.
    pub width_px: f32,
    /// Colour.
    pub colour: Rgba,
}

/// A filled disc of fixed pixel size.
#[derive(Debug, Clone, PartialEq)]
pub struct Disc {
    /// Centre, m.
    pub center: Point,
    /// Radius, pixels.
    pub radius_px: f32,
    /// Colour.
    pub colour: Rgba,
}

/// What to draw.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Polylines, drawn first.
    pub lines: Vec<Polyline>,
    /// Discs, drawn on top.
    pub discs: Vec<Disc>,
}

impl Frame {
    /// The bounding box of everything in the frame, m.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let pts = self
            .lines
            .iter()
            .flat_map(|l| l.points.iter().copied())
            .chain(self.discs.iter().map(|d| d.center));
        let mut b: Option<(Point, Point)> = None;
        for p in pts {
            b = Some(match b {
                None => (p, p),
                Some((lo, hi)) => (lo.inf(&p), hi.sup(&p)),
            });
        }
        b
    }

    /// Adds the stiffness ellipse of every control point that has a stiffness matrix, for each
    /// robot's analytic equilibrium at its servo targets: axes along the eigenvectors of `K`,
    /// semi-axis `4 mm × log10(k / 1 N/m)` (10 N/m: 4 mm, 1000 N/m: 12 mm), drawn at the
    /// simulated point.
    pub fn add_stiffness_ellipses(&mut self, sim: &Simulation) {
        use crate::statics::{
            control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
        };
        for r in &sim.robots {
            let q: Vec<f64> = r.servos.iter().map(|s| s.target).collect();
            let Ok(eq) = solve(
                &r.mechanism,
                &q,
                Start::Scratch,
                &[],
                &SolveOptions::default(),
            ) else {
                continue;
            };
            let Ok(points) = control_point_stiffness(&r.mechanism, &eq, StiffnessMethod::Exact)
            else {
                continue;
            };
            for p in points {
                let Some(k) = p.stiffness else { continue };
                let eig = nalgebra::SymmetricEigen::new(0.5 * (k + k.transpose()));
                let axis = |i: usize| {
                    let v = eig.eigenvectors.column(i);
                    let (s, c) = r.placement.angle.sin_cos();
                    let world = Point::new(c * v[0] - s * v[1], s * v[0] + c * v[1]);
                    world * (0.004 * eig.eigenvalues[i].max(1.0).log10())
                };
                let (a, b) = (axis(0), axis(1));
                let centre = r.control_point_world(&sim.world, p.index);
                let pts = (0..48)
                    .map(|i| {
                        let t = std::f64::consts::TAU * i as f64 / 48.0;
                        centre + a * t.cos() + b * t.sin()
                    })
                    .collect();
                self.lines.push(Polyline {
                    points: pts,
                    closed: true,
                    width_px: 1.5,
                    colour: ELLIPSE_COLOUR,
                });
            }
        }
    }

    /// The state of a simulation: every robot's links (chains blue, spring part red) and control
    /// points, every object's outline (green) and the sponges' cells.
    pub fn from_simulation(sim: &Simulation) -> Frame {
        let mut f = Frame::default();
        let pose = |h: rapier2d_f64::prelude::RigidBodyHandle| {
            let b = &sim.world.bodies[h];
            (b.translation(), b.rotation().angle())
        };
        for r in &sim.robots {
            let seg = |h, len: f64| {
                let (t, a) = pose(h);
                let p = Point::new(t.x, t.y);
                vec![p, p + len * Point::new(a.cos(), a.sin())]
            };
            let m = &r.mechanism;
            let chain_pts = |links: &[rapier2d_f64::prelude::RigidBodyHandle], lengths: &[f64]| {
                let mut pts = Vec::new();
                for (&h, &l) in links.iter().zip(lengths) {
                    let s = seg(h, l);
                    if pts.is_empty() {
                        pts.push(s[0]);
                    }
                    pts.push(s[1]);
                }
                pts
            };
            for (links, lengths) in [
                (&r.left_links, &m.left.link_lengths),
                (&r.right_links, &m.right.link_lengths),
            ] {
                f.lines.push(Polyline {
                    points: chain_pts(links, lengths),
                    closed: false,
                    width_px: 5.0,
                    colour: CHAIN_COLOUR,
                });
            }
            f.lines.push(Polyline {
                points: chain_pts(&r.spring_links, &m.spring.link_lengths),
                closed: false,
                width_px: 4.0,
                colour: SPRING_COLOUR,
            });
            for k in 0..m.control_points.len() {
                f.discs.push(Disc {
                    center: r.control_point_world(&sim.world, k),
                    radius_px: 4.0,
                    colour: POINT_COLOUR,
                });
            }
        }
        for (_, h) in &sim.objects {
            let b = &sim.world.bodies[*h];
            for &c in b.colliders() {
                let col = &sim.world.colliders[c];
                // Outline vertices in the collider's frame: a convex polygon's, or a box's corners.
                let local: Vec<rapier2d_f64::math::Vector> =
                    if let Some(poly) = col.shape().as_convex_polygon() {
                        poly.points().to_vec()
                    } else if let Some(cub) = col.shape().as_cuboid() {
                        let h = cub.half_extents;
                        [(-h.x, -h.y), (h.x, -h.y), (h.x, h.y), (-h.x, h.y)]
                            .iter()
                            .map(|&(x, y)| rapier2d_f64::math::Vector::new(x, y))
                            .collect()
                    } else {
                        continue;
                    };
                let points = local
                    .into_iter()
                    .map(|p| {
                        let w = col.position().transform_point(p);
                        Point::new(w.x, w.y)
                    })
                    .collect();
                f.lines.push(Polyline {
                    points,
                    closed: true,
                    width_px: 3.0,
                    colour: OBJECT_COLOUR,
                });
            }
        }
        for s in &sim.sponges {
            let half = 0.5 * s.spec.side / s.spec.nodes as f64;
            for &h in &s.nodes {
                let t = sim.world.bodies[h].translation();
                let c = Point::new(t.x, t.y);
                let pts = [(-half, -half), (half, -half), (half, half), (-half, half)]
                    .iter()
                    .map(|&(x, y)| c + Point::new(x, y))
                    .collect();
                f.lines.push(Polyline {
                    points: pts,
                    closed: true,
                    width_px: 2.0,
                    colour: OBJECT_COLOUR,
                });
            }
        }
        f
    }
}
