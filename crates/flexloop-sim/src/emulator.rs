//! The rig emulator: the simulated rig behind the rig protocol (`docs/rig-protocol.md`), in real
//! time at the protocol's control rate, as a rig's firmware would serve it: encoder counts of the
//! prototype's resolution, motor currents with noise, a stated reply latency, tracked control
//! points, a watchdog that zeroes the outputs 10 ms (as configured) after the last valid frame,
//! a latching emergency stop, and faults injected on request (dropped frames, corrupt frames, a
//! stall, a joint that sticks, a motor held at its torque limit, a disconnect).

use super::{SimRig, Simulation};
use flexloop_rig::protocol::{
    self, FrameSplitter, JointName, Message, Mode, PerJoint, PerRobot, Refusal, TrackedPoints,
    WireJoint,
};
use flexloop_rig::transport::Transport;
use flexloop_rig::{Clock, FaultKind, JointCommand, RigError, RigPort};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Faults to inject, with when they begin (seconds from the first frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// Probability that a received frame is ignored, as if lost.
    pub drop: f64,
    /// Probability that a sent frame has one bit flipped.
    pub corrupt: f64,
    /// From this time on the rig answers nothing (its link stays open).
    pub stall_at: Option<f64>,
    /// At this time the rig closes the link.
    pub disconnect_at: Option<f64>,
    /// This joint sticks (holds still whatever is commanded) from this time on.
    pub stick: Option<(String, f64)>,
    /// This joint's motor gives a fifth of its torque from this time on, so it sits at its limit.
    pub weak: Option<(String, f64)>,
}

/// How the emulated rig behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorSettings {
    /// Control period, µs (1000: 1 kHz).
    pub period_us: u16,
    /// Delay between a frame's arrival and the answer, s (100 µs).
    pub latency: f64,
    /// Standard deviation of the reported motor currents, mA (2).
    pub current_noise_ma: f64,
    /// Standard deviation of the tracked control points, m (0).
    pub tracker_noise_m: f64,
    /// Seed of the noise and the faults' dice.
    pub seed: u64,
    /// Faults.
    pub faults: FaultPlan,
    /// Joint torque per ampere of motor current, N·m/A.
    pub joint_torque_per_amp: f64,
}

impl EmulatorSettings {
    /// The defaults for a drive with `joint_torque_per_amp`.
    pub fn new(joint_torque_per_amp: f64) -> Self {
        EmulatorSettings {
            period_us: 1000,
            latency: 100e-6,
            current_noise_ma: 2.0,
            tracker_noise_m: 0.0,
            seed: 1,
            faults: FaultPlan::default(),
            joint_torque_per_amp,
        }
    }
}

/// Why the emulator stopped serving a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmulatorEnd {
    /// The host closed the link.
    HostClosed,
    /// The injected disconnect.
    Disconnected,
    /// Asked to stop.
    Stopped,
}

/// What the emulator counted while serving a link.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorReport {
    /// Valid frames received.
    pub frames: u64,
    /// Frames received with a bad CRC or body, dropped.
    pub corrupt_received: u64,
    /// Frames ignored by the injected drop.
    pub dropped: u64,
    /// Frames sent with a bit flipped.
    pub corrupted_sent: u64,
    /// Commands taken.
    pub commands: u64,
    /// Periods the emulator overran.
    pub overruns: u64,
    /// Times the watchdog zeroed the outputs.
    pub watchdog_trips: u64,
    /// Seconds from the last valid frame to zero outputs, at each watchdog trip.
    pub watchdog_delays: Vec<f64>,
    /// Seconds from an emergency-stop frame's arrival to zero outputs.
    pub estop_delays: Vec<f64>,
    /// How it ended.
    pub end: EmulatorEnd,
    /// Rig time at the end, s.
    pub rig_time: f64,
}

/// A small deterministic generator for noise and the faults' dice (xorshift64*).
struct Dice(u64);

impl Dice {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Approximately normal: the sum of 12 uniforms less 6.
    fn normal(&mut self) -> f64 {
        (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
    }
}

struct Emulated {
    rig: SimRig,
    settings: EmulatorSettings,
    mode: Mode,
    watchdog: Duration,
    last_valid: Option<Instant>,
    dice: Dice,
    outbox: Vec<(Instant, Vec<u8>)>,
    seq: u32,
    report: EmulatorReport,
    stuck_ticks: Vec<u32>,
    faults: Vec<Option<FaultKind>>,
    fault_sent: Vec<bool>,
    counts_per_rev: u32,
}

impl Emulated {
    fn resolution(&self) -> f64 {
        std::f64::consts::TAU / self.counts_per_rev as f64
    }

