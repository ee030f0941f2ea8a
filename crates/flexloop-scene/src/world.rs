//! The world a scene describes, as plain data: simulation settings, objects, the sponge, the
//! grasp experiment and its protocol. The simulation builds a rapier world from these; the
//! experiments read the protocol from them; neither is needed to read a scene.

use crate::Disturbance;
use flexloop_control::StiffnessTarget;
use flexloop_model::mechanism::{ControlPointId, Point};

/// World settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    /// Time step, s.
    pub timestep: f64,
    /// rapier solver iterations per step. In rapier 0.36 each is a substep of the time step,
    /// over which the spring torques (computed once per step) stay constant; with more than one
    /// that hold injects energy (about `ω² dt` per second), so flexloop keeps one and spends the
    /// effort on `pgs_iterations` instead.
    pub solver_iterations: usize,
    /// Projected Gauss–Seidel iterations inside each substep (joint and contact accuracy).
    pub pgs_iterations: usize,
    /// rapier's length unit (slop and prediction distances scale with it), m.
    pub length_unit: f64,
    /// How far a touching pair may move relative to each other before rapier looks for its
    /// contact features again, m (rapier's contact recycling: within it a pair keeps its
    /// contact points, so a new feature — an edge, a vertex, another face — is not seen; 0
    /// looks every step). `None`: rapier's own, 0.05 of the length unit — 5 mm, as long as the
    /// grasps' slip criterion (docs/simulation.md, "Contact recycling").
    pub contact_recycle_distance: Option<f64>,
    /// Friction coefficient of the link colliders.
    pub link_friction: f64,
    /// Natural frequency of rapier's soft contacts, Hz. rapier's default (30 Hz, ζ = 10) lets a
    /// 0.2 g sponge node or a 2.5 g styrofoam block sink into a link under a few tens of mN
    /// (its contact spring is `m ω²`); 400 Hz makes a node's contact about as stiff as its
    /// lattice springs (ω dt = 0.63 at 0.25 ms).
    pub contact_frequency_hz: f64,
    /// Damping ratio of the soft contacts.
    pub contact_damping_ratio: f64,
    /// The simulated servos' loop gains (the firmware's; the real rig has its own).
    pub servo: ServoGains,
}

/// Gains of the simulated position servos: a PI position loop on the encoder reading commands a
/// joint velocity, which a velocity loop tracks with the drive's torque limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoGains {
    /// Proportional gain of the position loop, 1/s (default 40).
    pub position_gain: f64,
    /// Integral gain of the position loop, 1/s² (default 400: no steady-state error under load).
    pub integral_gain: f64,
    /// Velocity-loop gain, joint torque per unit velocity error, N·m·s/rad (default 5).
    pub velocity_gain: f64,
}

impl Default for ServoGains {
    fn default() -> Self {
        ServoGains {
            position_gain: 40.0,
            integral_gain: 400.0,
            velocity_gain: 5.0,
        }
    }
}

impl Default for SimSettings {
    /// 0.25 ms steps, one substep with 4 PGS iterations, 0.1 m length unit (parts of
    /// 50-100 mm). At 0.25 ms the undamped spring part keeps its oscillation energy within
    /// 0.5 % over 10 s and the settled shape within 5e-5 rad of the analytic equilibrium (1 %
    /// and the same at 0.5 ms).
    fn default() -> Self {
        SimSettings {
            timestep: 2.5e-4,
            solver_iterations: 1,
            pgs_iterations: 4,
            length_unit: 0.1,
            contact_recycle_distance: None,
            link_friction: 0.5,
            contact_frequency_hz: 400.0,
            contact_damping_ratio: 1.0,
            servo: ServoGains::default(),
        }
    }
}

/// The outline of a rigid object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectShape {
    /// A rectangle.
    Box {
        /// Width, m.
        width: f64,
        /// Height, m.
        height: f64,
    },
    /// A regular polygon (e.g. the paper's octagonal prism, `sides = 8`).
    RegularPolygon {
        /// Number of sides.
        sides: usize,
        /// Radius of the circumscribed circle, m.
        circumradius: f64,
    },
}

impl ObjectShape {
    /// Area, m².
    pub fn area(&self) -> f64 {
        match *self {
            ObjectShape::Box { width, height } => width * height,
            ObjectShape::RegularPolygon {
                sides,
                circumradius,
            } => {
                let n = sides as f64;
                0.5 * n * circumradius * circumradius * (std::f64::consts::TAU / n).sin()
            }
        }
    }
}

