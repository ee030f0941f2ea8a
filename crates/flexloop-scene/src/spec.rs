//! The scene file's schema, as serde types. Field documentation is the scene format's reference.
//!
//! Numbers that must be positive, finite or a fraction are checked while the file is read, so
//! that an error points at the offending value's line and column.

use serde::de::{self, Deserializer};
use serde::Deserialize;
use toml::Spanned;

/// The whole scene file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// `[scene]`: name, description and the shared mechanism file it uses.
    pub scene: Spanned<SceneInfo>,
    /// `[mechanism]`: the elastic closed-loop robot, when the scene defines it itself.
    #[serde(default)]
    pub mechanism: Option<Spanned<MechanismSpec>>,
    /// `[actuators]`: motor, gear and encoder data, when the scene defines its mechanism itself
    /// (absent: the paper's prototype).
    #[serde(default)]
    pub actuators: Option<Spanned<ActuatorSpec>>,
    /// `[control]`: planner limits and named stiffness distributions.
    #[serde(default)]
    pub control: ControlSpec,
    /// `[simulation]`: time step and solver settings.
    #[serde(default)]
    pub simulation: SimulationSpec,
    /// `[[robots]]`: robots of the scene's mechanism placed in the world.
    #[serde(default)]
    pub robots: Vec<RobotSpec>,
    /// `[[objects]]`: free rigid objects.
    #[serde(default)]
    pub objects: Vec<ObjectSpec>,
    /// `[grasp]`: a two-robot grasp with its protocol.
    #[serde(default)]
    pub grasp: Option<Spanned<GraspSpecFile>>,
    /// `[expect]`: what a regression run must measure.
    #[serde(default)]
    pub expect: Option<toml::Table>,
}

/// A shared mechanism file: a mechanism with its drive, written as a scene writes them inline.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MechanismFile {
    /// `[mechanism]`: the elastic closed-loop robot.
    pub mechanism: MechanismSpec,
    /// `[actuators]`: motor, gear and encoder data (defaults: the paper's prototype).
    #[serde(default)]
    pub actuators: ActuatorSpec,
}

