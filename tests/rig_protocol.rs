//! The rig protocol's codec: a frame built by hand from the specification decodes; every message
//! round-trips; random and mutated bytes never panic the decoder and never yield a frame whose CRC
//! does not match (property tests).

use flexloop::rig::protocol::{
    cobs_decode, cobs_encode, decode, encode, DecodeError, FrameSplitter, Message, Mode, Refusal,
    WireJoint,
};
use flexloop::rig::FaultKind;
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

#[test]
fn the_crc_is_ieee_802_3() {
    assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
}

#[test]
fn a_heartbeat_built_by_hand_decodes() {
    let mut raw = vec![0x08, 0x01, 0x00, 0x00, 0x00];
    let crc = crc32fast::hash(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let wire = cobs_by_hand(&raw);
    let mut ours = Vec::new();
    encode(1, &Message::Heartbeat, &mut ours);
    assert_eq!(ours, wire);
    assert_eq!(
        decode(&wire[..wire.len() - 1]).unwrap(),
        (1, Message::Heartbeat)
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
        let mut enc = Vec::new();
        cobs_encode(&data, &mut enc);
        assert_eq!(enc.last(), Some(&0));
        assert!(!enc[..enc.len() - 1].contains(&0));
        assert_eq!(cobs_decode(&enc[..enc.len() - 1]).unwrap(), data);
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
                velocities: v.then(|| targets.iter().map(|x| x / 2).collect()),
                torques: t.then(|| targets.iter().map(|&x| x as i16).collect()),
                targets,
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
                joints,
                tracked,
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
                joints,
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
        let mut wire = Vec::new();
        encode(seq, &msg, &mut wire);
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
        let mut wire = Vec::new();
        encode(seq, &msg, &mut wire);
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
    let mut wire = Vec::new();
    encode(9, &Message::Enable, &mut wire);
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
