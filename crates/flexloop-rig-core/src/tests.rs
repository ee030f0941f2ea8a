//! One test per rule of `docs/rig-protocol.md` the rig's side must keep, named after it, on a
//! mock hardware whose clock, sensors and outputs the test sets and reads.

extern crate std;
use crate::*;
use flexloop_rig_protocol::{
    capability, decode, encode, kind, DescriptorError, FaultKind, InstrumentReadings, JointName,
    Message, Mode, PerJoint, PerRobot, Refusal, TrackedPoints, MAX_WIRE,
};
use std::vec;
use std::vec::Vec;

/// A board the test controls: the clock, every joint's sensors, the outputs last given; and,
/// when it has them, the instruments' readings and every motion the stage was given.
struct Mock {
    now: u64,
    sensors: Vec<JointSensors>,
    drives: Option<Vec<Drive>>,
    tracker: bool,
    stage: Option<StageReading>,
    stage_motions: Vec<Option<StageTarget>>,
    gauge: Option<ForceSample>,
    load_cell: Option<i32>,
}

impl Mock {
    /// A board without tracker or instruments.
    fn bare() -> Self {
        Mock {
            now: 0,
            sensors: vec![JointSensors::default(); 4],
            drives: None,
            tracker: false,
            stage: None,
            stage_motions: Vec::new(),
            gauge: None,
            load_cell: None,
        }
    }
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
    fn stage(&mut self) -> Option<StageReading> {
        self.stage
    }
    fn drive_stage(&mut self, motion: Option<StageTarget>) {
        self.stage_motions.push(motion);
    }
    fn gauge(&mut self) -> Option<ForceSample> {
        self.gauge
    }
    fn load_cell(&mut self) -> Option<i32> {
        self.load_cell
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
        instruments: Instruments::NONE,
    }
}

fn rig() -> (Rig, Mock) {
    (Rig::new(config(4)).unwrap(), Mock::bare())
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
        stage: None,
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
        instruments,
    } = answer
    else {
        panic!("{answer:?}")
    };
    assert_eq!(
        (version, counts_per_rev, period_us, capabilities),
        (2, COUNTS, 1000, 0)
    );
    assert_eq!(joints.as_slice(), ["L1", "L2", "R1", "R2"]);
    assert_eq!(
        instruments,
        Instruments::NONE,
        "no instrument: no descriptor"
    );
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
            stage: None,
        },
        Message::Command {
            targets: PerJoint::from_slice(&[10; 4]).unwrap(),
            velocities: None,
            torques: Some(PerJoint::from_slice(&[0, 0, 0, 401]).unwrap()),
            stage: None,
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
        instruments,
    } = a
    else {
        panic!("{a:?}")
    };
    assert_eq!((answers, rig_time_us, mode), (3, 123_456, Mode::Enabled));
    assert_eq!(
        instruments,
        InstrumentReadings::NONE,
        "no instrument: no reading"
    );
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
        tracker: true,
        ..Mock::bare()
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
        stage: None,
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

/// The paper's bench: a 50 mm linear stage at up to 5 mm/s, a 50 N force gauge of 1 mN sampled
/// every 500 µs on it, a 100 N load cell of 10 mN.
fn bench() -> Instruments {
    Instruments {
        stage: Some(StageDescriptor {
            travel_min_um: 0,
            travel_max_um: 50_000,
            speed_limit_um_s: 5_000,
        }),
        gauge: Some(GaugeDescriptor {
            resolution_un: 1_000,
            range_un: 50_000_000,
            sample_period_us: 500,
        }),
        load_cell: Some(LoadCellDescriptor {
            resolution_un: 10_000,
            range_un: 100_000_000,
        }),
    }
}

/// A rig with the bench's instruments, and a board that has them, at rest at 10 mm.
fn instrumented() -> (Rig, Mock) {
    let mut c = config(4);
    c.instruments = bench();
    let hw = Mock {
        stage: Some(StageReading {
            position_um: 10_000,
            ..StageReading::default()
        }),
        gauge: Some(ForceSample {
            force_un: 0,
            sampled_at_us: 0,
        }),
        load_cell: Some(0),
        ..Mock::bare()
    };
    (Rig::new(c).unwrap(), hw)
}

fn stage_command(target_um: i32, speed_um_s: u32) -> Message {
    Message::Command {
        targets: PerJoint::from_slice(&[1; 4]).unwrap(),
        velocities: None,
        torques: None,
        stage: Some(StageTarget {
            target_um,
            speed_um_s,
        }),
    }
}

