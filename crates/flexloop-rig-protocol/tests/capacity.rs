//! The codec's fixed capacities: the largest messages fit in a frame and round-trip; lists and
//! names refuse what exceeds them; bytes that claim more decode to an error naming the count;
//! encoding into a short buffer or with mismatched lists is an error, never a panic.

use flexloop_rig_protocol::{
    capability, cobs_decode, decode, encode, CapacityError, DecodeError, DescriptorError,
    EncodeError, FaultKind, ForceSample, FrameSplitter, GaugeDescriptor, InstrumentReadings,
    Instruments, JointName, List, LoadCellDescriptor, Message, Mode, PerJoint, PerRobot,
    StageDescriptor, StageReading, StageTarget, TrackedPoints, WireJoint, MAX_FRAME, MAX_JOINTS,
    MAX_JOINT_NAME, MAX_ROBOTS, MAX_TRACKED, MAX_WIRE,
};
use proptest::prelude::*;

fn wire(seq: u32, msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE];
    let n = encode(seq, msg, &mut out).unwrap();
    out[..n].to_vec()
}

/// The raw frame's length (type, sequence number, body, CRC) of an encoded message.
fn raw_len(wire: &[u8]) -> usize {
    cobs_decode(&wire[..wire.len() - 1]).unwrap().len()
}

/// A raw frame (type, sequence number 1, `body`) with its CRC, COBS-encoded, without the zero.
fn frame_of(kind: u8, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![kind, 1, 0, 0, 0];
    raw.extend_from_slice(body);
    raw.extend_from_slice(&crc32fast::hash(&raw).to_le_bytes());
    let mut out = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = flexloop_rig_protocol::cobs_encode(&raw, &mut out).unwrap();
    out.truncate(n - 1);
    out
}

fn full_command() -> Message {
    let targets = PerJoint::try_from_iter((0..MAX_JOINTS as i32).map(|i| i - 8)).unwrap();
    Message::Command {
        targets,
        velocities: Some(targets),
        torques: Some(PerJoint::try_from_iter(targets.iter().map(|&t| t as i16)).unwrap()),
        stage: Some(StageTarget {
            target_um: i32::MIN,
            speed_um_s: u32::MAX,
        }),
    }
}

/// Every instrument, every field at an extreme.
fn all_instruments() -> Instruments {
    Instruments {
        stage: Some(StageDescriptor {
            travel_min_um: i32::MIN,
            travel_max_um: i32::MAX,
            speed_limit_um_s: u32::MAX,
        }),
        gauge: Some(GaugeDescriptor {
            resolution_un: 1,
            range_un: i32::MAX as u32,
            sample_period_us: u32::MAX,
        }),
        load_cell: Some(LoadCellDescriptor {
            resolution_un: i32::MAX as u32,
            range_un: i32::MAX as u32,
        }),
    }
}

fn full_hello_reply() -> Message {
    let name = "n".repeat(MAX_JOINT_NAME);
    Message::HelloReply {
        version: 2,
        counts_per_rev: 204_800,
        period_us: 1_000,
        capabilities: !capability::RESERVED,
        joints: PerJoint::try_from_iter((0..MAX_JOINTS).map(|_| JointName::new(&name).unwrap()))
            .unwrap(),
        instruments: all_instruments(),
    }
}

fn full_state() -> Message {
    let joint = WireJoint {
        position: -1,
        velocity: i32::MAX,
        current_ma: i16::MIN,
        saturated: true,
        fault: Some(FaultKind::Encoder),
    };
    let points = TrackedPoints::try_from_iter((0..MAX_TRACKED as i32).map(|i| (i, -i))).unwrap();
    Message::State {
        answers: u32::MAX,
        rig_time_us: u64::MAX,
        mode: Mode::EmergencyStopped,
        joints: PerJoint::from_slice(&[joint; MAX_JOINTS]).unwrap(),
        tracked: PerRobot::from_slice(&[points; MAX_ROBOTS]).unwrap(),
        instruments: InstrumentReadings {
            stage: Some(StageReading {
                position_um: i32::MIN,
                at_min_stop: true,
                at_max_stop: true,
                moving: true,
            }),
            gauge: Some(ForceSample {
                force_un: i32::MAX,
                sampled_at_us: u64::MAX,
            }),
            load_cell_un: Some(i32::MIN),
        },
    }
}

