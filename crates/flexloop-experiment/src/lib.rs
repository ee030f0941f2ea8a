//! The experiments of the paper, written only against the rig port ([`flexloop_rig::RigPort`])
//! and its sensor ports: the grasp ([`grasp`]), the force-gauge probe ([`probe`]) and the
//! learning trials ([`learning`]). Each is a state machine over a [`Phase`], ticking at the
//! rig's control period; none knows whether the motors are a model, the simulation or the real
//! rig. What only a simulation can know comes through the rig's optional observer; without it
//! an experiment still runs, with fewer metrics.
//!
//! Everything an experiment does goes to a [`Recorder`]: every control tick (command and state),
//! every sample period (control points, a snapshot where there is one, the protocol's series),
//! phase changes and other events, and the outcome. The run log and the Rerun stream are
//! recorders; so is [`Recorders`], which passes everything to several.

pub mod contact_load;
pub mod grasp;
pub mod learning;
pub mod probe;
pub mod replay;

use flexloop_control::{ControlError, PlanError};
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_model::statics::StaticsError;
use flexloop_rig::{
    Backend, ClockKind, JointCommand, JointInfo, JointState, RigError, RigPort, SensorKind,
    Snapshot, Tick,
};
use flexloop_scene::Scene;
use serde::Serialize;
use thiserror::Error;

/// Where an experiment is.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Moving from wherever the rig is to the start configuration.
    Approach,
    /// Holding still until the robot rests.
    Settle,
    /// Closing on the object.
    Close,
    /// Holding the object.
    Hold,
    /// Pulling the object.
    Pull,
    /// Bringing the gauge onto the point.
    Engage,
    /// Reading the gauge with the stage at rest.
    Baseline,
    /// The first slow push that finds the travel.
    Search,
    /// Returning the stage.
    Return,
    /// Pushing to and holding a sample position.
    Sample,
    /// Moving to a trajectory point of a learning trial.
    Move,
    /// Finished.
    Done,
}

impl Phase {
    /// The phase's name, as logs write it.
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Approach => "approach",
            Phase::Settle => "settle",
            Phase::Close => "close",
            Phase::Hold => "hold",
            Phase::Pull => "pull",
            Phase::Engage => "engage",
            Phase::Baseline => "baseline",
            Phase::Search => "search",
            Phase::Return => "return",
            Phase::Sample => "sample",
            Phase::Move => "move",
            Phase::Done => "done",
        }
    }
}

impl std::fmt::Display for Phase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an experiment stopped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExperimentError {
    /// The rig refused or failed.
    #[error("{phase} phase: {source}")]
    Rig {
        /// Where the experiment was.
        phase: Phase,
        /// The rig's error.
        source: RigError,
    },
    /// A configuration could not be planned.
    #[error("cannot plan the {what}: {source}")]
    Plan {
        /// Which configuration.
        what: &'static str,
        /// The planner's error.
        source: PlanError,
    },
    /// The controller failed.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The model failed.
    #[error(transparent)]
    Statics(#[from] StaticsError),
    /// A sensor the experiment needs is absent.
    #[error("the {needed_for} needs a {sensor}, which this rig does not have")]
    NoSensor {
        /// The sensor.
        sensor: SensorKind,
        /// What needs it.
        needed_for: &'static str,
    },
    /// The motors cannot hold the command: a joint stayed at its torque limit.
    #[error("the motors cannot hold this command: joint {joint} was at its {limit:.3} N·m limit in {ticks} of the last {of} ticks of the settle; plan a shape that needs less torque")]
    TorqueLimit {
        /// The joint's name.
        joint: String,
        /// Its torque limit, N·m.
        limit: f64,
        /// Ticks at the limit.
        ticks: u64,
        /// Ticks looked at.
        of: u64,
    },
    /// The robot did not come to rest in time.
    #[error("the robot did not settle within {time:.2} s (largest link speed {speed:.3e} rad/s)")]
    NotSettled {
        /// Time waited, s.
        time: f64,
        /// Largest speed at the end, rad/s.
        speed: f64,
    },
    /// A request that cannot be carried out as given.
    #[error("{0}")]
    Invalid(String),
    /// A learning trial stopped at a point of its trajectory.
    #[error("at trial {trial}, trajectory point {point}: {error}")]
    AtPoint {
        /// Trial, from 0.
        trial: usize,
        /// Trajectory point, from 0.
        point: usize,
        /// Why.
        error: Box<ExperimentError>,
    },
}

/// Which experiment a run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    /// A grasp.
    Grasp,
    /// A probe measurement.
    Probe,
    /// Learning trials.
    Learning,
    /// A recorded run played back.
    Replay,
}

