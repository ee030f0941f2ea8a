//! The protocol's messages, with lists of fixed capacity.

use crate::{
    FaultKind, InstrumentReadings, Instruments, JointName, List, StageTarget, MAX_FRAME,
    MAX_JOINTS, MAX_ROBOTS, MAX_TRACKED,
};

/// One value per joint, in the order of `HELLO_REPLY`'s names: at most [`MAX_JOINTS`].
pub type PerJoint<T> = List<T, MAX_JOINTS>;
/// One entry per tracked robot: at most [`MAX_ROBOTS`].
pub type PerRobot<T> = List<T, MAX_ROBOTS>;
/// A robot's tracked control points `(x, y)`, µm, world frame: at most [`MAX_TRACKED`].
pub type TrackedPoints = List<(i32, i32), MAX_TRACKED>;
/// A frame's bytes before COBS (type, sequence number, body, CRC): at most [`MAX_FRAME`].
pub type RawFrame = List<u8, MAX_FRAME>;

/// Message types, host to rig below 0x80, rig to host from 0x80.
pub mod kind {
    /// Host: who are you?
    pub const HELLO: u8 = 0x01;
    /// Host: set the control period and the watchdog.
    pub const CONFIGURE: u8 = 0x02;
    /// Host: motors on, holding their present positions.
    pub const ENABLE: u8 = 0x03;
    /// Host: motors off.
    pub const DISABLE: u8 = 0x04;
    /// Host: stop now and latch.
    pub const ESTOP: u8 = 0x05;
    /// Host: clear the latch (motors stay off).
    pub const REARM: u8 = 0x06;
    /// Host: joint targets.
    pub const COMMAND: u8 = 0x07;
    /// Host: nothing to command, send the state.
    pub const HEARTBEAT: u8 = 0x08;
    /// Rig: identity.
    pub const HELLO_REPLY: u8 = 0x81;
    /// Rig: done.
    pub const ACK: u8 = 0x82;
    /// Rig: refused.
    pub const NACK: u8 = 0x83;
    /// Rig: the joints' state.
    pub const STATE: u8 = 0x84;
    /// Rig: a joint's fault began.
    pub const FAULT: u8 = 0x85;
}

/// Why the rig refused a request (`NACK`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Not configured yet.
    NotConfigured = 1,
    /// Emergency-stopped: re-arm first.
    EmergencyStopped = 2,
    /// The command lists another number of joints.
    JointCount = 3,
    /// Unknown message type.
    UnknownMessage = 4,
    /// Motors not enabled.
    NotEnabled = 5,
    /// A field out of its range.
    BadValue = 6,
    /// A stage target beyond an end stop of the linear stage (version 2).
    StageTravel = 7,
    /// A stage speed of 0 or over the linear stage's speed limit (version 2).
    StageSpeed = 8,
    /// A stage target to a rig without a linear stage (version 2).
    NoStage = 9,
}

impl Refusal {
    pub(crate) fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            1 => Refusal::NotConfigured,
            2 => Refusal::EmergencyStopped,
            3 => Refusal::JointCount,
            4 => Refusal::UnknownMessage,
            5 => Refusal::NotEnabled,
            6 => Refusal::BadValue,
            7 => Refusal::StageTravel,
            8 => Refusal::StageSpeed,
            9 => Refusal::NoStage,
            _ => return None,
        })
    }
}

/// The rig's mode, as `STATE` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Not configured.
    Unconfigured = 0,
    /// Configured, motors off.
    Disabled = 1,
    /// Motors on.
    Enabled = 2,
    /// Emergency-stopped, latched.
    EmergencyStopped = 3,
}

impl Mode {
    pub(crate) fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Mode::Unconfigured,
            1 => Mode::Disabled,
            2 => Mode::Enabled,
            3 => Mode::EmergencyStopped,
            _ => return None,
        })
    }
}

