//! The rig protocol's codec: a frame built by hand from the specification decodes; every message
//! round-trips; random and mutated bytes never panic the decoder and never yield a frame whose CRC
//! does not match (property tests).

use flexloop_rig_protocol::{
    cobs_decode, cobs_encode, decode, encode, DecodeError, FaultKind, FrameSplitter, JointName,
    Message, Mode, PerJoint, PerRobot, Refusal, TrackedPoints, WireJoint, MAX_WIRE,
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

#[test]
fn a_state_built_by_hand_decodes_and_encodes_alike() {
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
    let by_hand = frame_by_hand(0x84, &body);
    let joint = WireJoint {
        position: -5,
        velocity: 40,
        current_ma: -300,
        saturated: true,
        fault: Some(FaultKind::Stuck),
    };
    let state = Message::State {
        answers: 7,
        rig_time_us: 123_456,
        mode: Mode::Enabled,
        joints: PerJoint::from_slice(&[joint]).unwrap(),
        tracked: PerRobot::from_slice(&[TrackedPoints::from_slice(&[(1_000, -2_000)]).unwrap()])
            .unwrap(),
    };
    assert_eq!(decode(&by_hand).unwrap(), (1, state.clone()));
    assert_eq!(wire(1, &state), [by_hand, vec![0]].concat());
}

#[test]
fn a_hello_reply_and_a_command_built_by_hand_decode() {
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
    };
    assert_eq!(decode(&frame_by_hand(0x07, &body)).unwrap(), (1, command));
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
            any::<bool>()
        )
            .prop_map(|(targets, v, t)| Message::Command {
                velocities: v
                    .then(|| PerJoint::try_from_iter(targets.iter().map(|x| x / 2)).unwrap()),
                torques: t
                    .then(|| PerJoint::try_from_iter(targets.iter().map(|&x| x as i16)).unwrap()),
                targets: PerJoint::from_slice(&targets).unwrap(),
            }),
        (
            any::<u32>(),
            any::<u64>(),
            prop::collection::vec(joint, 0..10),
            prop::collection::vec(
                prop::collection::vec((any::<i32>(), any::<i32>()), 0..6),
                0..3
            )
        )
            .prop_map(|(answers, rig_time_us, joints, tracked)| Message::State {
                answers,
                rig_time_us,
                mode: Mode::Enabled,
                joints: PerJoint::from_slice(&joints).unwrap(),
                tracked: PerRobot::try_from_iter(
                    tracked
                        .iter()
                        .map(|r| TrackedPoints::from_slice(r).unwrap())
                )
                .unwrap(),
            }),
        (
            any::<u32>(),
            prop::collection::vec("[A-Za-z0-9/]{1,12}", 0..10)
        )
            .prop_map(|(counts_per_rev, joints)| Message::HelloReply {
                version: 1,
                counts_per_rev,
                period_us: 1000,
                capabilities: 1,
                joints: PerJoint::try_from_iter(joints.iter().map(|j| JointName::new(j).unwrap()))
                    .unwrap(),
            }),
        (any::<u8>(), any::<u32>()).prop_map(|(kind, seq)| Message::Nack {
            kind,
            seq,
            reason: Refusal::NotEnabled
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
