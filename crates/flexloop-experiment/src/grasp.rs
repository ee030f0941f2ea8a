//! The grasp protocol of the paper's experiment (Sec. 4): two prototypes facing each other close
//! on an object with a stiffness distribution, hold it, and a disturbance ramped on the object
//! measures how much the grasp bears before the object slips.
//!
//! Protocol: both robots plan (flexibility planner, the scene's distribution) a configuration whose
//! centre control point sits `squeeze` past the object's face, and a start configuration `approach`
//! further back ([`GraspPlan`]). On the rig (the phases are in `grasp/phases.rs`) they move to the
//! start ([`Phase::Approach`](crate::Phase::Approach), skipped when already there), rest for
//! `settle_time` ([`Phase::Settle`](crate::Phase::Settle)), move their targets linearly to the
//! grasp over `close_time` ([`Phase::Close`](crate::Phase::Close)), hold for `hold_time`
//! ([`Phase::Hold`](crate::Phase::Hold)), then the scene's
//! [`Disturbance`](flexloop_scene::Disturbance) ([`Phase::Pull`](crate::Phase::Pull)): a load on
//! the object grows at `load_rate` until the object has slipped `slip_distance` relative to the
//! pads (the midpoint of the two centre control points) or the load has stayed at `load_max` for
//! `overshoot_time`. A pull is a force of the load along its direction; a shake swings that force
//! through ± the load at its frequency, and the margin is the amplitude borne; a twist is a torque
//! about the object's axis of the load times the object's half-height, its slip the arc its faces
//! turn through against the pads, and its margin the load (the tangential force at the two faces
//! together, so that margin/squeeze compares with 2μ as for a pull). The disturbance needs the
//! rig's pull actuator and the slip the observer's object pose; without them the run ends after the
//! hold.

mod phases;

use super::contact_load::{deflection_under, CentreLoad};
use super::{Driver, ExperimentError, Outcome, Recorder, RunKind, SeriesRow};
use flexloop_control::{Obstacle, Plan, PlanRequest, Planner, PlannerLimits, StiffnessTarget};
use flexloop_model::mechanism::{ControlPointId, Point, LINK_RADIUS};
use flexloop_rig::{PointContact, RigPort, Snapshot};
use flexloop_scene::{GraspSpec, Scene};
use serde::{Deserialize, Serialize};

/// A stiffness target of the grasp plan and what the plan achieves (analytically, before contact).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct PlannedStiffness {
    /// The control point (serialised as its number, from 1).
    #[schemars(with = "std::num::NonZeroUsize")]
    pub point: ControlPointId,
    /// Target probe stiffness, N/m.
    pub target_n_per_m: f64,
    /// Achieved probe stiffness, N/m.
    pub achieved_n_per_m: Option<f64>,
}

/// The two configurations of a grasp, planned on the model.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspPlan {
    /// Where both robots start, rad.
    pub q_start: Vec<f64>,
    /// The grasp, rad.
    pub q_grasp: Vec<f64>,
    /// How far the grasp pushes the centre point past first contact, m (the scene's squeeze,
    /// or the push that closes by its squeeze force).
    pub depth: f64,
    /// The grasp plan's probe-stiffness targets and achieved values.
    pub planned_stiffness: Vec<PlannedStiffness>,
}

/// Iterations allowed to find the push that closes by force.
const MAX_FORCE_ITERATIONS: usize = 12;

/// How far the model's control point `main` moves back (toward the robot's −y) under a load of
/// `force` N pushing it so, at actuator angles `q`, m.
fn centre_deflection(
    mech: &flexloop_model::mechanism::Mechanism,
    main: ControlPointId,
    q: &[f64],
    force: f64,
) -> Result<f64, ExperimentError> {
    let load = [flexloop_model::statics::PointLoad {
        point: main,
        force: Point::new(0.0, -force),
    }];
    Ok(deflection_under(mech, mech.control_points[main.index()], q, &load)?.1)
}

/// The clearance a plan around the object keeps between the spring links and the outline
/// (moved in by the squeeze for the grasp), m: the centre link touches at exactly zero, which the
/// planner's barrier cannot hold.
pub const CONTACT_CLEARANCE: f64 = 5e-4;

/// How close two successive pushes of closing by force must come for the push to count as
/// found, m.
const FORCE_DEPTH_TOLERANCE: f64 = 1e-6;

impl GraspPlan {
    /// Plans the grasp and its start for the scene's distribution.
    pub fn new(scene: &Scene, spec: &GraspSpec) -> Result<Self, ExperimentError> {
        let hold_height = 0.5 * spec.gap - spec.half_height() - LINK_RADIUS;
        let (depth, grasp) = match spec.squeeze_force {
            None => (
                spec.squeeze,
                plan_at(
                    scene,
                    spec,
                    hold_height + spec.squeeze,
                    spec.squeeze,
                    "grasp",
                )?,
            ),
            Some(force) => close_by_force(scene, spec, hold_height, force)?,
        };
        let planned_stiffness = grasp
            .outcomes
            .iter()
            .filter_map(|o| match o.target {
                StiffnessTarget::Probe {
                    point, stiffness, ..
                } => Some(PlannedStiffness {
                    point,
                    target_n_per_m: stiffness,
                    achieved_n_per_m: o.achieved_probe,
                }),
                StiffnessTarget::Matrix { .. } => None,
            })
            .collect();
        let start_height = hold_height - spec.approach;
        let q_start = plan_at(scene, spec, start_height, 0.0, "grasp's start")?.q;
        Ok(GraspPlan {
            q_start,
            q_grasp: grasp.q,
            depth,
            planned_stiffness,
        })
    }
}

