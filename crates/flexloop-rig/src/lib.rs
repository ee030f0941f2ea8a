//! The rig port: the one interface through which every experiment drives actuators, whether
//! they are a quasi-static model ([`ModelRig`]), the rapier simulation (`sim::SimRig`) or the
//! real rig behind a bridge. It follows ros2_control's hardware components: a lifecycle
//! (configure → activate ⇄ deactivate → shut down, and a latching emergency stop), commands
//! refused unless active, `write` of a joint command and `read` of a joint state, per joint by
//! the scene's names. Optional sensors (a main-point tracker, a force gauge, a pull actuator with
//! its load cell) are ports of their own; what only a simulation can know (object pose,
//! contacts, spring angles) comes through an optional [`WorldObserver`].
//!
//! Time is a [`Clock`] the experiment reads: simulation time for the simulated rig, a monotonic
//! clock on hardware. [`RigPort::tick`] lets one control period pass.

pub mod bridge;
pub mod conformance;
mod lifecycle;
mod model;
pub mod observe;
pub mod realtime;
pub use flexloop_rig_protocol as protocol;
pub mod transport;

pub use bridge::{
    BridgeSettings, BridgeStats, RigBridge, DEFAULT_GAUGE_STIFFNESS, DEFAULT_LOAD_CELL_STIFFNESS,
    DEFAULT_MISSED_REPLY_BUDGET, DEFAULT_PULL_GAIN,
};
pub use lifecycle::{Lifecycle, LifecycleState};
pub use model::ModelRig;
pub use observe::{
    ContactForce, ObjectSnapshot, PointContact, RobotSnapshot, Snapshot, WorldObserver,
};
pub use transport::RigAddress;

use flexloop_model::mechanism::{ControlPointId, DriveModel, Mechanism, Point};
use flexloop_model::statics::StaticsError;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Which clock a rig's times are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockKind {
    /// Simulated time: advances only when the rig ticks.
    Simulation,
    /// A monotonic (steady) clock of the host, from the rig's activation.
    Monotonic,
}

/// The time an experiment reads.
pub trait Clock {
    /// Seconds since the clock's start.
    fn now(&self) -> f64;
    /// Which clock this is.
    fn clock_kind(&self) -> ClockKind;
}

/// A monotonic clock from when it was made.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    start: std::time::Instant,
}

impl Default for MonotonicClock {
    fn default() -> Self {
        MonotonicClock {
            start: std::time::Instant::now(),
        }
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn clock_kind(&self) -> ClockKind {
        ClockKind::Monotonic
    }
}

/// What stands behind a rig port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// The quasi-static mechanism model.
    Model,
    /// The rapier simulation.
    Sim,
    /// A real rig, through a bridge.
    Rig,
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Backend::Model => "model",
            Backend::Sim => "sim",
            Backend::Rig => "rig",
        })
    }
}

/// One actuated joint as the rig declares it: its scene name and limits (the run log's
/// `joint_limits` records it as it is).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct JointInfo {
    /// Name, e.g. `L1`, or `lower/L1` when a rig has several robots.
    pub name: String,
    /// Lowest commandable angle, rad.
    pub min: f64,
    /// Highest commandable angle, rad.
    pub max: f64,
    /// Joint torque limit of the drive, N·m.
    pub torque_limit: f64,
    /// Joint speed limit of the drive, rad/s.
    pub speed_limit: f64,
    /// Encoder resolution, rad per count.
    pub resolution: f64,
}

/// The joints of `robots` robots of one mechanism: names prefixed by the robot's name when
/// there are several.
pub fn joints_of(mechanism: &Mechanism, drive: &DriveModel, robots: &[String]) -> Vec<JointInfo> {
    let names = mechanism.actuated_joint_names();
    let limits: Vec<(f64, f64)> = mechanism
        .left
        .limits()
        .chain(mechanism.right.limits())
        .collect();
    let mut out = Vec::new();
    for robot in robots {
        for (name, &(min, max)) in names.iter().zip(&limits) {
            out.push(JointInfo {
                name: if robots.len() == 1 {
                    name.clone()
                } else {
                    format!("{robot}/{name}")
                },
                min,
                max,
                torque_limit: drive.joint_torque_limit(),
                speed_limit: drive.joint_speed_limit(),
                resolution: drive.joint_resolution(),
            });
        }
    }
    out
}

/// A command to every joint, in the order of [`RigPort::joints`].
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct JointCommand {
    /// Position targets, rad.
    pub targets: Vec<f64>,
    /// Velocity feed-forward, rad/s (none: zero).
    pub velocities: Option<Vec<f64>>,
    /// Torque feed-forward, N·m (none: zero).
    pub torques: Option<Vec<f64>>,
}

