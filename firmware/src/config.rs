//! The rig this firmware drives: the prototype's four actuated joints (one robot), its
//! encoders, drives and servo gains.

use flexloop_rig_core::{Instruments, JointConfig, RigConfig, ServoSettings};
use flexloop_rig_protocol::{JointName, PerJoint};

/// Actuated joints.
pub const JOINTS: usize = 4;
/// Their names, as the scene names one robot's joints.
pub const NAMES: [&str; JOINTS] = ["L1", "L2", "R1", "R2"];
/// Encoder counts per joint turn: 512 pulses × 4 (quadrature) × gear 100.
pub const COUNTS_PER_REV: u32 = 204_800;
/// Joint torque per ampere: 0.0122 N·m/A × gear 100 × 70 %.
pub const JOINT_TORQUE_PER_AMP: f64 = 0.0122 * 100.0 * 0.7;
/// Joint torque limit: the 5 W, 8600 rpm motor's rated torque through the gear, N·m.
pub const TORQUE_LIMIT: f64 = 5.0 / (8600.0 * core::f64::consts::TAU / 60.0) * 100.0 * 0.7;
/// Joint speed limit: 8600 rpm through the gear, rad/s.
pub const SPEED_LIMIT: f64 = 8600.0 * core::f64::consts::TAU / 60.0 / 100.0;
/// Joint travel, rad: L1 and R1 0..180°, L2 and R2 ±170° (the scenes' prototype).
const TRAVEL: [(f64, f64); JOINTS] = [(0.0, 180.0), (-170.0, 170.0), (0.0, 180.0), (-170.0, 170.0)];

/// The control period, µs: the board runs 1 kHz. Under QEMU 7.2's netduinoplus2 the USART
/// takes its received bytes one at a time through QEMU's main loop: a COMMAND/STATE exchange
/// (29 + 74 bytes) took 20-30 ms on the 2-core test machine under load (200-300 Hz unloaded),
/// so the QEMU build states 50 ms (20 Hz), which it sustains there.
#[cfg(not(feature = "qemu"))]
pub const PERIOD_US: u16 = 1000;
/// The control period, µs (see the board's).
#[cfg(feature = "qemu")]
pub const PERIOD_US: u16 = 50_000;

/// The servo interval, µs: the position and velocity loops run at 1 kHz on both builds.
pub const SERVO_US: u64 = 1000;

/// The rig core's configuration.
pub fn rig_config() -> RigConfig {
    let servo = ServoSettings {
        position_gain: 20.0,
        integral_gain: 0.0,
        velocity_gain: 2.0,
        torque_limit: TORQUE_LIMIT,
        speed_limit: SPEED_LIMIT,
    };
    let res = core::f64::consts::TAU / f64::from(COUNTS_PER_REV);
    let mut joints = PerJoint::new();
    for (name, (lo, hi)) in NAMES.iter().zip(TRAVEL) {
        let _ = joints.push(JointConfig {
            name: JointName::new(name).unwrap_or_default(),
            min_counts: (lo.to_radians() / res) as i32,
            max_counts: (hi.to_radians() / res) as i32,
            servo,
        });
    }
    RigConfig {
        counts_per_rev: COUNTS_PER_REV,
        period_us: PERIOD_US,
        joint_torque_per_amp: JOINT_TORQUE_PER_AMP,
        tracker: false,
        joints,
        // The board has no linear stage, force gauge or load cell.
        instruments: Instruments::NONE,
    }
}