    fn queue(&mut self, now: Instant, msg: &Message) -> Result<(), RigError> {
        self.seq = self.seq.wrapping_add(1);
        let mut buf = [0u8; protocol::MAX_WIRE];
        let n = protocol::encode(self.seq, msg, &mut buf).map_err(|_| self.too_many())?;
        let mut frame = buf[..n].to_vec();
        if self.settings.faults.corrupt > 0.0 && self.dice.uniform() < self.settings.faults.corrupt
        {
            // One bit of the frame's content, not its closing zero.
            let i = (self.dice.uniform() * (frame.len() - 1) as f64) as usize;
            let bit = (self.dice.uniform() * 8.0) as u32;
            frame[i] ^= 1 << bit.min(7);
            self.report.corrupted_sent += 1;
        }
        let due = now + Duration::from_secs_f64(self.settings.latency);
        self.outbox.push((due, frame));
        Ok(())
    }

    /// The rig has more joints than a frame carries.
    fn too_many(&self) -> RigError {
        RigError::JointCount {
            got: self.rig.joints().len(),
            expected: protocol::MAX_JOINTS,
        }
    }

    fn motors(&mut self, on: bool) {
        for r in &mut self.rig.simulation_mut().robots {
            r.motors_off = !on;
        }
    }

    fn state(&mut self, answers: u32) -> Result<Message, RigError> {
        let s = self.rig.read()?;
        let res = self.resolution();
        let per_amp = self.settings.joint_torque_per_amp;
        let noise = self.settings.current_noise_ma;
        let mut joints = PerJoint::new();
        for (i, j) in s.joints.iter().enumerate() {
            let current = j.effort / per_amp * 1e3 + noise * self.dice.normal();
            joints
                .push(WireJoint {
                    position: (j.position / res).round() as i32,
                    velocity: (j.velocity / res).round() as i32,
                    current_ma: current.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16,
                    saturated: j.saturated,
                    fault: self.faults[i],
                })
                .map_err(|_| self.too_many())?;
        }
        let sigma = self.settings.tracker_noise_m;
        let robots = self.rig.simulation().robots.len();
        let mut tracked = PerRobot::new();
        for r in 0..robots {
            let points = flexloop_rig::PointTracker::control_points(&mut self.rig, r)?;
            let seen = TrackedPoints::try_from_iter(points.iter().map(|p| {
                let x = p.x + sigma * self.dice.normal();
                let y = p.y + sigma * self.dice.normal();
                ((x * 1e6).round() as i32, (y * 1e6).round() as i32)
            }))
            .map_err(|_| self.too_many())?;
            tracked.push(seen).map_err(|_| self.too_many())?;
        }
        Ok(Message::State {
            answers,
            rig_time_us: (s.rig_time * 1e6).round() as u64,
            mode: self.mode,
            joints,
            tracked,
        })
    }

    fn handle(&mut self, now: Instant, seq: u32, msg: Message) -> Result<(), RigError> {
        let kind = msg.kind();
        let ack = Message::Ack { kind, seq };
        let nack = |reason| Message::Nack { kind, seq, reason };
        let reply = match msg {
            Message::Hello { .. } => Message::HelloReply {
                version: protocol::PROTOCOL_VERSION,
                counts_per_rev: self.counts_per_rev,
                period_us: self.settings.period_us,
                capabilities: 1,
                joints: self.joint_names()?,
            },
            Message::Configure { watchdog_ms, .. } => {
                self.watchdog = Duration::from_millis(watchdog_ms.max(1) as u64);
                if self.mode == Mode::Unconfigured {
                    self.mode = Mode::Disabled;
                }
                ack
            }
            Message::Enable => match self.mode {
                Mode::Unconfigured => nack(Refusal::NotConfigured),
                Mode::EmergencyStopped => nack(Refusal::EmergencyStopped),
                _ => {
                    // The motors take over where the joints are.
                    let s = self.rig.read()?;
                    let held =
                        JointCommand::positions(s.joints.iter().map(|j| j.position).collect());
                    self.rig.write(&held)?;
                    self.motors(true);
                    self.mode = Mode::Enabled;
                    ack
                }
            },
            Message::Disable => {
                if self.mode == Mode::Enabled {
                    self.motors(false);
                    self.mode = Mode::Disabled;
                }
                ack
            }
            Message::EmergencyStop => {
                self.motors(false);
                self.mode = Mode::EmergencyStopped;
                ack
            }
            Message::Rearm => {
                if self.mode == Mode::EmergencyStopped {
                    self.mode = Mode::Disabled;
                }
                ack
            }
            Message::Command { targets, .. } => {
                if self.mode != Mode::Enabled {
                    nack(if self.mode == Mode::EmergencyStopped {
                        Refusal::EmergencyStopped
                    } else {
                        Refusal::NotEnabled
                    })
                } else if targets.len() != self.rig.joints().len() {
                    nack(Refusal::JointCount)
                } else {
                    let res = self.resolution();
                    let cmd =
                        JointCommand::positions(targets.iter().map(|&c| c as f64 * res).collect());
                    match self.rig.write(&cmd) {
                        Ok(()) => {
                            self.report.commands += 1;
                            self.state(seq)?
                        }
                        // The firmware's own limits: refused, not driven.
                        Err(_) => nack(Refusal::BadValue),
                    }
                }
            }
            Message::Heartbeat => self.state(seq)?,
            _ => nack(Refusal::UnknownMessage),
        };
        self.queue(now, &reply)
    }