#[test]
fn the_largest_messages_fit_in_a_frame_as_documented() {
    for (msg, documented) in [
        (full_command(), 179),
        (full_hello_reply(), 835),
        (full_state(), 754),
    ] {
        let w = wire(u32::MAX, &msg);
        assert!(w.len() <= MAX_WIRE);
        assert_eq!(raw_len(&w), documented);
        assert!(documented <= MAX_FRAME);
        assert_eq!(decode(&w[..w.len() - 1]).unwrap(), (u32::MAX, msg));
    }
}

#[test]
fn lists_refuse_more_than_their_capacity() {
    let over = CapacityError {
        capacity: MAX_JOINTS,
    };
    assert_eq!(PerJoint::<i32>::from_slice(&[0; MAX_JOINTS + 1]), Err(over));
    assert_eq!(
        PerJoint::<i32>::try_from_iter(0..=MAX_JOINTS as i32),
        Err(over)
    );
    let mut list = PerJoint::<i32>::from_slice(&[7; MAX_JOINTS - 1]).unwrap();
    assert_eq!(list.extend_from_slice(&[1, 2]), Err(over));
    assert_eq!(
        list.len(),
        MAX_JOINTS - 1,
        "nothing appended when not all fit"
    );
    assert_eq!(list.push(1), Ok(()));
    assert_eq!(list.push(2), Err(over));
    assert_eq!(list.len(), MAX_JOINTS);
    assert_eq!(list.into_iter().filter(|&x| x == 7).count(), MAX_JOINTS - 1);
    list.clear();
    assert!(list.is_empty());
    let tiny: Result<List<u8, 2>, _> = [1u8, 2, 3][..].try_into();
    assert_eq!(tiny, Err(CapacityError { capacity: 2 }));
}

#[test]
fn joint_names_refuse_more_than_their_bytes() {
    let longest = "é".repeat(MAX_JOINT_NAME / 2);
    assert_eq!(JointName::new(&longest).unwrap(), longest.as_str());
    assert_eq!(
        JointName::new(&format!("{longest}x")),
        Err(CapacityError {
            capacity: MAX_JOINT_NAME
        })
    );
    let name = JointName::try_from("left/L1").unwrap();
    assert_eq!(name.to_string(), "left/L1");
    assert_eq!(format!("{name:?}"), "\"left/L1\"");
    assert_eq!(JointName::default(), "");
    let names = PerJoint::from_slice(&[name, JointName::new("left/L2").unwrap()]).unwrap();
    assert_eq!(names.join(", "), "left/L1, left/L2");
    assert!(names
        .iter()
        .map(JointName::as_str)
        .eq(["left/L1", "left/L2"]));
}

/// A `STATE` body of `joints` joints, `robots` robots and `points` points each, every field
/// in range.
fn state_body(joints: usize, robots: usize, points: usize) -> Vec<u8> {
    let mut body = vec![0; 12];
    body.extend_from_slice(&[2, joints as u8]);
    body.extend(std::iter::repeat_n(0u8, 12 * joints));
    body.push(robots as u8);
    for _ in 0..robots {
        body.push(points as u8);
        body.extend(std::iter::repeat_n(0u8, 8 * points));
    }
    body
}

fn over(field: &'static str, capacity: usize) -> Result<(u32, Message), DecodeError> {
    Err(DecodeError::OverCapacity { field, capacity })
}

#[test]
fn decoding_more_than_a_capacity_names_the_count() {
    assert!(decode(&frame_of(
        0x84,
        &state_body(MAX_JOINTS, MAX_ROBOTS, MAX_TRACKED)
    ))
    .is_ok());
    assert_eq!(
        decode(&frame_of(0x84, &state_body(MAX_JOINTS + 1, 0, 0))),
        over("joint count", MAX_JOINTS)
    );
    assert_eq!(
        decode(&frame_of(0x84, &state_body(1, MAX_ROBOTS + 1, 0))),
        over("tracked robots", MAX_ROBOTS)
    );
    assert_eq!(
        decode(&frame_of(0x84, &state_body(1, 1, MAX_TRACKED + 1))),
        over("tracked points", MAX_TRACKED)
    );
    let mut command = vec![0b11, MAX_JOINTS as u8 + 1];
    command.extend(std::iter::repeat_n(0u8, 10 * (MAX_JOINTS + 1)));
    assert_eq!(
        decode(&frame_of(0x07, &command)),
        over("joint count", MAX_JOINTS)
    );
    // With a stage target after the lists, the count is still what is named.
    let mut command = vec![0b111, MAX_JOINTS as u8 + 1];
    command.extend(std::iter::repeat_n(0u8, 10 * (MAX_JOINTS + 1) + 8));
    assert_eq!(
        decode(&frame_of(0x07, &command)),
        over("joint count", MAX_JOINTS)
    );
}

