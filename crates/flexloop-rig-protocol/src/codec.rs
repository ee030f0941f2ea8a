//! Messages to frames and back.

use crate::cobs::CobsWriter;
use crate::fault::{fault_code, fault_from};
use crate::instrument::{capability, command_flag, stage_flag};
use crate::message::{kind, Message, Mode, Refusal, WireJoint};
use crate::{
    cobs_decode, DescriptorError, ForceSample, GaugeDescriptor, InstrumentReadings, Instruments,
    JointName, List, LoadCellDescriptor, StageDescriptor, StageReading, StageTarget, TrackedPoints,
    MAX_FRAME, MAX_JOINT_NAME, MAX_WIRE,
};
use core::fmt;

/// Why a message was not encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer is too short for the frame ([`MAX_WIRE`] bytes always suffice).
    BufferTooSmall,
    /// A `COMMAND`'s list (named) does not have one value per target.
    ListLength(&'static str),
    /// A field (named) has a reserved bit set.
    ReservedBits(&'static str),
    /// `HELLO_REPLY`'s capability bit of an instrument (named) disagrees with its descriptor:
    /// set the bit and give the descriptor, or neither.
    Capability(&'static str),
    /// An instrument descriptor's field out of its range.
    Descriptor(DescriptorError),
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::BufferTooSmall => write!(
                f,
                "the output buffer is too short for the frame ({MAX_WIRE} bytes always suffice)"
            ),
            EncodeError::ListLength(what) => {
                write!(f, "`{what}` does not have one value per target")
            }
            EncodeError::ReservedBits(what) => write!(f, "`{what}` has a reserved bit set"),
            EncodeError::Capability(what) => write!(
                f,
                "the capability bit of the {what} disagrees with its descriptor (give both or neither)"
            ),
            EncodeError::Descriptor(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why bytes are not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
    /// A count (named) claims more elements than this codec's capacity for them.
    OverCapacity {
        /// The count's field.
        field: &'static str,
        /// The capacity.
        capacity: usize,
    },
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
            DecodeError::OverCapacity { field, capacity } => {
                write!(f, "`{field}` is more than the capacity of {capacity}")
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// A frame being written: COBS-encoded as it goes, its CRC summed as it goes.
struct W<'a> {
    cobs: CobsWriter<'a>,
    crc: crc32fast::Hasher,
}

impl W<'_> {
    fn bytes(&mut self, b: &[u8]) -> Result<(), EncodeError> {
        self.crc.update(b);
        b.iter().try_for_each(|&x| self.cobs.byte(x))
    }
    fn u8(&mut self, v: u8) -> Result<(), EncodeError> {
        self.bytes(&[v])
    }
    fn u16(&mut self, v: u16) -> Result<(), EncodeError> {
        self.bytes(&v.to_le_bytes())
    }
    fn i16(&mut self, v: i16) -> Result<(), EncodeError> {
        self.bytes(&v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) -> Result<(), EncodeError> {
        self.bytes(&v.to_le_bytes())
    }
    fn i32(&mut self, v: i32) -> Result<(), EncodeError> {
        self.bytes(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) -> Result<(), EncodeError> {
        self.bytes(&v.to_le_bytes())
    }
    /// A list's count: at most its capacity, at most 255 (checked at compile time).
    fn count(&mut self, n: usize) -> Result<(), EncodeError> {
        self.u8(n as u8)
    }
    /// The CRC of everything written, then the closing zero; the frame's length.
    fn finish(self) -> Result<usize, EncodeError> {
        let W { mut cobs, crc } = self;
        for b in crc.finalize().to_le_bytes() {
            cobs.byte(b)?;
        }
        cobs.finish()
    }
}

/// Encodes a message with its sequence number into a complete frame (COBS, closing zero) in
/// `out`; the frame's length. A buffer of [`MAX_WIRE`] bytes holds every message: the
/// capacities keep every raw frame within [`MAX_FRAME`] (checked at compile time).
pub fn encode(seq: u32, msg: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut w = W {
        cobs: CobsWriter::new(out)?,
        crc: crc32fast::Hasher::new(),
    };
    w.u8(msg.kind())?;
    w.u32(seq)?;
    body(&mut w, msg)?;
    w.finish()
}

fn body(w: &mut W<'_>, msg: &Message) -> Result<(), EncodeError> {
    match msg {
        Message::Hello { version } => w.u16(*version),
        Message::Configure {
            period_us,
            watchdog_ms,
        } => {
            w.u16(*period_us)?;
            w.u16(*watchdog_ms)
        }
        Message::Enable
        | Message::Disable
        | Message::EmergencyStop
        | Message::Rearm
        | Message::Heartbeat => Ok(()),
        Message::Command {
            targets,
            velocities,
            torques,
            stage,
        } => command(
            w,
            targets,
            velocities.as_deref(),
            torques.as_deref(),
            stage.as_ref(),
        ),
        Message::HelloReply {
            version,
            counts_per_rev,
            period_us,
            capabilities,
            joints,
            instruments,
        } => {
            check_capabilities(*capabilities, instruments)?;
            w.u16(*version)?;
            w.u32(*counts_per_rev)?;
            w.u16(*period_us)?;
            w.u8(*capabilities)?;
            w.count(joints.len())?;
            joints.iter().try_for_each(|name| {
                w.count(name.len())?;
                w.bytes(name.as_bytes())
            })?;
            descriptors(w, instruments)
        }
        Message::Ack { kind, seq } => {
            w.u8(*kind)?;
            w.u32(*seq)
        }
        Message::Nack { kind, seq, reason } => {
            w.u8(*kind)?;
            w.u32(*seq)?;
            w.u8(*reason as u8)
        }
        Message::State {
            answers,
            rig_time_us,
            mode,
            joints,
            tracked,
            instruments,
        } => {
            w.u32(*answers)?;
            w.u64(*rig_time_us)?;
            w.u8(*mode as u8)?;
            state_lists(w, joints, tracked)?;
            readings(w, instruments)
        }
        Message::Fault {
            joint,
            fault,
            rig_time_us,
        } => {
            w.u8(*joint)?;
            w.u8(fault_code(Some(*fault)))?;
            w.u64(*rig_time_us)
        }
    }
}

fn command(
    w: &mut W<'_>,
    targets: &[i32],
    velocities: Option<&[i32]>,
    torques: Option<&[i16]>,
    stage: Option<&StageTarget>,
) -> Result<(), EncodeError> {
    if velocities.is_some_and(|v| v.len() != targets.len()) {
        return Err(EncodeError::ListLength("velocities"));
    }
    if torques.is_some_and(|t| t.len() != targets.len()) {
        return Err(EncodeError::ListLength("torques"));
    }
    let flag = |on: bool, bit: u8| if on { bit } else { 0 };
    w.u8(flag(velocities.is_some(), command_flag::VELOCITIES)
        | flag(torques.is_some(), command_flag::TORQUES)
        | flag(stage.is_some(), command_flag::STAGE_TARGET))?;
    w.count(targets.len())?;
    targets.iter().try_for_each(|&t| w.i32(t))?;
    velocities
        .unwrap_or_default()
        .iter()
        .try_for_each(|&v| w.i32(v))?;
    torques
        .unwrap_or_default()
        .iter()
        .try_for_each(|&t| w.i16(t))?;
    if let Some(s) = stage {
        w.i32(s.target_um)?;
        w.u32(s.speed_um_s)?;
    }
    Ok(())
}

/// `HELLO_REPLY`'s capabilities: no reserved bit, the instruments' bits as the descriptors.
fn check_capabilities(capabilities: u8, instruments: &Instruments) -> Result<(), EncodeError> {
    if capabilities & capability::RESERVED != 0 {
        return Err(EncodeError::ReservedBits("capabilities"));
    }
    let differ = (capabilities ^ instruments.capability_bits()) & capability::INSTRUMENTS;
    for (bit, name) in [
        (capability::LINEAR_STAGE, "linear stage"),
        (capability::FORCE_GAUGE, "force gauge"),
        (capability::LOAD_CELL, "load cell"),
    ] {
        if differ & bit != 0 {
            return Err(EncodeError::Capability(name));
        }
    }
    instruments.check().map_err(EncodeError::Descriptor)
}

/// The descriptors of the instruments present, in bit order, after the joint names.
fn descriptors(w: &mut W<'_>, instruments: &Instruments) -> Result<(), EncodeError> {
    if let Some(s) = instruments.stage {
        w.i32(s.travel_min_um)?;
        w.i32(s.travel_max_um)?;
        w.u32(s.speed_limit_um_s)?;
    }
    if let Some(g) = instruments.gauge {
        w.u32(g.resolution_un)?;
        w.u32(g.range_un)?;
        w.u32(g.sample_period_us)?;
    }
    if let Some(l) = instruments.load_cell {
        w.u32(l.resolution_un)?;
        w.u32(l.range_un)?;
    }
    Ok(())
}

/// `STATE`'s readings section: nothing without a reading (a version 1 body), otherwise their
/// flags and the readings present, in bit order.
fn readings(w: &mut W<'_>, readings: &InstrumentReadings) -> Result<(), EncodeError> {
    let flags = readings.flags();
    if flags == 0 {
        return Ok(());
    }
    w.u8(flags)?;
    if let Some(s) = readings.stage {
        w.i32(s.position_um)?;
        let flag = |on: bool, bit: u8| if on { bit } else { 0 };
        w.u8(flag(s.at_min_stop, stage_flag::AT_MIN_STOP)
            | flag(s.at_max_stop, stage_flag::AT_MAX_STOP)
            | flag(s.moving, stage_flag::MOVING))?;
    }
    if let Some(g) = readings.gauge {
        w.i32(g.force_un)?;
        w.u64(g.sampled_at_us)?;
    }
    if let Some(f) = readings.load_cell_un {
        w.i32(f)?;
    }
    Ok(())
}

fn state_lists(
    w: &mut W<'_>,
    joints: &[WireJoint],
    tracked: &[TrackedPoints],
) -> Result<(), EncodeError> {
    w.count(joints.len())?;
    for j in joints {
        w.i32(j.position)?;
        w.i32(j.velocity)?;
        w.i16(j.current_ma)?;
        w.u8(u8::from(j.saturated) | (u8::from(j.fault.is_some()) << 1))?;
        w.u8(fault_code(j.fault))?;
    }
    w.count(tracked.len())?;
    for robot in tracked {
        w.count(robot.len())?;
        robot.iter().try_for_each(|&(x, y)| {
            w.i32(x)?;
            w.i32(y)
        })?;
    }
    Ok(())
}

/// A frame's body being read; every read names its field for the error.
struct R<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> R<'a> {
    /// Whether bytes are left: a version 2 section follows the version 1 body.
    fn more(&self) -> bool {
        self.at < self.b.len()
    }
    fn take<const K: usize>(&mut self, what: &'static str) -> Result<[u8; K], DecodeError> {
        let mut a = [0; K];
        a.copy_from_slice(self.slice(K, what)?);
        Ok(a)
    }
    fn slice(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or(DecodeError::Truncated(what))?;
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, DecodeError> {
        Ok(u8::from_le_bytes(self.take(what)?))
    }
    fn u16(&mut self, what: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.take(what)?))
    }
    fn i16(&mut self, what: &'static str) -> Result<i16, DecodeError> {
        Ok(i16::from_le_bytes(self.take(what)?))
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }
    fn i32(&mut self, what: &'static str) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.take(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }

    /// `n` elements (as the field `count` claims), each read by `item`.
    fn list<T: Copy + Default, const N: usize>(
        &mut self,
        n: usize,
        count: &'static str,
        mut item: impl FnMut(&mut Self) -> Result<T, DecodeError>,
    ) -> Result<List<T, N>, DecodeError> {
        let over = DecodeError::OverCapacity {
            field: count,
            capacity: N,
        };
        if n > N {
            return Err(over);
        }
        let mut list = List::new();
        for _ in 0..n {
            list.push(item(self)?).map_err(|_| over)?;
        }
        Ok(list)
    }

    /// A count byte, then that many elements.
    fn counted<T: Copy + Default, const N: usize>(
        &mut self,
        count: &'static str,
        item: impl FnMut(&mut Self) -> Result<T, DecodeError>,
    ) -> Result<List<T, N>, DecodeError> {
        let n = usize::from(self.u8(count)?);
        self.list(n, count, item)
    }

    fn name(&mut self) -> Result<JointName, DecodeError> {
        let over = DecodeError::OverCapacity {
            field: "name length",
            capacity: MAX_JOINT_NAME,
        };
        let len = usize::from(self.u8("name length")?);
        if len > MAX_JOINT_NAME {
            return Err(over);
        }
        let name = core::str::from_utf8(self.slice(len, "name")?)
            .map_err(|_| DecodeError::BadValue("name"))?;
        JointName::new(name).map_err(|_| over)
    }

    fn joint(&mut self) -> Result<WireJoint, DecodeError> {
        let position = self.i32("position")?;
        let velocity = self.i32("velocity")?;
        let current_ma = self.i16("current")?;
        let flags = self.u8("joint flags")?;
        let fault = fault_from(self.u8("fault code")?)?;
        if flags & !0b11 != 0 || (flags & 2 != 0) != fault.is_some() {
            return Err(DecodeError::BadValue("joint flags"));
        }
        Ok(WireJoint {
            position,
            velocity,
            current_ma,
            saturated: flags & 1 != 0,
            fault,
        })
    }
}

/// Decodes one frame's bytes (without the closing zero): its sequence number and message. A frame
/// whose CRC does not match is never decoded further.
pub fn decode(frame: &[u8]) -> Result<(u32, Message), DecodeError> {
    // Cheaply refused before decoding: more bytes than any frame's COBS.
    if frame.len() > MAX_WIRE {
        return Err(DecodeError::Long);
    }
    let raw = cobs_decode(frame)?;
    if raw.len() < 9 {
        return Err(DecodeError::Short);
    }
    let (body, crc) = raw.split_last_chunk::<4>().ok_or(DecodeError::Short)?;
    if crc32fast::hash(body).to_le_bytes() != *crc {
        return Err(DecodeError::Crc);
    }
    let mut r = R { b: body, at: 0 };
    let k = r.u8("type")?;
    let seq = r.u32("sequence")?;
    let msg = message(&mut r, k)?;
    if r.at != body.len() {
        return Err(DecodeError::Trailing);
    }
    Ok((seq, msg))
}

fn message(r: &mut R<'_>, k: u8) -> Result<Message, DecodeError> {
    Ok(match k {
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
        kind::COMMAND => command_from(r)?,
        kind::HELLO_REPLY => hello_reply_from(r)?,
        kind::ACK => Message::Ack {
            kind: r.u8("acked type")?,
            seq: r.u32("acked sequence")?,
        },
        kind::NACK => Message::Nack {
            kind: r.u8("refused type")?,
            seq: r.u32("refused sequence")?,
            reason: Refusal::from_code(r.u8("reason")?).ok_or(DecodeError::BadValue("reason"))?,
        },
        kind::STATE => Message::State {
            answers: r.u32("answers")?,
            rig_time_us: r.u64("rig time")?,
            mode: Mode::from_code(r.u8("mode")?).ok_or(DecodeError::BadValue("mode"))?,
            joints: r.counted("joint count", R::joint)?,
            tracked: r.counted("tracked robots", |r| {
                r.counted("tracked points", |r| Ok((r.i32("x")?, r.i32("y")?)))
            })?,
            instruments: readings_from(r)?,
        },
        kind::FAULT => Message::Fault {
            joint: r.u8("joint")?,
            fault: fault_from(r.u8("fault code")?)?.ok_or(DecodeError::BadValue("fault code"))?,
            rig_time_us: r.u64("rig time")?,
        },
        other => return Err(DecodeError::UnknownKind(other)),
    })
}

fn command_from(r: &mut R<'_>) -> Result<Message, DecodeError> {
    let flags = r.u8("flags")?;
    if flags & command_flag::RESERVED != 0 {
        return Err(DecodeError::BadValue("flags"));
    }
    let n = usize::from(r.u8("joint count")?);
    let targets = r.list(n, "joint count", |r| r.i32("targets"))?;
    let velocities = if flags & command_flag::VELOCITIES != 0 {
        Some(r.list(n, "joint count", |r| r.i32("velocities"))?)
    } else {
        None
    };
    let torques = if flags & command_flag::TORQUES != 0 {
        Some(r.list(n, "joint count", |r| r.i16("torques"))?)
    } else {
        None
    };
    let stage = if flags & command_flag::STAGE_TARGET != 0 {
        Some(StageTarget {
            target_um: r.i32("stage target")?,
            speed_um_s: r.u32("stage speed")?,
        })
    } else {
        None
    };
    Ok(Message::Command {
        targets,
        velocities,
        torques,
        stage,
    })
}

fn hello_reply_from(r: &mut R<'_>) -> Result<Message, DecodeError> {
    let version = r.u16("version")?;
    let counts_per_rev = r.u32("counts_per_rev")?;
    let period_us = r.u16("period_us")?;
    let capabilities = r.u8("capabilities")?;
    if capabilities & capability::RESERVED != 0 {
        return Err(DecodeError::BadValue("capabilities"));
    }
    let joints = r.counted("joint count", R::name)?;
    let has = |bit: u8| capabilities & bit != 0;
    let mut instruments = Instruments::NONE;
    if has(capability::LINEAR_STAGE) {
        instruments.stage = Some(StageDescriptor {
            travel_min_um: r.i32("stage travel min")?,
            travel_max_um: r.i32("stage travel max")?,
            speed_limit_um_s: r.u32("stage speed limit")?,
        });
    }
    if has(capability::FORCE_GAUGE) {
        instruments.gauge = Some(GaugeDescriptor {
            resolution_un: r.u32("gauge resolution")?,
            range_un: r.u32("gauge range")?,
            sample_period_us: r.u32("gauge sample period")?,
        });
    }
    if has(capability::LOAD_CELL) {
        instruments.load_cell = Some(LoadCellDescriptor {
            resolution_un: r.u32("load cell resolution")?,
            range_un: r.u32("load cell range")?,
        });
    }
    instruments
        .check()
        .map_err(|e| DecodeError::BadValue(e.field()))?;
    Ok(Message::HelloReply {
        version,
        counts_per_rev,
        period_us,
        capabilities,
        joints,
        instruments,
    })
}

/// `STATE`'s readings section: absent in a version 1 body (no readings), else its flags and
/// the readings they announce.
fn readings_from(r: &mut R<'_>) -> Result<InstrumentReadings, DecodeError> {
    let mut readings = InstrumentReadings::NONE;
    if !r.more() {
        return Ok(readings);
    }
    let flags = r.u8("instrument flags")?;
    if flags & !capability::INSTRUMENTS != 0 {
        return Err(DecodeError::BadValue("instrument flags"));
    }
    if flags & capability::LINEAR_STAGE != 0 {
        let position_um = r.i32("stage position")?;
        let f = r.u8("stage flags")?;
        if f & stage_flag::RESERVED != 0 {
            return Err(DecodeError::BadValue("stage flags"));
        }
        readings.stage = Some(StageReading {
            position_um,
            at_min_stop: f & stage_flag::AT_MIN_STOP != 0,
            at_max_stop: f & stage_flag::AT_MAX_STOP != 0,
            moving: f & stage_flag::MOVING != 0,
        });
    }
    if flags & capability::FORCE_GAUGE != 0 {
        readings.gauge = Some(ForceSample {
            force_un: r.i32("gauge force")?,
            sampled_at_us: r.u64("gauge sample time")?,
        });
    }
    if flags & capability::LOAD_CELL != 0 {
        readings.load_cell_un = Some(r.i32("load cell force")?);
    }
    Ok(readings)
}
