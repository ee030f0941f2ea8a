//! The rig protocol, version 1 (`docs/rig-protocol.md` is its specification): frames of a
//! message type, a sequence number, a body and a CRC-32, COBS-encoded and ended by a zero byte;
//! little-endian throughout. Encoding and decoding only: no I/O.

use std::fmt;

/// The protocol's version.
pub const PROTOCOL_VERSION: u16 = 1;
/// The largest frame, before COBS, in bytes.
pub const MAX_FRAME: usize = 1024;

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
}

impl Refusal {
    fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            1 => Refusal::NotConfigured,
            2 => Refusal::EmergencyStopped,
            3 => Refusal::JointCount,
            4 => Refusal::UnknownMessage,
            5 => Refusal::NotEnabled,
            6 => Refusal::BadValue,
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
    fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Mode::Unconfigured,
            1 => Mode::Disabled,
            2 => Mode::Enabled,
            3 => Mode::EmergencyStopped,
            _ => return None,
        })
    }
}

/// Fault codes on the wire.
pub fn fault_code(f: Option<super::FaultKind>) -> u8 {
    use super::FaultKind::*;
    match f {
        None => 0,
        Some(Stall) => 1,
        Some(Stuck) => 2,
        Some(OverTorque) => 3,
        Some(Encoder) => 4,
    }
}

fn fault_from(c: u8) -> Result<Option<super::FaultKind>, DecodeError> {
    use super::FaultKind::*;
    Ok(match c {
        0 => None,
        1 => Some(Stall),
        2 => Some(Stuck),
        3 => Some(OverTorque),
        4 => Some(Encoder),
        _ => return Err(DecodeError::BadValue("fault code")),
    })
}

/// One joint in a `STATE`.
#[derive(Debug, Clone, Copy, PartialEq)]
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
    pub fault: Option<super::FaultKind>,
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
    /// `COMMAND`: targets, and optionally velocity and torque feed-forward.
    Command {
        /// Position targets, counts.
        targets: Vec<i32>,
        /// Velocity feed-forward, counts/s.
        velocities: Option<Vec<i32>>,
        /// Torque feed-forward, mN·m at the joint.
        torques: Option<Vec<i16>>,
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
        /// Bit 0: the state carries tracked control points.
        capabilities: u8,
        /// Joint names, in the order of every joint array.
        joints: Vec<String>,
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
        joints: Vec<WireJoint>,
        /// Tracked control points per robot, µm, world frame (empty without a tracker).
        tracked: Vec<Vec<(i32, i32)>>,
    },
    /// `FAULT`.
    Fault {
        /// Joint index.
        joint: u8,
        /// The fault.
        fault: super::FaultKind,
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

/// Why bytes are not a frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// Not valid COBS.
    Cobs,
    /// Shorter than a header and a CRC.
    Short,
    /// Longer than [`MAX_FRAME`].
    Long,
    /// The CRC does not match.
    Crc,
    /// An unknown message type.
    UnknownKind(u8),
    /// The body ends early.
    Truncated(&'static str),
    /// A field out of its range.
    BadValue(&'static str),
    /// Bytes after the body.
    Trailing,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Cobs => f.write_str("not valid COBS"),
            DecodeError::Short => f.write_str("shorter than a header and its CRC"),
            DecodeError::Long => write!(f, "longer than {MAX_FRAME} bytes"),
            DecodeError::Crc => f.write_str("CRC mismatch"),
            DecodeError::UnknownKind(k) => write!(f, "unknown message type 0x{k:02x}"),
            DecodeError::Truncated(what) => write!(f, "the body ends inside `{what}`"),
            DecodeError::BadValue(what) => write!(f, "`{what}` out of range"),
            DecodeError::Trailing => f.write_str("bytes after the body"),
        }
    }
}

