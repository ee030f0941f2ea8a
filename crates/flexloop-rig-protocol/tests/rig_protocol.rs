//! The rig protocol's codec: a frame built by hand from the specification decodes; every message
//! round-trips; random and mutated bytes never panic the decoder and never yield a frame whose CRC
//! does not match (property tests).

use flexloop_rig_protocol::{
    capability, cobs_decode, cobs_encode, decode, encode, DecodeError, DescriptorError,
    EncodeError, FaultKind, ForceSample, FrameSplitter, GaugeDescriptor, InstrumentReadings,
    Instruments, JointName, LoadCellDescriptor, Message, Mode, PerJoint, PerRobot, Refusal,
    StageDescriptor, StageReading, StageTarget, TrackedPoints, WireJoint, MAX_WIRE,
};
use proptest::prelude::*;

/// COBS written out from the specification, independently of the codec's.
fn cobs_by_hand(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for block in data.split(|&b| b == 0) {
        let mut rest = block;
        loop {
            let take = rest.len().min(254);
            out.push(take as u8 + 1);
            out.extend_from_slice(&rest[..take]);
            rest = &rest[take..];
            if take < 254 {
                break;
            }
            if rest.is_empty() {
                break;
            }
        }
    }
    out.push(0);
    out
}

/// The complete frame of `msg`, closing zero included.
fn wire(seq: u32, msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE];
    let n = encode(seq, msg, &mut out).unwrap();
    out[..n].to_vec()
}

/// A raw frame (type, sequence number 1, `body`) with its CRC, COBS-encoded by hand, without
/// the closing zero.
fn frame_by_hand(kind: u8, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![kind, 1, 0, 0, 0];
    raw.extend_from_slice(body);
    raw.extend_from_slice(&crc32fast::hash(&raw).to_le_bytes());
    let mut w = cobs_by_hand(&raw);
    w.pop();
    w
}

#[test]
fn the_crc_is_ieee_802_3() {
    assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
}

#[test]
fn a_heartbeat_built_by_hand_decodes() {
    let mut raw = vec![0x08, 0x01, 0x00, 0x00, 0x00];
    let crc = crc32fast::hash(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let by_hand = cobs_by_hand(&raw);
    assert_eq!(wire(1, &Message::Heartbeat), by_hand);
    assert_eq!(
        decode(&by_hand[..by_hand.len() - 1]).unwrap(),
        (1, Message::Heartbeat)
    );
}

/// A version 1 `STATE` body, as version 1's encoder wrote it: one joint, one robot's point.
fn v1_state_body() -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&7u32.to_le_bytes()); // answers
    body.extend_from_slice(&123_456u64.to_le_bytes()); // rig time
    body.extend_from_slice(&[2, 1]); // enabled, one joint
    body.extend_from_slice(&(-5i32).to_le_bytes());
    body.extend_from_slice(&40i32.to_le_bytes());
    body.extend_from_slice(&(-300i16).to_le_bytes());
    body.extend_from_slice(&[0b11, 2]); // saturated, a fault: stuck
    body.extend_from_slice(&[1, 1]); // one robot, one point
    body.extend_from_slice(&1_000i32.to_le_bytes());
    body.extend_from_slice(&(-2_000i32).to_le_bytes());
    body
}

/// The message of [`v1_state_body`], with `instruments`.
fn v1_state(instruments: InstrumentReadings) -> Message {
    let joint = WireJoint {
        position: -5,
        velocity: 40,
        current_ma: -300,
        saturated: true,
        fault: Some(FaultKind::Stuck),
    };
    Message::State {
        answers: 7,
        rig_time_us: 123_456,
        mode: Mode::Enabled,
        joints: PerJoint::from_slice(&[joint]).unwrap(),
        tracked: PerRobot::from_slice(&[TrackedPoints::from_slice(&[(1_000, -2_000)]).unwrap()])
            .unwrap(),
        instruments,
    }
}