/// The readings section of every instrument, all zero but the flags.
fn all_readings() -> Vec<u8> {
    let mut r = vec![capability::INSTRUMENTS];
    r.extend(std::iter::repeat_n(0u8, 5 + 12 + 4));
    r
}

#[test]
fn the_readings_after_a_full_state_fit_and_after_an_over_capacity_one_are_not_read() {
    let mut full = state_body(MAX_JOINTS, MAX_ROBOTS, MAX_TRACKED);
    full.extend_from_slice(&all_readings());
    let frame = frame_of(0x84, &full);
    let Ok((_, Message::State { instruments, .. })) = decode(&frame) else {
        panic!("a full STATE with every reading decodes")
    };
    assert_eq!(instruments.flags(), capability::INSTRUMENTS);
    assert_eq!(cobs_decode(&frame).unwrap().len(), 754);
    // A count over its capacity is named, whatever follows it.
    let mut body = state_body(1, MAX_ROBOTS + 1, 0);
    body.extend_from_slice(&all_readings());
    assert_eq!(
        decode(&frame_of(0x84, &body)),
        over("tracked robots", MAX_ROBOTS)
    );
    // Readings beyond the largest frame: the frame is too long.
    let mut long = full.clone();
    long.extend(std::iter::repeat_n(1u8, MAX_FRAME - 754 + 1));
    assert_eq!(decode(&frame_of(0x84, &long)), Err(DecodeError::Long));
    // One byte more than the readings announce.
    full.push(0);
    assert_eq!(decode(&frame_of(0x84, &full)), Err(DecodeError::Trailing));
}

#[test]
fn decoding_too_many_or_too_long_names_names_the_count() {
    let reply = |names: &[Vec<u8>]| {
        let mut body = vec![1, 0, 0, 32, 3, 0, 0xe8, 3, 1, names.len() as u8];
        for n in names {
            body.push(n.len() as u8);
            body.extend_from_slice(n);
        }
        decode(&frame_of(0x81, &body))
    };
    assert!(reply(&vec![vec![b'j'; MAX_JOINT_NAME]; MAX_JOINTS]).is_ok());
    assert_eq!(
        reply(&vec![vec![b'j'; 2]; MAX_JOINTS + 1]),
        over("joint count", MAX_JOINTS)
    );
    assert_eq!(
        reply(&[vec![b'j'; MAX_JOINT_NAME + 1]]),
        over("name length", MAX_JOINT_NAME)
    );
    assert_eq!(
        reply(&[vec![0xff, b'j']]),
        Err(DecodeError::BadValue("name"))
    );
}

#[test]
fn a_short_buffer_or_mismatched_lists_are_errors() {
    let msg = full_state();
    let needed = wire(1, &msg).len();
    let mut out = vec![0u8; needed];
    for short in 0..needed {
        assert_eq!(
            encode(1, &msg, &mut out[..short]),
            Err(EncodeError::BufferTooSmall)
        );
    }
    assert_eq!(encode(1, &msg, &mut out), Ok(needed));
    let targets = PerJoint::from_slice(&[1, 2, 3]).unwrap();
    let command = |velocities, torques| Message::Command {
        targets,
        velocities,
        torques,
        stage: None,
    };
    assert_eq!(
        encode(
            1,
            &command(Some(PerJoint::from_slice(&[1]).unwrap()), None),
            &mut out
        ),
        Err(EncodeError::ListLength("velocities"))
    );
    assert_eq!(
        encode(1, &command(None, Some(PerJoint::new())), &mut out),
        Err(EncodeError::ListLength("torques"))
    );
}

#[test]
fn the_splitter_counts_and_drops_overlong_frames() {
    let heartbeat = wire(3, &Message::Heartbeat);
    let mut stream = vec![0x55; MAX_WIRE];
    stream.push(0);
    stream.extend_from_slice(&heartbeat);
    let mut splitter = FrameSplitter::new();
    let mut frames = Vec::new();
    // In pieces, as a transport delivers them.
    for piece in stream.chunks(100) {
        splitter.feed(piece, |f| frames.push(decode(f)));
    }
    assert_eq!(splitter.overlong(), 1);
    assert_eq!(
        frames,
        [Err(DecodeError::Short), Ok((3, Message::Heartbeat))]
    );
    // The longest a frame can be is kept whole.
    let mut longest = vec![0x55; MAX_WIRE - 1];
    longest.push(0);
    let mut lengths = Vec::new();
    splitter.feed(&longest, |f| lengths.push(f.len()));
    assert_eq!((lengths, splitter.overlong()), (vec![MAX_WIRE - 1], 1));
}