/// What a recorder learns when a run starts.
#[derive(Debug, Clone, Copy)]
pub struct RunInfo<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The experiment.
    pub kind: RunKind,
    /// What stands behind the port.
    pub backend: Backend,
    /// The rig's clock.
    pub clock: ClockKind,
    /// The rig's joints.
    pub joints: &'a [JointInfo],
    /// The robots' names, in the joints' order.
    pub robots: &'a [String],
    /// The control period, s.
    pub period: f64,
    /// The main control point, where the experiment holds one.
    pub main_point: Option<ControlPointId>,
}

/// One control tick.
#[derive(Debug, Clone, Copy)]
pub struct TickRecord<'a> {
    /// Ticks since activation.
    pub tick: u64,
    /// The phase.
    pub phase: Phase,
    /// The command written before the tick.
    pub command: &'a JointCommand,
    /// The pull set on the object for the tick, world frame, N (where the experiment pulls).
    pub pull: Option<Point>,
    /// The torque set about the object's axis for the tick, N·m (where the experiment twists).
    pub twist: Option<f64>,
    /// The state read after it.
    pub state: &'a JointState,
}

/// One row of a grasp's time series (every sample period).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct SeriesRow {
    /// Time, s.
    pub time_s: f64,
    /// Phase.
    pub phase: Phase,
    /// Pull force, N.
    pub pull_n: f64,
    /// Object centre, m.
    pub object_x_m: f64,
    /// Object centre, m.
    pub object_y_m: f64,
    /// Slip relative to the pads since the pull began, m.
    pub slip_m: f64,
    /// Contact force of the lower robot on the object, N.
    pub lower_contact_n: f64,
    /// Contact force of the upper robot on the object, N.
    pub upper_contact_n: f64,
}

/// What the gauge reads at one moment of a probe measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ProbeReading {
    /// Stage displacement along the push direction from where the point settled, m.
    pub stage_m: f64,
    /// Gauge force (pushing the point along `direction`), N.
    pub force_n: f64,
    /// Where the gauge's tip is, world frame, m.
    #[schemars(with = "[f64; 2]")]
    pub tip: Point,
    /// Push direction (unit).
    #[schemars(with = "[f64; 2]")]
    pub direction: Point,
    /// The control point's displacement along `direction` from where it settled, m.
    pub point_displacement_m: f64,
}

/// What an experiment records every sample period.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Ticks since activation.
    pub tick: u64,
    /// Time, s.
    pub time: f64,
    /// The phase.
    pub phase: Phase,
    /// The last state read.
    pub state: &'a JointState,
    /// Every robot's control points, world frame, m (from the tracker; empty without one).
    pub control_points: &'a [Vec<Point>],
    /// The whole scene, where the rig has an observer.
    pub snapshot: Option<&'a Snapshot>,
    /// A grasp's series row.
    pub grasp: Option<&'a SeriesRow>,
    /// A probe's gauge reading.
    pub probe: Option<&'a ProbeReading>,
}

/// Something that happened in a run.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Event {
    /// A new phase began.
    Phase {
        /// Time, s.
        time: f64,
        /// The phase.
        phase: Phase,
    },
    /// A joint reached its torque limit (reported when it begins).
    Saturation {
        /// Time, s.
        time: f64,
        /// The joint.
        joint: String,
    },
    /// A joint reported a fault.
    Fault {
        /// Time, s.
        time: f64,
        /// The joint.
        joint: String,
        /// The fault.
        #[schemars(with = "flexloop_rig::FaultKindSchema")]
        fault: flexloop_rig::FaultKind,
    },
    /// A part of the protocol was skipped.
    Skipped {
        /// Time, s.
        time: f64,
        /// The phase skipped.
        phase: Phase,
        /// The sensor it lacked.
        missing: SensorKind,
    },
    /// The run failed.
    Failed {
        /// Time, s.
        time: f64,
        /// The error.
        error: String,
    },
}