impl JointCommand {
    /// Position targets alone.
    pub fn positions(targets: Vec<f64>) -> Self {
        JointCommand {
            targets,
            velocities: None,
            torques: None,
        }
    }
}

/// A fault a joint reports (the wire protocol defines it, so the rig and the host share it).
pub use flexloop_rig_protocol::FaultKind;

/// [`FaultKind`]'s JSON Schema, for the run log's channels (`#[schemars(with =
/// "FaultKindSchema")]`): the protocol crate, `no_std` and allocation-free for the firmware,
/// derives none, so the host states it here — a string, one of the names serde writes.
pub struct FaultKindSchema;

impl FaultKindSchema {
    /// Every fault kind, in the wire codes' order.
    pub const ALL: [FaultKind; 4] = [
        FaultKind::Stall,
        FaultKind::Stuck,
        FaultKind::OverTorque,
        FaultKind::Encoder,
    ];

    /// The name a log writes for `f` (serde's `snake_case`; `tests/log_schema.rs` checks the
    /// two agree). The match is exhaustive, so a new fault kind does not compile until it is
    /// named here and added to [`ALL`](Self::ALL).
    pub fn name(f: FaultKind) -> &'static str {
        match f {
            FaultKind::Stall => "stall",
            FaultKind::Stuck => "stuck",
            FaultKind::OverTorque => "over_torque",
            FaultKind::Encoder => "encoder",
        }
    }
}

impl schemars::JsonSchema for FaultKindSchema {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "FaultKind".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let names: Vec<&str> = Self::ALL.iter().map(|&f| Self::name(f)).collect();
        schemars::json_schema!({
            "description": "A fault a joint reports.",
            "type": "string",
            "enum": names,
        })
    }
}

/// One joint's reading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointReading {
    /// The target the rig is holding, rad.
    pub target: f64,
    /// Encoder position, rad (quantised as read).
    pub position: f64,
    /// Velocity, rad/s.
    pub velocity: f64,
    /// Effort: the motor's joint torque, N·m.
    pub effort: f64,
    /// Whether the motor was at its torque limit.
    pub saturated: bool,
    /// A fault, if the joint reports one.
    pub fault: Option<FaultKind>,
}

/// The rig's state as read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointState {
    /// Sequence number of the reading, from 0 at activation.
    pub seq: u64,
    /// When the host read it, on the experiment's clock, s.
    pub host_time: f64,
    /// When the rig measured it, on the rig's own clock, s.
    pub rig_time: f64,
    /// Per joint, in the order of [`RigPort::joints`].
    pub joints: Vec<JointReading>,
}

impl JointState {
    /// Every joint's measured angle, rad, in the order of [`RigPort::joints`].
    pub fn positions(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.position).collect()
    }
}

/// Which of a joint's limits a command broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitKind {
    /// Below the joint's lowest angle.
    Min,
    /// Above the joint's highest angle.
    Max,
    /// Faster than the drive's speed limit.
    Speed,
    /// More torque than the drive gives.
    Torque,
}

impl LimitKind {
    /// The unit of the limit's values.
    pub fn unit(&self) -> &'static str {
        match self {
            LimitKind::Min | LimitKind::Max => "rad",
            LimitKind::Speed => "rad/s",
            LimitKind::Torque => "N·m",
        }
    }
}

impl std::fmt::Display for LimitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LimitKind::Min => "lower limit",
            LimitKind::Max => "upper limit",
            LimitKind::Speed => "speed limit",
            LimitKind::Torque => "torque limit",
        })
    }
}

/// A sensor a rig may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    /// A tracker of the control points' positions.
    Tracker,
    /// The force gauge of the probe.
    ForceGauge,
    /// The pull actuator and its load cell.
    Pull,
    /// The simulation's observer of the world.
    Observer,
}

impl std::fmt::Display for SensorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SensorKind::Tracker => "control-point tracker",
            SensorKind::ForceGauge => "force gauge",
            SensorKind::Pull => "pull actuator",
            SensorKind::Observer => "world observer",
        })
    }
}

