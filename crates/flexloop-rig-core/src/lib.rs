//! The rig's firmware logic (`docs/rig-protocol.md` is its specification), `no_std` and
//! without heap: plain state and pure steps behind a small hardware trait ([`RigHardware`]:
//! encoder counts, motor outputs, a free-running µs clock, an optional tracker, the optional
//! instruments: a linear stage, a force gauge on it, a load cell), so that every
//! rule is a host unit test and the same code runs in the rig emulator (the rapier world as the
//! hardware) and in the reference firmware (`firmware/`: a board's timers, or a motor model
//! under QEMU).
//!
//! The firmware's loop, whatever the hardware:
//!
//! - every byte from the host into a [`flexloop_rig_protocol::FrameSplitter`], every frame
//!   into [`Rig::frame`], which answers through a callback;
//! - every servo interval, [`Rig::servo`] (the position and velocity loops, the drives);
//! - every control period, [`Rig::period`] (the watchdog and the fault checks, `FAULT`s).
//!
//! The rules: modes unconfigured → disabled (`CONFIGURE`) → enabled (`ENABLE`), and e-stopped
//! (`ESTOP`, latched until `REARM`, then disabled); outputs are driven only while enabled; the
//! watchdog zeroes them [`DEFAULT_WATCHDOG_MS`] (or as configured) after the last valid frame;
//! whatever zeroes the motors (e-stop, watchdog, disable, a fault) also stops the linear stage;
//! `COMMAND`s are refused with their `NACK` reason (a stage target beyond an end stop or over
//! the speed limit, too); a frame that does not decode is dropped and counted, never acted on.

#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod config;
mod faults;
mod hardware;
mod rig;
pub mod servo;

pub use config::{ConfigError, JointConfig, RigConfig};
pub use faults::{stops_the_motors, JointWatch};
pub use flexloop_rig_protocol::{
    ForceSample, GaugeDescriptor, Instruments, LoadCellDescriptor, StageDescriptor, StageReading,
    StageTarget,
};
pub use hardware::{Drive, JointSensors, RigHardware};
pub use rig::{Counters, FrameOutcome, Rig};
pub use servo::{PositionLoop, ServoSettings};

/// The watchdog's time before `CONFIGURE` sets it, ms (what the host asks, too).
pub const DEFAULT_WATCHDOG_MS: u16 = 10;

/// The watchdog trips this many control periods before its time, so that the outputs are
/// zero within it whatever the phase of the loop that checks it against the frames' arrival.
pub const WATCHDOG_MARGIN_PERIODS: u32 = 2;

/// A driven joint further than this from its target may be stuck, rad.
pub const STUCK_DISTANCE_RAD: f64 = 0.01;

/// ... if it moves slower than this, rad/s ...
pub const STUCK_SPEED_RAD_S: f64 = 0.001;

/// ... for this many control periods in a row (50 ms at 1 kHz).
pub const STUCK_PERIODS: u32 = 50;

/// A measured current above this many times the limit means the drive is not limiting it.
pub const OVER_TORQUE_FACTOR: f64 = 1.25;

/// ... for this many control periods in a row: an over-torque fault.
pub const OVER_TORQUE_PERIODS: u32 = 10;

/// An encoder reading further from the last than this many times the most the joint can turn
/// in a servo interval (at its speed limit) is implausible ...
pub const ENCODER_JUMP_FACTOR: f64 = 4.0;

/// ... plus this many counts, for the quantisation at standstill.
pub const ENCODER_JUMP_SLACK_COUNTS: u32 = 2;

/// The share of its torque a weak motor gives (the fault the emulator injects), through
/// [`Rig::derate`].
pub const WEAK_MOTOR_FACTOR: f64 = 0.2;

#[cfg(test)]
mod tests;