/// COBS encoding of `data` (no zero byte in the result), with the closing zero appended.
pub fn cobs_encode(data: &[u8], out: &mut Vec<u8>) {
    let mut code_at = out.len();
    out.push(0);
    let mut code = 1u8;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xff {
                out[code_at] = code;
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out[code_at] = code;
    out.push(0);
}

/// COBS decoding of one frame's bytes (without its closing zero).
pub fn cobs_decode(data: &[u8]) -> Result<Vec<u8>, DecodeError> {
    let mut out = Vec::with_capacity(data.len());
    let mut i = 0;
    while i < data.len() {
        let code = data[i] as usize;
        let end = i + code;
        if code == 0 || end > data.len() || data[i + 1..end].contains(&0) {
            return Err(DecodeError::Cobs);
        }
        out.extend_from_slice(&data[i + 1..end]);
        i = end;
        // A block shorter than 254 bytes stands for its bytes and a zero, but for the last.
        if code < 0xff && i < data.len() {
            out.push(0);
        }
        if out.len() > MAX_FRAME {
            return Err(DecodeError::Long);
        }
    }
    Ok(out)
}

struct W(Vec<u8>);

impl W {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
}

/// Encodes a message with its sequence number into a complete frame (COBS, closing zero).
pub fn encode(seq: u32, msg: &Message, out: &mut Vec<u8>) {
    let mut w = W(Vec::with_capacity(64));
    w.u8(msg.kind());
    w.u32(seq);
    match msg {
        Message::Hello { version } => w.u16(*version),
        Message::Configure {
            period_us,
            watchdog_ms,
        } => {
            w.u16(*period_us);
            w.u16(*watchdog_ms);
        }
        Message::Enable
        | Message::Disable
        | Message::EmergencyStop
        | Message::Rearm
        | Message::Heartbeat => {}
        Message::Command {
            targets,
            velocities,
            torques,
        } => {
            w.u8(u8::from(velocities.is_some()) | (u8::from(torques.is_some()) << 1));
            w.u8(targets.len() as u8);
            targets.iter().for_each(|&t| w.i32(t));
            if let Some(v) = velocities {
                v.iter().for_each(|&x| w.i32(x));
            }
            if let Some(t) = torques {
                t.iter().for_each(|&x| w.i16(x));
            }
        }
        Message::HelloReply {
            version,
            counts_per_rev,
            period_us,
            capabilities,
            joints,
        } => {
            w.u16(*version);
            w.u32(*counts_per_rev);
            w.u16(*period_us);
            w.u8(*capabilities);
            w.u8(joints.len() as u8);
            for j in joints {
                let b = j.as_bytes();
                w.u8(b.len().min(255) as u8);
                w.0.extend_from_slice(&b[..b.len().min(255)]);
            }
        }
        Message::Ack { kind, seq } => {
            w.u8(*kind);
            w.u32(*seq);
        }
        Message::Nack { kind, seq, reason } => {
            w.u8(*kind);
            w.u32(*seq);
            w.u8(*reason as u8);
        }
        Message::State {
            answers,
            rig_time_us,
            mode,
            joints,
            tracked,
        } => {
            w.u32(*answers);
            w.u64(*rig_time_us);
            w.u8(*mode as u8);
            w.u8(joints.len() as u8);
            for j in joints {
                w.i32(j.position);
                w.i32(j.velocity);
                w.i16(j.current_ma);
                w.u8(u8::from(j.saturated) | (u8::from(j.fault.is_some()) << 1));
                w.u8(fault_code(j.fault));
            }
            w.u8(tracked.len() as u8);
            for robot in tracked {
                w.u8(robot.len() as u8);
                for &(x, y) in robot {
                    w.i32(x);
                    w.i32(y);
                }
            }
        }
        Message::Fault {
            joint,
            fault,
            rig_time_us,
        } => {
            w.u8(*joint);
            w.u8(fault_code(Some(*fault)));
            w.u64(*rig_time_us);
        }
    }
    let crc = crc32fast::hash(&w.0);
    w.u32(crc);
    cobs_encode(&w.0, out);
}

struct R<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> R<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or(DecodeError::Truncated(what))?;
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, DecodeError> {
        Ok(self.take(1, what)?[0])
    }
    fn u16(&mut self, what: &'static str) -> Result<u16, DecodeError> {
        let s = self.take(2, what)?;
        Ok(u16::from_le_bytes([s[0], s[1]]))
    }
    fn i16(&mut self, what: &'static str) -> Result<i16, DecodeError> {
        Ok(self.u16(what)? as i16)
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, DecodeError> {
        let s = self.take(4, what)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn i32(&mut self, what: &'static str) -> Result<i32, DecodeError> {
        Ok(self.u32(what)? as i32)
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, DecodeError> {
        let s = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(u64::from_le_bytes(a))
    }
}

/// Decodes one frame's bytes (without the closing zero): its sequence number and message. A frame
/// whose CRC does not match is never decoded further.
pub fn decode(frame: &[u8]) -> Result<(u32, Message), DecodeError> {
    if frame.len() > MAX_FRAME + MAX_FRAME / 254 + 2 {
        return Err(DecodeError::Long);
    }
    let raw = cobs_decode(frame)?;
    if raw.len() < 9 {
        return Err(DecodeError::Short);
    }
    let (body, crc) = raw.split_at(raw.len() - 4);
    if crc32fast::hash(body) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
        return Err(DecodeError::Crc);
    }
    let mut r = R { b: body, at: 0 };
    let k = r.u8("type")?;
    let seq = r.u32("sequence")?;
    let list = |r: &mut R<'_>, n: usize, what| -> Result<Vec<i32>, DecodeError> {
        (0..n).map(|_| r.i32(what)).collect()
    };
    let msg = match k {
        kind::HELLO => Message::Hello {
            version: r.u16("version")?,
        },
        kind::CONFIGURE => Message::Configure {
            period_us: r.u16("period_us")?,
            watchdog_ms: r.u16("watchdog_ms")?,
        },
        kind::ENABLE => Message::Enable,
        kind::DISABLE => Message::Disable,
        kind::ESTOP => Message::EmergencyStop,
        kind::REARM => Message::Rearm,
        kind::HEARTBEAT => Message::Heartbeat,
        kind::COMMAND => {
            let flags = r.u8("flags")?;
            if flags & !0b11 != 0 {
                return Err(DecodeError::BadValue("flags"));
            }
            let n = r.u8("joint count")? as usize;
            let targets = list(&mut r, n, "targets")?;
            let velocities = if flags & 1 != 0 {
                Some(list(&mut r, n, "velocities")?)
            } else {
                None
            };
            let torques = if flags & 2 != 0 {
                Some((0..n).map(|_| r.i16("torques")).collect::<Result<_, _>>()?)
            } else {
                None
            };
            Message::Command {
                targets,
                velocities,
                torques,
            }
        }
        kind::HELLO_REPLY => {
            let version = r.u16("version")?;
            let counts_per_rev = r.u32("counts_per_rev")?;
            let period_us = r.u16("period_us")?;
            let capabilities = r.u8("capabilities")?;
            let n = r.u8("joint count")? as usize;
            let mut joints = Vec::with_capacity(n);
            for _ in 0..n {
                let len = r.u8("name length")? as usize;
                let name = std::str::from_utf8(r.take(len, "name")?)
                    .map_err(|_| DecodeError::BadValue("name"))?;
                joints.push(name.to_string());
            }
            Message::HelloReply {
                version,
                counts_per_rev,
                period_us,
                capabilities,
                joints,
            }
        }
        kind::ACK => Message::Ack {
            kind: r.u8("acked type")?,
            seq: r.u32("acked sequence")?,
        },
        kind::NACK => Message::Nack {
            kind: r.u8("refused type")?,
            seq: r.u32("refused sequence")?,
            reason: Refusal::from_code(r.u8("reason")?).ok_or(DecodeError::BadValue("reason"))?,
        },
        kind::STATE => {
            let answers = r.u32("answers")?;
            let rig_time_us = r.u64("rig time")?;
            let mode = Mode::from_code(r.u8("mode")?).ok_or(DecodeError::BadValue("mode"))?;
            let n = r.u8("joint count")? as usize;
            let mut joints = Vec::with_capacity(n);
            for _ in 0..n {
                let position = r.i32("position")?;
                let velocity = r.i32("velocity")?;
                let current_ma = r.i16("current")?;
                let flags = r.u8("joint flags")?;
                let fault = fault_from(r.u8("fault code")?)?;
                if flags & !0b11 != 0 || (flags & 2 != 0) != fault.is_some() {
                    return Err(DecodeError::BadValue("joint flags"));
                }
                joints.push(WireJoint {
                    position,
                    velocity,
                    current_ma,
                    saturated: flags & 1 != 0,
                    fault,
                });
            }
            let robots = r.u8("tracked robots")? as usize;
            let mut tracked = Vec::with_capacity(robots);
            for _ in 0..robots {
                let m = r.u8("tracked points")? as usize;
                let mut pts = Vec::with_capacity(m);
                for _ in 0..m {
                    pts.push((r.i32("x")?, r.i32("y")?));
                }
                tracked.push(pts);
            }
            Message::State {
                answers,
                rig_time_us,
                mode,
                joints,
                tracked,
            }
        }
        kind::FAULT => Message::Fault {
            joint: r.u8("joint")?,
            fault: fault_from(r.u8("fault code")?)?.ok_or(DecodeError::BadValue("fault code"))?,
            rig_time_us: r.u64("rig time")?,
        },
        other => return Err(DecodeError::UnknownKind(other)),
    };
    if r.at != body.len() {
        return Err(DecodeError::Trailing);
    }
    Ok((seq, msg))
}

/// Splits a byte stream into frames at zero bytes, keeping an unfinished frame for the next bytes.
#[derive(Debug, Default)]
pub struct FrameSplitter {
    partial: Vec<u8>,
    overflow: bool,
}

impl FrameSplitter {
    /// Feeds bytes; calls `frame` with every complete frame's bytes (without the zero). A frame
    /// that grew beyond the largest possible is dropped whole, reported as an empty slice.
    pub fn feed(&mut self, bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        for &b in bytes {
            if b == 0 {
                if self.overflow {
                    frame(&[]);
                } else if !self.partial.is_empty() {
                    frame(&self.partial);
                }
                self.partial.clear();
                self.overflow = false;
            } else if self.partial.len() < 2 * MAX_FRAME {
                self.partial.push(b);
            } else {
                self.overflow = true;
            }
        }
    }
}
