//! One test per rule of `docs/rig-protocol.md` the rig's side must keep, named after it, on a
//! mock hardware whose clock, sensors and outputs the test sets and reads.

extern crate std;
use crate::*;
use flexloop_rig_protocol::{
    decode, encode, kind, FaultKind, JointName, Message, Mode, PerJoint, PerRobot, Refusal,
    TrackedPoints, MAX_WIRE,
};
use std::vec;
use std::vec::Vec;

/// A board the test controls: the clock, every joint's sensors, the outputs last given.
struct Mock {
    now: u64,
    sensors: Vec<JointSensors>,
    drives: Option<Vec<Drive>>,
    tracker: bool,
}

impl RigHardware for Mock {
    fn now_us(&mut self) -> u64 {
        self.now
    }
    fn sense(&mut self, joint: usize) -> JointSensors {
        self.sensors[joint]
    }
    fn drive(&mut self, drives: Option<&[Drive]>) {
        self.drives = drives.map(<[Drive]>::to_vec);
    }
    fn track(&mut self, robots: &mut PerRobot<TrackedPoints>) -> bool {
        robots.clear();
        if self.tracker {
            let pts = TrackedPoints::from_slice(&[(1, 2), (3, 4)]).unwrap();
            robots.push(pts).unwrap();
        }
        self.tracker
    }
}

const COUNTS: u32 = 204_800;
const TORQUE_PER_AMP: f64 = 1.0;

fn servo() -> ServoSettings {
    ServoSettings {
        position_gain: 50.0,
        integral_gain: 0.0,
        velocity_gain: 2.0,
        torque_limit: 0.4,
        speed_limit: 9.0,
    }
}

fn config(n: usize) -> RigConfig {
    let names = ["L1", "L2", "R1", "R2"];
    let joints = PerJoint::try_from_iter((0..n).map(|i| JointConfig {
        name: JointName::new(names[i]).unwrap(),
        min_counts: -100_000,
        max_counts: 100_000,
        servo: servo(),
    }))
    .unwrap();
    RigConfig {
        counts_per_rev: COUNTS,
        period_us: 1000,
        joint_torque_per_amp: TORQUE_PER_AMP,
        tracker: false,
        joints,
    }
}

fn rig() -> (Rig, Mock) {
    let hw = Mock {
        now: 0,
        sensors: vec![JointSensors::default(); 4],
        drives: None,
        tracker: false,
    };
    (Rig::new(config(4)).unwrap(), hw)
}

/// Sends `msg` as frame `seq`; the rig's answers, decoded.
fn send(rig: &mut Rig, hw: &mut Mock, seq: u32, msg: &Message) -> Vec<(u32, Message)> {
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(seq, msg, &mut buf).unwrap();
    raw(rig, hw, &buf[..n - 1])
}

/// Hands the rig one frame's bytes (without the closing zero); its answers.
fn raw(rig: &mut Rig, hw: &mut Mock, bytes: &[u8]) -> Vec<(u32, Message)> {
    let mut got = Vec::new();
    rig.frame(hw, bytes, &mut |f: &[u8]| {
        assert_eq!(f.last(), Some(&0), "a complete frame ends with its zero");
        got.push(decode(&f[..f.len() - 1]).unwrap());
    });
    got
}

fn only(answers: Vec<(u32, Message)>) -> Message {
    assert_eq!(answers.len(), 1, "{answers:?}");
    answers.into_iter().next().unwrap().1
}

fn nack(reason: Refusal, kind: u8, seq: u32) -> Message {
    Message::Nack { kind, seq, reason }
}

fn command(targets: &[i32]) -> Message {
    Message::Command {
        targets: PerJoint::from_slice(targets).unwrap(),
        velocities: None,
        torques: None,
    }
}

fn configure() -> Message {
    Message::Configure {
        period_us: 1000,
        watchdog_ms: 10,
    }
}

/// A rig configured and enabled, at time 0.
fn enabled() -> (Rig, Mock) {
    let (mut rig, mut hw) = rig();
    send(&mut rig, &mut hw, 1, &configure());
    send(&mut rig, &mut hw, 2, &Message::Enable);
    assert_eq!(rig.mode(), Mode::Enabled);
    (rig, hw)
}