#[test]
fn hello_reports_the_instruments_with_their_descriptors() {
    let (mut rig, mut hw) = instrumented();
    let Message::HelloReply {
        version,
        capabilities,
        instruments,
        ..
    } = only(send(&mut rig, &mut hw, 1, &Message::Hello { version: 2 }))
    else {
        panic!()
    };
    assert_eq!(version, 2);
    assert_eq!(capabilities, 0b1_1100, "bits 2-4; no tracker, no lockstep");
    assert_eq!(instruments, bench());
    // Only a load cell: bit 4 and its descriptor alone.
    let mut c = config(4);
    c.tracker = true;
    c.instruments.load_cell = bench().load_cell;
    let mut rig = Rig::new(c).unwrap();
    let Message::HelloReply {
        capabilities,
        instruments,
        ..
    } = only(send(&mut rig, &mut hw, 1, &Message::Hello { version: 2 }))
    else {
        panic!()
    };
    assert_eq!(capabilities, capability::TRACKER | capability::LOAD_CELL);
    assert_eq!(
        (instruments.stage, instruments.gauge, instruments.load_cell),
        (None, None, bench().load_cell)
    );
}

#[test]
fn state_carries_the_instruments_readings_sampled_when_it_was_asked() {
    let (mut rig, mut hw) = instrumented();
    hw.now = 7_000;
    hw.stage = Some(StageReading {
        position_um: 49_990,
        at_min_stop: false,
        at_max_stop: true,
        moving: false,
    });
    hw.gauge = Some(ForceSample {
        force_un: 1_234_000,
        sampled_at_us: 6_800,
    });
    hw.load_cell = Some(-56_000);
    let Message::State {
        rig_time_us,
        instruments,
        ..
    } = only(send(&mut rig, &mut hw, 1, &Message::Heartbeat))
    else {
        panic!()
    };
    assert_eq!(rig_time_us, 7_000);
    assert_eq!(
        instruments,
        InstrumentReadings {
            stage: hw.stage,
            gauge: hw.gauge,
            load_cell_un: Some(-56_000),
        }
    );
    // A reading the board cannot give is left out, the others kept.
    hw.gauge = None;
    let Message::State { instruments, .. } = only(send(&mut rig, &mut hw, 2, &Message::Heartbeat))
    else {
        panic!()
    };
    assert_eq!(
        (instruments.gauge, instruments.load_cell_un),
        (None, Some(-56_000))
    );
}

#[test]
fn instruments_the_config_does_not_declare_are_not_read() {
    // A board with readings, a rig configured without instruments: none in STATE.
    let (_, hw) = instrumented();
    let (mut rig, _) = rig();
    let mut hw = hw;
    let Message::State { instruments, .. } = only(send(&mut rig, &mut hw, 1, &Message::Heartbeat))
    else {
        panic!()
    };
    assert_eq!(instruments, InstrumentReadings::NONE);
}

#[test]
fn a_stage_target_within_its_travel_and_speed_limit_is_taken_and_driven_at_once() {
    let (mut rig, mut hw) = instrumented();
    send(&mut rig, &mut hw, 1, &configure());
    send(&mut rig, &mut hw, 2, &Message::Enable);
    for (seq, (target, speed)) in [(3, (25_000, 2_000)), (4, (0, 5_000)), (5, (50_000, 1))] {
        let a = only(send(&mut rig, &mut hw, seq, &stage_command(target, speed)));
        assert!(
            matches!(a, Message::State { answers, .. } if answers == seq),
            "{a:?}"
        );
        assert_eq!(
            hw.stage_motions.last(),
            Some(&Some(StageTarget {
                target_um: target,
                speed_um_s: speed
            }))
        );
    }
    assert_eq!(rig.target(0), Some(1), "the joints' targets are taken too");
    // A COMMAND without a stage target leaves the stage's motion as it is.
    let before = hw.stage_motions.len();
    send(&mut rig, &mut hw, 6, &command(&[2; 4]));
    assert_eq!(hw.stage_motions.len(), before);
}

#[test]
fn a_stage_target_beyond_an_end_stop_or_too_fast_is_refused_whole() {
    let (mut rig, mut hw) = instrumented();
    send(&mut rig, &mut hw, 1, &configure());
    send(&mut rig, &mut hw, 2, &Message::Enable);
    let cases = [
        (stage_command(-1, 1_000), Refusal::StageTravel),
        (stage_command(50_001, 1_000), Refusal::StageTravel),
        (stage_command(i32::MIN, 1_000), Refusal::StageTravel),
        (stage_command(25_000, 5_001), Refusal::StageSpeed),
        (stage_command(25_000, 0), Refusal::StageSpeed),
        (stage_command(25_000, u32::MAX), Refusal::StageSpeed),
    ];
    for (i, (c, reason)) in cases.iter().enumerate() {
        let seq = 10 + i as u32;
        assert_eq!(
            only(send(&mut rig, &mut hw, seq, c)),
            nack(*reason, kind::COMMAND, seq)
        );
    }
    // Nothing was taken: neither the stage's motion nor the joints' targets.
    assert!(hw.stage_motions.is_empty(), "{:?}", hw.stage_motions);
    assert_eq!(rig.target(0), Some(0));
    assert_eq!(rig.counters().commands, 0);
    // A joint out of range refuses the stage target with it.
    let mut c = stage_command(25_000, 1_000);
    if let Message::Command { targets, .. } = &mut c {
        targets[2] = 100_001;
    }
    assert_eq!(
        only(send(&mut rig, &mut hw, 20, &c)),
        nack(Refusal::BadValue, kind::COMMAND, 20)
    );
    assert!(hw.stage_motions.is_empty());
}