/// Why a rig refused or failed a request. No simulator or transport type leaks through it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RigError {
    /// The request needs another lifecycle state.
    #[error("cannot {action} while the rig is {state}; {fix}", fix = state.fix())]
    WrongState {
        /// What was asked.
        action: &'static str,
        /// The state the rig is in.
        state: Lifecycle,
    },
    /// A command lists the wrong number of joints.
    #[error("the command lists {got} joints but the rig has {expected}")]
    JointCount {
        /// Joints of the rig.
        expected: usize,
        /// Joints in the command.
        got: usize,
    },
    /// A command breaks a joint's limit; nothing was sent.
    #[error("joint {joint}: {value:.5} {unit} is beyond its {limit} of {bound:.5} {unit}; nothing was sent", unit = limit.unit())]
    Limit {
        /// The joint's name.
        joint: String,
        /// Which limit.
        limit: LimitKind,
        /// The commanded value (rad, rad/s or N·m).
        value: f64,
        /// The limit's value.
        bound: f64,
    },
    /// A command that is not a finite number; nothing was sent.
    #[error("joint {joint}: the command is not a finite number; nothing was sent")]
    NotFinite {
        /// The joint's name.
        joint: String,
    },
    /// A joint reports a fault.
    #[error("joint {joint} reports a fault: {kind}")]
    Fault {
        /// The joint's name.
        joint: String,
        /// What kind.
        kind: FaultKind,
    },
    /// The rig did not answer in time.
    #[error("the rig did not answer within {waited_s:.3} s")]
    Timeout {
        /// How long the host waited, s.
        waited_s: f64,
    },
    /// The link to the rig is gone.
    #[error("the link to the rig is lost")]
    LinkLost,
    /// The rig stopped its motors itself, as its `STATE` reports.
    #[error("the rig {stop} (rig time {rig_time_s:.3} s)")]
    StoppedByRig {
        /// How.
        stop: RigStop,
        /// The rig's clock in that `STATE`, s.
        rig_time_s: f64,
    },
    /// The rig stopped answering for longer than its own watchdog: its outputs are off by now.
    #[error("the rig has not answered for {silent_s:.3} s, past its watchdog of {watchdog_s:.3} s, so its motors are off (last answer at rig time {rig_time_s:.3} s); check the link and the rig, relieve the host, or serve the scene with `flexloop rig emulate --lockstep`")]
    Silent {
        /// Since the last answer, s.
        silent_s: f64,
        /// The rig's watchdog time, s.
        watchdog_s: f64,
        /// The rig's clock at its last answer, s.
        rig_time_s: f64,
    },
    /// The run's budget of missed replies is spent.
    #[error("{missed} commands went unanswered within their period, past the run's budget of {budget} (rig time {rig_time_s:.3} s of its last answer); raise the budget (`missed_reply_budget` in the scene's [control] table, or --missed-reply-budget), relieve the host, or serve the scene with `flexloop rig emulate --lockstep`")]
    ErrorBudget {
        /// Commands unanswered within their period in this run.
        missed: u64,
        /// The budget.
        budget: u64,
        /// The rig's clock at its last answer, s.
        rig_time_s: f64,
    },
    /// The rig is emergency-stopped; it stays so until re-armed.
    #[error("the rig is emergency-stopped; re-arm it before commanding again")]
    EmergencyStopped,
    /// A sensor the request needs is not there.
    #[error("the rig has no {0}")]
    NoSensor(SensorKind),
    /// An instrument was asked to move or read before it was engaged.
    #[error("the rig's {0} is not engaged; engage it first")]
    NotEngaged(SensorKind),
    /// An instrument has sent no reading yet.
    #[error("the rig's {0} has sent no reading yet; tick once more before reading it")]
    NoReading(SensorKind),
    /// A stage target beyond the linear stage's travel; nothing was sent.
    #[error("the linear stage's target {target_mm:.3} mm is beyond its travel of {min_mm:.3} to {max_mm:.3} mm; nothing was sent")]
    StageTravel {
        /// The target, mm on the stage's scale.
        target_mm: f64,
        /// The low end stop, mm.
        min_mm: f64,
        /// The high end stop, mm.
        max_mm: f64,
    },
    /// A request the rig's instruments cannot serve.
    #[error("the rig cannot {0}")]
    Unsupported(&'static str),
    /// The model rig's loop cannot take the commanded shape.
    #[error("the rig's loop cannot take that configuration: {0}")]
    Statics(#[from] StaticsError),
    /// The rig could not be reached.
    #[error("cannot reach the rig at {address}: {reason}; is it (or `flexloop rig emulate`) running there?")]
    Unreachable {
        /// Where.
        address: String,
        /// What the operating system said.
        reason: String,
    },
    /// The rig refused a request.
    #[error("the rig refused to {action}: {reason:?}")]
    Refused {
        /// What was asked.
        action: &'static str,
        /// Why.
        reason: protocol::Refusal,
    },
    /// The rig does not match the scene; it is not configured.
    #[error("the rig's {what} is {rig} but the scene's is {scene}; it is not enabled (connect the rig the scene describes, or fix the scene)")]
    Mismatch {
        /// What differs.
        what: &'static str,
        /// The rig's value.
        rig: String,
        /// The scene's value.
        scene: String,
    },
    /// The simulated plant's state stopped being finite or exploded.
    #[error("the simulated rig blew up at t = {time_s:.4} s (largest speed {speed:.1} m/s or rad/s); try a smaller timestep")]
    Diverged {
        /// Simulated time, s.
        time_s: f64,
        /// The largest speed seen.
        speed: f64,
    },
}

/// Checks a command against the joints' count, position, speed and torque limits before
/// anything is sent.
pub fn check_command(joints: &[JointInfo], cmd: &JointCommand) -> Result<(), RigError> {
    let count = |n: usize| {
        if n == joints.len() {
            Ok(())
        } else {
            Err(RigError::JointCount {
                expected: joints.len(),
                got: n,
            })
        }
    };
    count(cmd.targets.len())?;
    let limit = |j: &JointInfo, value: f64, limit: LimitKind, bound: f64| {
        Err(RigError::Limit {
            joint: j.name.clone(),
            limit,
            value,
            bound,
        })
    };
    for (j, &t) in joints.iter().zip(&cmd.targets) {
        if !t.is_finite() {
            return Err(RigError::NotFinite {
                joint: j.name.clone(),
            });
        }
        if t < j.min {
            return limit(j, t, LimitKind::Min, j.min);
        }
        if t > j.max {
            return limit(j, t, LimitKind::Max, j.max);
        }
    }
    for (values, kind) in [
        (&cmd.velocities, LimitKind::Speed),
        (&cmd.torques, LimitKind::Torque),
    ] {
        let Some(values) = values else { continue };
        count(values.len())?;
        for (j, &v) in joints.iter().zip(values) {
            let bound = match kind {
                LimitKind::Speed => j.speed_limit,
                _ => j.torque_limit,
            };
            if !v.is_finite() {
                return Err(RigError::NotFinite {
                    joint: j.name.clone(),
                });
            }
            if v.abs() > bound {
                return limit(j, v, kind, bound);
            }
        }
    }
    Ok(())
}

/// What a control period brought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    /// The state is this period's, or a few periods old (fewer missed replies in a row than
    /// the rig's stale threshold): the experiment goes on.
    Fresh,
    /// The rig has not answered for `missed_in_row` periods in a row: the state is stale, the
    /// rig holds the last command, and the experiment waits for the rig to answer again.
    Stale {
        /// Periods in a row without an answer.
        missed_in_row: u32,
    },
}