#[test]
fn hello_is_answered_with_the_rigs_identity() {
    let (mut rig, mut hw) = rig();
    let answer = only(send(&mut rig, &mut hw, 1, &Message::Hello { version: 1 }));
    let Message::HelloReply {
        version,
        counts_per_rev,
        period_us,
        capabilities,
        joints,
    } = answer
    else {
        panic!("{answer:?}")
    };
    assert_eq!(
        (version, counts_per_rev, period_us, capabilities),
        (1, COUNTS, 1000, 0)
    );
    assert_eq!(joints.as_slice(), ["L1", "L2", "R1", "R2"]);
}

#[test]
fn configure_makes_an_unconfigured_rig_disabled() {
    let (mut rig, mut hw) = rig();
    assert_eq!(rig.mode(), Mode::Unconfigured);
    let a = only(send(
        &mut rig,
        &mut hw,
        7,
        &Message::Configure {
            period_us: 1000,
            watchdog_ms: 25,
        },
    ));
    assert_eq!(
        a,
        Message::Ack {
            kind: kind::CONFIGURE,
            seq: 7
        }
    );
    assert_eq!(rig.mode(), Mode::Disabled);
    assert_eq!(rig.watchdog_us(), 25_000);
}

#[test]
fn configure_with_another_period_or_no_watchdog_is_refused_bad_value() {
    let (mut rig, mut hw) = rig();
    for (seq, (period_us, watchdog_ms)) in [(1, (500, 10)), (2, (1000, 0))] {
        let a = only(send(
            &mut rig,
            &mut hw,
            seq,
            &Message::Configure {
                period_us,
                watchdog_ms,
            },
        ));
        assert_eq!(a, nack(Refusal::BadValue, kind::CONFIGURE, seq));
    }
    assert_eq!(rig.mode(), Mode::Unconfigured);
}

#[test]
fn enable_before_configure_is_refused_not_configured() {
    let (mut rig, mut hw) = rig();
    let a = only(send(&mut rig, &mut hw, 1, &Message::Enable));
    assert_eq!(a, nack(Refusal::NotConfigured, kind::ENABLE, 1));
    assert_eq!(rig.mode(), Mode::Unconfigured);
}

#[test]
fn enable_takes_over_holding_the_joints_present_positions() {
    let (mut rig, mut hw) = rig();
    hw.sensors[2].counts = 1234;
    send(&mut rig, &mut hw, 1, &configure());
    let a = only(send(&mut rig, &mut hw, 2, &Message::Enable));
    assert_eq!(
        a,
        Message::Ack {
            kind: kind::ENABLE,
            seq: 2
        }
    );
    assert_eq!(rig.target(2), Some(1234));
    // At its target and at rest: no torque.
    rig.servo(&mut hw, 1e-3);
    let drives = hw.drives.clone().expect("driven");
    assert!(drives.iter().all(|d| d.torque == 0.0), "{drives:?}");
}

#[test]
fn outputs_are_zero_unless_enabled() {
    let (mut rig, mut hw) = rig();
    hw.sensors[0].counts = 500;
    for mode_msg in [None, Some(configure())] {
        if let Some(m) = mode_msg {
            send(&mut rig, &mut hw, 1, &m);
        }
        hw.drives = Some(Vec::new());
        rig.servo(&mut hw, 1e-3);
        assert_eq!(hw.drives, None, "{:?}", rig.mode());
    }
}

#[test]
fn disable_zeroes_the_outputs() {
    let (mut rig, mut hw) = enabled();
    rig.servo(&mut hw, 1e-3);
    assert!(hw.drives.is_some());
    let a = only(send(&mut rig, &mut hw, 3, &Message::Disable));
    assert_eq!(
        a,
        Message::Ack {
            kind: kind::DISABLE,
            seq: 3
        }
    );
    assert_eq!(hw.drives, None);
    assert_eq!(rig.mode(), Mode::Disabled);
}

