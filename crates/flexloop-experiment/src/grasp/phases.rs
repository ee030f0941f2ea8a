//! The grasp protocol as its phases: approach, settle, close, hold, then the disturbance the
//! scene asks for (a pull, a shake or a twist: [`Disturbance`]). Each phase is a small method of
//! [`GraspRunState`], what they share; [`protocol`] runs them in order and gathers the metrics.

use super::{GraspMetrics, GraspPlan, GraspRun, PullMeasurement, SLIDE_RATE};
use crate::contact_load::{centre_load, CentreLoad};
use crate::{Driver, Event, ExperimentError, Phase, SeriesRow};
use flexloop_model::mechanism::{wrap_angle, Mechanism, Point};
use flexloop_rig::{PointContact, SensorKind, Snapshot};
use flexloop_scene::{Disturbance, GraspSpec};
use std::f64::consts::TAU;

/// The robots of a grasp: the lower one (its joints first on the rig), then the upper one.
const ROBOTS: usize = 2;

/// How many encoder resolutions a joint may be off the start and count as there: the approach
/// spends no time on it (a joint the servo holds still sits within a count or two).
const AT_START_RESOLUTIONS: f64 = 2.0;

/// What the phases of one grasp run share: the driver, the grasp, and the series so far.
struct GraspRunState<'r, 'd> {
    d: &'r mut Driver<'d>,
    spec: &'r GraspSpec,
    /// Control ticks per recorded sample.
    every: u64,
    series: Vec<SeriesRow>,
}

/// What the end of the hold showed the rig's observer.
struct HoldOutcome {
    held: bool,
    /// The lower robot's contact force sum, N.
    squeeze_force: f64,
    penetration: f64,
    compression: f64,
    contacts: Vec<PointContact>,
    centre_loads: Vec<Option<CentreLoad>>,
    /// How many robots touched the object.
    touching: usize,
    snapshot: Snapshot,
}

/// Where a pulled object began to slide over the pads.
#[derive(Debug, Clone, Copy)]
struct SlideOnset {
    /// The load then, N.
    load: f64,
    /// The sum of the contact normals on the object then, N.
    normal: f64,
    /// What the contact normals bore against the pull then, N.
    resistance: f64,
}

/// What the disturbance measured.
#[derive(Debug, Default)]
struct Disturbed {
    /// The largest load borne before the slip passed `slip_distance`, N.
    margin: f64,
    /// Whether the load reached its maximum and stayed there without the object slipping.
    capped: bool,
    /// The slip at the end, m.
    slip: f64,
    onset: Option<SlideOnset>,
}

/// What a disturbance sets on the rig's pull actuator for one tick.
#[derive(Debug, Clone, Copy)]
enum Setting {
    /// A force on the object, world frame, N.
    Force(Point),
    /// A torque about the object's axis, counter-clockwise, N·m.
    Torque(f64),
}

/// Runs the grasp's phases on `d` from `plan`; `link_friction` is the links' friction
/// coefficient, for Coulomb's bound.
pub(super) fn protocol(
    d: &mut Driver<'_>,
    mechanism: &Mechanism,
    spec: &GraspSpec,
    plan: &GraspPlan,
    link_friction: f64,
) -> Result<GraspRun, ExperimentError> {
    let every = ((spec.protocol.sample_period / d.rig.period()).round() as u64).max(1);
    let mut run = GraspRunState {
        d,
        spec,
        every,
        series: Vec::new(),
    };
    let both = |q: &[f64]| [q, q].concat();
    let (q_start, q_grasp) = (both(&plan.q_start), both(&plan.q_grasp));
    run.approach(&q_start)?;
    run.settle()?;
    run.close(&q_start, &q_grasp)?;
    let (before_hold, after_hold) = run.hold()?;
    let Some(hold) = run.assess_hold(mechanism, before_hold, after_hold) else {
        let pulled = run.pull_unobserved()?;
        return Ok(run.finish(plan, None, pulled));
    };
    let disturbed = if hold.held {
        run.disturb(after_hold.unwrap_or_else(Point::zeros))?
    } else {
        Disturbed::default()
    };
    let metrics = run.metrics(&hold, &disturbed, link_friction);
    Ok(run.finish(plan, Some((metrics, hold.snapshot)), None))
}

