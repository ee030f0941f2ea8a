//! A picture of a run as plain geometry: polylines and discs in world coordinates, which the
//! renderer draws. Frames are made from a run's snapshots (`rig::Snapshot`), whether they came
//! from a simulation just run or from a run log; building one needs no GPU.

use flexloop_model::mechanism::{ControlPointId, Mechanism, Point};
use flexloop_model::statics::{
    control_point_stiffness, solve, PointStiffness, SolveOptions, Start, StiffnessMethod,
};
use flexloop_rig::{ContactForce, PointContact, RobotSnapshot, Snapshot};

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
/// Semi-axis of a stiffness ellipse per decade of its principal stiffness in N/m, m: an axis
/// is `0.004 log10(k)` m long (12 mm for 1000 N/m).
pub const ELLIPSE_M_PER_DECADE: f64 = 0.004;
/// Length of a contact-force arrow per newton, m.
pub const CONTACT_ARROW_M_PER_N: f64 = 0.04;
/// Length of the probe's force arrow per newton, m.
pub const PROBE_ARROW_M_PER_N: f64 = 0.02;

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
    /// The title, time, scale bar and legend drawn around it, if any.
    pub caption: Option<super::caption::Caption>,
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
    /// ([`CONTACT_ARROW_M_PER_N`]), in the contact colour.
    pub fn add_contact_forces(&mut self, contacts: &[ContactForce]) {
        for c in contacts {
            let v = c.force * CONTACT_ARROW_M_PER_N;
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

    /// A snapshot: every robot's links (chains blue, spring part red) and control points, every
    /// object's outline (green) and the sponges' cells.
    pub fn from_snapshot(snapshot: &Snapshot) -> Frame {
        let mut f = Frame::default();
        f.add_robots(snapshot);
        f.add_objects(snapshot);
        f
    }

    /// The picture of a grasp at its hold: the snapshot, the stiffness ellipses of the model at
    /// the servo targets, each contact's force as an arrow, and a disc at the deepest contact of
    /// every control point's link that carries more than `threshold` N.
    pub fn at_hold(
        snapshot: &Snapshot,
        mechanism: &Mechanism,
        contacts: &[PointContact],
        threshold: f64,
    ) -> Frame {
        let mut f = Frame::from_snapshot(snapshot);
        f.add_stiffness_ellipses(&stiffness_ellipses(mechanism, snapshot));
        f.add_contact_forces(&snapshot.contacts);
        for c in contacts {
            if let (true, Some(p)) = (c.force_n > threshold, c.position) {
                f.discs.push(Disc {
                    center: Point::new(p[0], p[1]),
                    radius_px: 5.0,
                    colour: CONTACT_COLOUR,
                });
            }
        }
        f
    }

    /// Adds every robot's links and control points: per robot, in order, the left chain, the
    /// right chain and the spring part.
    pub fn add_robots(&mut self, snapshot: &Snapshot) {
        for r in &snapshot.robots {
            for points in [&r.left_chain, &r.right_chain] {
                self.lines.push(Polyline {
                    points: points.clone(),
                    closed: false,
                    width_px: 5.0,
                    colour: CHAIN_COLOUR,
                });
            }
            self.lines.push(Polyline {
                points: r.spring_part.clone(),
                closed: false,
                width_px: 4.0,
                colour: SPRING_COLOUR,
            });
            for &center in &r.control_points {
                self.discs.push(Disc {
                    center,
                    radius_px: 4.0,
                    colour: POINT_COLOUR,
                });
            }
        }
    }

    /// Adds every object's outline and the sponges' cells.
    pub fn add_objects(&mut self, snapshot: &Snapshot) {
        for o in &snapshot.objects {
            // A sponge's cells are drawn thinner than a rigid object's outline.
            let width_px = if o.name.starts_with("sponge") {
                2.0
            } else {
                3.0
            };
            for points in &o.outlines {
                self.lines.push(Polyline {
                    points: points.clone(),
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
    /// The control point.
    pub point: ControlPointId,
    /// Principal stiffnesses (eigenvalues of `K`), smaller first, N/m.
    pub principal: [f64; 2],
    /// The outline, world frame, m.
    pub outline: Vec<Point>,
}

impl StiffnessEllipse {
    /// `P3 616–1041 N/m`: the point and its principal stiffnesses.
    pub fn label(&self) -> String {
        format!(
            "{} {:.0}–{:.0} N/m",
            self.point, self.principal[0], self.principal[1]
        )
    }
}

/// The analytic model of a robot at its servo targets: every control point's position and
/// stiffness there, in the robot's frame. What the robot should settle to when nothing touches
/// it.
pub fn model_at_targets(
    mechanism: &Mechanism,
    robot: &RobotSnapshot,
) -> Result<Vec<PointStiffness>, flexloop_model::statics::StaticsError> {
    let eq = solve(
        mechanism,
        &robot.targets,
        Start::Scratch,
        &[],
        &SolveOptions::default(),
    )?;
    control_point_stiffness(mechanism, &eq, StiffnessMethod::Exact)
}

/// The stiffness ellipse of every control point with a full-rank stiffness, for every robot whose
/// servo targets give a stable equilibrium.
pub fn stiffness_ellipses(mechanism: &Mechanism, snapshot: &Snapshot) -> Vec<StiffnessEllipse> {
    let mut out = Vec::new();
    for (ri, r) in snapshot.robots.iter().enumerate() {
        let Ok(points) = model_at_targets(mechanism, r) else {
            continue;
        };
        out.extend(ellipses_of(r, ri, &points));
    }
    out
}

/// The stiffness ellipses of robot `robot` (index `index`) from its model's control points,
/// drawn about its measured points.
pub fn ellipses_of(
    robot: &RobotSnapshot,
    index: usize,
    points: &[PointStiffness],
) -> Vec<StiffnessEllipse> {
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
                robot.placement.rotate_to_world(Point::new(v[0], v[1]))
                    * (ELLIPSE_M_PER_DECADE * eig.eigenvalues[i].max(1.0).log10())
            };
            let (a, b) = (axis(0), axis(1));
            let centre = *robot.control_points.get(p.point.index())?;
            let outline = (0..48)
                .map(|i| {
                    let t = std::f64::consts::TAU * i as f64 / 48.0;
                    centre + a * t.cos() + b * t.sin()
                })
                .collect();
            Some(StiffnessEllipse {
                robot: index,
                point: p.point,
                principal: [eig.eigenvalues[lo], eig.eigenvalues[hi]],
                outline,
            })
        })
        .collect()
}
