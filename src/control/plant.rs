//! The port between the flexibility controller and what it drives: set actuator angles, read
//! back where the main control point went. The controller cannot tell a model from the rig.

use crate::mechanism::{DriveModel, LoopGeometry, Mechanism, MechanismError, Point};
use crate::statics::{self, SolveOptions, Start, StaticsError};
use thiserror::Error;

/// Why a plant could not carry out a command.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    /// The command itself was refused (count, limits).
    #[error("command refused: {0}")]
    Refused(#[from] MechanismError),
    /// The plant's loop cannot take the commanded shape.
    #[error("the plant cannot take that configuration: {0}")]
    Statics(#[from] StaticsError),
    /// The plant stopped answering or failed.
    #[error("the plant failed: {0}")]
    Failed(String),
    /// The motors cannot hold the commanded shape: a servo is at its torque limit once settled.
    /// A learning correction from such a trial would chase the motors' give, not the model's
    /// error.
    #[error("the motors cannot hold this command: {0}; plan a shape that needs less torque")]
    TorqueLimit(String),
}

/// Something that moves the actuators and reports the main control point.
pub trait Plant {
    /// Commands actuator angles (rad, left chain first), waits for the robot to settle and
    /// returns the measured position of the main control point (m).
    fn apply(&mut self, q: &[f64]) -> Result<Point, PlantError>;
}

/// A quasi-static plant from a mechanism model that may differ from the controller's: the servos
/// settle on the nearest encoder count (`DriveModel::quantise`), the spring part settles into
/// the equilibrium reached continuously from its previous shape.
#[derive(Debug, Clone)]
pub struct ModelPlant {
    mechanism: Mechanism,
    drive: DriveModel,
    main_point: usize,
    state: Option<Vec<f64>>,
    /// Actuator angles the servos actually hold after the last command, rad.
    pub held: Vec<f64>,
}

impl ModelPlant {
    /// A plant of `mechanism` whose joints are read through `drive`'s encoders, reporting
    /// control point `main_point` (0-based).
    pub fn new(mechanism: Mechanism, drive: DriveModel, main_point: usize) -> Self {
        ModelPlant {
            mechanism,
            drive,
            main_point,
            state: None,
            held: Vec::new(),
        }
    }
}

impl Plant for ModelPlant {
    fn apply(&mut self, q: &[f64]) -> Result<Point, PlantError> {
        self.mechanism.check_joint_limits(q)?;
        let held: Vec<f64> = q.iter().map(|&v| self.drive.quantise(v)).collect();
        let start = match &self.state {
            Some(t) => Start::Warm(t),
            None => Start::Scratch,
        };
        let eq = statics::solve(&self.mechanism, &held, start, &[], &SolveOptions::default())?;
        let limit = self.drive.joint_torque_limit();
        let torques = statics::actuator_torques(&self.mechanism, &eq)?;
        let names = self.mechanism.actuated_joint_names();
        if let Some((name, t)) = names.iter().zip(&torques).find(|(_, t)| t.abs() > limit) {
            return Err(PlantError::TorqueLimit(format!(
                "joint {name} needs {:.3} N·m of the {limit:.3} N·m the drive gives",
                t.abs()
            )));
        }
        let geo = LoopGeometry::new(&self.mechanism.spring, eq.tips, &eq.theta);
        let p = geo.point_position(self.mechanism.control_points[self.main_point]);
        self.state = Some(eq.theta);
        self.held = held;
        Ok(p)
    }
}