/// `[grasp]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspSpecFile {
    /// The materials file, relative to the scene file's folder (absent: [`DEFAULT_MATERIALS`]).
    #[serde(default)]
    pub materials: Option<Spanned<String>>,
    /// `sponge-cube` or `octagon`.
    pub object: Spanned<String>,
    /// A material of the materials file.
    pub material: Spanned<String>,
    /// Cube side, or the octagon's circumradius, m.
    pub size: Positive,
    /// Depth of the object out of the plane, m.
    pub depth: Positive,
    /// The `[[control.distributions]]` entry both robots plan for (its targets; the held
    /// position follows from the geometry).
    pub distribution: Spanned<String>,
    /// `table` (gravity into the table, the object's sliding friction on it as a force in the
    /// plane) or `vertical` (gravity along −y in the plane).
    #[serde(default = "default_setting")]
    pub setting: Spanned<String>,
    /// Distance between the two robots' ground lines, m.
    pub gap: Positive,
    /// Offset of the object's centre from the middle between the robots, m.
    #[serde(default)]
    pub object_offset: [Finite; 2],
    /// How far each robot's centre pushes past first contact, m.
    pub squeeze: NonNegative,
    /// Close by force instead: the squeeze each robot's centre should press with, N; the push
    /// past first contact is then found from the model (and `squeeze` is its first guess).
    #[serde(default)]
    pub squeeze_force: Option<Positive>,
    /// How far back from the grasp each robot starts, m.
    pub approach: NonNegative,
    /// Duration of closing, s.
    pub close_time: Positive,
    /// Duration of holding before the disturbance, s.
    pub hold_time: Positive,
    /// How the held object is disturbed: `pull` (the default), `shake` or `twist` (the
    /// `Disturbance` of the validated scene).
    #[serde(default)]
    pub disturbance: Option<Spanned<String>>,
    /// Direction of a pull or a shake on the object (a twist has none).
    #[serde(default)]
    pub pull_direction: Option<Spanned<[Finite; 2]>>,
    /// Ramp rate of the disturbance's load, N/s: the pull's force, the shake's amplitude, the
    /// twist's torque over the object's half-height.
    pub pull_rate: Positive,
    /// Largest load, N.
    pub pull_max: Positive,
    /// Slip (relative to the pads) that ends the grasp, m.
    pub slip_distance: Positive,
    /// A shake's frequency, Hz (only with `disturbance = "shake"`, which needs it).
    #[serde(default)]
    pub shake_hz: Option<Spanned<Positive>>,
    /// Retired: a shake is now `disturbance = "shake"` with `shake_hz`; refused with that
    /// spelling.
    #[serde(default)]
    pub pull_shake_hz: Option<Spanned<toml::Value>>,
    /// Retired: a twist is now `disturbance = "twist"`; refused with that spelling.
    #[serde(default)]
    pub pull_twist: Option<Spanned<toml::Value>>,
    /// How far above the centre control point's planned height the rest of the spring part may
    /// rise, m (0.003).
    #[serde(default = "default_ceiling_offset")]
    pub ceiling_offset: NonNegative,
    /// Plan around the object's outline instead of under a ceiling: every spring link outside
    /// the outline at first contact, and outside it moved in by `squeeze` for the grasp
    /// (false, the default: the ceiling).
    #[serde(default)]
    pub plan_around_object: bool,
    /// Time at the start configuration before closing, s (0.3).
    #[serde(default = "default_settle_time")]
    pub settle_time: NonNegative,
    /// Speed of the approach to the start, a share of the slowest joint's speed limit (0.1).
    #[serde(default = "default_approach_speed_share")]
    pub approach_speed_share: ShareOfLimit,
    /// Time the load stays at its maximum before the margin counts as capped, s (0.5).
    #[serde(default = "default_overshoot_time")]
    pub overshoot_time: NonNegative,
    /// Period of the recorded series and snapshots, s (0.01).
    #[serde(default = "default_sample_period")]
    pub sample_period: Positive,
    /// Contact force above which a link counts as touching, N (0.001).
    #[serde(default = "default_contact_threshold")]
    pub contact_threshold: Positive,
    /// Lattice nodes per side of the sponge (4).
    #[serde(default = "default_sponge_nodes")]
    pub sponge_nodes: PositiveCount,
    /// Damping ratio of the sponge lattice's edge springs (0.3).
    #[serde(default = "default_sponge_damping")]
    pub sponge_damping_ratio: NonNegative,
}

fn default_ceiling_offset() -> NonNegative {
    NonNegative(0.003)
}
fn default_settle_time() -> NonNegative {
    NonNegative(0.3)
}
fn default_approach_speed_share() -> ShareOfLimit {
    ShareOfLimit(0.1)
}
fn default_overshoot_time() -> NonNegative {
    NonNegative(0.5)
}
fn default_sample_period() -> Positive {
    Positive(0.01)
}
fn default_contact_threshold() -> Positive {
    Positive(1e-3)
}
fn default_sponge_nodes() -> PositiveCount {
    PositiveCount(4)
}
fn default_sponge_damping() -> NonNegative {
    NonNegative(0.3)
}

/// The materials file a `[grasp]` without a `materials` key reads, relative to the scene file's
/// folder: the bundled materials, seen from `scenes/`.
pub const DEFAULT_MATERIALS: &str = "../assets/materials.toml";

fn default_setting() -> Spanned<String> {
    Spanned::new(0..0, "table".into())
}

/// The materials file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialsFile {
    /// By name.
    pub materials: std::collections::BTreeMap<String, MaterialSpec>,
}

/// One material.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Density, kg/m³.
    pub density_kg_m3: Positive,
    /// Young's modulus, Pa.
    pub youngs_modulus_pa: Positive,
    /// Poisson ratio.
    pub poisson_ratio: NonNegative,
    /// Friction coefficient against the links.
    pub friction_on_links: NonNegative,
    /// Friction coefficient against the table.
    pub friction_on_table: NonNegative,
}

