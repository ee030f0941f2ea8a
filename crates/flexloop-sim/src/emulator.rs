//! The rig emulator: the rig core ([`flexloop_rig_core`], the firmware's logic: modes, the
//! watchdog, the e-stop latch, refusals, the joint servos, fault detection, `STATE`) on the
//! simulated rig as its hardware, behind the rig protocol (`docs/rig-protocol.md`) in real time
//! at the protocol's control rate. This file holds only what is not the rig's rules: the
//! transport, the stated reply latency, the faults injected on request (dropped frames, corrupt
//! frames, a stall, a joint that sticks, a weak motor, a disconnect) and the plant adapter (the
//! rapier world as [`RigHardware`]: encoder counts of the prototype's resolution, motor currents
//! with noise, tracked control points, a free-running µs clock).
//!
//! The core's servos run at every simulation step (its servo interval is the timestep): the
//! position loop is the core's, and the world realises the velocity loop as rapier's implicit
//! velocity motor with the core's gain and current limit, as the simulated rig's own servos do
//! (`servo.rs`), so the emulated plant behaves as the prototype's model does.

use super::{SimRig, Simulation};
use flexloop_rig::protocol::{self, kind, FrameSplitter, PerJoint, PerRobot, TrackedPoints};
use flexloop_rig::transport::Transport;
use flexloop_rig::{RigError, RigPort};
use flexloop_rig_core::{
    Drive, FrameOutcome, Instruments, JointConfig, JointSensors, Rig, RigConfig, RigHardware,
    WEAK_MOTOR_FACTOR,
};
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
    /// This joint's drive is derated to [`WEAK_MOTOR_FACTOR`] of its torque from this time on,
    /// so it sits at its limit.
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

/// The simulated rig as the rig core's hardware.
struct Plant {
    rig: SimRig,
    start: Instant,
    resolution: f64,
    per_amp: f64,
    current_noise_ma: f64,
    tracker_noise_m: f64,
    dice: Dice,
    /// Encoder counts, velocities (counts/s) and currents (mA, without noise) at this step.
    sensed: Option<Vec<JointSensors>>,
}

impl Plant {
    /// Every joint's sensors at the present step, without noise.
    fn sensed(&mut self) -> &[JointSensors] {
        let res = self.resolution;
        let per_amp = self.per_amp;
        let sim = self.rig.simulation();
        self.sensed.get_or_insert_with(|| {
            let mut all = Vec::new();
            for r in &sim.robots {
                let positions = r.actuator_angles(&sim.world);
                let velocities = r.actuator_velocities(&sim.world);
                for ((q, v), e) in positions.iter().zip(&velocities).zip(&r.efforts) {
                    all.push(JointSensors {
                        counts: (q / res).round() as i32,
                        velocity: (v / res).round() as i32,
                        current_ma: (e / per_amp * 1e3).round() as i16,
                    });
                }
            }
            all
        })
    }

    /// One simulation step; the sensors are read again after it.
    fn step(&mut self) -> Result<(), RigError> {
        self.sensed = None;
        self.rig.step()
    }
}

impl RigHardware for Plant {
    fn now_us(&mut self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
    fn sense(&mut self, joint: usize) -> JointSensors {
        let mut s = self.sensed().get(joint).copied().unwrap_or_default();
        let noisy = f64::from(s.current_ma) + self.current_noise_ma * self.dice.normal();
        s.current_ma = noisy.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
        s
    }
    fn drive(&mut self, drives: Option<&[Drive]>) {
        let sim = self.rig.simulation_mut();
        let mut rest = drives.unwrap_or_default();
        for r in &mut sim.robots {
            r.motors_off = drives.is_none();
            let (mine, others) = rest.split_at(r.servos.len().min(rest.len()));
            r.drives = drives.map(|_| mine.to_vec());
            rest = others;
        }
    }
    fn track(&mut self, robots: &mut PerRobot<TrackedPoints>) -> bool {
        robots.clear();
        let sigma = self.tracker_noise_m;
        for r in 0..self.rig.simulation().robots.len() {
            let Ok(points) = flexloop_rig::PointTracker::control_points(&mut self.rig, r) else {
                return false;
            };
            let mut seen = TrackedPoints::new();
            for p in points {
                let x = p.x + sigma * self.dice.normal();
                let y = p.y + sigma * self.dice.normal();
                // Capacities: more points or robots than a STATE carries are left out.
                let _ = seen.push(((x * 1e6).round() as i32, (y * 1e6).round() as i32));
            }
            let _ = robots.push(seen);
        }
        true
    }
}

/// The rig core's configuration for the simulated rig: its joints (names, travel, the servos'
/// gains and limits as the scene gives them), the encoders' resolution, the control period.
fn core_config(rig: &SimRig, settings: &EmulatorSettings) -> Result<RigConfig, RigError> {
    let sim = rig.simulation();
    let counts_per_rev = sim
        .robots
        .first()
        .map_or(1, |r| r.drive.counts_per_joint_turn().round() as u32);
    let res = std::f64::consts::TAU / f64::from(counts_per_rev.max(1));
    let too_many = || RigError::JointCount {
        got: rig.joints().len(),
        expected: protocol::MAX_JOINTS,
    };
    let servos = sim.robots.iter().flat_map(|r| r.servos.iter());
    let mut joints = PerJoint::new();
    for (j, s) in rig.joints().iter().zip(servos) {
        let name = protocol::JointName::new(&j.name).map_err(|_| too_many())?;
        let joint = JointConfig {
            name,
            min_counts: (j.min / res).ceil() as i32,
            max_counts: (j.max / res).floor() as i32,
            servo: s.settings.core(),
        };
        joints.push(joint).map_err(|_| too_many())?;
    }
    let config = RigConfig {
        counts_per_rev,
        period_us: settings.period_us,
        joint_torque_per_amp: settings.joint_torque_per_amp,
        tracker: true,
        joints,
        // The simulated rig has no linear stage, force gauge or load cell (yet).
        instruments: Instruments::NONE,
    };
    config.check().map_err(|e| RigError::Mismatch {
        what: "rig core configuration",
        rig: e.to_string(),
        scene: "a configuration the rig core takes".into(),
    })?;
    Ok(config)
}

/// The emulated rig while it serves one link.
struct Emulated {
    core: Rig,
    plant: Plant,
    settings: EmulatorSettings,
    link_dice: Dice,
    outbox: Vec<(Instant, Vec<u8>)>,
    report: EmulatorReport,
    /// When the first valid frame came (the faults' times count from it).
    first: Option<Instant>,
    /// When the last valid frame came.
    last_valid: Option<Instant>,
    estop_arrived: Option<Instant>,
    trip_from: Option<Instant>,
    stick: Option<(usize, f64)>,
    weak: Option<(usize, f64)>,
}

impl Emulated {
    /// Seconds since the first valid frame (0 before it).
    fn t(&self, now: Instant) -> f64 {
        self.first
            .map_or(0.0, |s| now.duration_since(s).as_secs_f64())
    }