#[test]
fn estop_zeroes_the_outputs_at_once_and_latches_until_rearm_and_enable() {
    let (mut rig, mut hw) = enabled();
    rig.servo(&mut hw, 1e-3);
    let a = only(send(&mut rig, &mut hw, 3, &Message::EmergencyStop));
    assert_eq!(
        a,
        Message::Ack {
            kind: kind::ESTOP,
            seq: 3
        }
    );
    // Zero in the handling of the frame itself, before any servo interval.
    assert_eq!(hw.drives, None);
    assert_eq!(rig.mode(), Mode::EmergencyStopped);
    assert_eq!(
        only(send(&mut rig, &mut hw, 4, &command(&[0; 4]))),
        nack(Refusal::EmergencyStopped, kind::COMMAND, 4)
    );
    assert_eq!(
        only(send(&mut rig, &mut hw, 5, &Message::Enable)),
        nack(Refusal::EmergencyStopped, kind::ENABLE, 5)
    );
    // DISABLE and CONFIGURE do not clear the latch.
    send(&mut rig, &mut hw, 6, &Message::Disable);
    send(&mut rig, &mut hw, 7, &configure());
    assert_eq!(rig.mode(), Mode::EmergencyStopped);
    // REARM: disabled, motors still off; ENABLE again drives.
    assert_eq!(
        only(send(&mut rig, &mut hw, 8, &Message::Rearm)),
        Message::Ack {
            kind: kind::REARM,
            seq: 8
        }
    );
    assert_eq!(rig.mode(), Mode::Disabled);
    rig.servo(&mut hw, 1e-3);
    assert_eq!(hw.drives, None);
    send(&mut rig, &mut hw, 9, &Message::Enable);
    rig.servo(&mut hw, 1e-3);
    assert!(hw.drives.is_some());
    assert_eq!(rig.counters().estops, 1);
}

#[test]
fn command_when_not_enabled_is_refused_not_enabled() {
    let (mut rig, mut hw) = rig();
    assert_eq!(
        only(send(&mut rig, &mut hw, 1, &command(&[0; 4]))),
        nack(Refusal::NotEnabled, kind::COMMAND, 1)
    );
    send(&mut rig, &mut hw, 2, &configure());
    assert_eq!(
        only(send(&mut rig, &mut hw, 3, &command(&[0; 4]))),
        nack(Refusal::NotEnabled, kind::COMMAND, 3)
    );
    assert_eq!(rig.counters().commands, 0);
}

#[test]
fn command_with_another_joint_count_is_refused_joint_count() {
    let (mut rig, mut hw) = enabled();
    for (seq, n) in [(3, 3), (4, 5)] {
        let a = only(send(&mut rig, &mut hw, seq, &command(&vec![10; n])));
        assert_eq!(a, nack(Refusal::JointCount, kind::COMMAND, seq));
    }
    assert_eq!(rig.target(0), Some(0));
}

#[test]
fn command_with_a_value_the_firmware_refuses_is_refused_whole_bad_value() {
    let (mut rig, mut hw) = enabled();
    // 9 rad/s is 293 377 counts/s; 0.4 N·m is 400 mN·m.
    let over_speed = (9.0 / rig.config().resolution()) as i32 + 1;
    let cases = [
        command(&[10, 10, 100_001, 10]),
        command(&[10, -100_001, 10, 10]),
        Message::Command {
            targets: PerJoint::from_slice(&[10; 4]).unwrap(),
            velocities: Some(PerJoint::from_slice(&[0, over_speed, 0, 0]).unwrap()),
            torques: None,
        },
        Message::Command {
            targets: PerJoint::from_slice(&[10; 4]).unwrap(),
            velocities: None,
            torques: Some(PerJoint::from_slice(&[0, 0, 0, 401]).unwrap()),
        },
    ];
    for (i, c) in cases.iter().enumerate() {
        let seq = 10 + i as u32;
        assert_eq!(
            only(send(&mut rig, &mut hw, seq, c)),
            nack(Refusal::BadValue, kind::COMMAND, seq)
        );
    }
    // Nothing was taken, not even the joints within range.
    assert_eq!(rig.target(0), Some(0));
    assert_eq!(rig.counters().commands, 0);
}

#[test]
fn command_is_answered_with_state_sampled_when_it_arrived() {
    let (mut rig, mut hw) = enabled();
    hw.now = 123_456;
    hw.sensors[1] = JointSensors {
        counts: -77,
        velocity: 42,
        current_ma: -13,
    };
    let a = only(send(&mut rig, &mut hw, 3, &command(&[5, 6, 7, 8])));
    let Message::State {
        answers,
        rig_time_us,
        mode,
        joints,
        tracked,
    } = a
    else {
        panic!("{a:?}")
    };
    assert_eq!((answers, rig_time_us, mode), (3, 123_456, Mode::Enabled));
    assert_eq!(
        (joints[1].position, joints[1].velocity, joints[1].current_ma),
        (-77, 42, -13)
    );
    assert!(tracked.is_empty(), "no tracker: robots = 0");
    assert_eq!(rig.target(3), Some(8));
}

