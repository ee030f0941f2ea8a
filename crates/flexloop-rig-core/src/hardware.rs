//! The small hardware trait the rig core runs on: encoder counts, motor outputs, a free-running
//! µs clock and an optional tracker. A board implements it with its timers and H-bridges, the
//! emulator with the rapier world, the QEMU build with a motor model.

use flexloop_rig_protocol::{PerRobot, TrackedPoints};

/// What a joint's sensors read at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JointSensors {
    /// Encoder position, counts (the quadrature counter extended to 32 bits).
    pub counts: i32,
    /// Velocity, counts/s (a board differentiates its counter or times its edges).
    pub velocity: i32,
    /// Motor current as measured, mA.
    pub current_ma: i16,
}

/// One motor's drive for the next servo interval, from the joint's servo.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Drive {
    /// Joint torque to give, N·m, already within `torque_limit` (a board turns it into a
    /// current set-point or a PWM duty).
    pub torque: f64,
    /// The joint velocity the servo's velocity loop aims at, rad/s: a plant that realises the
    /// velocity loop itself (an implicit solver) uses this with `velocity_gain` and the limit.
    pub velocity: f64,
    /// Velocity-loop gain, N·m·s/rad.
    pub velocity_gain: f64,
    /// The torque limit in force, N·m.
    pub torque_limit: f64,
}

/// The rig's hardware as the core sees it.
pub trait RigHardware {
    /// A free-running clock, µs since power-up; never reset, never counted from interrupts.
    fn now_us(&mut self) -> u64;
    /// Joint `joint`'s sensors now.
    fn sense(&mut self, joint: usize) -> JointSensors;
    /// Drives every motor (`Some`, one per joint, in joint order) or zeroes every output
    /// (`None`: H-bridges off, no torque).
    fn drive(&mut self, drives: Option<&[Drive]>);
    /// Fills `robots` with each robot's tracked control points (µm, world frame) if the rig
    /// has a tracker; `false` (and `robots` left empty) if it has none.
    fn track(&mut self, robots: &mut PerRobot<TrackedPoints>) -> bool {
        robots.clear();
        false
    }
}