    fn begun(&self, now: Instant, at: Option<f64>) -> bool {
        self.first.is_some() && at.is_some_and(|a| self.t(now) >= a)
    }

    /// Queues the frames the core sent, each after the latency, some with a bit flipped.
    fn queue(&mut self, now: Instant, frames: Vec<Vec<u8>>) {
        let due = now + Duration::from_secs_f64(self.settings.latency);
        for mut frame in frames {
            let p = self.settings.faults.corrupt;
            if p > 0.0 && self.link_dice.uniform() < p {
                // One bit of the frame's content, not its closing zero.
                let i = (self.link_dice.uniform() * (frame.len() - 1) as f64) as usize;
                let bit = (self.link_dice.uniform() * 8.0) as u32;
                frame[i] ^= 1 << bit.min(7);
                self.report.corrupted_sent += 1;
            }
            self.outbox.push((due, frame));
        }
    }

    /// The injected plant faults whose time has come: a joint that sticks, a weak motor.
    fn inject(&mut self, now: Instant) {
        if let Some((i, at)) = self.stick {
            if self.begun(now, Some(at)) {
                let per = self.per_robot();
                let sim = self.plant.rig.simulation();
                let angle = sim.robots[i / per].actuator_angles(&sim.world)[i % per];
                self.plant.rig.simulation_mut().robots[i / per].stuck[i % per] = Some(angle);
                self.stick = None;
            }
        }
        if let Some((i, at)) = self.weak {
            if self.begun(now, Some(at)) {
                self.core.derate(i, WEAK_MOTOR_FACTOR);
                self.weak = None;
            }
        }
    }

    fn per_robot(&self) -> usize {
        self.plant.rig.joints().len() / self.plant.rig.simulation().robots.len().max(1)
    }

    /// One control period: the core's watchdog and fault checks, then the servos and the world
    /// for every simulation step of the period.
    fn period(&mut self, now: Instant) -> Result<(), RigError> {
        self.inject(now);
        let trips = self.core.counters().watchdog_trips;
        let mut sent = Vec::new();
        self.core
            .period(&mut self.plant, &mut |f: &[u8]| sent.push(f.to_vec()));
        self.queue(now, sent);
        if self.core.counters().watchdog_trips > trips {
            self.trip_from = self.last_valid;
        }
        let dt = self.plant.rig.simulation().settings().timestep;
        for _ in 0..self.plant.rig.steps_per_tick() {
            self.core.servo(&mut self.plant, dt);
            self.plant.step()?;
        }
        if let Some(a) = self.estop_arrived.take() {
            self.report.estop_delays.push(a.elapsed().as_secs_f64());
        }
        if let Some(a) = self.trip_from.take() {
            self.report.watchdog_delays.push(a.elapsed().as_secs_f64());
        }
        Ok(())
    }