/// `[simulation]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationSpec {
    /// Time step, s.
    pub timestep: Positive,
    /// rapier substeps per step (its `num_solver_iterations`).
    pub substeps: PositiveCount,
    /// Projected Gauss–Seidel iterations per substep.
    pub pgs_iterations: PositiveCount,
    /// Friction coefficient of the link colliders.
    pub link_friction: NonNegative,
    /// Natural frequency of the soft contacts, Hz (400).
    pub contact_frequency_hz: Positive,
    /// Damping ratio of the soft contacts (1).
    pub contact_damping_ratio: NonNegative,
    /// rapier's contact-recycling window, m (absent: rapier's, 5 mm; 0: every step).
    pub contact_recycle_distance: Option<NonNegative>,
    /// Proportional gain of the simulated servos' position loop, 1/s (40).
    pub servo_position_gain: Positive,
    /// Integral gain of the simulated servos' position loop, 1/s² (400).
    pub servo_integral_gain: NonNegative,
    /// Velocity-loop gain of the simulated servos, N·m·s/rad (5).
    pub servo_velocity_gain: Positive,
}

impl Default for SimulationSpec {
    fn default() -> Self {
        SimulationSpec {
            timestep: Positive(2.5e-4),
            substeps: PositiveCount(1),
            pgs_iterations: PositiveCount(4),
            link_friction: NonNegative(0.5),
            contact_frequency_hz: Positive(400.0),
            contact_damping_ratio: NonNegative(1.0),
            contact_recycle_distance: None,
            servo_position_gain: Positive(40.0),
            servo_integral_gain: NonNegative(400.0),
            servo_velocity_gain: Positive(5.0),
        }
    }
}

/// One robot.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Name.
    pub name: String,
    /// World position of the mechanism frame's origin (the middle of the ground link), m.
    #[serde(default)]
    pub origin: [Finite; 2],
    /// Rotation of the mechanism frame, degrees (180: facing down).
    #[serde(default)]
    pub angle_deg: Finite,
    /// Actuator angles it holds, degrees, left chain first.
    pub q_deg: Spanned<Vec<Finite>>,
}

/// One free rigid object.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Name.
    pub name: String,
    /// Shape.
    pub shape: Spanned<ShapeSpec>,
    /// Centre position, m.
    pub position: [Finite; 2],
    /// Rotation, degrees.
    #[serde(default)]
    pub angle_deg: Finite,
    /// Mass, kg.
    pub mass: Positive,
    /// Friction coefficient.
    #[serde(default = "half_friction")]
    pub friction: NonNegative,
}

fn half_friction() -> NonNegative {
    NonNegative(0.5)
}

/// An object's shape.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum ShapeSpec {
    /// A rectangle of `size = [width, height]`, m.
    Box {
        /// Width and height, m.
        size: [Positive; 2],
    },
    /// A regular polygon with `sides` sides inscribed in a circle of radius `circumradius`, m.
    RegularPolygon {
        /// Number of sides (at least 3).
        sides: PositiveCount,
        /// Circumradius, m.
        circumradius: Positive,
    },
}

/// `[control]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSpec {
    /// Smallest allowed eigenvalue of the reduced Hessian, N·m/rad (distance from snap-through).
    pub stability_margin: NonNegative,
    /// Smallest allowed height of every joint above the ground line, m.
    pub ground_clearance: NonNegative,
    /// Relative tolerance within which a stiffness target counts as met.
    pub tolerance: Positive,
    /// Share of the drive's joint torque limit a plan may ask of a motor (1: the limit itself;
    /// less leaves headroom, e.g. for a rig stiffer than its drawing).
    pub torque_share: ShareOfLimit,
    /// `[[control.distributions]]`: named stiffness distributions with a held main point.
    pub distributions: Vec<DistributionSpec>,
    /// Rate at which the experiments' control loop ticks (writes commands, reads states), Hz.
    pub rate_hz: Positive,
    /// Commands a run on a rig may leave unanswered within their period before it ends
    /// (absent: the bridge's default).
    pub missed_reply_budget: Option<u64>,
}

