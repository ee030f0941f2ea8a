//! The small hardware trait the rig core runs on: encoder counts, motor outputs, a free-running
//! µs clock, an optional tracker and the optional instruments (a linear stage, a force gauge on
//! it, a load cell). A board implements it with its timers and H-bridges, the emulator with the
//! rapier world, the QEMU build with a motor model; the instruments' methods default to "no
//! such instrument", so a rig without them implements none of them.

use flexloop_rig_protocol::{ForceSample, PerRobot, StageReading, StageTarget, TrackedPoints};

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
    /// The linear stage now: its position (µm), end-stop switches and whether it moves;
    /// `None` if the rig has no stage (or it cannot be read).
    fn stage(&mut self) -> Option<StageReading> {
        None
    }
    /// Moves the linear stage toward `Some` target at its speed (µm, µm/s; the core has
    /// checked both against the end stops and the speed limit), or stops it where it is
    /// (`None`: e-stop, watchdog, disable, a fault). Called with every `COMMAND` that carries
    /// a target, often the same one again: moving on toward it is what it asks. A rig without a
    /// stage ignores it.
    fn drive_stage(&mut self, _motion: Option<StageTarget>) {}
    /// The force gauge's latest sample (µN, and the µs of [`RigHardware::now_us`] it was taken
    /// at); `None` if the rig has no gauge (or no sample yet).
    fn gauge(&mut self) -> Option<ForceSample> {
        None
    }
    /// The load cell's force now, µN (positive pulling); `None` if the rig has no load cell.
    fn load_cell(&mut self) -> Option<i32> {
        None
    }
}
