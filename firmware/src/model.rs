//! The QEMU build's hardware: a motor model inside the firmware, one per joint — an ideal
//! current-driven DC motor through the prototype's gear (100:1, 70 %) on a load inertia with
//! viscous friction, read through a quantising encoder (204 800 counts per joint turn). QEMU has
//! no motors; this gives the binary something to servo. Only this file differs from the board.

use crate::clock::Clock;
use crate::config::{COUNTS_PER_REV, JOINTS, JOINT_TORQUE_PER_AMP};
use flexloop_rig_core::{Drive, JointSensors, RigHardware};

/// The motor's rotor inertia, kg·m² (a 5 W brushed motor's order).
const ROTOR_INERTIA: f64 = 1.0e-6;
/// The gear ratio.
const GEAR: f64 = 100.0;
/// The link's inertia about its joint, kg·m² (the prototype's 0.1 m, 60 g link and what it carries).
const LOAD_INERTIA: f64 = 5.0e-3;
/// Viscous friction at the joint, N·m·s/rad.
const FRICTION: f64 = 0.01;
/// The joints' angles at power-up, rad: within every joint's travel.
const START: [f64; JOINTS] = [1.0, 0.5, 2.0, -0.5];

/// Rounds to the nearest integer (no libm on the target).
fn round(x: f64) -> i32 {
    if x >= 0.0 {
        (x + 0.5) as i32
    } else {
        (x - 0.5) as i32
    }
}

/// The motor model and the µs clock.
pub struct Hardware {
    clock: Clock,
    angle: [f64; JOINTS],
    speed: [f64; JOINTS],
    torque: [f64; JOINTS],
}

impl Hardware {
    /// The model at rest at [`START`], motors off.
    pub fn new(clock: Clock) -> Self {
        Hardware {
            clock,
            angle: START,
            speed: [0.0; JOINTS],
            torque: [0.0; JOINTS],
        }
    }

    /// Advances every joint by `dt` s under its motor's torque (semi-implicit Euler: stable
    /// for the velocity loop's gain, 2 N·m·s/rad × 1 ms / 0.015 kg·m² = 0.13 < 2).
    pub fn advance(&mut self, dt: f64) {
        let inertia = LOAD_INERTIA + ROTOR_INERTIA * GEAR * GEAR;
        for j in 0..JOINTS {
            let accel = (self.torque[j] - FRICTION * self.speed[j]) / inertia;
            self.speed[j] += accel * dt;
            self.angle[j] += self.speed[j] * dt;
        }
    }
}

impl RigHardware for Hardware {
    fn now_us(&mut self) -> u64 {
        self.clock.now_us()
    }
    fn sense(&mut self, joint: usize) -> JointSensors {
        let j = joint.min(JOINTS - 1);
        let res = core::f64::consts::TAU / f64::from(COUNTS_PER_REV);
        JointSensors {
            counts: round(self.angle[j] / res),
            velocity: round(self.speed[j] / res),
            current_ma: round(self.torque[j] / JOINT_TORQUE_PER_AMP * 1e3) as i16,
        }
    }
    fn drive(&mut self, drives: Option<&[Drive]>) {
        for j in 0..JOINTS {
            self.torque[j] = drives.and_then(|d| d.get(j)).map_or(0.0, |d| d.torque);
        }
    }
}

impl Hardware {
    /// Every output off (the panic handler's last act); the model has none to switch.
    pub fn all_off() {}
}