/// Why the rig itself stopped its motors, as its `STATE` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigStop {
    /// The rig is emergency-stopped (its own e-stop input, or an `ESTOP` it received).
    EmergencyStop,
    /// The rig disabled its motors on its own: its watchdog (no valid frame within its time)
    /// or a fault that stops the motors.
    Disabled,
}

impl std::fmt::Display for RigStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RigStop::EmergencyStop => "is emergency-stopped (its e-stop, or an ESTOP it received); re-arm it before commanding again",
            RigStop::Disabled => "disabled its motors itself (its watchdog saw no valid frame within its time, or a fault stops them); check the link and the missed replies, or serve the scene with `flexloop rig emulate --lockstep`",
        })
    }
}

/// The port every experiment drives.
pub trait RigPort: Clock {
    /// The joints, in command and state order.
    fn joints(&self) -> &[JointInfo];
    /// Which backend this is.
    fn backend(&self) -> Backend;
    /// The lifecycle state.
    fn lifecycle(&self) -> Lifecycle;
    /// Unconfigured → inactive: reach the rig, check it matches the scene.
    fn configure(&mut self) -> Result<(), RigError>;
    /// Inactive → active: the motors hold their present targets and take commands.
    fn activate(&mut self) -> Result<(), RigError>;
    /// Active → inactive: the motors stop taking commands.
    fn deactivate(&mut self) -> Result<(), RigError>;
    /// Any state → finalized.
    fn shutdown(&mut self) -> Result<(), RigError>;
    /// Stops the motors at once; latches until [`RigPort::rearm`].
    fn emergency_stop(&mut self);
    /// Emergency-stopped → inactive.
    fn rearm(&mut self) -> Result<(), RigError>;
    /// Sends joint targets; refused unless active, and refused whole if any breaks a limit.
    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError>;
    /// Reads the joints' state.
    fn read(&mut self) -> Result<JointState, RigError>;
    /// Lets one control period pass. [`Tick::Stale`] when the rig has not answered for a
    /// while: the state is old, the last command is held, and the experiment must not
    /// advance on it (it ticks again).
    fn tick(&mut self) -> Result<Tick, RigError>;
    /// The control period, s.
    fn period(&self) -> f64;
    /// The control-point tracker, if the rig has one.
    fn tracker(&mut self) -> Option<&mut dyn PointTracker>;
    /// The force gauge, if the rig has one.
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge>;
    /// The pull actuator, if the rig has one.
    fn pull(&mut self) -> Option<&mut dyn PullActuator>;
    /// The world observer, which only a simulated rig has.
    fn observer(&self) -> Option<&dyn WorldObserver>;
}