/// What a sponge is made of and how big it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpongeSpec {
    /// Centre, m.
    pub center: Point,
    /// Side of the square block, m.
    pub side: f64,
    /// Depth out of the plane, m.
    pub depth: f64,
    /// Nodes per side.
    pub nodes: usize,
    /// Density, kg/m³.
    pub density: f64,
    /// Young's modulus, Pa.
    pub youngs_modulus: f64,
    /// Friction coefficient against the links.
    pub friction: f64,
    /// Damping ratio of the edge springs (per node pair).
    pub damping_ratio: f64,
}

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
    /// The name of the stiffness distribution both robots plan for.
    pub distribution: String,
    /// Friction coefficient of the object on the table.
    pub table_friction: f64,
    /// Table or vertical.
    pub setting: Setting,
    /// Stiffness targets both robots plan for.
    pub targets: Vec<StiffnessTarget>,
    /// The main control point.
    pub main_point: ControlPointId,
    /// Distance between the ground lines, m.
    pub gap: f64,
    /// Offset of the object's centre from the middle between the robots, m.
    pub object_offset: Point,
    /// Push past first contact, m.
    pub squeeze: f64,
    /// Close by force: the squeeze to press with, N (the push is found from the model).
    pub squeeze_force: Option<f64>,
    /// Start distance back from the grasp, m.
    pub approach: f64,
    /// Closing time, s.
    pub close_time: f64,
    /// Holding time, s.
    pub hold_time: f64,
    /// How the object is disturbed after the hold.
    pub disturbance: Disturbance,
    /// Ramp rate of the disturbance's load (`pull_rate`), N/s: the pull's force, the shake's
    /// amplitude, or the twist's torque over [`GraspSpec::half_height`].
    pub load_rate: f64,
    /// Largest load (`pull_max`), N.
    pub load_max: f64,
    /// Slip that ends the grasp, m.
    pub slip_distance: f64,
    /// Timing and thresholds of the protocol.
    pub protocol: GraspProtocol,
}

/// The grasp protocol's timing and thresholds, with the defaults the scene keys document.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspProtocol {
    /// Height above the centre control point's planned height that the rest of the spring part
    /// must stay below, so it closes on the object from below, m (default 0.003).
    pub ceiling_offset: f64,
    /// Plan around the object's outline instead of under the ceiling (default false).
    pub plan_around_object: bool,
    /// Time at the start configuration before closing, s (default 0.3).
    pub settle_time: f64,
    /// Speed of the approach to the start from wherever the rig is, a share of the slowest
    /// joint's speed limit (default 0.1).
    pub approach_speed_share: f64,
    /// Time the load goes on at its maximum before the margin counts as capped, s (default 0.5).
    pub overshoot_time: f64,
    /// Period of the recorded time series and snapshots, s (default 0.01).
    pub sample_period: f64,
    /// Contact force above which a control point's link counts as touching, N (default 1e-3).
    pub contact_threshold: f64,
}

impl Default for GraspProtocol {
    fn default() -> Self {
        GraspProtocol {
            ceiling_offset: 0.003,
            plan_around_object: false,
            settle_time: 0.3,
            approach_speed_share: 0.1,
            overshoot_time: 0.5,
            sample_period: 0.01,
            contact_threshold: 1e-3,
        }
    }
}

impl GraspObject {
    /// What the object is, in a word (`sponge`, `octagon`).
    pub fn kind(&self) -> &'static str {
        match self {
            GraspObject::Sponge(_) => "sponge",
            GraspObject::Octagon { .. } => "octagon",
        }
    }

    /// The object's mass, kg.
    pub fn mass(&self) -> f64 {
        match self {
            GraspObject::Sponge(s) => s.density * s.side * s.side * s.depth,
            GraspObject::Octagon { mass, .. } => *mass,
        }
    }

    /// The object's friction coefficient against the links.
    pub fn friction(&self) -> f64 {
        match self {
            GraspObject::Sponge(s) => s.friction,
            GraspObject::Octagon { friction, .. } => *friction,
        }
    }
}

/// Standard gravity, m/s²: the weight on the table (and, standing up, in the plane).
pub const STANDARD_GRAVITY: f64 = 9.81;

impl GraspSpec {
    /// The object's sliding friction on the table, `μ_table m g` on a table, 0 standing up, N.
    pub fn table_friction_force(&self) -> f64 {
        match self.setting {
            Setting::Table => self.table_friction * self.object.mass() * STANDARD_GRAVITY,
            Setting::Vertical => 0.0,
        }
    }

    /// The object's outline in a robot's frame, where the plan holds it: centred between the
    /// two robots' ground lines, flats toward the robots.
    pub fn obstacle(&self) -> flexloop_control::Obstacle {
        let center = Point::new(0.0, 0.5 * self.gap);
        let (circumradius, sides) = match self.object {
            GraspObject::Sponge(s) => (s.side * std::f64::consts::FRAC_1_SQRT_2, 4),
            GraspObject::Octagon { circumradius, .. } => (circumradius, 8),
        };
        flexloop_control::Obstacle {
            center,
            circumradius,
            sides,
            // A vertex half a side's turn from +x puts a flat at ±y.
            angle: std::f64::consts::PI / sides as f64,
            exempt_link: None,
        }
    }

    /// How far the object gives under each robot's push per newton, m/N: half the block's
    /// compression between the two pads, `1 / (2 E d)` for the sponge (its compressive
    /// stiffness `E A / side = E d`); 0 for the rigid octagon.
    pub fn object_compliance(&self) -> f64 {
        match self.object {
            GraspObject::Sponge(s) => 1.0 / (2.0 * s.youngs_modulus * s.depth),
            GraspObject::Octagon { .. } => 0.0,
        }
    }

    /// The torque a twist of `load` N sets about the object's axis, N·m: the load times the
    /// object's half-height, so that the load is the tangential force the two faces bear
    /// together.
    pub fn twist_torque(&self, load: f64) -> f64 {
        load * self.half_height()
    }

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