#[test]
fn a_v1_state_built_by_hand_decodes_with_no_instruments_and_encodes_alike() {
    let by_hand = frame_by_hand(0x84, &v1_state_body());
    let state = v1_state(InstrumentReadings::NONE);
    assert_eq!(decode(&by_hand).unwrap(), (1, state.clone()));
    // Without readings a version 2 STATE is byte for byte a version 1 one.
    assert_eq!(wire(1, &state), [by_hand, vec![0]].concat());
}

#[test]
fn a_v2_state_built_by_hand_decodes_its_readings_and_encodes_alike() {
    let mut body = v1_state_body();
    body.push(0b1_1100); // stage, gauge, load cell
    body.extend_from_slice(&12_345i32.to_le_bytes());
    body.push(0b101); // at the low end stop, moving
    body.extend_from_slice(&(-1_500_000i32).to_le_bytes());
    body.extend_from_slice(&123_000u64.to_le_bytes());
    body.extend_from_slice(&2_500_000i32.to_le_bytes());
    let by_hand = frame_by_hand(0x84, &body);
    let state = v1_state(InstrumentReadings {
        stage: Some(StageReading {
            position_um: 12_345,
            at_min_stop: true,
            at_max_stop: false,
            moving: true,
        }),
        gauge: Some(ForceSample {
            force_un: -1_500_000,
            sampled_at_us: 123_000,
        }),
        load_cell_un: Some(2_500_000),
    });
    assert_eq!(decode(&by_hand).unwrap(), (1, state.clone()));
    assert_eq!(wire(1, &state), [by_hand, vec![0]].concat());
    // Only the load cell: its flag alone, then its force.
    let mut body = v1_state_body();
    body.push(capability::LOAD_CELL);
    body.extend_from_slice(&(-7i32).to_le_bytes());
    let only_load_cell = v1_state(InstrumentReadings {
        load_cell_un: Some(-7),
        ..InstrumentReadings::NONE
    });
    assert_eq!(
        decode(&frame_by_hand(0x84, &body)).unwrap(),
        (1, only_load_cell)
    );
    // A rig may send the section with no flag: no readings.
    let mut body = v1_state_body();
    body.push(0);
    assert_eq!(
        decode(&frame_by_hand(0x84, &body)).unwrap(),
        (1, v1_state(InstrumentReadings::NONE))
    );
}

#[test]
fn a_v1_hello_reply_and_v1_commands_built_by_hand_decode_with_no_instruments() {
    let mut body = Vec::new();
    body.extend_from_slice(&1u16.to_le_bytes());
    body.extend_from_slice(&204_800u32.to_le_bytes());
    body.extend_from_slice(&1_000u16.to_le_bytes());
    body.extend_from_slice(&[1, 2, 2, b'L', b'1', 2, b'R', b'1']);
    let names = ["L1", "R1"].map(|n| JointName::new(n).unwrap());
    let reply = Message::HelloReply {
        version: 1,
        counts_per_rev: 204_800,
        period_us: 1_000,
        capabilities: 1,
        joints: PerJoint::from_slice(&names).unwrap(),
        instruments: Instruments::NONE,
    };
    assert_eq!(decode(&frame_by_hand(0x81, &body)).unwrap(), (1, reply));

    let mut body = vec![0b10, 2]; // torques follow, two joints
    for t in [100i32, -100] {
        body.extend_from_slice(&t.to_le_bytes());
    }
    for t in [5i16, -5] {
        body.extend_from_slice(&t.to_le_bytes());
    }
    let command = Message::Command {
        targets: PerJoint::from_slice(&[100, -100]).unwrap(),
        velocities: None,
        torques: Some(PerJoint::from_slice(&[5, -5]).unwrap()),
        stage: None,
    };
    assert_eq!(decode(&frame_by_hand(0x07, &body)).unwrap(), (1, command));
    // Both lists, as version 1 wrote them.
    let mut body = vec![0b11, 1];
    body.extend_from_slice(&7i32.to_le_bytes());
    body.extend_from_slice(&(-8i32).to_le_bytes());
    body.extend_from_slice(&9i16.to_le_bytes());
    let command = Message::Command {
        targets: PerJoint::from_slice(&[7]).unwrap(),
        velocities: Some(PerJoint::from_slice(&[-8]).unwrap()),
        torques: Some(PerJoint::from_slice(&[9]).unwrap()),
        stage: None,
    };
    assert_eq!(decode(&frame_by_hand(0x07, &body)).unwrap(), (1, command));
}