/// A tracker of the robots' control points (a camera on the rig).
pub trait PointTracker {
    /// Every control point of robot `robot`, world frame, m.
    fn control_points(&mut self, robot: usize) -> Result<Vec<Point>, RigError>;
}

/// What the force gauge reads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GaugeReading {
    /// Force pushing the point along the gauge's direction, N.
    pub force_n: f64,
    /// Where the gauge's tip is, world frame, m.
    pub tip: Point,
}

/// The probe's force gauge on a linear stage.
pub trait ForceGauge {
    /// Brings the gauge's tip onto control point `point` of robot `robot`, its axis
    /// along `direction` (unit, world frame). Returns the gauge's spring rate, N/m.
    fn engage(
        &mut self,
        robot: usize,
        point: ControlPointId,
        direction: Point,
    ) -> Result<f64, RigError>;
    /// Moves the stage to `displacement` along the axis from where it engaged, m.
    fn set_stage(&mut self, displacement: f64) -> Result<(), RigError>;
    /// Reads the gauge.
    fn read(&mut self) -> Result<GaugeReading, RigError>;
}

/// A pull on the grasped object, with its load cell.
pub trait PullActuator {
    /// Sets the pull force, world frame, N.
    fn set_pull(&mut self, force: Point) -> Result<(), RigError>;
    /// Sets a torque about the object's axis (normal to the plane, counter-clockwise
    /// positive), N·m, acting with the pull.
    fn set_twist(&mut self, torque: f64) -> Result<(), RigError>;
    /// The force the load cell reads, N.
    fn load(&mut self) -> Result<f64, RigError>;
    /// How far the pulled point has moved along the pull since the pull began (0 before it
    /// began), m, where the actuator can tell (a stage's travel less its load cell's stretch);
    /// `None` where it cannot.
    fn travel(&mut self) -> Result<Option<f64>, RigError> {
        Ok(None)
    }
}

/// A rig seen as hardware sees it: every call goes to the rig inside, but it offers no world
/// observer. Running an experiment on a simulated rig through it shows what the experiment
/// measures on a real rig.
pub struct WithoutObserver<R>(pub R);

impl<R: RigPort> Clock for WithoutObserver<R> {
    fn now(&self) -> f64 {
        self.0.now()
    }
    fn clock_kind(&self) -> ClockKind {
        self.0.clock_kind()
    }
}

impl<R: RigPort> RigPort for WithoutObserver<R> {
    fn joints(&self) -> &[JointInfo] {
        self.0.joints()
    }
    fn backend(&self) -> Backend {
        self.0.backend()
    }
    fn lifecycle(&self) -> Lifecycle {
        self.0.lifecycle()
    }
    fn configure(&mut self) -> Result<(), RigError> {
        self.0.configure()
    }
    fn activate(&mut self) -> Result<(), RigError> {
        self.0.activate()
    }
    fn deactivate(&mut self) -> Result<(), RigError> {
        self.0.deactivate()
    }
    fn shutdown(&mut self) -> Result<(), RigError> {
        self.0.shutdown()
    }
    fn emergency_stop(&mut self) {
        self.0.emergency_stop()
    }
    fn rearm(&mut self) -> Result<(), RigError> {
        self.0.rearm()
    }
    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError> {
        self.0.write(cmd)
    }
    fn read(&mut self) -> Result<JointState, RigError> {
        self.0.read()
    }
    fn tick(&mut self) -> Result<Tick, RigError> {
        self.0.tick()
    }
    fn period(&self) -> f64 {
        self.0.period()
    }
    fn tracker(&mut self) -> Option<&mut dyn PointTracker> {
        self.0.tracker()
    }
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge> {
        self.0.gauge()
    }
    fn pull(&mut self) -> Option<&mut dyn PullActuator> {
        self.0.pull()
    }
    fn observer(&self) -> Option<&dyn WorldObserver> {
        None
    }
}
