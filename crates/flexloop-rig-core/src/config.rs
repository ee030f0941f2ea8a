//! What a rig is: its joints (names, travel, servos), its encoders' resolution, its control
//! period, its drives' torque constant and its instruments; checked once when the core is built.

use crate::ServoSettings;
use core::fmt;
use flexloop_rig_protocol::{DescriptorError, Instruments, JointName, PerJoint};

/// One actuated joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointConfig {
    /// Its name, as `HELLO_REPLY` sends it.
    pub name: JointName,
    /// The lowest target the firmware takes, counts.
    pub min_counts: i32,
    /// The highest target the firmware takes, counts.
    pub max_counts: i32,
    /// Its servo's gains and limits.
    pub servo: ServoSettings,
}

/// The rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigConfig {
    /// Encoder counts per joint revolution (the prototype: 512 × 4 × 100 = 204 800).
    pub counts_per_rev: u32,
    /// The control period the rig runs at, µs (1000: 1 kHz).
    pub period_us: u16,
    /// Joint torque per ampere of motor current (torque constant × gear × efficiency), N·m/A.
    pub joint_torque_per_amp: f64,
    /// Whether `STATE` carries tracked control points (capability bit 0).
    pub tracker: bool,
    /// The joints, in wire order.
    pub joints: PerJoint<JointConfig>,
    /// The instruments (capability bits 2-4 and their descriptors in `HELLO_REPLY`, their
    /// readings in `STATE`); [`Instruments::NONE`] for a rig without them.
    pub instruments: Instruments,
}

/// Why a rig configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// No joint at all.
    NoJoints,
    /// Zero encoder counts per revolution.
    CountsPerRev,
    /// A control period of zero.
    Period,
    /// A torque constant that is not finite and positive (the value, N·m/A).
    TorquePerAmp(f64),
    /// A joint (index) whose servo has a gain or limit that is not finite and positive.
    Servo(usize),
    /// A joint (index) whose lowest target is above its highest.
    Travel(usize),
    /// An instrument's descriptor with a field out of its range.
    Instrument(DescriptorError),
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::NoJoints => f.write_str("the rig has no joint; list at least one"),
            ConfigError::CountsPerRev => {
                f.write_str("counts_per_rev is 0; give the encoder counts per joint revolution")
            }
            ConfigError::Period => f.write_str("period_us is 0; give the control period in µs"),
            ConfigError::TorquePerAmp(v) => write!(
                f,
                "joint_torque_per_amp is {v} N·m/A; give the torque constant × gear × efficiency (> 0)"
            ),
            ConfigError::Servo(j) => write!(
                f,
                "joint {j}'s servo has a gain or limit that is not finite and positive; fix its ServoSettings"
            ),
            ConfigError::Travel(j) => {
                write!(f, "joint {j}'s min_counts is above its max_counts; swap them")
            }
            ConfigError::Instrument(e) => write!(f, "the instruments' {e}"),
        }
    }
}

impl core::error::Error for ConfigError {}

impl RigConfig {
    /// Checks every field; the first that is wrong.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.joints.is_empty() {
            return Err(ConfigError::NoJoints);
        }
        if self.counts_per_rev == 0 {
            return Err(ConfigError::CountsPerRev);
        }
        if self.period_us == 0 {
            return Err(ConfigError::Period);
        }
        let k = self.joint_torque_per_amp;
        if !(k.is_finite() && k > 0.0) {
            return Err(ConfigError::TorquePerAmp(k));
        }
        for (i, j) in self.joints.iter().enumerate() {
            if !j.servo.is_valid() {
                return Err(ConfigError::Servo(i));
            }
            if j.min_counts > j.max_counts {
                return Err(ConfigError::Travel(i));
            }
        }
        self.instruments.check().map_err(ConfigError::Instrument)
    }

    /// Radians per encoder count.
    pub fn resolution(&self) -> f64 {
        core::f64::consts::TAU / self.counts_per_rev as f64
    }
}