/// One joint in a `STATE`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WireJoint {
    /// Encoder position, counts.
    pub position: i32,
    /// Velocity, counts/s.
    pub velocity: i32,
    /// Motor current, mA.
    pub current_ma: i16,
    /// At its current (torque) limit.
    pub saturated: bool,
    /// A fault.
    pub fault: Option<FaultKind>,
}

/// A message of the protocol.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `HELLO`: the host's protocol version.
    Hello {
        /// Version.
        version: u16,
    },
    /// `CONFIGURE`: control period and watchdog.
    Configure {
        /// Control period, µs.
        period_us: u16,
        /// The rig zeroes its outputs this long after the last valid frame, ms.
        watchdog_ms: u16,
    },
    /// `ENABLE`.
    Enable,
    /// `DISABLE`.
    Disable,
    /// `ESTOP`.
    EmergencyStop,
    /// `REARM`.
    Rearm,
    /// `COMMAND`: targets, and optionally velocity and torque feed-forward (one per target)
    /// and a target of the linear stage.
    Command {
        /// Position targets, counts.
        targets: PerJoint<i32>,
        /// Velocity feed-forward, counts/s.
        velocities: Option<PerJoint<i32>>,
        /// Torque feed-forward, mN·m at the joint.
        torques: Option<PerJoint<i16>>,
        /// Where the linear stage goes, and how fast (version 2; flag bit 2).
        stage: Option<StageTarget>,
    },
    /// `HEARTBEAT`.
    Heartbeat,
    /// `HELLO_REPLY`: the rig's identity.
    HelloReply {
        /// Version.
        version: u16,
        /// Encoder counts per joint revolution.
        counts_per_rev: u32,
        /// The rig's control period, µs.
        period_us: u16,
        /// [`crate::capability`] bits: 0 tracked control points, 1 lockstep, 2 a linear
        /// stage, 3 a force gauge, 4 a load cell (bits 2-4 as `instruments` has them).
        capabilities: u8,
        /// Joint names, in the order of every joint array.
        joints: PerJoint<JointName>,
        /// The instruments' descriptors (version 2; none from a version 1 rig).
        instruments: Instruments,
    },
    /// `ACK` of a message.
    Ack {
        /// Its type.
        kind: u8,
        /// Its sequence number.
        seq: u32,
    },
    /// `NACK` of a message.
    Nack {
        /// Its type.
        kind: u8,
        /// Its sequence number.
        seq: u32,
        /// Why.
        reason: Refusal,
    },
    /// `STATE`.
    State {
        /// The sequence number of the message answered.
        answers: u32,
        /// The rig's clock, µs.
        rig_time_us: u64,
        /// Mode.
        mode: Mode,
        /// Joints.
        joints: PerJoint<WireJoint>,
        /// Tracked control points per robot (empty without a tracker).
        tracked: PerRobot<TrackedPoints>,
        /// The instruments' readings (version 2; none from a version 1 rig).
        instruments: InstrumentReadings,
    },
    /// `FAULT`.
    Fault {
        /// Joint index.
        joint: u8,
        /// The fault.
        fault: FaultKind,
        /// The rig's clock, µs.
        rig_time_us: u64,
    },
}

impl Message {
    /// The message's type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Message::Hello { .. } => kind::HELLO,
            Message::Configure { .. } => kind::CONFIGURE,
            Message::Enable => kind::ENABLE,
            Message::Disable => kind::DISABLE,
            Message::EmergencyStop => kind::ESTOP,
            Message::Rearm => kind::REARM,
            Message::Command { .. } => kind::COMMAND,
            Message::Heartbeat => kind::HEARTBEAT,
            Message::HelloReply { .. } => kind::HELLO_REPLY,
            Message::Ack { .. } => kind::ACK,
            Message::Nack { .. } => kind::NACK,
            Message::State { .. } => kind::STATE,
            Message::Fault { .. } => kind::FAULT,
        }
    }
}