/// How a run ended.
#[derive(Debug, Clone, Copy)]
pub enum Outcome<'a> {
    /// A grasp with its metrics (where the rig could observe them).
    Grasp(&'a grasp::GraspRun),
    /// A probe measurement.
    Probe(&'a probe::ProbeMeasurement),
    /// A learning trial.
    Trial(&'a flexloop_control::TrialRecord),
}

/// Takes what an experiment records. Recording must not stop a run: a recorder that fails keeps
/// its error for its owner to report after the run.
pub trait Recorder {
    /// The run starts.
    fn start(&mut self, info: &RunInfo<'_>);
    /// One control tick.
    fn tick(&mut self, tick: &TickRecord<'_>);
    /// One sample period.
    fn sample(&mut self, sample: &Sample<'_>);
    /// An event.
    fn event(&mut self, event: &Event);
    /// The run ended.
    fn finish(&mut self, outcome: &Outcome<'_>);
}

/// A recorder that records nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoRecorder;

impl Recorder for NoRecorder {
    fn start(&mut self, _: &RunInfo<'_>) {}
    fn tick(&mut self, _: &TickRecord<'_>) {}
    fn sample(&mut self, _: &Sample<'_>) {}
    fn event(&mut self, _: &Event) {}
    fn finish(&mut self, _: &Outcome<'_>) {}
}

/// Several recorders at once.
#[derive(Default)]
pub struct Recorders<'a>(pub Vec<&'a mut dyn Recorder>);

impl Recorder for Recorders<'_> {
    fn start(&mut self, info: &RunInfo<'_>) {
        self.0.iter_mut().for_each(|r| r.start(info));
    }
    fn tick(&mut self, tick: &TickRecord<'_>) {
        self.0.iter_mut().for_each(|r| r.tick(tick));
    }
    fn sample(&mut self, sample: &Sample<'_>) {
        self.0.iter_mut().for_each(|r| r.sample(sample));
    }
    fn event(&mut self, event: &Event) {
        self.0.iter_mut().for_each(|r| r.event(event));
    }
    fn finish(&mut self, outcome: &Outcome<'_>) {
        self.0.iter_mut().for_each(|r| r.finish(outcome));
    }
}

/// The tick loop every experiment shares: it brings the rig up, writes the present command and
/// lets a period pass on every tick, reads the state back, and records all of it.
pub(crate) struct Driver<'a> {
    pub rig: &'a mut dyn RigPort,
    pub rec: &'a mut dyn Recorder,
    pub phase: Phase,
    pub ticks: u64,
    pub command: JointCommand,
    pub state: JointState,
    /// The pull on the object, when the experiment sets one.
    pub pull: Option<Point>,
    /// The twist on the object, N·m, when the experiment sets one.
    pub twist: Option<f64>,
    saturated: Vec<bool>,
    /// Ticks in which some joint was at its torque limit.
    pub(crate) saturated_ticks: u64,
}

impl<'a> Driver<'a> {
    /// Configures and activates the rig (where it is not yet), reads its state and tells the
    /// recorder the run starts. The first command holds `targets`.
    pub fn start(
        rig: &'a mut dyn RigPort,
        rec: &'a mut dyn Recorder,
        scene: &Scene,
        kind: RunKind,
        robots: &[String],
        main_point: Option<ControlPointId>,
        targets: Vec<f64>,
    ) -> Result<Self, ExperimentError> {
        let up = |e| ExperimentError::Rig {
            phase: Phase::Approach,
            source: e,
        };
        if rig.lifecycle() == flexloop_rig::Lifecycle::Unconfigured {
            rig.configure().map_err(up)?;
        }
        if rig.lifecycle() == flexloop_rig::Lifecycle::Inactive {
            rig.activate().map_err(up)?;
        }
        let state = rig.read().map_err(up)?;
        rec.start(&RunInfo {
            scene,
            kind,
            backend: rig.backend(),
            clock: rig.clock_kind(),
            joints: rig.joints(),
            robots,
            period: rig.period(),
            main_point,
        });
        let n = state.joints.len();
        Ok(Driver {
            rig,
            rec,
            phase: Phase::Approach,
            ticks: 0,
            command: JointCommand::positions(targets),
            state,
            pull: None,
            twist: None,
            saturated: vec![false; n],
            saturated_ticks: 0,
        })
    }

    /// Enters a phase.
    pub fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.rec.event(&Event::Phase {
            time: self.rig.now(),
            phase,
        });
    }

    /// One control tick: writes the command, lets a period pass, reads the state. While the
    /// rig's state is stale the command is held (written again each period) and the
    /// experiment does not advance: the tick returns once the rig answers again, or with the
    /// error that ends the run.
    pub fn tick(&mut self) -> Result<(), ExperimentError> {
        let phase = self.phase;
        let wrap = |source| ExperimentError::Rig { phase, source };
        loop {
            self.rig.write(&self.command).map_err(wrap)?;
            match self.rig.tick().map_err(wrap)? {
                Tick::Fresh => break,
                // The rig counts these (`BridgeStats::stale_periods`).
                Tick::Stale { .. } => {}
            }
        }
        self.state = self.rig.read().map_err(wrap)?;
        self.ticks += 1;
        self.rec.tick(&TickRecord {
            tick: self.ticks,
            phase: self.phase,
            command: &self.command,
            pull: self.pull,
            twist: self.twist,
            state: &self.state,
        });
        let time = self.rig.now();
        if self.state.joints.iter().any(|j| j.saturated) {
            self.saturated_ticks += 1;
        }
        for (i, j) in self.state.joints.iter().enumerate() {
            if j.saturated && !self.saturated[i] {
                self.rec.event(&Event::Saturation {
                    time,
                    joint: self.rig.joints()[i].name.clone(),
                });
            }
            self.saturated[i] = j.saturated;
            if let Some(fault) = j.fault {
                let joint = self.rig.joints()[i].name.clone();
                self.rec.event(&Event::Fault {
                    time,
                    joint: joint.clone(),
                    fault,
                });
                return Err(wrap(RigError::Fault { joint, kind: fault }));
            }
        }
        Ok(())
    }

    /// Every robot's control points from the tracker (empty without one).
    pub fn control_points(&mut self, robots: usize) -> Result<Vec<Vec<Point>>, ExperimentError> {
        let phase = self.phase;
        match self.rig.tracker() {
            Some(t) => (0..robots)
                .map(|r| {
                    t.control_points(r)
                        .map_err(|source| ExperimentError::Rig { phase, source })
                })
                .collect(),
            None => Ok(Vec::new()),
        }
    }

    /// Records a sample, with a snapshot where the rig has an observer.
    pub fn sample(
        &mut self,
        robots: usize,
        grasp: Option<&SeriesRow>,
        probe: Option<&ProbeReading>,
    ) -> Result<(), ExperimentError> {
        let points = self.control_points(robots)?;
        let snapshot = self.rig.observer().map(|o| o.snapshot());
        self.rec.sample(&Sample {
            tick: self.ticks,
            time: self.rig.now(),
            phase: self.phase,
            state: &self.state,
            control_points: &points,
            snapshot: snapshot.as_ref(),
            grasp,
            probe,
        });
        Ok(())
    }

    /// Ticks for `duration` seconds (rounded to whole ticks).
    pub fn ticks_for(&self, duration: f64) -> u64 {
        (duration / self.rig.period()).round() as u64
    }

    /// Ends the run: the rig is deactivated, the recorder told a failure if there was one.
    pub fn end<T>(&mut self, result: Result<T, ExperimentError>) -> Result<T, ExperimentError> {
        if let Err(e) = &result {
            self.rec.event(&Event::Failed {
                time: self.rig.now(),
                error: e.to_string(),
            });
        }
        if self.rig.lifecycle() == flexloop_rig::Lifecycle::Active {
            let _ = self.rig.deactivate();
        }
        self.phase = Phase::Done;
        result
    }
}