#[test]
fn heartbeat_is_answered_with_state_in_every_mode() {
    let (mut rig, mut hw) = rig();
    let a = only(send(&mut rig, &mut hw, 1, &Message::Heartbeat));
    assert!(
        matches!(
            a,
            Message::State {
                answers: 1,
                mode: Mode::Unconfigured,
                ..
            }
        ),
        "{a:?}"
    );
}

#[test]
fn each_side_numbers_its_own_frames_and_answers_name_the_frame_answered() {
    let (mut rig, mut hw) = rig();
    let mut seqs = Vec::new();
    for host_seq in [100, 5, 77] {
        let (seq, msg) = send(&mut rig, &mut hw, host_seq, &Message::Heartbeat).remove(0);
        seqs.push(seq);
        assert!(matches!(msg, Message::State { answers, .. } if answers == host_seq));
    }
    assert_eq!(seqs, [1, 2, 3]);
}

#[test]
fn a_frame_whose_crc_does_not_match_is_dropped_never_acted_on() {
    let (mut rig, mut hw) = rig();
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(1, &configure(), &mut buf).unwrap();
    let mut bad = buf[..n - 1].to_vec();
    let last = bad.len() - 1;
    bad[last] ^= 0x10;
    assert!(raw(&mut rig, &mut hw, &bad).is_empty());
    assert_eq!(rig.mode(), Mode::Unconfigured);
    assert_eq!(rig.counters().corrupt, 1);
    assert_eq!(
        rig.last_valid_us(),
        None,
        "a dropped frame does not feed the watchdog"
    );
}

#[test]
fn a_cut_off_frame_is_dropped_and_counted() {
    let (mut rig, mut hw) = enabled();
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(3, &command(&[1, 2, 3, 4]), &mut buf).unwrap();
    for cut in [1, 4, n / 2, n - 2] {
        assert!(
            raw(&mut rig, &mut hw, &buf[..cut]).is_empty(),
            "cut at {cut}"
        );
    }
    assert_eq!(rig.counters().corrupt, 4);
    assert_eq!(rig.target(0), Some(0));
}

#[test]
fn a_message_the_rig_does_not_take_is_refused_unknown_message() {
    let (mut rig, mut hw) = rig();
    let a = only(send(
        &mut rig,
        &mut hw,
        9,
        &Message::Ack { kind: 1, seq: 1 },
    ));
    assert_eq!(a, nack(Refusal::UnknownMessage, kind::ACK, 9));
}

#[test]
fn the_watchdog_zeroes_the_outputs_within_its_time_of_the_last_valid_frame() {
    let (mut rig, mut hw) = enabled();
    let mut none = |_: &[u8]| {};
    // The loop checks once a period; the outputs must be zero by 10 ms after the last frame.
    let mut zero_at = None;
    for t in (0..=10_000).step_by(1000) {
        hw.now = t;
        rig.period(&mut hw, &mut none);
        rig.servo(&mut hw, 1e-3);
        if hw.drives.is_none() && zero_at.is_none() {
            zero_at = Some(t);
        }
    }
    let zero_at = zero_at.expect("tripped");
    assert!((10_000 - 2 * 1000..=10_000).contains(&zero_at), "{zero_at}");
    assert_eq!(rig.mode(), Mode::Disabled, "the host must ENABLE again");
    assert_eq!(rig.counters().watchdog_trips, 1);
}

#[test]
fn the_watchdog_holds_while_valid_frames_come() {
    let (mut rig, mut hw) = enabled();
    let mut none = |_: &[u8]| {};
    for k in 1..100u32 {
        hw.now = u64::from(k) * 1000;
        send(&mut rig, &mut hw, 10 + k, &Message::Heartbeat);
        rig.period(&mut hw, &mut none);
    }
    assert_eq!(rig.mode(), Mode::Enabled);
    assert_eq!(rig.counters().watchdog_trips, 0);
}

/// Runs `periods` control periods, collecting the frames the rig sends unasked.
fn periods(rig: &mut Rig, hw: &mut Mock, periods: u32) -> Vec<Message> {
    let mut sent = Vec::new();
    for _ in 0..periods {
        hw.now += 1000;
        // Frames keep coming: the watchdog is not what is tested.
        send(rig, hw, 1000, &Message::Heartbeat);
        rig.period(hw, &mut |f: &[u8]| {
            sent.push(decode(&f[..f.len() - 1]).unwrap().1)
        });
    }
    sent
}