impl GraspRunState<'_, '_> {
    /// Approach: from wherever the rig is to the start, at the protocol's
    /// `approach_speed_share` of the slowest joint's speed limit (no time where it is already
    /// there).
    fn approach(&mut self, q_start: &[f64]) -> Result<(), ExperimentError> {
        self.d.enter(Phase::Approach);
        let from: Vec<f64> = self.d.state.positions();
        let joints = self.d.rig.joints();
        let speed = self.spec.protocol.approach_speed_share
            * joints
                .iter()
                .map(|j| j.speed_limit)
                .fold(f64::INFINITY, f64::min);
        let far = from
            .iter()
            .zip(q_start)
            .zip(joints)
            .map(|((a, b), j)| ((a - b).abs() - AT_START_RESOLUTIONS * j.resolution).max(0.0))
            .fold(0.0, f64::max);
        let ticks = self.d.ticks_for(far / speed);
        self.ramp(&from, q_start, ticks)?;
        self.d.command.targets = q_start.to_vec();
        Ok(())
    }

    /// Settle: rest at the start for the protocol's `settle_time`.
    fn settle(&mut self) -> Result<(), ExperimentError> {
        self.d.enter(Phase::Settle);
        let ticks = self.d.ticks_for(self.spec.protocol.settle_time);
        self.rest(ticks)
    }

    /// Close: the targets move linearly from the start to the grasp over `close_time`.
    fn close(&mut self, q_start: &[f64], q_grasp: &[f64]) -> Result<(), ExperimentError> {
        self.d.enter(Phase::Close);
        let ticks = self.d.ticks_for(self.spec.close_time).max(1);
        self.ramp(q_start, q_grasp, ticks)
    }

    /// Hold: rest at the grasp for `hold_time`. Returns the object's place relative to the pads
    /// as the hold began and as it ended (where the rig can tell).
    fn hold(&mut self) -> Result<(Option<Point>, Option<Point>), ExperimentError> {
        let before = self.relative()?;
        self.d.enter(Phase::Hold);
        let ticks = self.d.ticks_for(self.spec.hold_time);
        self.rest(ticks)?;
        Ok((before, self.relative()?))
    }

    /// What the end of the hold shows: whether both robots touch the object and it stayed put
    /// (`held`), the squeeze, the contacts, and each centre point under the contact forces
    /// against the model. `None` on a rig without an observer (the disturbance is then skipped,
    /// and recorded so).
    fn assess_hold(
        &mut self,
        mechanism: &Mechanism,
        before: Option<Point>,
        after: Option<Point>,
    ) -> Option<HoldOutcome> {
        // Where the rig can still pull and tell the slip, the pull runs without the observer.
        let pulls_unobserved = self.pulls_unobserved();
        let Some(observer) = self.d.rig.observer() else {
            if pulls_unobserved {
                return None;
            }
            self.d.rec.event(&Event::Skipped {
                time: self.d.rig.now(),
                phase: Phase::Pull,
                missing: SensorKind::Observer,
            });
            return None;
        };
        let spec = self.spec;
        let threshold = spec.protocol.contact_threshold;
        let hold_slip = match (after, before) {
            (Some(a), Some(b)) => (a - b).norm(),
            _ => f64::INFINITY,
        };
        let snapshot = observer.snapshot();
        // A loaded shape the model cannot solve leaves that robot's check undefined.
        let link_forces = observer.contacts();
        let centre_loads = snapshot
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
        let compression = match (
            observer.object_rest_extent(),
            observer.object_extent(Point::y()),
        ) {
            (Some(rest), Some(now)) => rest - now,
            _ => 0.0,
        };
        Some(HoldOutcome {
            held: touching[0] && touching[1] && hold_slip < spec.slip_distance,
            squeeze_force: observer.contact_force(0),
            penetration: observer.deepest_penetration(),
            compression,
            contacts: observer.point_contacts(),
            centre_loads,
            touching: touching.iter().filter(|t| **t).count(),
            snapshot,
        })
    }

