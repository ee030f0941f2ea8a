//! Position servos of the actuated joints, as on the prototype: a PI position loop on the
//! encoder reading commands a joint velocity, which a velocity loop tracks with a torque limited
//! to the motor's rating through the gear (`docs/model.md`, §7). The position loop is the rig
//! core's ([`flexloop_rig_core::PositionLoop`]), the one the rig's firmware runs.

use flexloop_model::mechanism::DriveModel;
use flexloop_rig_core::PositionLoop;
use flexloop_scene::ServoGains;

/// Gains and limits of one position servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSettings {
    /// Proportional gain of the position loop, 1/s.
    pub position_gain: f64,
    /// Integral gain of the position loop, 1/s².
    pub integral_gain: f64,
    /// Velocity-loop gain (joint torque per unit velocity error), N·m·s/rad.
    pub velocity_gain: f64,
    /// Joint torque limit, N·m.
    pub torque_limit: f64,
    /// Joint speed limit, rad/s.
    pub speed_limit: f64,
}

impl ServoSettings {
    /// A servo of the scene's gains with the drive's torque and speed limits.
    pub fn for_drive(drive: &DriveModel, gains: ServoGains) -> Self {
        ServoSettings {
            position_gain: gains.position_gain,
            integral_gain: gains.integral_gain,
            velocity_gain: gains.velocity_gain,
            torque_limit: drive.joint_torque_limit(),
            speed_limit: drive.joint_speed_limit(),
        }
    }

    /// The same settings as the rig core takes them.
    pub fn core(&self) -> flexloop_rig_core::ServoSettings {
        flexloop_rig_core::ServoSettings {
            position_gain: self.position_gain,
            integral_gain: self.integral_gain,
            velocity_gain: self.velocity_gain,
            torque_limit: self.torque_limit,
            speed_limit: self.speed_limit,
        }
    }
}

/// The state of one servo's position loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo {
    /// Gains and limits.
    pub settings: ServoSettings,
    /// Commanded joint angle, rad.
    pub target: f64,
    position_loop: PositionLoop,
}

impl Servo {
    /// A servo holding `target`.
    pub fn new(settings: ServoSettings, target: f64) -> Self {
        Servo {
            settings,
            target,
            position_loop: PositionLoop::default(),
        }
    }

    /// Starts the integrator at the state that holds `torque` (N·m) without error: the robot
    /// then starts at rest instead of sagging while the integral builds up.
    pub fn preload(&mut self, torque: f64) {
        self.position_loop.preload(&self.settings.core(), torque);
    }

    /// One control period: from the encoder reading, the joint velocity to command (rad/s),
    /// limited to the speed limit; the integrator stops while the command saturates.
    pub fn velocity_command(&mut self, reading: f64, dt: f64) -> f64 {
        self.position_loop
            .velocity_command(&self.settings.core(), self.target, reading, dt)
    }
}