    /// The joints' names as the handshake sends them.
    fn joint_names(&self) -> Result<PerJoint<JointName>, RigError> {
        let mut names = PerJoint::new();
        for j in self.rig.joints() {
            let name = JointName::new(&j.name).map_err(|_| self.too_many())?;
            names.push(name).map_err(|_| self.too_many())?;
        }
        Ok(names)
    }

    /// The firmware's stuck-joint detection: a driven joint far from its target that does not
    /// move for 50 periods.
    fn detect_stuck(&mut self, now: Instant) -> Result<(), RigError> {
        if self.mode != Mode::Enabled {
            return Ok(());
        }
        let s = self.rig.read()?;
        for (i, j) in s.joints.iter().enumerate() {
            let far = (j.target - j.position).abs() > 0.01;
            let still = j.velocity.abs() < 1e-3;
            self.stuck_ticks[i] = if far && still {
                self.stuck_ticks[i] + 1
            } else {
                0
            };
            if self.stuck_ticks[i] >= 50 && !self.fault_sent[i] {
                self.faults[i] = Some(FaultKind::Stuck);
                self.fault_sent[i] = true;
                let msg = Message::Fault {
                    joint: i as u8,
                    fault: FaultKind::Stuck,
                    rig_time_us: (s.rig_time * 1e6) as u64,
                };
                self.queue(now, &msg)?;
            }
        }
        Ok(())
    }
}

/// Serves the rig protocol on `link` with the simulated rig `rig` (its robots at rest, holding
/// their targets, as a rig holds its pose at power-up) until the host closes the link, the
/// injected disconnect, or `stop`.
pub fn emulate(
    rig: SimRig,
    settings: EmulatorSettings,
    link: &mut dyn Transport,
    stop: &AtomicBool,
) -> Result<EmulatorReport, RigError> {
    let counts_per_rev = rig
        .simulation()
        .robots
        .first()
        .map_or(1, |r| r.drive.counts_per_joint_turn().round() as u32);
    let n = rig.joints().len();
    let names: Vec<String> = rig.joints().iter().map(|j| j.name.clone()).collect();
    flexloop_rig::transport::precise_timers();
    let mut rig = rig;
    rig.configure()?;
    rig.activate()?;
    let mut e = Emulated {
        rig,
        dice: Dice(settings.seed.max(1)),
        settings,
        mode: Mode::Unconfigured,
        watchdog: Duration::from_millis(10),
        last_valid: None,
        outbox: Vec::new(),
        seq: 0,
        report: EmulatorReport {
            frames: 0,
            corrupt_received: 0,
            dropped: 0,
            corrupted_sent: 0,
            commands: 0,
            overruns: 0,
            watchdog_trips: 0,
            watchdog_delays: Vec::new(),
            estop_delays: Vec::new(),
            end: EmulatorEnd::Stopped,
            rig_time: 0.0,
        },
        stuck_ticks: vec![0; n],
        faults: vec![None; n],
        fault_sent: vec![false; n],
        counts_per_rev,
    };
    let joint = |name: &Option<(String, f64)>| {
        name.as_ref()
            .and_then(|(j, t)| names.iter().position(|n| n == j).map(|i| (i, *t)))
    };
    let stick = joint(&e.settings.faults.stick);
    let weak = joint(&e.settings.faults.weak);
    let per_robot = n / e.rig.simulation().robots.len().max(1);
    let period = Duration::from_micros(e.settings.period_us as u64);
    let mut splitter = FrameSplitter::default();
    let mut buf = [0u8; 4096];
    let mut start: Option<Instant> = None;
    let mut deadline = Instant::now();
    let (mut stuck_done, mut weak_done) = (false, false);
    let mut estop_arrived: Option<Instant> = None;
    let mut trip_from: Option<Instant> = None;
    loop {
        // The period's work: stop, faults, the watchdog, the firmware's checks, one step.
        if stop.load(Ordering::SeqCst) {
            e.report.end = EmulatorEnd::Stopped;
            break;
        }
        let now = Instant::now();
        let t = start.map_or(0.0, |s| now.duration_since(s).as_secs_f64());
        let begun = |at: Option<f64>| start.is_some() && at.is_some_and(|a| t >= a);
        if begun(e.settings.faults.disconnect_at) {
            e.report.end = EmulatorEnd::Disconnected;
            break;
        }
        let stalled = begun(e.settings.faults.stall_at);
        // The watchdog trips two periods early, so the outputs are zero (at the next step)
        // within its time of the last valid frame whatever the phase of the two clocks.
        if let (Mode::Enabled, Some(last)) = (e.mode, e.last_valid) {
            if now.duration_since(last) + 2 * period > e.watchdog {
                e.motors(false);
                e.mode = Mode::Disabled;
                e.report.watchdog_trips += 1;
                trip_from = Some(last);
            }
        }
        if let (Some((i, at)), false) = (stick, stuck_done) {
            if begun(Some(at)) {
                let sim = e.rig.simulation();
                let angle = sim.robots[i / per_robot].actuator_angles(&sim.world)[i % per_robot];
                e.rig.simulation_mut().robots[i / per_robot].stuck[i % per_robot] = Some(angle);
                stuck_done = true;
            }
        }
        if let (Some((i, at)), false) = (weak, weak_done) {
            if begun(Some(at)) {
                let servo = &mut e.rig.simulation_mut().robots[i / per_robot].servos[i % per_robot];
                servo.settings.torque_limit *= 0.2;
                weak_done = true;
            }
        }
        e.detect_stuck(now)?;
        e.rig.tick()?;
        if let Some(a) = estop_arrived.take() {
            e.report.estop_delays.push(a.elapsed().as_secs_f64());
        }
        if let Some(a) = trip_from.take() {
            e.report.watchdog_delays.push(a.elapsed().as_secs_f64());
        }
        if Instant::now() > deadline + period {
            e.report.overruns += 1;
            deadline = Instant::now();
        }
        deadline += period;
        // Until the next period: answer frames as they come, each after the latency.
        loop {
            let now = Instant::now();
            let (due, later): (Vec<_>, Vec<_>) = e.outbox.drain(..).partition(|(d, _)| *d <= now);
            e.outbox = later;
            for (_, frame) in due {
                if !stalled && link.send(&frame).is_err() {
                    e.report.end = EmulatorEnd::HostClosed;
                    e.report.rig_time = e.rig.now();
                    return Ok(e.report);
                }
            }
            if now >= deadline {
                break;
            }
            let wake = e
                .outbox
                .iter()
                .map(|(d, _)| *d)
                .fold(deadline, Instant::min);
            let got = match link.recv(&mut buf, wake.saturating_duration_since(now)) {
                Ok(n) => n,
                Err(_) => {
                    e.report.end = EmulatorEnd::HostClosed;
                    e.report.rig_time = e.rig.now();
                    return Ok(e.report);
                }
            };
            let mut frames = Vec::new();
            let mut bad = 0;
            splitter.feed(&buf[..got], |f| match protocol::decode(f) {
                Ok(m) => frames.push(m),
                Err(_) => bad += 1,
            });
            e.report.corrupt_received += bad;
            let arrived = Instant::now();
            for (seq, msg) in frames {
                if stalled {
                    continue;
                }
                if e.settings.faults.drop > 0.0 && e.dice.uniform() < e.settings.faults.drop {
                    e.report.dropped += 1;
                    continue;
                }
                start.get_or_insert(arrived);
                e.report.frames += 1;
                e.last_valid = Some(arrived);
                if matches!(msg, Message::EmergencyStop) {
                    estop_arrived = Some(arrived);
                }
                e.handle(arrived, seq, msg)?;
            }
        }
    }
    e.report.rig_time = e.rig.now();
    Ok(e.report)
}

/// The emulated rig of a world: every robot of `sim` named as in `names`, at 1 kHz.
pub fn emulated_rig(sim: Simulation, names: &[&str]) -> Result<SimRig, super::SimError> {
    SimRig::new(sim, names, 1e-3)
}