/// The plan holding the centre control point at height `y` with the scene's distribution.
/// Planned around the object: every spring link but the centre's (whose contact the main target
/// sets) outside its outline moved in by `depth` (0 at the start, the squeeze for the grasp) and
/// a clearance of [`CONTACT_CLEARANCE`]. Otherwise the spring part stays within the ceiling
/// offset of the centre's height: it closes on the object from below instead of folding through
/// it.
fn plan_at(
    scene: &Scene,
    spec: &GraspSpec,
    y: f64,
    depth: f64,
    what: &'static str,
) -> Result<Plan, ExperimentError> {
    let mech = &scene.mechanism;
    let limits = if spec.protocol.plan_around_object {
        PlannerLimits {
            obstacle: Some(Obstacle {
                exempt_link: Some(mech.control_points[spec.main_point.index()].link),
                ..spec.obstacle().inset(depth + CONTACT_CLEARANCE)
            }),
            ..scene.planner_limits
        }
    } else {
        PlannerLimits {
            ceiling: Some(y + spec.protocol.ceiling_offset),
            ..scene.planner_limits
        }
    };
    let req = PlanRequest {
        main_point: spec.main_point,
        main_target: Point::new(0.0, y),
        targets: spec.targets.clone(),
        tolerance: scene.tolerance,
    };
    Planner::new(mech, limits)
        .plan(&req)
        .map_err(|source| ExperimentError::Plan { what, source })
}

/// Closing by force: the push δ past first contact at which the model's centre point, loaded by
/// the squeeze `force` N along the squeeze axis, comes back to the face, the object giving N ×
/// its compliance: δ = d(δ) + c N, `d` the centre's deflection under N at the plan for δ.
/// Fixed-point iteration from the scene's squeeze (d changes little with δ), to
/// [`FORCE_DEPTH_TOLERANCE`]. The push and its plan.
fn close_by_force(
    scene: &Scene,
    spec: &GraspSpec,
    hold_height: f64,
    force: f64,
) -> Result<(f64, Plan), ExperimentError> {
    let mut depth = spec.squeeze;
    let mut grasp = plan_at(scene, spec, hold_height + depth, depth, "grasp")?;
    for _ in 0..MAX_FORCE_ITERATIONS {
        let next = centre_deflection(&scene.mechanism, spec.main_point, &grasp.q, force)?
            + spec.object_compliance() * force;
        if (next - depth).abs() < FORCE_DEPTH_TOLERANCE {
            return Ok((depth, grasp));
        }
        depth = next;
        grasp = plan_at(scene, spec, hold_height + depth, depth, "grasp")?;
    }
    Err(ExperimentError::Invalid(format!(
        "a squeeze of {force} N: no push past first contact found within {MAX_FORCE_ITERATIONS} iterations (last {:.3} mm); ask for less squeeze_force or close by position",
        1e3 * depth
    )))
}

/// What a grasp run measured, where the rig's observer could see it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct GraspMetrics {
    /// Whether both robots held the object at the end of the hold.
    pub held: bool,
    /// The largest load borne before the object slipped `slip_distance`, N: the pull's force,
    /// the shake's amplitude, the twist's torque over the object's half-height.
    pub grasp_margin_n: f64,
    /// Whether the load reached its maximum without slip (the margin is then a lower bound).
    pub margin_capped: bool,
    /// Slip of the object relative to the pads at the end of the disturbance, m.
    pub slip_m: f64,
    /// Total normal squeeze (sum of contact forces of the lower robot) at the end of the hold, N.
    pub squeeze_force_n: f64,
    /// The pull at which the object began to slide over the pads (its slip rate first above
    /// [`SLIDE_RATE`]), N; `None` if it never did. The margin is larger by what the pull grew
    /// while the object slid `slip_distance`.
    #[serde(default)]
    pub slide_onset_n: Option<f64>,
    /// The sum of the normal contact forces on the object (both robots) at the slide's onset, N.
    #[serde(default)]
    pub slip_normal_n: f64,
    /// How much of the pull the contact normals themselves bore there (their component against
    /// the pull: the geometric part of the hold, not friction), N.
    #[serde(default)]
    pub normal_resistance_n: f64,
    /// Coulomb's bound on the pull at the slide's onset: the pads' friction `μ · slip_normal_n`
    /// (μ the link–object pair's coefficient), the object's sliding friction on the table
    /// `μ_table m g` and `normal_resistance_n`, N. `None` where the object did not slide.
    #[serde(default)]
    pub coulomb_bound_n: Option<f64>,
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
    /// Per robot, its centre control point under the hold's contact forces, simulated against
    /// the model (`None` where it touched nothing, touched with an actuator link, or the model
    /// could not solve the loaded shape).
    #[serde(default)]
    pub centre_loads: Vec<Option<CentreLoad>>,
    /// Control ticks in which some servo was at its torque limit (the motors then give way).
    #[serde(default)]
    pub saturated_ticks: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Steps taken.
    pub steps: u64,
}