#[test]
fn over_long_bytes_are_long() {
    assert_eq!(decode(&[0x55; MAX_WIRE + 1]), Err(DecodeError::Long));
    let mut ones = vec![0xff];
    ones.extend_from_slice(&[1; 254]);
    let five_blocks = ones.repeat(5);
    assert_eq!(cobs_decode(&five_blocks), Err(DecodeError::Long));
}

#[test]
fn errors_and_faults_read_as_before() {
    let texts = [
        (DecodeError::Cobs, "not valid COBS"),
        (DecodeError::Short, "shorter than a header and its CRC"),
        (DecodeError::Long, "longer than 1024 bytes"),
        (DecodeError::Crc, "CRC mismatch"),
        (DecodeError::UnknownKind(0x7f), "unknown message type 0x7f"),
        (DecodeError::Truncated("x"), "the body ends inside `x`"),
        (DecodeError::BadValue("mode"), "`mode` out of range"),
        (DecodeError::Trailing, "bytes after the body"),
        (
            DecodeError::OverCapacity {
                field: "joint count",
                capacity: 16,
            },
            "`joint count` is more than the capacity of 16",
        ),
    ];
    for (e, text) in texts {
        assert_eq!(e.to_string(), text);
    }
    let faults = [
        (FaultKind::Stall, "stall"),
        (FaultKind::Stuck, "stuck joint"),
        (FaultKind::OverTorque, "over torque"),
        (FaultKind::Encoder, "encoder fault"),
    ];
    for (f, text) in faults {
        assert_eq!(f.to_string(), text);
    }
    let e: &dyn std::error::Error = &EncodeError::ListLength("torques");
    assert_eq!(
        e.to_string(),
        "`torques` does not have one value per target"
    );
    let e: &dyn std::error::Error = &EncodeError::ReservedBits("capabilities");
    assert_eq!(e.to_string(), "`capabilities` has a reserved bit set");
    for (e, text) in [
        (
            DescriptorError::StageTravel,
            "`stage travel` out of range: travel_min_um is above travel_max_um",
        ),
        (
            DescriptorError::StageSpeedLimit,
            "`stage speed limit` out of range: speed_limit_um_s is 0",
        ),
        (
            DescriptorError::GaugeSamplePeriod,
            "`gauge sample period` out of range: sample_period_us is 0",
        ),
        (
            DescriptorError::LoadCellResolution,
            "`load cell resolution` out of range: resolution_un is 0",
        ),
    ] {
        assert_eq!(e.to_string(), text);
    }
}

fn a_state_up_to_capacity() -> impl Strategy<Value = Message> {
    let joint = (any::<i32>(), any::<i32>(), any::<i16>(), any::<bool>()).prop_map(
        |(position, velocity, current_ma, saturated)| WireJoint {
            position,
            velocity,
            current_ma,
            saturated,
            fault: None,
        },
    );
    (
        prop::collection::vec(joint, 0..=MAX_JOINTS),
        prop::collection::vec(
            prop::collection::vec((any::<i32>(), any::<i32>()), 0..=MAX_TRACKED),
            0..=MAX_ROBOTS,
        ),
        any::<bool>(),
    )
        .prop_map(|(joints, tracked, with_readings)| Message::State {
            answers: 1,
            rig_time_us: 2,
            mode: Mode::Disabled,
            joints: PerJoint::from_slice(&joints).unwrap(),
            tracked: PerRobot::try_from_iter(
                tracked
                    .iter()
                    .map(|r| TrackedPoints::from_slice(r).unwrap()),
            )
            .unwrap(),
            instruments: if with_readings {
                InstrumentReadings {
                    stage: Some(StageReading::default()),
                    gauge: Some(ForceSample::default()),
                    load_cell_un: Some(-1),
                }
            } else {
                InstrumentReadings::NONE
            },
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn states_and_names_up_to_capacity_round_trip(
        state in a_state_up_to_capacity(),
        names in prop::collection::vec("[a-zé/]{0,24}", 0..=MAX_JOINTS),
    ) {
        let reply = Message::HelloReply {
            version: 2,
            counts_per_rev: 1,
            period_us: 1,
            capabilities: capability::INSTRUMENTS,
            joints: PerJoint::try_from_iter(names.iter().map(|n| JointName::new(n).unwrap())).unwrap(),
            instruments: all_instruments(),
        };
        for msg in [state, reply] {
            let w = wire(5, &msg);
            prop_assert!(raw_len(&w) <= MAX_FRAME);
            prop_assert_eq!(decode(&w[..w.len() - 1]).unwrap(), (5, msg));
        }
    }
}
