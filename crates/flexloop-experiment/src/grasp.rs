//! The grasp protocol of the paper's experiment (Sec. 4): two prototypes facing each other close
//! on an object with a stiffness distribution, hold it, and a pull force ramped along a
//! direction measures how much the grasp bears before the object slips.
//!
//! Protocol: both robots plan (flexibility planner, the scene's distribution) a configuration
//! whose centre control point sits `squeeze` past the object's face, and a start configuration
//! `approach` further back ([`GraspPlan`]). On the rig they move to the start ([`Phase::Approach`],
//! skipped when already there), rest for `settle_time` ([`Phase::Settle`]), move their targets
//! linearly to the grasp over `close_time` ([`Phase::Close`]), hold for `hold_time`
//! ([`Phase::Hold`]), then a force on the object grows at `pull_rate` along `pull_direction`
//! until the object has slipped `slip_distance` relative to the pads (the midpoint of the two
//! centre control points) or the force has stayed at `pull_max` for `overshoot_time`
//! ([`Phase::Pull`]). With `pull_shake_hz` set the pull is a shake instead: the force swings
//! through ±its amplitude at that frequency while the amplitude ramps the same way, and the
//! margin is the amplitude borne. With `pull_twist` the pull is a torque about the object's
//! axis of the pull times the object's half-height, the slip the arc its faces turn through
//! against the pads, and the margin the pull (the torque over the half-height: the tangential
//! force at the two faces together, so that margin/squeeze compares with 2μ as for a pull). The pull needs the rig's pull actuator and the slip the observer's object
//! pose; without them the run ends after the hold.

use super::contact_load::{centre_load, deflection_under, CentreLoad};
use super::{Driver, Event, ExperimentError, Outcome, Phase, Recorder, RunKind, SeriesRow};
use flexloop_control::{Obstacle, Plan, PlanRequest, Planner, PlannerLimits, StiffnessTarget};
use flexloop_model::mechanism::{Point, LINK_RADIUS};
use flexloop_rig::{PointContact, RigPort, SensorKind, Snapshot};
use flexloop_scene::{GraspSpec, Scene};
use serde::{Deserialize, Serialize};

/// A stiffness target of the grasp plan and what the plan achieves (analytically, before contact).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct PlannedStiffness {
    /// Control point, counted from 1.
    pub point: usize,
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
    main: usize,
    q: &[f64],
    force: f64,
) -> Result<f64, ExperimentError> {
    let load = [flexloop_model::statics::PointLoad {
        point: main,
        force: Point::new(0.0, -force),
    }];
    Ok(deflection_under(mech, mech.control_points[main], q, &load)?.1)
}

/// The clearance a plan around the object keeps between the spring links and the outline
/// (moved in by the squeeze for the grasp), m: the centre link touches at exactly zero, which the
/// planner's barrier cannot hold.
pub const CONTACT_CLEARANCE: f64 = 5e-4;

