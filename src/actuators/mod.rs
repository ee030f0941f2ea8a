//! The actuator port the rest of flexloop drives: command joint targets, read joint states and
//! time. The simulated motors are its first implementation; a rig bridge implements the same
//! trait, so a controller never knows which it drives.

use crate::control::{Plant, PlantError};
use crate::mechanism::{MechanismError, Point};
use crate::sim::{SimError, Simulation};
use thiserror::Error;

/// What the actuators report.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    /// Time of the reading, s (simulation or rig clock).
    pub time: f64,
    /// Encoder angles of the actuated joints, rad (left chain first), quantised as read.
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s.
    pub velocities: Vec<f64>,
}

/// Why the actuators could not carry out a request.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ActuatorError {
    /// The command was refused (count, joint limits).
    #[error("command refused: {0}")]
    Refused(#[from] MechanismError),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The hardware stopped answering or reported a fault.
    #[error("actuators not answering: {0}")]
    Unresponsive(String),
}

/// The actuator port.
pub trait Actuators {
    /// Number of actuated joints.
    fn joint_count(&self) -> usize;
    /// Sets new joint targets, rad (left chain first). Targets outside the joint limits are
    /// refused, not clipped.
    fn command(&mut self, targets: &[f64]) -> Result<(), ActuatorError>;
    /// Reads the joint state.
    fn read(&self) -> Result<JointState, ActuatorError>;
    /// Lets `duration` seconds pass with the current targets.
    fn wait(&mut self, duration: f64) -> Result<(), ActuatorError>;
}

/// The servos of one robot of a [`Simulation`], as an actuator port; it also reports the
/// position of one control point, as the rig's tracking does.
pub struct SimulatedMotors {
    /// The simulation.
    pub sim: Simulation,
    /// Which robot.
    pub robot: usize,
    /// Control point measured by [`Plant::apply`], 0-based.
    pub main_point: usize,
    /// Time [`Plant::apply`] waits for the robot to settle after a command, s.
    pub settle_time: f64,
}

impl Actuators for SimulatedMotors {
    fn joint_count(&self) -> usize {
        self.sim.robots[self.robot].servos.len()
    }

    fn command(&mut self, targets: &[f64]) -> Result<(), ActuatorError> {
        let robot = &mut self.sim.robots[self.robot];
        robot.mechanism.check_joint_limits(targets)?;
        for (s, &t) in robot.servos.iter_mut().zip(targets) {
            s.target = t;
        }
        Ok(())
    }

    fn read(&self) -> Result<JointState, ActuatorError> {
        let robot = &self.sim.robots[self.robot];
        Ok(JointState {
            time: self.sim.time,
            positions: robot.encoder_angles(&self.sim.world),
            velocities: robot.actuator_velocities(&self.sim.world),
        })
    }

    fn wait(&mut self, duration: f64) -> Result<(), ActuatorError> {
        Ok(self.sim.run_for(duration)?)
    }
}

impl Plant for SimulatedMotors {
    fn apply(&mut self, q: &[f64]) -> Result<Point, PlantError> {
        let fail = |e: ActuatorError| match e {
            ActuatorError::Refused(m) => PlantError::Refused(m),
            other => PlantError::Failed(other.to_string()),
        };
        self.command(q).map_err(fail)?;
        // Servos may touch their torque limit while they move; one still there over the last
        // fifth of the settle cannot hold the shape.
        self.wait(0.8 * self.settle_time).map_err(fail)?;
        let before = self.sim.robots[self.robot].saturated_steps;
        let rest = 0.2 * self.settle_time;
        self.wait(rest).map_err(fail)?;
        let robot = &self.sim.robots[self.robot];
        let steps = robot.saturated_steps - before;
        let of = (rest / self.sim.settings().timestep).round();
        if steps as f64 >= 0.5 * of {
            let limit = robot
                .servos
                .first()
                .map_or(0.0, |s| s.settings.torque_limit);
            return Err(PlantError::TorqueLimit(format!(
                "a servo was at its {limit:.3} N·m limit in {steps} of the last {of:.0} steps of the settle"
            )));
        }
        let p = robot.control_point_world(&self.sim.world, self.main_point);
        Ok(robot.placement.to_local(p))
    }
}