impl Default for ControlSpec {
    fn default() -> Self {
        ControlSpec {
            stability_margin: NonNegative(0.01),
            ground_clearance: NonNegative(0.0),
            tolerance: Positive(0.1),
            torque_share: ShareOfLimit(1.0),
            distributions: Vec::new(),
            rate_hz: Positive(1000.0),
            missed_reply_budget: None,
        }
    }
}

/// A named stiffness distribution.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistributionSpec {
    /// Name, used by `flexloop plan --distribution NAME`.
    pub name: String,
    /// Main control point, counted from 1.
    pub main_point: Spanned<usize>,
    /// Where the main point is held, m.
    pub main_target: [Finite; 2],
    /// The stiffness targets.
    pub targets: Spanned<Vec<TargetSpec>>,
}

/// One stiffness target: a probe stiffness along `direction`, or a full `matrix`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// Control point, counted from 1.
    pub point: Spanned<usize>,
    /// Probe direction (normalised on reading); with `stiffness`.
    #[serde(default)]
    pub direction: Option<Spanned<[Finite; 2]>>,
    /// Probe stiffness, N/m; with `direction`.
    #[serde(default)]
    pub stiffness: Option<Positive>,
    /// Full stiffness matrix `[kxx, kxy, kyy]`, N/m; instead of `direction` and `stiffness`.
    #[serde(default)]
    pub matrix: Option<Spanned<[Finite; 3]>>,
    /// Weight in the least squares (default 1).
    #[serde(default = "one")]
    pub weight: Positive,
}

fn one() -> Positive {
    Positive(1.0)
}

/// `[scene]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    /// Short name, used in reports.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// A shared mechanism file holding the scene's `[mechanism]` and `[actuators]`, relative
    /// to the scene file's folder; absent when the scene defines them itself.
    #[serde(default)]
    pub mechanism: Option<Spanned<String>>,
}

/// `[mechanism]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MechanismSpec {
    /// Distance between the ground pivots `O_L = (−b/2, 0)` and `O_R = (b/2, 0)`, m.
    pub base_width: Positive,
    /// `[mechanism.left_chain]`.
    pub left_chain: ChainSpec,
    /// `[mechanism.right_chain]`.
    pub right_chain: ChainSpec,
    /// `[mechanism.spring_part]`.
    pub spring_part: SpringPartSpec,
    /// `[[mechanism.control_points]]`; default: the midpoint of every spring link.
    #[serde(default)]
    pub control_points: Option<Spanned<Vec<ControlPointSpec>>>,
}

/// An actuator chain.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainSpec {
    /// Link lengths from the ground pivot outward, m.
    pub link_lengths: Spanned<Vec<Positive>>,
    /// Lower joint limits, degrees (first joint absolute from +x, the others relative).
    pub joint_min_deg: Spanned<Vec<Finite>>,
    /// Upper joint limits, degrees.
    pub joint_max_deg: Spanned<Vec<Finite>>,
    /// Link masses, kg.
    pub link_masses: Spanned<Vec<Positive>>,
    /// Link moments of inertia about their centres, kg·m².
    pub link_inertias: Spanned<Vec<Positive>>,
}

/// The spring part.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringPartSpec {
    /// Spring link lengths `s_1..s_(Ne−1)`, m.
    pub link_lengths: Spanned<Vec<Positive>>,
    /// Spring rates of the `Ne` elastic joints, N·m/rad (give this or the next).
    #[serde(default)]
    pub spring_rates: Option<Spanned<Vec<Positive>>>,
    /// Spring rates of the `Ne` elastic joints, N·mm/deg (the catalogue unit).
    #[serde(default)]
    pub spring_rates_n_mm_per_deg: Option<Spanned<Vec<Positive>>>,
    /// Rest angles of the springs, degrees; default all 0.
    #[serde(default)]
    pub rest_angles_deg: Option<Spanned<Vec<Finite>>>,
    /// Spring link masses, kg.
    pub link_masses: Spanned<Vec<Positive>>,
    /// Spring link moments of inertia about their centres, kg·m².
    pub link_inertias: Spanned<Vec<Positive>>,
    /// Viscous damping of each elastic joint, N·m·s/rad (simulation only).
    #[serde(default)]
    pub joint_damping: NonNegative,
}