impl GraspMetrics {
    /// The pull at the slide's onset over Coulomb's bound there: at most 1 (`None` where the
    /// object did not slide, or the bound is not positive).
    pub fn coulomb_ratio(&self) -> Option<f64> {
        let (onset, bound) = (self.slide_onset_n?, self.coulomb_bound_n?);
        (bound > 0.0).then(|| onset / bound)
    }

    /// The centre point's simulated deflection under the hold's contacts over the model's, the
    /// robot furthest from 1 (`None` unless both robots' checks are defined).
    pub fn centre_deflection_ratio(&self) -> Option<f64> {
        let ratios: Option<Vec<f64>> = self
            .centre_loads
            .iter()
            .map(|c| c.and_then(|c| c.deflection_ratio()))
            .collect();
        let ratios = ratios.filter(|r| !r.is_empty())?;
        ratios
            .into_iter()
            .max_by(|a, b| (a - 1.0).abs().total_cmp(&(b - 1.0).abs()))
    }

    /// The centre's contact stiffness in the grasp (normal force over deflection) over the
    /// plan's `K₃` at the same actuator angles, averaged over the robots (`None` unless both are
    /// defined).
    pub fn centre_stiffness_ratio(&self) -> Option<f64> {
        let ratios: Option<Vec<f64>> = self
            .centre_loads
            .iter()
            .map(|c| {
                c.and_then(|c| Some(c.contact_stiffness_n_per_m()? / c.planned_stiffness_n_per_m))
            })
            .collect();
        let ratios = ratios.filter(|r| !r.is_empty())?;
        Some(ratios.iter().sum::<f64>() / ratios.len() as f64)
    }

    /// The margin over the hold's squeeze: above 2μ the grasp holds by more than friction of
    /// that squeeze can explain (`None` without a squeeze).
    pub fn margin_over_squeeze(&self) -> Option<f64> {
        (self.squeeze_force_n > 0.0).then(|| self.grasp_margin_n / self.squeeze_force_n)
    }
}

/// The slip rate of the object over the pads above which it counts as sliding, m/s: about
/// three times the creep the pads' compliance lets through while the pull grows (0.25-0.45 mm/s
/// in the bundled scenes).
pub const SLIDE_RATE: f64 = 1e-3;

/// What the pull measured on a rig that observes no contacts, through its pull actuator's load
/// cell and travel and the tracker's pads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PullMeasurement {
    /// The largest load the load cell read before the object slipped `slip_distance`
    /// relative to the pads, N.
    pub grasp_margin_n: f64,
    /// Whether the pull reached its maximum without slip (the margin is then a lower bound).
    pub margin_capped: bool,
    /// The object's slip relative to the pads at the end of the pull, m: the pulled point's
    /// travel against the pads' midpoint, as the tracker reads the pads.
    pub slip_m: f64,
}

/// A finished grasp run.
#[derive(Debug, Clone)]
pub struct GraspRun {
    /// The grasp plan's probe-stiffness targets and achieved values.
    pub planned_stiffness: Vec<PlannedStiffness>,
    /// The metrics; `None` on a rig without an observer.
    pub metrics: Option<GraspMetrics>,
    /// On a rig without an observer but with a pull actuator and a tracker: what its pull
    /// measured.
    pub pull: Option<PullMeasurement>,
    /// Time series, one row per sample period (empty without an observer).
    pub series: Vec<SeriesRow>,
    /// The scene at the end of the hold, where the rig has an observer.
    pub hold_snapshot: Option<Snapshot>,
    /// Control ticks run.
    pub ticks: u64,
    /// Time on the rig's clock at the end, s.
    pub time_s: f64,
}

/// Runs the grasp of `spec` on `rig` (both robots' joints, the lower robot's first) from
/// `plan`, recording to `rec`.
pub fn run_grasp(
    scene: &Scene,
    spec: &GraspSpec,
    plan: &GraspPlan,
    rig: &mut dyn RigPort,
    rec: &mut dyn Recorder,
) -> Result<GraspRun, ExperimentError> {
    let names: Vec<String> = ["lower", "upper"].map(String::from).to_vec();
    let both = |q: &[f64]| [q, q].concat();
    let mut d = Driver::start(
        rig,
        rec,
        scene,
        RunKind::Grasp,
        &names,
        Some(spec.main_point),
        both(&plan.q_start),
    )?;
    let result = phases::protocol(
        &mut d,
        &scene.mechanism,
        spec,
        plan,
        scene.simulation.link_friction,
    );
    let result = d.end(result);
    if let Ok(run) = &result {
        d.rec.finish(&Outcome::Grasp(run));
    }
    result
}