#[test]
fn a_stuck_joint_is_reported_after_50_periods_once_and_kept_in_every_state() {
    let (mut rig, mut hw) = enabled();
    // 0.02 rad from its target (652 counts), not moving.
    send(&mut rig, &mut hw, 3, &command(&[652, 0, 0, 0]));
    let first = periods(&mut rig, &mut hw, STUCK_PERIODS - 1);
    assert!(first.is_empty(), "{first:?}");
    let sent = periods(&mut rig, &mut hw, 5);
    assert_eq!(sent.len(), 1, "{sent:?}");
    assert!(matches!(
        sent[0],
        Message::Fault {
            joint: 0,
            fault: FaultKind::Stuck,
            ..
        }
    ));
    let s = only(send(&mut rig, &mut hw, 4, &Message::Heartbeat));
    let Message::State { joints, .. } = s else {
        panic!()
    };
    assert_eq!(joints[0].fault, Some(FaultKind::Stuck));
    assert_eq!(joints[1].fault, None);
}

#[test]
fn a_moving_or_near_joint_is_not_stuck() {
    let (mut rig, mut hw) = enabled();
    send(&mut rig, &mut hw, 3, &command(&[652, 300, 0, 0]));
    // Joint 0 moves at 0.003 rad/s (98 counts/s); joint 1 is 0.009 rad from its target.
    hw.sensors[0].velocity = 98;
    assert!(periods(&mut rig, &mut hw, 3 * STUCK_PERIODS).is_empty());
}

#[test]
fn the_saturated_flag_is_set_while_the_servo_asks_for_its_current_limit() {
    let (mut rig, mut hw) = enabled();
    // 0.1 rad of error: 50/s × 0.1 rad = 5 rad/s, × 2 N·m·s/rad = 10 N·m > 0.4 N·m.
    send(&mut rig, &mut hw, 3, &command(&[3260, 3, 0, 0]));
    rig.servo(&mut hw, 1e-3);
    let d = hw.drives.clone().unwrap();
    assert_eq!(d[0].torque, 0.4);
    assert!(rig.saturated(0) && !rig.saturated(1));
    let s = only(send(&mut rig, &mut hw, 4, &Message::Heartbeat));
    let Message::State { joints, .. } = s else {
        panic!()
    };
    assert!(joints[0].saturated && !joints[1].saturated);
    // Derated to a fifth, the limit in force is a fifth.
    assert!(rig.derate(0, WEAK_MOTOR_FACTOR));
    rig.servo(&mut hw, 1e-3);
    assert!((hw.drives.clone().unwrap()[0].torque - 0.08).abs() < 1e-12);
    assert!(!rig.derate(0, 1.5) && !rig.derate(0, f64::NAN));
}

#[test]
fn an_over_torque_is_reported_and_zeroes_the_outputs() {
    let (mut rig, mut hw) = enabled();
    // Limit 0.4 N·m at 1 N·m/A: 400 mA; 1.25 × that is 500 mA.
    hw.sensors[3].current_ma = 501;
    let before = periods(&mut rig, &mut hw, OVER_TORQUE_PERIODS - 1);
    assert!(before.is_empty());
    let sent = periods(&mut rig, &mut hw, 1);
    assert!(
        matches!(
            sent[..],
            [Message::Fault {
                joint: 3,
                fault: FaultKind::OverTorque,
                ..
            }]
        ),
        "{sent:?}"
    );
    assert_eq!(hw.drives, None);
    assert_eq!(rig.mode(), Mode::Disabled);
}

#[test]
fn a_current_at_its_limit_is_no_over_torque() {
    let (mut rig, mut hw) = enabled();
    hw.sensors[3].current_ma = 499;
    assert!(periods(&mut rig, &mut hw, 10 * OVER_TORQUE_PERIODS).is_empty());
}

#[test]
fn an_encoder_that_jumps_further_than_its_joint_can_turn_is_a_fault() {
    let (mut rig, mut hw) = enabled();
    // 9 rad/s for 1 ms is 293 counts; 4 × that + 2 = 1 175.
    hw.sensors[1].counts = 1170;
    rig.servo(&mut hw, 1e-3);
    assert!(hw.drives.is_some() && rig.fault(1).is_none());
    hw.sensors[1].counts = 1170 + 1180;
    rig.servo(&mut hw, 1e-3);
    assert_eq!(rig.fault(1), Some(FaultKind::Encoder));
    assert_eq!(hw.drives, None);
    let sent = periods(&mut rig, &mut hw, 1);
    assert!(
        matches!(
            sent[..],
            [Message::Fault {
                joint: 1,
                fault: FaultKind::Encoder,
                ..
            }]
        ),
        "{sent:?}"
    );
}