/// A control point on a spring link.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlPointSpec {
    /// Spring link, counted from 1 at the left tip.
    pub link: Spanned<usize>,
    /// Position along the link, 0 at its first joint, 1 at its second; default 0.5.
    #[serde(default = "half")]
    pub fraction: Fraction,
}

fn half() -> Fraction {
    Fraction(0.5)
}

/// `[actuators]`: the drive of every actuated joint.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorSpec {
    /// Rated motor power, W.
    pub motor_rated_power_w: Positive,
    /// Rated motor speed, rpm.
    pub motor_rated_speed_rpm: Positive,
    /// Gear reduction ratio.
    pub gear_ratio: Positive,
    /// Gear efficiency, 0..1.
    pub gear_efficiency: Fraction,
    /// Encoder pulses per motor revolution.
    pub encoder_pulses_per_rev: PositiveCount,
    /// Counts per pulse (4 for quadrature x4 decoding).
    pub encoder_quadrature: PositiveCount,
    /// Motor rotor inertia, kg·m².
    pub motor_rotor_inertia_kg_m2: NonNegative,
    /// Motor torque constant, N·m/A (0.0122: a 5 W, 12 V motor of 8 600 rpm); the rig reports
    /// motor currents, the host turns them into joint torques with it.
    pub motor_torque_constant_nm_per_a: Positive,
}

impl Default for ActuatorSpec {
    /// The paper's prototype: 5 W DC motor, 100:1 harmonic drive, 512 ppr encoder read x4.
    /// Rated speed, gear efficiency and rotor inertia are not in the paper: 8 600 rpm and
    /// 4.1 g·cm² (a typical 5 W precious-metal-brush motor) and 0.7 (harmonic drive at rated load).
    fn default() -> Self {
        ActuatorSpec {
            motor_rated_power_w: Positive(5.0),
            motor_rated_speed_rpm: Positive(8600.0),
            gear_ratio: Positive(100.0),
            gear_efficiency: Fraction(0.7),
            encoder_pulses_per_rev: PositiveCount(512),
            encoder_quadrature: PositiveCount(4),
            motor_rotor_inertia_kg_m2: NonNegative(4.1e-7),
            motor_torque_constant_nm_per_a: Positive(0.0122),
        }
    }
}

macro_rules! checked_number {
    ($name:ident, $inner:ty, $doc:literal, $check:expr, $want:literal) => {
        #[doc = $doc]
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        pub struct $name(pub $inner);

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let v = <$inner>::deserialize(d)?;
                let ok: fn($inner) -> bool = $check;
                if ok(v) {
                    Ok($name(v))
                } else {
                    Err(de::Error::custom(format!(
                        concat!("{} is not allowed here: the value must be ", $want),
                        v
                    )))
                }
            }
        }
    };
}

checked_number!(
    Positive,
    f64,
    "A finite number greater than zero.",
    |v| v.is_finite() && v > 0.0,
    "a finite number greater than 0"
);
checked_number!(
    NonNegative,
    f64,
    "A finite number of at least zero.",
    |v| v.is_finite() && v >= 0.0,
    "a finite number of at least 0"
);
checked_number!(
    Finite,
    f64,
    "Any finite number.",
    |v| v.is_finite(),
    "a finite number"
);
checked_number!(
    Fraction,
    f64,
    "A number in [0, 1].",
    |v| (0.0..=1.0).contains(&v),
    "a number from 0 to 1"
);
checked_number!(
    ShareOfLimit,
    f64,
    "A number in (0, 1].",
    |v| v > 0.0 && v <= 1.0,
    "greater than 0 and at most 1 (a share of the limit)"
);
checked_number!(
    PositiveCount,
    u32,
    "A whole number of at least 1.",
    |v| v >= 1,
    "a whole number of at least 1"
);