    /// The disturbance: its load grows at `load_rate` up to `load_max` until the object has
    /// slipped `slip_distance` from `rel0` (its place relative to the pads at the end of the
    /// hold) or the load has stayed at its maximum for `overshoot_time`. Skipped, and recorded
    /// so, on a rig without a pull actuator.
    fn disturb(&mut self, rel0: Point) -> Result<Disturbed, ExperimentError> {
        if self.d.rig.pull().is_none() {
            self.d.rec.event(&Event::Skipped {
                time: self.d.rig.now(),
                phase: Phase::Pull,
                missing: SensorKind::Pull,
            });
            return Ok(Disturbed::default());
        }
        self.d.enter(Phase::Pull);
        let spec = self.spec;
        let period = self.d.rig.period();
        let overshoot = self.d.ticks_for(spec.protocol.overshoot_time);
        let turn0 = match spec.disturbance {
            Disturbance::Twist => self.turned()?,
            Disturbance::Pull { .. } | Disturbance::Shake { .. } => None,
        };
        let mut out = Disturbed::default();
        let (mut load, mut last_slip): (f64, f64) = (0.0, 0.0);
        let (mut ticks, mut after_max) = (0u64, 0u64);
        loop {
            load = (load + spec.load_rate * period).min(spec.load_max);
            ticks += 1;
            self.apply(load, ticks as f64 * period)?;
            self.d.tick()?;
            out.slip = self.slip(rel0, turn0)?;
            self.record(load, out.slip)?;
            if out.slip > spec.slip_distance {
                break;
            }
            // Sliding sets in where the slip rate first exceeds SLIDE_RATE: Coulomb's bound is
            // checked there, with the contact forces of that tick. Under a shake or a twist the
            // pads' own elastic swing moves the object faster than that without any sliding:
            // no onset is taken.
            let rate = (out.slip - last_slip) / period;
            last_slip = out.slip;
            if let (None, Disturbance::Pull { direction }) = (out.onset, spec.disturbance) {
                if rate > SLIDE_RATE {
                    out.onset = self.slide_onset(load, direction);
                }
            }
            out.margin = load;
            if load >= spec.load_max {
                after_max += 1;
                if after_max > overshoot {
                    out.capped = true;
                    break;
                }
            }
        }
        self.release()?;
        Ok(out)
    }

    /// Sets the disturbance's load of `load` N, `t` s after it began, on the rig's pull
    /// actuator, and on the driver, which logs it with the tick.
    fn apply(&mut self, load: f64, t: f64) -> Result<(), ExperimentError> {
        let setting = match self.spec.disturbance {
            Disturbance::Pull { direction } => Setting::Force(direction * load),
            Disturbance::Shake { direction, hz } => {
                Setting::Force(direction * (load * (TAU * hz * t).sin()))
            }
            Disturbance::Twist => Setting::Torque(self.spec.twist_torque(load)),
        };
        let phase = self.d.phase;
        let wrap = |source| ExperimentError::Rig { phase, source };
        match setting {
            Setting::Force(force) => {
                if let Some(actuator) = self.d.rig.pull() {
                    actuator.set_pull(force).map_err(wrap)?;
                }
                self.d.pull = Some(force);
            }
            Setting::Torque(torque) => {
                if let Some(actuator) = self.d.rig.pull() {
                    actuator.set_twist(torque).map_err(wrap)?;
                }
                self.d.twist = Some(torque);
            }
        }
        Ok(())
    }

    /// Takes the disturbance off the object.
    fn release(&mut self) -> Result<(), ExperimentError> {
        let phase = self.d.phase;
        if let Some(actuator) = self.d.rig.pull() {
            actuator
                .set_pull(Point::zeros())
                .and_then(|()| actuator.set_twist(0.0))
                .map_err(|source| ExperimentError::Rig { phase, source })?;
        }
        self.d.pull = None;
        self.d.twist = None;
        Ok(())
    }

    /// The object's slip against the pads since the disturbance began, m: for a twist the arc
    /// its faces have turned through from `turn0`, otherwise its centre's move from `rel0`
    /// relative to the pads; infinite where the rig cannot tell.
    fn slip(&mut self, rel0: Point, turn0: Option<f64>) -> Result<f64, ExperimentError> {
        Ok(match self.spec.disturbance {
            Disturbance::Twist => match (self.turned()?, turn0) {
                (Some(a), Some(a0)) => wrap_angle(a - a0).abs() * self.spec.half_height(),
                _ => f64::INFINITY,
            },
            Disturbance::Pull { .. } | Disturbance::Shake { .. } => self
                .relative()?
                .map_or(f64::INFINITY, |r| (r - rel0).norm()),
        })
    }

    /// The contact forces at a pull of `load` N along `direction` where the object begins to
    /// slide (`None` without an observer).
    fn slide_onset(&self, load: f64, direction: Point) -> Option<SlideOnset> {
        let contacts = self.d.rig.observer()?.contacts();
        let normal: f64 = contacts.iter().map(|c| c.force.norm()).sum();
        let along: f64 = contacts.iter().map(|c| c.force.dot(&direction)).sum();
        Some(SlideOnset {
            load,
            normal,
            resistance: -along / direction.norm(),
        })
    }

