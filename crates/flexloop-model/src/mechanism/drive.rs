//! The actuator model of the prototype: DC motor, harmonic drive and encoder per actuated joint
//! (`docs/model.md`, §7).

use std::f64::consts::TAU;

/// Motor, gear and encoder of every actuated joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveModel {
    /// Rated (continuous) motor power, W.
    pub motor_rated_power: f64,
    /// Rated motor speed, rad/s (at the motor shaft).
    pub motor_rated_speed: f64,
    /// Gear reduction (joint turns once per `gear_ratio` motor turns).
    pub gear_ratio: f64,
    /// Gear efficiency, 0..1.
    pub gear_efficiency: f64,
    /// Encoder pulses per motor revolution (per channel).
    pub encoder_pulses_per_rev: u32,
    /// Counts per pulse from quadrature decoding (4 for x4 decoding).
    pub encoder_quadrature: u32,
    /// Rotor inertia of the motor, kg·m² (at the motor shaft).
    pub motor_rotor_inertia: f64,
    /// Motor torque constant, N·m/A.
    pub motor_torque_constant: f64,
}

impl DriveModel {
    /// Rated motor torque `P / ω`, N·m.
    pub fn motor_rated_torque(&self) -> f64 {
        self.motor_rated_power / self.motor_rated_speed
    }

    /// Continuous joint torque limit: rated motor torque through the gear, N·m.
    pub fn joint_torque_limit(&self) -> f64 {
        self.motor_rated_torque() * self.gear_ratio * self.gear_efficiency
    }

    /// Joint torque per ampere of motor current: torque constant through the gear, N·m/A.
    pub fn joint_torque_per_amp(&self) -> f64 {
        self.motor_torque_constant * self.gear_ratio * self.gear_efficiency
    }

    /// Joint speed limit: rated motor speed through the gear, rad/s.
    pub fn joint_speed_limit(&self) -> f64 {
        self.motor_rated_speed / self.gear_ratio
    }

    /// The rotor's inertia as felt at the joint, `J_rotor N²`, kg·m².
    pub fn reflected_rotor_inertia(&self) -> f64 {
        self.motor_rotor_inertia * self.gear_ratio * self.gear_ratio
    }

    /// Encoder counts per joint turn (512 ppr × 4 × 100 = 204 800 for the prototype).
    pub fn counts_per_joint_turn(&self) -> f64 {
        f64::from(self.encoder_pulses_per_rev)
            * f64::from(self.encoder_quadrature)
            * self.gear_ratio
    }

    /// Joint angle resolution, rad per count.
    pub fn joint_resolution(&self) -> f64 {
        TAU / self.counts_per_joint_turn()
    }

    /// An angle as the encoder reports it: rounded to the nearest count.
    pub fn quantise(&self, angle: f64) -> f64 {
        let r = self.joint_resolution();
        (angle / r).round() * r
    }
}
