//! The rig protocol, version 1 (`docs/rig-protocol.md` is its specification): frames of a
//! message type, a sequence number, a body and a CRC-32, COBS-encoded and ended by a zero byte;
//! little-endian throughout. Encoding and decoding only: no I/O.
//!
//! `no_std` and without allocation, so the rig's firmware and the host share one codec. Every
//! list a message carries has a fixed capacity, and the capacities are chosen so that the
//! largest message of each type fits in [`MAX_FRAME`] (checked at compile time):
//!
//! | message | largest raw frame (header 5 + body + CRC 4) |
//! |---|---|
//! | `COMMAND` | 9 + 2 + [`MAX_JOINTS`] × (4 + 4 + 2) = 171 bytes |
//! | `HELLO_REPLY` | 9 + 10 + [`MAX_JOINTS`] × (1 + [`MAX_JOINT_NAME`]) = 803 bytes |
//! | `STATE` | 9 + 14 + [`MAX_JOINTS`] × 12 + 1 + [`MAX_ROBOTS`] × (1 + 8 × [`MAX_TRACKED`]) = 732 bytes |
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
mod message;
mod splitter;

pub use bounded::{CapacityError, JointName, List};
pub use cobs::{cobs_decode, cobs_encode};
pub use codec::{decode, encode, DecodeError, EncodeError};
pub use fault::{fault_code, FaultKind};
pub use message::{
    capability, kind, Message, Mode, PerJoint, PerRobot, RawFrame, Refusal, TrackedPoints,
    WireJoint,
};
pub use splitter::FrameSplitter;

/// The protocol's version.
pub const PROTOCOL_VERSION: u16 = 1;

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
/// The largest `COMMAND`: flags, count, and a target, a velocity and a torque per joint.
const LARGEST_COMMAND: usize = FRAME_OVERHEAD + 2 + MAX_JOINTS * (4 + 4 + 2);
/// The largest `HELLO_REPLY`: its fixed fields, then every name at its longest.
const LARGEST_HELLO_REPLY: usize = FRAME_OVERHEAD + 10 + MAX_JOINTS * (1 + MAX_JOINT_NAME);
/// The largest `STATE`: its fixed fields, every joint, every robot's points.
const LARGEST_STATE: usize =
    FRAME_OVERHEAD + 14 + MAX_JOINTS * 12 + 1 + MAX_ROBOTS * (1 + 8 * MAX_TRACKED);

const _: () = assert!(LARGEST_COMMAND <= MAX_FRAME);
const _: () = assert!(LARGEST_HELLO_REPLY <= MAX_FRAME);
const _: () = assert!(LARGEST_STATE <= MAX_FRAME);
// Counts are one byte on the wire.
const _: () = assert!(MAX_JOINTS <= 255 && MAX_JOINT_NAME <= 255);
const _: () = assert!(MAX_ROBOTS <= 255 && MAX_TRACKED <= 255);