    /// Rests for `ticks` ticks, recording.
    fn rest(&mut self, ticks: u64) -> Result<(), ExperimentError> {
        for _ in 0..ticks {
            self.d.tick()?;
            self.record(0.0, 0.0)?;
        }
        Ok(())
    }

    /// Moves the targets linearly from `a` to `b` over `ticks` ticks, recording.
    fn ramp(&mut self, a: &[f64], b: &[f64], ticks: u64) -> Result<(), ExperimentError> {
        for i in 1..=ticks {
            let s = i as f64 / ticks as f64;
            self.d.command.targets = a.iter().zip(b).map(|(a, b)| a + s * (b - a)).collect();
            self.d.tick()?;
            self.record(0.0, 0.0)?;
        }
        Ok(())
    }

    /// Every sample period: the series row (with the disturbance's `load` and the `slip`) and
    /// the sample, where the rig has an observer; the sample alone otherwise.
    fn record(&mut self, load: f64, slip: f64) -> Result<(), ExperimentError> {
        let d = &mut *self.d;
        if d.ticks % self.every != 0 {
            return Ok(());
        }
        let row = d.rig.observer().map(|o| {
            let c = o.object_center().unwrap_or_else(Point::zeros);
            SeriesRow {
                time_s: d.rig.now(),
                phase: d.phase,
                pull_n: load,
                object_x_m: c.x,
                object_y_m: c.y,
                slip_m: slip,
                lower_contact_n: o.contact_force(0),
                upper_contact_n: o.contact_force(1),
            }
        });
        d.sample(ROBOTS, row.as_ref(), None)?;
        self.series.extend(row);
        Ok(())
    }

    /// The pads: the two robots' main control points (lower, upper), where the rig tracks them.
    fn pads(&mut self) -> Result<Option<(Point, Point)>, ExperimentError> {
        let main = self.spec.main_point;
        let points = self.d.control_points(ROBOTS)?;
        Ok((points.len() >= ROBOTS).then(|| (points[0][main.index()], points[1][main.index()])))
    }

    /// The object's centre relative to the pads' midpoint.
    fn relative(&mut self) -> Result<Option<Point>, ExperimentError> {
        let center = self.d.rig.observer().and_then(|o| o.object_center());
        Ok(center
            .zip(self.pads()?)
            .map(|(c, (lower, upper))| c - 0.5 * (lower + upper)))
    }

    /// The object's turn relative to the pads: its orientation less that of the line from the
    /// lower pad to the upper one, rad.
    fn turned(&mut self) -> Result<Option<f64>, ExperimentError> {
        let angle = self.d.rig.observer().and_then(|o| o.object_angle());
        Ok(angle.zip(self.pads()?).map(|(a, (lower, upper))| {
            let across = upper - lower;
            a - across.y.atan2(across.x)
        }))
    }

    /// The grasp's metrics from the hold and the disturbance.
    fn metrics(&self, hold: &HoldOutcome, dist: &Disturbed, link_friction: f64) -> GraspMetrics {
        let spec = self.spec;
        // Coulomb: against the pull, friction at the pads gives at most μ N, the table
        // μ_t m g, and the contact normals what their tilt against the pull direction gives.
        let pair_friction = spec.object.friction().min(link_friction);
        let onset = dist.onset;
        let threshold = spec.protocol.contact_threshold;
        GraspMetrics {
            held: hold.held,
            grasp_margin_n: dist.margin,
            margin_capped: dist.capped,
            slip_m: dist.slip,
            squeeze_force_n: hold.squeeze_force,
            slide_onset_n: onset.map(|o| o.load),
            slip_normal_n: onset.map_or(0.0, |o| o.normal),
            normal_resistance_n: onset.map_or(0.0, |o| o.resistance),
            coulomb_bound_n: onset
                .map(|o| pair_friction * o.normal + spec.table_friction_force() + o.resistance),
            penetration_m: hold.penetration,
            compression_m: hold.compression,
            contact_points: hold
                .contacts
                .iter()
                .filter(|c| c.force_n > threshold)
                .count(),
            touching: hold.touching,
            contacts: hold.contacts.clone(),
            centre_loads: hold.centre_loads.clone(),
            saturated_ticks: self.d.saturated_ticks,
            sim_time_s: self.d.rig.now(),
            steps: self.d.rig.observer().map_or(self.d.ticks, |o| o.steps()),
        }
    }