/// The three instruments of the paper's bench: a 50 mm stage at up to 5 mm/s, a 50 N gauge of
/// 1 mN sampled at 1 kHz, a 100 N load cell of 10 mN.
fn bench_instruments() -> Instruments {
    Instruments {
        stage: Some(StageDescriptor {
            travel_min_um: 0,
            travel_max_um: 50_000,
            speed_limit_um_s: 5_000,
        }),
        gauge: Some(GaugeDescriptor {
            resolution_un: 1_000,
            range_un: 50_000_000,
            sample_period_us: 1_000,
        }),
        load_cell: Some(LoadCellDescriptor {
            resolution_un: 10_000,
            range_un: 100_000_000,
        }),
    }
}

/// A version 2 `HELLO_REPLY` body, one joint `L1`, the capabilities `caps`, then `tail`.
fn v2_hello_body(caps: u8, tail: &[u8]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&2u16.to_le_bytes());
    body.extend_from_slice(&204_800u32.to_le_bytes());
    body.extend_from_slice(&1_000u16.to_le_bytes());
    body.extend_from_slice(&[caps, 1, 2, b'L', b'1']);
    body.extend_from_slice(tail);
    body
}

/// The descriptors of [`bench_instruments`] as bytes, in bit order.
fn bench_descriptor_bytes() -> Vec<u8> {
    let mut tail = Vec::new();
    for v in [0i32, 50_000] {
        tail.extend_from_slice(&v.to_le_bytes());
    }
    for v in [5_000u32, 1_000, 50_000_000, 1_000, 10_000, 100_000_000] {
        tail.extend_from_slice(&v.to_le_bytes());
    }
    tail
}

#[test]
fn a_v2_hello_reply_and_command_built_by_hand_decode_and_encode_alike() {
    let body = v2_hello_body(0b1_1101, &bench_descriptor_bytes());
    let reply = Message::HelloReply {
        version: 2,
        counts_per_rev: 204_800,
        period_us: 1_000,
        capabilities: capability::TRACKER | capability::INSTRUMENTS,
        joints: PerJoint::from_slice(&[JointName::new("L1").unwrap()]).unwrap(),
        instruments: bench_instruments(),
    };
    let by_hand = frame_by_hand(0x81, &body);
    assert_eq!(decode(&by_hand).unwrap(), (1, reply.clone()));
    assert_eq!(wire(1, &reply), [by_hand, vec![0]].concat());
    // The lockstep bit carries no descriptor.
    let lockstep = Message::HelloReply {
        version: 2,
        counts_per_rev: 204_800,
        period_us: 1_000,
        capabilities: capability::LOCKSTEP,
        joints: PerJoint::from_slice(&[JointName::new("L1").unwrap()]).unwrap(),
        instruments: Instruments::NONE,
    };
    assert_eq!(
        decode(&frame_by_hand(0x81, &v2_hello_body(0b10, &[]))).unwrap(),
        (1, lockstep)
    );

    let mut body = vec![0b101, 1]; // velocities and a stage target follow, one joint
    body.extend_from_slice(&100i32.to_le_bytes());
    body.extend_from_slice(&(-3i32).to_le_bytes());
    body.extend_from_slice(&25_000i32.to_le_bytes());
    body.extend_from_slice(&2_000u32.to_le_bytes());
    let command = Message::Command {
        targets: PerJoint::from_slice(&[100]).unwrap(),
        velocities: Some(PerJoint::from_slice(&[-3]).unwrap()),
        torques: None,
        stage: Some(StageTarget {
            target_um: 25_000,
            speed_um_s: 2_000,
        }),
    };
    let by_hand = frame_by_hand(0x07, &body);
    assert_eq!(decode(&by_hand).unwrap(), (1, command.clone()));
    assert_eq!(wire(1, &command), [by_hand, vec![0]].concat());
}

