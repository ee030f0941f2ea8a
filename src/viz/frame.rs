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

    /// Adds the stiffness ellipses of [`stiffness_ellipses`].
    pub fn add_stiffness_ellipses(&mut self, ellipses: &[StiffnessEllipse]) {
        for e in ellipses {
            self.lines.push(Polyline {
                points: e.outline.clone(),
                closed: true,
                width_px: 1.5,
                colour: ELLIPSE_COLOUR,
            });
        }
    }

    /// Adds each contact's force on the object as an arrow from the contact point, 40 mm per N
    /// ([`super::stream::CONTACT_ARROW_M_PER_N`]), in the contact colour.
    pub fn add_contact_forces(&mut self, contacts: &[crate::sim::ContactForce]) {
        for c in contacts {
            let v = c.force * super::stream::CONTACT_ARROW_M_PER_N;
            let length = v.norm();
            if length < 1e-4 {
                continue;
            }
            let tip = c.position + v;
            // Arrowhead: two 3 mm strokes 25° either side of the shaft.
            let back = -v / length * 0.003;
            let (s, co) = 25f64.to_radians().sin_cos();
            let side = |sign: f64| {
                tip + Point::new(
                    co * back.x - sign * s * back.y,
                    sign * s * back.x + co * back.y,
                )
            };
            self.lines.push(Polyline {
                points: vec![c.position, tip, side(1.0)],
                closed: false,
                width_px: 2.0,
                colour: CONTACT_COLOUR,
            });
            self.lines.push(Polyline {
                points: vec![tip, side(-1.0)],
                closed: false,
                width_px: 2.0,
                colour: CONTACT_COLOUR,
            });
        }
    }

    /// The state of a simulation: every robot's links (chains blue, spring part red) and control
    /// points, every object's outline (green) and the sponges' cells.
    pub fn from_simulation(sim: &Simulation) -> Frame {
        let mut f = Frame::default();
        f.add_robots(sim);
        f.add_objects(sim);
        f
    }

    /// Adds every robot's links and control points: per robot, in order, the left chain, the
    /// right chain and the spring part.
    pub fn add_robots(&mut self, sim: &Simulation) {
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
                self.lines.push(Polyline {
                    points: chain_pts(links, lengths),
                    closed: false,
                    width_px: 5.0,
                    colour: CHAIN_COLOUR,
                });
            }
            self.lines.push(Polyline {
                points: chain_pts(&r.spring_links, &m.spring.link_lengths),
                closed: false,
                width_px: 4.0,
                colour: SPRING_COLOUR,
            });
            for k in 0..m.control_points.len() {
                self.discs.push(Disc {
                    center: r.control_point_world(&sim.world, k),
                    radius_px: 4.0,
                    colour: POINT_COLOUR,
                });
            }
        }
    }

    /// Adds every object's outline and the sponges' cells.
    pub fn add_objects(&mut self, sim: &Simulation) {
        for (name, outlines) in object_outlines(sim) {
            // A sponge's cells are drawn thinner than a rigid object's outline.
            let width_px = if name.starts_with("sponge") { 2.0 } else { 3.0 };
            for points in outlines {
                self.lines.push(Polyline {
                    points,
                    closed: true,
                    width_px,
                    colour: OBJECT_COLOUR,
                });
            }
        }
    }
}

/// A control point's stiffness ellipse: axes along the eigenvectors of its stiffness matrix `K`
/// (of the analytic equilibrium at the robot's servo targets), semi-axis `4 mm × log10(k / 1 N/m)`
/// (10 N/m: 4 mm, 1000 N/m: 12 mm), drawn about the simulated point.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessEllipse {
    /// The robot (0-based).
    pub robot: usize,
    /// The control point (0-based).
    pub point: usize,
    /// Principal stiffnesses (eigenvalues of `K`), smaller first, N/m.
    pub principal: [f64; 2],
    /// The outline, world frame, m.
    pub outline: Vec<Point>,
}

impl StiffnessEllipse {
    /// `P3 616–1041 N/m`: the point and its principal stiffnesses.
    pub fn label(&self) -> String {
        format!(
            "P{} {:.0}–{:.0} N/m",
            self.point + 1,
            self.principal[0],
            self.principal[1]
        )
    }
}

/// The stiffness ellipse of every control point with a full-rank stiffness, for every robot whose
/// servo targets give a stable equilibrium.
pub fn stiffness_ellipses(sim: &Simulation) -> Vec<StiffnessEllipse> {
    let mut out = Vec::new();
    for (ri, r) in sim.robots.iter().enumerate() {
        let Ok((_, points)) = r.model_at_targets() else {
            continue;
        };
        out.extend(ellipses_of(sim, ri, &points));
    }
    out
}

/// The stiffness ellipses of robot `robot` from its model's control points.
pub fn ellipses_of(
    sim: &Simulation,
    robot: usize,
    points: &[crate::statics::PointStiffness],
) -> Vec<StiffnessEllipse> {
    let r = &sim.robots[robot];
    points
        .iter()
        .filter_map(|p| {
            let k = p.stiffness?;
            let eig = nalgebra::SymmetricEigen::new(0.5 * (k + k.transpose()));
            let (lo, hi) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
                (0, 1)
            } else {
                (1, 0)
            };
            let axis = |i: usize| {
                let v = eig.eigenvectors.column(i);
                r.placement.rotate_to_world(Point::new(v[0], v[1]))
                    * (0.004 * eig.eigenvalues[i].max(1.0).log10())
            };
            let (a, b) = (axis(0), axis(1));
            let centre = r.control_point_world(&sim.world, p.index);
            let outline = (0..48)
                .map(|i| {
                    let t = std::f64::consts::TAU * i as f64 / 48.0;
                    centre + a * t.cos() + b * t.sin()
                })
                .collect();
            Some(StiffnessEllipse {
                robot,
                point: p.index,
                principal: [eig.eigenvalues[lo], eig.eigenvalues[hi]],
                outline,
            })
        })
        .collect()
}

/// Every object's outlines by name, world frame: a rigid object's collider polygons, a sponge's
/// cells (`sponge`, or `sponge0`, `sponge1`, .. if there are several).
pub fn object_outlines(sim: &Simulation) -> Vec<(String, Vec<Vec<Point>>)> {
    let mut out = Vec::new();
    for (name, h) in &sim.objects {
        let b = &sim.world.bodies[*h];
        let mut outlines = Vec::new();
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
            outlines.push(
                local
                    .into_iter()
                    .map(|p| {
                        let w = col.position().transform_point(p);
                        Point::new(w.x, w.y)
                    })
                    .collect(),
            );
        }
        out.push((name.clone(), outlines));
    }
    for (i, s) in sim.sponges.iter().enumerate() {
        let name = if sim.sponges.len() == 1 {
            "sponge".to_string()
        } else {
            format!("sponge{i}")
        };
        let half = 0.5 * s.spec.side / s.spec.nodes as f64;
        let cells = s
            .nodes
            .iter()
            .map(|&h| {
                let t = sim.world.bodies[h].translation();
                let c = Point::new(t.x, t.y);
                [(-half, -half), (half, -half), (half, half), (-half, half)]
                    .iter()
                    .map(|&(x, y)| c + Point::new(x, y))
                    .collect()
            })
            .collect();
        out.push((name, cells));
    }
    out
}