impl GraspPlan {
    /// Plans the grasp and its start for the scene's distribution.
    pub fn new(scene: &Scene, spec: &GraspSpec) -> Result<Self, ExperimentError> {
        let mech = &scene.mechanism;
        let hold_height = 0.5 * spec.gap - spec.half_height() - LINK_RADIUS;
        // Planned around the object: every spring link but the centre's (whose contact the
        // main target sets) outside its outline moved in by `depth` (0 at the start, the
        // squeeze for the grasp) and a clearance of CONTACT_CLEARANCE.
        // Otherwise the spring part stays within the ceiling offset of the centre's height: it
        // closes on the object from below instead of folding through it.
        let plan_at = |y: f64, depth: f64, what: &'static str| -> Result<Plan, ExperimentError> {
            let limits = if spec.protocol.plan_around_object {
                PlannerLimits {
                    obstacle: Some(Obstacle {
                        exempt_link: Some(mech.control_points[spec.main_point].link),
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
            let planner = Planner::new(mech, limits);
            let req = PlanRequest {
                main_point: spec.main_point,
                main_target: Point::new(0.0, y),
                targets: spec.targets.clone(),
                tolerance: scene.tolerance,
            };
            planner
                .plan(&req)
                .map_err(|source| ExperimentError::Plan { what, source })
        };
        // Closing by force: the push δ past first contact at which the model's centre point,
        // loaded by the squeeze N along the squeeze axis, comes back to the face, the object
        // giving N × its compliance: δ = d(δ) + c N, `d` the centre's deflection under N at
        // the plan for δ. Fixed-point iteration from the scene's squeeze (d changes little
        // with δ); to 1 µm.
        let mut depth = spec.squeeze;
        let mut grasp = plan_at(hold_height + depth, depth, "grasp")?;
        if let Some(force) = spec.squeeze_force {
            let mut converged = false;
            for _ in 0..MAX_FORCE_ITERATIONS {
                let next = centre_deflection(mech, spec.main_point, &grasp.q, force)?
                    + spec.object_compliance() * force;
                if (next - depth).abs() < 1e-6 {
                    converged = true;
                    break;
                }
                depth = next;
                grasp = plan_at(hold_height + depth, depth, "grasp")?;
            }
            if !converged {
                return Err(ExperimentError::Invalid(format!(
                    "a squeeze of {force} N: no push past first contact found within {MAX_FORCE_ITERATIONS} iterations (last {:.3} mm); ask for less squeeze_force or close by position",
                    1e3 * depth
                )));
            }
        }
        let planned_stiffness = grasp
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
        let q_start = plan_at(hold_height - spec.approach, 0.0, "grasp's start")?.q;
        Ok(GraspPlan {
            q_start,
            q_grasp: grasp.q,
            depth,
            planned_stiffness,
        })
    }
}

/// What a grasp run measured, where the rig's observer could see it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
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

/// A finished grasp run.
#[derive(Debug, Clone)]
pub struct GraspRun {
    /// The grasp plan's probe-stiffness targets and achieved values.
    pub planned_stiffness: Vec<PlannedStiffness>,
    /// The metrics; `None` on a rig without an observer.
    pub metrics: Option<GraspMetrics>,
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
    let result = protocol(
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

fn protocol(
    d: &mut Driver<'_>,
    mechanism: &flexloop_model::mechanism::Mechanism,
    spec: &GraspSpec,
    plan: &GraspPlan,
    link_friction: f64,
) -> Result<GraspRun, ExperimentError> {
    let p = spec.protocol;
    let period = d.rig.period();
    let every = ((p.sample_period / period).round() as u64).max(1);
    let observed = d.rig.observer().is_some();
    let both = |q: &[f64]| [q, q].concat();
    let q_start = both(&plan.q_start);
    let q_grasp = both(&plan.q_grasp);
    let mut series = Vec::new();

    // The pads: the two robots' centre control points (lower, upper), where the rig tracks them.
    let main = spec.main_point;
    let pads = |d: &mut Driver<'_>| -> Result<Option<(Point, Point)>, ExperimentError> {
        let points = d.control_points(2)?;
        Ok((points.len() >= 2).then(|| (points[0][main], points[1][main])))
    };
    // The object's centre relative to the pads' midpoint.
    let relative = |d: &mut Driver<'_>| -> Result<Option<Point>, ExperimentError> {
        let center = d.rig.observer().and_then(|o| o.object_center());
        Ok(center
            .zip(pads(d)?)
            .map(|(c, (lower, upper))| c - 0.5 * (lower + upper)))
    };
    // The object's turn relative to the pads: its orientation less that of the line from the
    // lower pad to the upper one, rad.
    let turned = |d: &mut Driver<'_>| -> Result<Option<f64>, ExperimentError> {
        let angle = d.rig.observer().and_then(|o| o.object_angle());
        Ok(angle.zip(pads(d)?).map(|(a, (lower, upper))| {
            let across = upper - lower;
            a - across.y.atan2(across.x)
        }))
    };
    let record = |d: &mut Driver<'_>,
                  pull: f64,
                  slip: f64,
                  series: &mut Vec<SeriesRow>|
     -> Result<(), ExperimentError> {
        if d.ticks % every != 0 {
            return Ok(());
        }
        let row = d.rig.observer().map(|o| {
            let c = o.object_center().unwrap_or_else(Point::zeros);
            SeriesRow {
                time_s: d.rig.now(),
                phase: d.phase,
                pull_n: pull,
                object_x_m: c.x,
                object_y_m: c.y,
                slip_m: slip,
                lower_contact_n: o.contact_force(0),
                upper_contact_n: o.contact_force(1),
            }
        });
        d.sample(2, row.as_ref(), None)?;
        series.extend(row);
        Ok(())
    };

    // Approach: from wherever the rig is to the start, at a tenth of the drive's speed limit.
    d.enter(Phase::Approach);
    let from: Vec<f64> = d.state.joints.iter().map(|j| j.position).collect();
    let speed = 0.1
        * d.rig
            .joints()
            .iter()
            .map(|j| j.speed_limit)
            .fold(f64::INFINITY, f64::min);
    let far = from
        .iter()
        .zip(&q_start)
        .zip(d.rig.joints())
        .map(|((a, b), j)| ((a - b).abs() - 2.0 * j.resolution).max(0.0))
        .fold(0.0, f64::max);
    // The targets move linearly from `a` to `b` over `ticks` ticks.
    let ramp = |d: &mut Driver<'_>,
                a: &[f64],
                b: &[f64],
                ticks: u64,
                series: &mut Vec<SeriesRow>|
     -> Result<(), ExperimentError> {
        for i in 1..=ticks {
            let s = i as f64 / ticks as f64;
            d.command.targets = a.iter().zip(b).map(|(a, b)| a + s * (b - a)).collect();
            d.tick()?;
            record(d, 0.0, 0.0, series)?;
        }
        Ok(())
    };
    let approach_ticks = d.ticks_for(far / speed);
    ramp(d, &from, &q_start, approach_ticks, &mut series)?;
    d.command.targets.clone_from(&q_start);

    d.enter(Phase::Settle);
    for _ in 0..d.ticks_for(p.settle_time) {
        d.tick()?;
        record(d, 0.0, 0.0, &mut series)?;
    }
    d.enter(Phase::Close);
    let close_ticks = d.ticks_for(spec.close_time).max(1);
    ramp(d, &q_start, &q_grasp, close_ticks, &mut series)?;
    let before_hold = relative(d)?;
    d.enter(Phase::Hold);
    for _ in 0..d.ticks_for(spec.hold_time) {
        d.tick()?;
        record(d, 0.0, 0.0, &mut series)?;
    }
    let rel0 = relative(d)?;
    let Some(observer) = d.rig.observer().filter(|_| observed) else {
        d.rec.event(&Event::Skipped {
            time: d.rig.now(),
            phase: Phase::Pull,
            missing: SensorKind::Observer,
        });
        return Ok(GraspRun {
            planned_stiffness: plan.planned_stiffness.clone(),
            metrics: None,
            series,
            hold_snapshot: None,
            ticks: d.ticks,
            time_s: d.rig.now(),
        });
    };
    let threshold = p.contact_threshold;
    let hold_slip = match (rel0, before_hold) {
        (Some(a), Some(b)) => (a - b).norm(),
        _ => f64::INFINITY,
    };
    let contacts = observer.point_contacts();
    let hold_snapshot = observer.snapshot();
    // The centre points under the hold's contact forces, simulated against the model (a
    // loaded shape the model cannot solve leaves that robot's check undefined).
    let link_forces = observer.contacts();
    let centre_loads: Vec<Option<CentreLoad>> = hold_snapshot
        .robots
        .iter()
        .enumerate()
        .map(|(r, robot)| {
            centre_load(mechanism, spec.main_point, r, robot, &link_forces)
                .ok()
                .flatten()
        })
        .collect();
    let touching = [0, 1].map(|r| observer.contact_force(r) > threshold);
    let held = touching[0] && touching[1] && hold_slip < spec.slip_distance;
    let squeeze_force = observer.contact_force(0);
    let penetration = observer.deepest_penetration();
    let compression = match (
        observer.object_rest_extent(),
        observer.object_extent(Point::y()),
    ) {
        (Some(rest), Some(now)) => rest - now,
        _ => 0.0,
    };

    // Pull.
    let mut margin = 0.0;
    let mut capped = false;
    let mut slip = 0.0;
    let mut pull: f64 = 0.0;
    // (pull, normal force sum, the normals' resistance along the pull) where sliding set in.
    let mut onset: Option<(f64, f64, f64)> = None;
    let mut last_slip = 0.0;
    if held {
        if d.rig.pull().is_none() {
            d.rec.event(&Event::Skipped {
                time: d.rig.now(),
                phase: Phase::Pull,
                missing: SensorKind::Pull,
            });
        } else {
            d.enter(Phase::Pull);
            let rel0 = rel0.unwrap_or_else(Point::zeros);
            let overshoot = d.ticks_for(p.overshoot_time);
            let mut after_max = 0;
            let shake = spec.pull_shake_hz > 0.0;
            // A twist is a torque `pull × arm`; its slip is the arc the faces turn through
            // against the pads.
            let (twist, arm) = (spec.pull_twist, spec.half_height());
            let turn0 = if twist { turned(d)? } else { None };
            let mut pull_ticks = 0u64;
            loop {
                pull = (pull + spec.pull_rate * period).min(spec.pull_max);
                pull_ticks += 1;
                // A shake swings the pull through ±pull at pull_shake_hz.
                let wave = if shake {
                    let t = pull_ticks as f64 * period;
                    (2.0 * std::f64::consts::PI * spec.pull_shake_hz * t).sin()
                } else {
                    1.0
                };
                let f = spec.pull_direction * (pull * wave);
                let torque = pull * wave * arm;
                let phase = d.phase;
                if let Some(actuator) = d.rig.pull() {
                    if twist {
                        actuator.set_twist(torque)
                    } else {
                        actuator.set_pull(f)
                    }
                    .map_err(|source| ExperimentError::Rig { phase, source })?;
                }
                if twist {
                    d.twist = Some(torque);
                } else {
                    d.pull = Some(f);
                }
                d.tick()?;
                slip = if twist {
                    match (turned(d)?, turn0) {
                        (Some(a), Some(a0)) => {
                            flexloop_model::mechanism::wrap_angle(a - a0).abs() * arm
                        }
                        _ => f64::INFINITY,
                    }
                } else {
                    relative(d)?.map_or(f64::INFINITY, |r| (r - rel0).norm())
                };
                record(d, pull, slip, &mut series)?;
                if slip > spec.slip_distance {
                    break;
                }
                // Sliding sets in where the slip rate first exceeds SLIDE_RATE: Coulomb's bound
                // is checked there, with the contact forces of that tick.
                let rate = (slip - last_slip) / period;
                last_slip = slip;
                // (Under a shake the pads' own elastic swing moves the object faster than
                // that without any sliding: no onset is taken.)
                if onset.is_none() && !shake && !twist && rate > SLIDE_RATE {
                    if let Some(o) = d.rig.observer() {
                        let contacts = o.contacts();
                        let normal: f64 = contacts.iter().map(|c| c.force.norm()).sum();
                        let along: f64 = contacts
                            .iter()
                            .map(|c| c.force.dot(&spec.pull_direction))
                            .sum();
                        onset = Some((pull, normal, -along / spec.pull_direction.norm()));
                    }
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
            let phase = d.phase;
            if let Some(actuator) = d.rig.pull() {
                actuator
                    .set_pull(Point::zeros())
                    .and_then(|()| actuator.set_twist(0.0))
                    .map_err(|source| ExperimentError::Rig { phase, source })?;
            }
            d.pull = None;
            d.twist = None;
        }
    }
    let steps = d.rig.observer().map_or(d.ticks, |o| o.steps());
    // Coulomb: against the pull, friction at the pads gives at most μ N, the table μ_t m g,
    // and the contact normals what their tilt against the pull direction gives.
    let pair_friction = spec.object.friction().min(link_friction);
    let coulomb_bound = onset.map(|(_, normal, resistance)| {
        pair_friction * normal + spec.table_friction_force() + resistance
    });
    Ok(GraspRun {
        planned_stiffness: plan.planned_stiffness.clone(),
        metrics: Some(GraspMetrics {
            held,
            grasp_margin_n: margin,
            margin_capped: capped,
            slip_m: slip,
            squeeze_force_n: squeeze_force,
            slide_onset_n: onset.map(|o| o.0),
            slip_normal_n: onset.map_or(0.0, |o| o.1),
            normal_resistance_n: onset.map_or(0.0, |o| o.2),
            coulomb_bound_n: coulomb_bound,
            penetration_m: penetration,
            compression_m: compression,
            contact_points: contacts.iter().filter(|c| c.force_n > threshold).count(),
            touching: touching.iter().filter(|t| **t).count(),
            contacts,
            centre_loads,
            saturated_ticks: d.saturated_ticks,
            sim_time_s: d.rig.now(),
            steps,
        }),
        series,
        hold_snapshot: Some(hold_snapshot),
        ticks: d.ticks,
        time_s: d.rig.now(),
    })
}