#[test]
fn the_new_refusals_decode_with_their_codes() {
    for (code, reason) in [
        (7, Refusal::StageTravel),
        (8, Refusal::StageSpeed),
        (9, Refusal::NoStage),
    ] {
        let mut body = vec![0x07];
        body.extend_from_slice(&5u32.to_le_bytes());
        body.push(code);
        let nack = Message::Nack {
            kind: 0x07,
            seq: 5,
            reason,
        };
        assert_eq!(decode(&frame_by_hand(0x83, &body)).unwrap(), (1, nack));
        assert_eq!(reason as u8, code);
    }
    let mut body = vec![0x07, 5, 0, 0, 0, 10];
    assert_eq!(
        decode(&frame_by_hand(0x83, &body)),
        Err(DecodeError::BadValue("reason"))
    );
    body[5] = 0;
    assert_eq!(
        decode(&frame_by_hand(0x83, &body)),
        Err(DecodeError::BadValue("reason"))
    );
}

#[test]
fn malformed_instrument_fields_name_the_field() {
    let d = bench_descriptor_bytes();
    let bad = |kind: u8, body: &[u8]| decode(&frame_by_hand(kind, body));
    // Reserved capability bits.
    for caps in [1 << 5, 1 << 6, 1 << 7] {
        assert_eq!(
            bad(0x81, &v2_hello_body(caps, &[])),
            Err(DecodeError::BadValue("capabilities"))
        );
    }
    // A descriptor announced and cut off, or missing: named by its field.
    assert_eq!(
        bad(0x81, &v2_hello_body(capability::LINEAR_STAGE, &d[..10])),
        Err(DecodeError::Truncated("stage speed limit"))
    );
    assert_eq!(
        bad(0x81, &v2_hello_body(capability::FORCE_GAUGE, &[])),
        Err(DecodeError::Truncated("gauge resolution"))
    );
    assert_eq!(
        bad(0x81, &v2_hello_body(capability::LOAD_CELL, &d[20..27])),
        Err(DecodeError::Truncated("load cell range"))
    );
    // A descriptor not announced: bytes after the body.
    assert_eq!(
        bad(0x81, &v2_hello_body(capability::LINEAR_STAGE, &d[..16])),
        Err(DecodeError::Trailing)
    );
    // A descriptor out of its range.
    let stage = |min: i32, max: i32, speed: u32| {
        let mut t = Vec::new();
        t.extend_from_slice(&min.to_le_bytes());
        t.extend_from_slice(&max.to_le_bytes());
        t.extend_from_slice(&speed.to_le_bytes());
        bad(0x81, &v2_hello_body(capability::LINEAR_STAGE, &t))
    };
    assert_eq!(stage(10, 9, 1), Err(DecodeError::BadValue("stage travel")));
    assert_eq!(
        stage(0, 9, 0),
        Err(DecodeError::BadValue("stage speed limit"))
    );
    assert!(stage(9, 9, 1).is_ok(), "a travel of one point is a travel");
    let gauge = |resolution: u32, range: u32, period: u32| {
        let mut t = Vec::new();
        for v in [resolution, range, period] {
            t.extend_from_slice(&v.to_le_bytes());
        }
        bad(0x81, &v2_hello_body(capability::FORCE_GAUGE, &t))
    };
    assert_eq!(
        gauge(0, 10, 1),
        Err(DecodeError::BadValue("gauge resolution"))
    );
    assert_eq!(gauge(10, 9, 1), Err(DecodeError::BadValue("gauge range")));
    assert_eq!(
        gauge(1, i32::MAX as u32 + 1, 1),
        Err(DecodeError::BadValue("gauge range"))
    );
    assert_eq!(
        gauge(1, 10, 0),
        Err(DecodeError::BadValue("gauge sample period"))
    );
    let mut t = Vec::new();
    for v in [10u32, 0] {
        t.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(
        bad(0x81, &v2_hello_body(capability::LOAD_CELL, &t)),
        Err(DecodeError::BadValue("load cell range"))
    );

    // STATE: reserved bits of the readings' flags (tracker and lockstep bits included) and of
    // the stage's flags; readings cut off.
    for flags in [capability::TRACKER, capability::LOCKSTEP, 1 << 7] {
        let mut body = v1_state_body();
        body.push(flags);
        assert_eq!(
            bad(0x84, &body),
            Err(DecodeError::BadValue("instrument flags"))
        );
    }
    let mut body = v1_state_body();
    body.push(capability::LINEAR_STAGE);
    body.extend_from_slice(&0i32.to_le_bytes());
    body.push(1 << 3);
    assert_eq!(bad(0x84, &body), Err(DecodeError::BadValue("stage flags")));
    let mut body = v1_state_body();
    body.push(capability::FORCE_GAUGE);
    body.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
    assert_eq!(
        bad(0x84, &body),
        Err(DecodeError::Truncated("gauge sample time"))
    );
    let mut body = v1_state_body();
    body.extend_from_slice(&[capability::LOAD_CELL, 1, 2, 3, 4, 5]);
    assert_eq!(bad(0x84, &body), Err(DecodeError::Trailing));

    // COMMAND: a stage target announced and cut off; a reserved flag.
    let mut body = vec![0b100, 0];
    body.extend_from_slice(&5i32.to_le_bytes());
    assert_eq!(bad(0x07, &body), Err(DecodeError::Truncated("stage speed")));
    assert_eq!(bad(0x07, &[0b1000, 0]), Err(DecodeError::BadValue("flags")));
}

#[test]
fn a_hello_reply_whose_bits_disagree_with_its_descriptors_is_not_encoded() {
    let reply = |capabilities: u8, instruments: Instruments| Message::HelloReply {
        version: 2,
        counts_per_rev: 1,
        period_us: 1,
        capabilities,
        joints: PerJoint::new(),
        instruments,
    };
    let mut out = [0u8; MAX_WIRE];
    let all = bench_instruments();
    let cases = [
        (
            reply(capability::INSTRUMENTS, Instruments::NONE),
            EncodeError::Capability("linear stage"),
        ),
        (
            reply(capability::INSTRUMENTS, Instruments { gauge: None, ..all }),
            EncodeError::Capability("force gauge"),
        ),
        (
            reply(capability::LINEAR_STAGE | capability::FORCE_GAUGE, all),
            EncodeError::Capability("load cell"),
        ),
        (
            reply(0, Instruments { stage: None, ..all }),
            EncodeError::Capability("force gauge"),
        ),
        (
            reply(1 << 5, Instruments::NONE),
            EncodeError::ReservedBits("capabilities"),
        ),
        (
            reply(
                capability::LINEAR_STAGE,
                Instruments {
                    stage: Some(StageDescriptor {
                        travel_min_um: 1,
                        travel_max_um: 0,
                        speed_limit_um_s: 1,
                    }),
                    ..Instruments::NONE
                },
            ),
            EncodeError::Descriptor(DescriptorError::StageTravel),
        ),
    ];
    for (msg, e) in cases {
        assert_eq!(encode(1, &msg, &mut out), Err(e), "{msg:?}");
    }
    assert_eq!(
        EncodeError::Capability("load cell").to_string(),
        "the capability bit of the load cell disagrees with its descriptor (give both or neither)"
    );
    assert_eq!(
        EncodeError::Descriptor(DescriptorError::GaugeRange).to_string(),
        "`gauge range` out of range: range_un is below resolution_un or above 2 147 483 647 µN"
    );
}

#[test]
fn cobs_handles_long_runs_and_zeros() {
    for data in [
        vec![],
        vec![0],
        vec![0, 0],
        vec![1; 253],
        vec![1; 254],
        vec![1; 255],
        vec![7; 600],
        (0..=255u8).cycle().take(900).collect::<Vec<_>>(),
    ] {
        let mut enc = vec![0u8; data.len() + data.len() / 254 + 2];
        let n = cobs_encode(&data, &mut enc).unwrap();
        let enc = &enc[..n];
        assert_eq!(enc.last(), Some(&0));
        assert!(!enc[..enc.len() - 1].contains(&0));
        assert_eq!(
            cobs_decode(&enc[..enc.len() - 1]).unwrap().as_slice(),
            &data[..]
        );
    }
}

fn a_fault() -> impl Strategy<Value = Option<FaultKind>> {
    prop_oneof![
        Just(None),
        Just(Some(FaultKind::Stall)),
        Just(Some(FaultKind::Stuck)),
        Just(Some(FaultKind::OverTorque)),
        Just(Some(FaultKind::Encoder)),
    ]
}

fn a_stage_target() -> impl Strategy<Value = Option<StageTarget>> {
    prop::option::of(
        (any::<i32>(), any::<u32>()).prop_map(|(target_um, speed_um_s)| StageTarget {
            target_um,
            speed_um_s,
        }),
    )
}

/// Any valid set of descriptors, each present or not.
pub fn some_instruments() -> impl Strategy<Value = Instruments> {
    let stage =
        (any::<i32>(), any::<i32>(), 1..=u32::MAX).prop_map(|(a, b, speed)| StageDescriptor {
            travel_min_um: a.min(b),
            travel_max_um: a.max(b),
            speed_limit_um_s: speed,
        });
    let force = (1..=i32::MAX as u32, 1..=i32::MAX as u32).prop_map(|(a, b)| (a.min(b), a.max(b)));
    let gauge = (force.clone(), 1..=u32::MAX).prop_map(|((resolution_un, range_un), period)| {
        GaugeDescriptor {
            resolution_un,
            range_un,
            sample_period_us: period,
        }
    });
    let load_cell = force.prop_map(|(resolution_un, range_un)| LoadCellDescriptor {
        resolution_un,
        range_un,
    });
    (
        prop::option::of(stage),
        prop::option::of(gauge),
        prop::option::of(load_cell),
    )
        .prop_map(|(stage, gauge, load_cell)| Instruments {
            stage,
            gauge,
            load_cell,
        })
}

/// Any readings, each present or not.
pub fn some_readings() -> impl Strategy<Value = InstrumentReadings> {
    let stage = (any::<i32>(), any::<bool>(), any::<bool>(), any::<bool>()).prop_map(
        |(position_um, at_min_stop, at_max_stop, moving)| StageReading {
            position_um,
            at_min_stop,
            at_max_stop,
            moving,
        },
    );
    let gauge = (any::<i32>(), any::<u64>()).prop_map(|(force_un, sampled_at_us)| ForceSample {
        force_un,
        sampled_at_us,
    });
    (
        prop::option::of(stage),
        prop::option::of(gauge),
        prop::option::of(any::<i32>()),
    )
        .prop_map(|(stage, gauge, load_cell_un)| InstrumentReadings {
            stage,
            gauge,
            load_cell_un,
        })
}

fn a_message() -> impl Strategy<Value = Message> {
    let joint = (
        any::<i32>(),
        any::<i32>(),
        any::<i16>(),
        any::<bool>(),
        a_fault(),
    )
        .prop_map(
            |(position, velocity, current_ma, saturated, fault)| WireJoint {
                position,
                velocity,
                current_ma,
                saturated,
                fault,
            },
        );
    prop_oneof![
        any::<u16>().prop_map(|version| Message::Hello { version }),
        (any::<u16>(), any::<u16>()).prop_map(|(period_us, watchdog_ms)| Message::Configure {
            period_us,
            watchdog_ms
        }),
        Just(Message::Enable),
        Just(Message::EmergencyStop),
        Just(Message::Heartbeat),
        (
            prop::collection::vec(any::<i32>(), 0..12),
            any::<bool>(),
            any::<bool>(),
            a_stage_target()
        )
            .prop_map(|(targets, v, t, stage)| Message::Command {
                velocities: v
                    .then(|| PerJoint::try_from_iter(targets.iter().map(|x| x / 2)).unwrap()),
                torques: t
                    .then(|| PerJoint::try_from_iter(targets.iter().map(|&x| x as i16)).unwrap()),
                targets: PerJoint::from_slice(&targets).unwrap(),
                stage,
            }),
        (
            any::<u32>(),
            any::<u64>(),
            prop::collection::vec(joint, 0..10),
            prop::collection::vec(
                prop::collection::vec((any::<i32>(), any::<i32>()), 0..6),
                0..3
            ),
            some_readings()
        )
            .prop_map(|(answers, rig_time_us, joints, tracked, instruments)| {
                Message::State {
                    answers,
                    rig_time_us,
                    mode: Mode::Enabled,
                    joints: PerJoint::from_slice(&joints).unwrap(),
                    tracked: PerRobot::try_from_iter(
                        tracked
                            .iter()
                            .map(|r| TrackedPoints::from_slice(r).unwrap()),
                    )
                    .unwrap(),
                    instruments,
                }
            }),
        (
            any::<u32>(),
            prop::collection::vec("[A-Za-z0-9/]{1,12}", 0..10),
            0u8..4,
            some_instruments(),
            1u16..=2,
        )
            .prop_map(|(counts_per_rev, joints, low_bits, instruments, version)| {
                Message::HelloReply {
                    version,
                    counts_per_rev,
                    period_us: 1000,
                    capabilities: low_bits | instruments.capability_bits(),
                    joints: PerJoint::try_from_iter(
                        joints.iter().map(|j| JointName::new(j).unwrap()),
                    )
                    .unwrap(),
                    instruments,
                }
            }),
        (any::<u8>(), any::<u32>(), 1u8..=9).prop_map(|(kind, seq, code)| Message::Nack {
            kind,
            seq,
            reason: [
                Refusal::NotConfigured,
                Refusal::EmergencyStopped,
                Refusal::JointCount,
                Refusal::UnknownMessage,
                Refusal::NotEnabled,
                Refusal::BadValue,
                Refusal::StageTravel,
                Refusal::StageSpeed,
                Refusal::NoStage,
            ][usize::from(code - 1)]
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_message_round_trips(seq in any::<u32>(), msg in a_message()) {
        let wire = wire(seq, &msg);
        prop_assert_eq!(wire.iter().filter(|&&b| b == 0).count(), 1);
        prop_assert_eq!(decode(&wire[..wire.len() - 1]).unwrap(), (seq, msg));
    }

    #[test]
    fn random_bytes_never_panic_and_never_pass_a_bad_crc(bytes in prop::collection::vec(any::<u8>(), 0..1500)) {
        let mut splitter = FrameSplitter::default();
        splitter.feed(&bytes, |f| {
            if let Ok((_, _)) = decode(f) {
                // Accepted only with a matching CRC, checked here independently.
                let raw = cobs_decode(f).unwrap();
                let (body, crc) = raw.split_at(raw.len() - 4);
                assert_eq!(crc32fast::hash(body).to_le_bytes(), crc);
            }
        });
    }

    #[test]
    fn flipped_bits_are_caught(seq in any::<u32>(), msg in a_message(), flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..4)) {
        let wire = wire(seq, &msg);
        let body = wire.len() - 1;
        let mut bad = wire[..body].to_vec();
        for (i, bit) in &flips {
            bad[i.index(body)] ^= 1 << bit;
        }
        if bad != wire[..body] {
            // A flip may make a zero (splitting the frame) or break COBS; whatever the pieces,
            // none decodes to anything but the original.
            let mut splitter = FrameSplitter::default();
            bad.push(0);
            splitter.feed(&bad, |f| {
                if let Ok(got) = decode(f) {
                    assert_eq!(got, (seq, msg.clone()), "a corrupted frame was accepted");
                }
            });
        }
    }
}

#[test]
fn malformed_frames_name_what_is_wrong() {
    assert_eq!(decode(&[]), Err(DecodeError::Short));
    assert_eq!(decode(&[0x02, 1]), Err(DecodeError::Short));
    let wire = wire(9, &Message::Enable);
    let mut bad = wire[..wire.len() - 1].to_vec();
    let last = bad.len() - 1;
    bad[last] ^= 0x40;
    assert_eq!(decode(&bad), Err(DecodeError::Crc));
    // A well-formed frame of an unknown type.
    let mut raw = vec![0x7f, 1, 0, 0, 0];
    raw.extend_from_slice(&crc32fast::hash(&raw).to_le_bytes());
    let w = cobs_by_hand(&raw);
    assert_eq!(
        decode(&w[..w.len() - 1]),
        Err(DecodeError::UnknownKind(0x7f))
    );
}