#[test]
fn a_stage_target_to_a_rig_without_a_stage_is_refused_no_stage() {
    let (mut rig, mut hw) = enabled();
    assert_eq!(
        only(send(&mut rig, &mut hw, 3, &stage_command(0, 1))),
        nack(Refusal::NoStage, kind::COMMAND, 3)
    );
    assert!(hw.stage_motions.is_empty());
    assert_eq!(rig.target(0), Some(0));
    // A rig with a gauge and a load cell but no stage refuses it too.
    let mut c = config(4);
    c.instruments = Instruments {
        stage: None,
        ..bench()
    };
    let mut rig = Rig::new(c).unwrap();
    send(&mut rig, &mut hw, 1, &configure());
    send(&mut rig, &mut hw, 2, &Message::Enable);
    assert_eq!(
        only(send(&mut rig, &mut hw, 3, &stage_command(0, 1))),
        nack(Refusal::NoStage, kind::COMMAND, 3)
    );
}

#[test]
fn a_stage_target_when_not_enabled_is_refused_like_any_command() {
    let (mut rig, mut hw) = instrumented();
    assert_eq!(
        only(send(&mut rig, &mut hw, 1, &stage_command(1_000, 1_000))),
        nack(Refusal::NotEnabled, kind::COMMAND, 1)
    );
    send(&mut rig, &mut hw, 2, &configure());
    send(&mut rig, &mut hw, 3, &Message::EmergencyStop);
    assert_eq!(
        only(send(&mut rig, &mut hw, 4, &stage_command(1_000, 1_000))),
        nack(Refusal::EmergencyStopped, kind::COMMAND, 4)
    );
    assert!(
        !hw.stage_motions.iter().any(Option::is_some),
        "{:?}",
        hw.stage_motions
    );
}

/// An instrumented rig, enabled, its stage sent toward 40 mm.
fn stage_moving() -> (Rig, Mock) {
    let (mut rig, mut hw) = instrumented();
    send(&mut rig, &mut hw, 1, &configure());
    send(&mut rig, &mut hw, 2, &Message::Enable);
    send(&mut rig, &mut hw, 3, &stage_command(40_000, 5_000));
    assert!(hw.stage_motions.last().is_some_and(Option::is_some));
    (rig, hw)
}

#[test]
fn estop_disable_the_watchdog_and_a_fault_stop_the_stage_as_they_zero_the_motors() {
    let (mut rig, mut hw) = stage_moving();
    send(&mut rig, &mut hw, 4, &Message::EmergencyStop);
    assert_eq!((hw.stage_motions.last(), &hw.drives), (Some(&None), &None));

    let (mut rig, mut hw) = stage_moving();
    send(&mut rig, &mut hw, 4, &Message::Disable);
    assert_eq!(hw.stage_motions.last(), Some(&None));

    let (mut rig, mut hw) = stage_moving();
    let mut none = |_: &[u8]| {};
    for t in (0..=10_000).step_by(1000) {
        hw.now = t;
        rig.period(&mut hw, &mut none);
    }
    assert_eq!(rig.counters().watchdog_trips, 1);
    assert_eq!(hw.stage_motions.last(), Some(&None));

    let (mut rig, mut hw) = stage_moving();
    hw.sensors[1].counts = 5_000; // an encoder jump
    rig.servo(&mut hw, 1e-3);
    assert_eq!(rig.fault(1), Some(FaultKind::Encoder));
    assert_eq!(hw.stage_motions.last(), Some(&None));
}

#[test]
fn a_rig_without_a_stage_is_never_told_to_stop_one() {
    let (mut rig, mut hw) = enabled();
    send(&mut rig, &mut hw, 3, &Message::EmergencyStop);
    assert!(hw.stage_motions.is_empty());
}

#[test]
fn an_instrument_descriptor_out_of_range_is_refused_naming_the_field() {
    let mut c = config(2);
    c.instruments = bench();
    if let Some(s) = c.instruments.stage.as_mut() {
        s.travel_min_um = 60_000;
    }
    let e = Rig::new(c).unwrap_err();
    assert_eq!(e, ConfigError::Instrument(DescriptorError::StageTravel));
    assert_eq!(
        std::format!("{e}"),
        "the instruments' `stage travel` out of range: travel_min_um is above travel_max_um"
    );
    let mut c = config(2);
    c.instruments = bench();
    if let Some(g) = c.instruments.gauge.as_mut() {
        g.sample_period_us = 0;
    }
    assert_eq!(
        Rig::new(c).unwrap_err(),
        ConfigError::Instrument(DescriptorError::GaugeSamplePeriod)
    );
}