    /// The pull on a rig without an observer, where it has a pull actuator and a tracker: the
    /// load grows at `load_rate` up to `load_max` until the object has slipped `slip_distance`
    /// relative to the pads (the pulled point's travel, as the actuator tells it, against the
    /// tracked pads' midpoint) or the load has stayed at its maximum for `overshoot_time`; the
    /// margin is the largest load the load cell read before. `None` (the pull skipped, and
    /// recorded so) where the rig lacks either, or the disturbance is not a pull.
    fn pull_unobserved(&mut self) -> Result<Option<PullMeasurement>, ExperimentError> {
        let Disturbance::Pull { direction } = self.spec.disturbance else {
            return Ok(None);
        };
        if !self.pulls_unobserved() {
            return Ok(None);
        }
        self.d.enter(Phase::Pull);
        let spec = self.spec;
        let period = self.d.rig.period();
        let overshoot = self.d.ticks_for(spec.protocol.overshoot_time);
        let rel0 = self.pulled_relative(direction)?;
        let mut out = PullMeasurement {
            grasp_margin_n: 0.0,
            margin_capped: false,
            slip_m: 0.0,
        };
        let (mut load, mut ticks, mut after_max) = (0.0f64, 0u64, 0u64);
        loop {
            load = (load + spec.load_rate * period).min(spec.load_max);
            ticks += 1;
            self.apply(load, ticks as f64 * period)?;
            self.d.tick()?;
            out.slip_m = rel0
                .zip(self.pulled_relative(direction)?)
                .map_or(f64::INFINITY, |(a, b)| (b - a).norm());
            self.record(load, out.slip_m)?;
            if out.slip_m > spec.slip_distance {
                break;
            }
            out.grasp_margin_n = out.grasp_margin_n.max(self.load_cell()?);
            if load >= spec.load_max {
                after_max += 1;
                if after_max > overshoot {
                    out.margin_capped = true;
                    break;
                }
            }
        }
        self.release()?;
        Ok(Some(out))
    }

    /// Whether the grasp pulls without an observer: its disturbance is a pull, and the rig
    /// tracks the pads and has a pull actuator that tells its travel.
    fn pulls_unobserved(&mut self) -> bool {
        matches!(self.spec.disturbance, Disturbance::Pull { .. })
            && self.d.rig.tracker().is_some()
            && self
                .d
                .rig
                .pull()
                .is_some_and(|p| matches!(p.travel(), Ok(Some(_))))
    }

    /// The pulled point relative to the pads' midpoint, where the pull actuator tells its
    /// travel along `direction` and the tracker the pads.
    fn pulled_relative(&mut self, direction: Point) -> Result<Option<Point>, ExperimentError> {
        let phase = self.d.phase;
        let travel = match self.d.rig.pull() {
            Some(p) => p
                .travel()
                .map_err(|source| ExperimentError::Rig { phase, source })?,
            None => None,
        };
        let Some(travel) = travel else {
            return Ok(None);
        };
        Ok(self
            .pads()?
            .map(|(lower, upper)| direction * travel - 0.5 * (lower + upper)))
    }

    /// The pull actuator's load cell, N.
    fn load_cell(&mut self) -> Result<f64, ExperimentError> {
        let phase = self.d.phase;
        match self.d.rig.pull() {
            Some(p) => p
                .load()
                .map_err(|source| ExperimentError::Rig { phase, source }),
            None => Err(ExperimentError::NoSensor {
                sensor: SensorKind::Pull,
                needed_for: "grasp's pull",
            }),
        }
    }

    /// The finished run, with its metrics and the hold's snapshot where the rig observed them,
    /// or what the pull measured where it did not.
    fn finish(
        self,
        plan: &GraspPlan,
        observed: Option<(GraspMetrics, Snapshot)>,
        pull: Option<PullMeasurement>,
    ) -> GraspRun {
        let (metrics, hold_snapshot) = observed.unzip();
        GraspRun {
            planned_stiffness: plan.planned_stiffness.clone(),
            metrics,
            pull,
            series: self.series,
            hold_snapshot,
            ticks: self.d.ticks,
            time_s: self.d.rig.now(),
        }
    }
}