#[test]
fn state_carries_tracked_points_when_the_rig_has_a_tracker() {
    let mut c = config(4);
    c.tracker = true;
    let mut rig = Rig::new(c).unwrap();
    let mut hw = Mock {
        now: 0,
        sensors: vec![JointSensors::default(); 4],
        drives: None,
        tracker: true,
    };
    let Message::HelloReply { capabilities, .. } =
        only(send(&mut rig, &mut hw, 1, &Message::Hello { version: 1 }))
    else {
        panic!()
    };
    assert_eq!(capabilities, 1);
    let Message::State { tracked, .. } = only(send(&mut rig, &mut hw, 2, &Message::Heartbeat))
    else {
        panic!()
    };
    assert_eq!(tracked.len(), 1);
    assert_eq!(tracked[0].as_slice(), [(1, 2), (3, 4)]);
}

#[test]
fn the_position_loop_closes_as_the_discrete_first_order_solution() {
    // A joint that turns at the commanded velocity (an ideal velocity loop): with Ki = 0 the
    // error after n intervals of dt is e0 (1 − Kp dt)^n exactly (forward Euler); the loop
    // works in radians, so the only rounding is the floating point's (1e-12 rad).
    let s = servo();
    let (dt, e0) = (1e-3, 0.05);
    let mut l = PositionLoop::default();
    let mut q = 0.0;
    for n in 1..=200 {
        q += l.velocity_command(&s, e0, q, dt) * dt;
        let expected = e0 * (1.0 - s.position_gain * dt).powi(n);
        assert!(
            ((e0 - q) - expected).abs() < 1e-12,
            "n = {n}: {} vs {expected}",
            e0 - q
        );
    }
}

#[test]
fn the_position_loop_stops_integrating_while_its_command_saturates() {
    let s = ServoSettings {
        integral_gain: 100.0,
        ..servo()
    };
    let mut l = PositionLoop::default();
    // 1 rad of error asks 50 rad/s > 9: clamped, and the integrator holds still.
    for _ in 0..100 {
        assert_eq!(l.velocity_command(&s, 1.0, 0.0, 1e-3), 9.0);
    }
    // At the target the integral is what it was: zero, so no command.
    assert_eq!(l.velocity_command(&s, 0.0, 0.0, 1e-3), 0.0);
}

#[test]
fn feed_forward_adds_to_the_servos_velocity_and_torque() {
    let (mut rig, mut hw) = enabled();
    let v_counts = 3260; // 0.1 rad/s
    let c = Message::Command {
        targets: PerJoint::from_slice(&[0; 4]).unwrap(),
        velocities: Some(PerJoint::from_slice(&[v_counts, 0, 0, 0]).unwrap()),
        torques: Some(PerJoint::from_slice(&[0, 50, 0, 0]).unwrap()),
    };
    send(&mut rig, &mut hw, 3, &c);
    rig.servo(&mut hw, 1e-3);
    let d = hw.drives.clone().unwrap();
    let v = f64::from(v_counts) * rig.config().resolution();
    assert!(
        (d[0].velocity - v).abs() < 1e-12 && (d[0].torque - 2.0 * v).abs() < 1e-12,
        "{d:?}"
    );
    assert!((d[1].torque - 0.05).abs() < 1e-12, "{d:?}");
}

#[test]
fn a_config_that_cannot_work_is_refused_naming_the_value() {
    let mut c = config(2);
    c.joint_torque_per_amp = -1.0;
    let e = Rig::new(c).unwrap_err();
    assert_eq!(e, ConfigError::TorquePerAmp(-1.0));
    assert!(std::format!("{e}").contains("-1"));
    let mut c = config(2);
    c.joints[1].servo.speed_limit = f64::INFINITY;
    assert_eq!(Rig::new(c).unwrap_err(), ConfigError::Servo(1));
    assert_eq!(Rig::new(config(0)).unwrap_err(), ConfigError::NoJoints);
    let mut c = config(1);
    c.counts_per_rev = 0;
    assert_eq!(Rig::new(c).unwrap_err(), ConfigError::CountsPerRev);
}