    /// Frames from the host: each one lost to the injected drop, or handed to the core.
    fn receive(&mut self, splitter: &mut FrameSplitter, bytes: &[u8], stalled: bool) {
        let mut frames = Vec::new();
        splitter.feed(bytes, |f| frames.push(f.to_vec()));
        let arrived = Instant::now();
        for f in frames {
            if stalled {
                continue;
            }
            let p = self.settings.faults.drop;
            if p > 0.0 && self.link_dice.uniform() < p {
                self.report.dropped += 1;
                continue;
            }
            let mut sent = Vec::new();
            let outcome = self
                .core
                .frame(&mut self.plant, &f, &mut |f: &[u8]| sent.push(f.to_vec()));
            if let FrameOutcome::Handled(k) = outcome {
                self.first.get_or_insert(arrived);
                self.last_valid = Some(arrived);
                if k == kind::ESTOP {
                    self.estop_arrived = Some(arrived);
                }
            }
            self.queue(arrived, sent);
        }
    }

    /// Sends the frames due; `false` if the host closed the link.
    fn flush(&mut self, link: &mut dyn Transport, now: Instant, stalled: bool) -> bool {
        let (due, later): (Vec<_>, Vec<_>) = self.outbox.drain(..).partition(|(d, _)| *d <= now);
        self.outbox = later;
        due.into_iter()
            .all(|(_, frame)| stalled || link.send(&frame).is_ok())
    }

    /// The report, with the core's counts.
    fn finish(mut self, end: EmulatorEnd) -> EmulatorReport {
        let c = self.core.counters();
        self.report.frames = c.frames;
        self.report.corrupt_received = c.corrupt;
        self.report.commands = c.commands;
        self.report.watchdog_trips = c.watchdog_trips;
        self.report.end = end;
        self.report.rig_time = self.plant.now_us() as f64 * 1e-6;
        self.report
    }
}

/// Serves the rig protocol on `link` with the simulated rig `rig` (its robots at rest at their
/// home pose; the motors off until the host enables them) until the host closes the link, the
/// injected disconnect, or `stop`.
pub fn emulate(
    rig: SimRig,
    settings: EmulatorSettings,
    link: &mut dyn Transport,
    stop: &AtomicBool,
) -> Result<EmulatorReport, RigError> {
    flexloop_rig::transport::precise_timers();
    let mut e = emulated(rig, settings)?;
    let period = Duration::from_micros(e.settings.period_us as u64);
    let mut splitter = FrameSplitter::default();
    let mut buf = [0u8; 4096];
    let mut deadline = Instant::now();
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(e.finish(EmulatorEnd::Stopped));
        }
        let now = Instant::now();
        if e.begun(now, e.settings.faults.disconnect_at) {
            return Ok(e.finish(EmulatorEnd::Disconnected));
        }
        let stalled = e.begun(now, e.settings.faults.stall_at);
        e.period(now)?;
        if Instant::now() > deadline + period {
            e.report.overruns += 1;
            deadline = Instant::now();
        }
        deadline += period;
        // Until the next period: answer frames as they come, each after the latency.
        loop {
            let now = Instant::now();
            if !e.flush(link, now, stalled) {
                return Ok(e.finish(EmulatorEnd::HostClosed));
            }
            if now >= deadline {
                break;
            }
            let wake = e
                .outbox
                .iter()
                .map(|(d, _)| *d)
                .fold(deadline, Instant::min);
            let Ok(got) = link.recv(&mut buf, wake.saturating_duration_since(now)) else {
                return Ok(e.finish(EmulatorEnd::HostClosed));
            };
            e.receive(&mut splitter, &buf[..got], stalled);
        }
    }
}

/// The emulated rig of `rig`: the core on the plant, the motors off, the faults to inject.
fn emulated(rig: SimRig, settings: EmulatorSettings) -> Result<Emulated, RigError> {
    let config = core_config(&rig, &settings)?;
    let core = Rig::new(config).map_err(|e| RigError::Mismatch {
        what: "rig core configuration",
        rig: e.to_string(),
        scene: "a configuration the rig core takes".into(),
    })?;
    let names: Vec<String> = rig.joints().iter().map(|j| j.name.clone()).collect();
    let joint = |name: &Option<(String, f64)>| {
        name.as_ref()
            .and_then(|(j, t)| names.iter().position(|n| n == j).map(|i| (i, *t)))
    };
    let (stick, weak) = (joint(&settings.faults.stick), joint(&settings.faults.weak));
    let mut rig = rig;
    rig.configure()?;
    rig.activate()?;
    let mut plant = Plant {
        resolution: core.config().resolution(),
        rig,
        start: Instant::now(),
        per_amp: settings.joint_torque_per_amp,
        current_noise_ma: settings.current_noise_ma,
        tracker_noise_m: settings.tracker_noise_m,
        dice: Dice(settings.seed.max(1)),
        sensed: None,
    };
    // Power-up: the outputs are off until the host enables the motors.
    plant.drive(None);
    Ok(Emulated {
        core,
        plant,
        link_dice: Dice(settings.seed.max(1) ^ 0x9E37_79B9_7F4A_7C15),
        settings,
        outbox: Vec::new(),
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
        first: None,
        last_valid: None,
        estop_arrived: None,
        trip_from: None,
        stick,
        weak,
    })
}

/// The emulated rig of a world: every robot of `sim` named as in `names`, at 1 kHz.
pub fn emulated_rig(sim: Simulation, names: &[&str]) -> Result<SimRig, super::SimError> {
    SimRig::new(sim, names, 1e-3)
}
