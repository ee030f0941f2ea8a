//! A quasi-static rig from a mechanism model that may differ from the controller's: the servos
//! hold the nearest encoder count of their targets, the spring part rests in the equilibrium
//! reached continuously from its previous shape, and a joint whose holding torque exceeds the
//! drive's limit reports itself saturated (the model does not sag: a reading from such a shape
//! is flagged, not trusted).

use super::{
    check_command, joints_of, Backend, Clock, ClockKind, ForceGauge, JointCommand, JointInfo,
    JointReading, JointState, Lifecycle, LifecycleState, PointTracker, PullActuator, RigError,
    RigPort, Tick, WorldObserver,
};
use flexloop_model::mechanism::{DriveModel, LoopGeometry, Mechanism, Placement, Point};
use flexloop_model::statics::{self, Equilibrium, SolveOptions, Start};

/// The model rig of one robot.
#[derive(Debug, Clone)]
pub struct ModelRig {
    mechanism: Mechanism,
    drive: DriveModel,
    placement: Placement,
    joints: Vec<JointInfo>,
    period: f64,
    time: f64,
    seq: u64,
    lifecycle: LifecycleState,
    targets: Vec<f64>,
    /// The equilibrium at the held targets and its holding torques.
    held: Option<(Vec<f64>, Equilibrium, Vec<f64>)>,
}

impl ModelRig {
    /// A rig of `mechanism` read through `drive`'s encoders, ticking every `period` seconds,
    /// holding `q` when it starts.
    pub fn new(
        mechanism: Mechanism,
        drive: DriveModel,
        q: &[f64],
        period: f64,
    ) -> Result<Self, RigError> {
        let joints = joints_of(&mechanism, &drive, &["robot".to_string()]);
        let mut rig = ModelRig {
            mechanism,
            drive,
            placement: Placement::default(),
            joints,
            period,
            time: 0.0,
            seq: 0,
            lifecycle: LifecycleState::default(),
            targets: q.to_vec(),
            held: None,
        };
        check_command(&rig.joints, &JointCommand::positions(q.to_vec()))?;
        rig.settle()?;
        Ok(rig)
    }

    /// The actuator angles the servos hold after the last command, rad.
    pub fn held(&self) -> Vec<f64> {
        self.held.as_ref().map_or_else(Vec::new, |h| h.0.clone())
    }

    /// Solves the equilibrium at the quantised targets if they changed.
    fn settle(&mut self) -> Result<(), RigError> {
        let q: Vec<f64> = self
            .targets
            .iter()
            .map(|&v| self.drive.quantise(v))
            .collect();
        if self.held.as_ref().is_some_and(|h| h.0 == q) {
            return Ok(());
        }
        let start = match &self.held {
            Some((_, eq, _)) => Start::Warm(&eq.theta),
            None => Start::Scratch,
        };
        let eq = statics::solve(&self.mechanism, &q, start, &[], &SolveOptions::default())?;
        let torques = statics::actuator_torques(&self.mechanism, &eq)?;
        self.held = Some((q, eq, torques));
        Ok(())
    }
}

impl Clock for ModelRig {
    fn now(&self) -> f64 {
        self.time
    }
    fn clock_kind(&self) -> ClockKind {
        ClockKind::Simulation
    }
}

impl PointTracker for ModelRig {
    fn control_points(&mut self, robot: usize) -> Result<Vec<Point>, RigError> {
        if robot != 0 {
            return Ok(Vec::new());
        }
        let (_, eq, _) = self.held.as_ref().ok_or(RigError::WrongState {
            action: "track the control points",
            state: self.lifecycle.get(),
        })?;
        let geo = LoopGeometry::new(&self.mechanism.spring, eq.tips, &eq.theta);
        Ok(self
            .mechanism
            .control_points
            .iter()
            .map(|&c| self.placement.to_world(geo.point_position(c)))
            .collect())
    }
}

impl RigPort for ModelRig {
    fn joints(&self) -> &[JointInfo] {
        &self.joints
    }
    fn backend(&self) -> Backend {
        Backend::Model
    }
    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle.get()
    }
    fn configure(&mut self) -> Result<(), RigError> {
        self.lifecycle.configure()
    }
    fn activate(&mut self) -> Result<(), RigError> {
        self.lifecycle.activate()
    }
    fn deactivate(&mut self) -> Result<(), RigError> {
        self.lifecycle.deactivate()
    }
    fn shutdown(&mut self) -> Result<(), RigError> {
        self.lifecycle.shutdown();
        Ok(())
    }
    fn emergency_stop(&mut self) {
        self.lifecycle.emergency_stop();
    }
    fn rearm(&mut self) -> Result<(), RigError> {
        self.lifecycle.rearm()
    }
    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError> {
        self.lifecycle.require_active("write a command")?;
        check_command(&self.joints, cmd)?;
        self.targets.clone_from(&cmd.targets);
        self.settle()
    }
    fn read(&mut self) -> Result<JointState, RigError> {
        let (held, _, torques) = self.held.as_ref().ok_or(RigError::WrongState {
            action: "read the joints",
            state: self.lifecycle.get(),
        })?;
        let joints = self
            .targets
            .iter()
            .zip(held)
            .zip(torques)
            .zip(&self.joints)
            .map(|(((&target, &position), &effort), info)| JointReading {
                target,
                position,
                velocity: 0.0,
                effort: effort.clamp(-info.torque_limit, info.torque_limit),
                saturated: effort.abs() > info.torque_limit,
                fault: None,
            })
            .collect();
        let state = JointState {
            seq: self.seq,
            host_time: self.time,
            rig_time: self.time,
            joints,
        };
        self.seq += 1;
        Ok(state)
    }
    fn tick(&mut self) -> Result<Tick, RigError> {
        self.time += self.period;
        Ok(Tick::Fresh)
    }
    fn period(&self) -> f64 {
        self.period
    }
    fn tracker(&mut self) -> Option<&mut dyn PointTracker> {
        Some(self)
    }
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge> {
        None
    }
    fn pull(&mut self) -> Option<&mut dyn PullActuator> {
        None
    }
    fn observer(&self) -> Option<&dyn WorldObserver> {
        None
    }
}
