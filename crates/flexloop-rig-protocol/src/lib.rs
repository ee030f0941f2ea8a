//! The rig protocol, version 2 (`docs/rig-protocol.md` is its specification): frames of a
//! message type, a sequence number, a body and a CRC-32, COBS-encoded and ended by a zero byte;
//! little-endian throughout. Encoding and decoding only: no I/O.
//!
//! Version 2 adds the paper's instruments ([`Instruments`]: a linear stage, a force gauge on
//! it, a load cell for the pull) as optional sections appended to version 1's bodies: their
//! descriptors after `HELLO_REPLY`'s names (announced by [`capability`] bits 2-4), their
//! readings after `STATE`'s tracked points, a stage target after `COMMAND`'s lists (flag bit
//! 2). A version 1 frame is a version 2 frame without them, so it decodes as one with no
//! instrument; a version 2 frame without them is byte for byte a version 1 frame.
//!
//! `no_std` and without allocation, so the rig's firmware and the host share one codec. Every
//! list a message carries has a fixed capacity, and the capacities are chosen so that the
//! largest message of each type fits in [`MAX_FRAME`] (checked at compile time):
//!
//! | message | largest raw frame (header 5 + body + CRC 4) |
//! |---|---|
//! | `COMMAND` | 9 + 2 + [`MAX_JOINTS`] × (4 + 4 + 2) + stage target 8 = 179 bytes |
//! | `HELLO_REPLY` | 9 + 10 + [`MAX_JOINTS`] × (1 + [`MAX_JOINT_NAME`]) + descriptors (12 + 12 + 8) = 835 bytes |
//! | `STATE` | 9 + 14 + [`MAX_JOINTS`] × 12 + 1 + [`MAX_ROBOTS`] × (1 + 8 × [`MAX_TRACKED`]) + readings (1 + 5 + 12 + 4) = 754 bytes |
//!
//! A message that exceeds a capacity cannot be built ([`List`] and [`JointName`] refuse the
//! excess with a [`CapacityError`]); bytes that claim more elements than a capacity decode to
//! [`DecodeError::OverCapacity`] naming the count.
//!
//! The error types implement `core::error::Error` (the same trait as `std::error::Error`), so
//! no `std` feature is needed. The one feature, `serde` (off by default), derives
//! serialisation for [`FaultKind`], in `snake_case` as the host's run logs write it.

#![no_std]
#![forbid(unsafe_code)]

mod bounded;
mod cobs;
mod codec;
mod fault;
mod instrument;
mod message;
mod splitter;

pub use bounded::{CapacityError, JointName, List};
pub use cobs::{cobs_decode, cobs_encode};
pub use codec::{decode, encode, DecodeError, EncodeError};
pub use fault::{fault_code, FaultKind};
pub use instrument::{
    capability, command_flag, stage_flag, DescriptorError, ForceSample, GaugeDescriptor,
    InstrumentReadings, Instruments, LoadCellDescriptor, StageDescriptor, StageReading,
    StageTarget, GAUGE_DESCRIPTOR_BYTES, GAUGE_READING_BYTES, LOAD_CELL_DESCRIPTOR_BYTES,
    LOAD_CELL_READING_BYTES, STAGE_DESCRIPTOR_BYTES, STAGE_READING_BYTES, STAGE_TARGET_BYTES,
};
pub use message::{
    kind, Message, Mode, PerJoint, PerRobot, RawFrame, Refusal, TrackedPoints, WireJoint,
};
pub use splitter::FrameSplitter;

/// The protocol's version: 2, with the instruments.
pub const PROTOCOL_VERSION: u16 = 2;

/// The oldest version this codec serves: a version 1 frame decodes as a version 2 frame with
/// no instrument.
pub const OLDEST_PROTOCOL_VERSION: u16 = 1;

/// Whether a rig (or host) of `version` is served: [`OLDEST_PROTOCOL_VERSION`] to
/// [`PROTOCOL_VERSION`].
pub fn version_served(version: u16) -> bool {
    (OLDEST_PROTOCOL_VERSION..=PROTOCOL_VERSION).contains(&version)
}

/// The largest frame, before COBS, in bytes.
pub const MAX_FRAME: usize = 1024;

/// The largest frame on the wire, in bytes: COBS adds one code byte per 254 bytes of a
/// [`MAX_FRAME`] frame and one more, and the closing zero follows. A buffer of this size holds
/// every encoded message.
pub const MAX_WIRE: usize = MAX_FRAME + MAX_FRAME / 254 + 2;

/// The most joints a message lists: [`MAX_ROBOTS`] robots of the prototype's four actuated
/// joints (two per chain).
pub const MAX_JOINTS: usize = 16;

/// The longest joint name, in bytes of UTF-8: a scene names a robot's joints `robot/L1`, so this
/// leaves robot names up to 44 bytes while sixteen of them fit in one `HELLO_REPLY`.
pub const MAX_JOINT_NAME: usize = 48;

/// The most robots a `STATE` tracks: the scenes have one or two (a grasp's pair), four is room.
pub const MAX_ROBOTS: usize = 4;

/// The most tracked control points per robot: the prototype tracks five (the midpoint of each
/// spring link); sixteen allows a spring part of up to sixteen links.
pub const MAX_TRACKED: usize = 16;

/// Header (type, sequence number) and CRC around every body.
const FRAME_OVERHEAD: usize = 1 + 4 + 4;
/// The largest `COMMAND`: flags, count, a target, a velocity and a torque per joint, a stage
/// target.
const LARGEST_COMMAND: usize = FRAME_OVERHEAD + 2 + MAX_JOINTS * (4 + 4 + 2) + STAGE_TARGET_BYTES;
/// The largest `HELLO_REPLY`: its fixed fields, every name at its longest, every instrument's
/// descriptor.
const LARGEST_HELLO_REPLY: usize = FRAME_OVERHEAD
    + 10
    + MAX_JOINTS * (1 + MAX_JOINT_NAME)
    + STAGE_DESCRIPTOR_BYTES
    + GAUGE_DESCRIPTOR_BYTES
    + LOAD_CELL_DESCRIPTOR_BYTES;
/// The largest `STATE`: its fixed fields, every joint, every robot's points, the readings'
/// flags and every instrument's reading.
const LARGEST_STATE: usize = FRAME_OVERHEAD
    + 14
    + MAX_JOINTS * 12
    + 1
    + MAX_ROBOTS * (1 + 8 * MAX_TRACKED)
    + 1
    + STAGE_READING_BYTES
    + GAUGE_READING_BYTES
    + LOAD_CELL_READING_BYTES;

const _: () = assert!(LARGEST_COMMAND <= MAX_FRAME);
const _: () = assert!(LARGEST_HELLO_REPLY <= MAX_FRAME);
const _: () = assert!(LARGEST_STATE <= MAX_FRAME);
// The table above, as documented.
const _: () = assert!(LARGEST_COMMAND == 179);
const _: () = assert!(LARGEST_HELLO_REPLY == 835);
const _: () = assert!(LARGEST_STATE == 754);
// Counts are one byte on the wire.
const _: () = assert!(MAX_JOINTS <= 255 && MAX_JOINT_NAME <= 255);
const _: () = assert!(MAX_ROBOTS <= 255 && MAX_TRACKED <= 255);
