//! The rig emulator: the rig core ([`flexloop_rig_core`], the firmware's logic: modes, the
//! watchdog, the e-stop latch, refusals, the joint servos, fault detection, `STATE`) on the
//! simulated rig as its hardware, behind the rig protocol (`docs/rig-protocol.md`) in real time
//! at the protocol's control rate. This file holds only what is not the rig's rules: the
//! transport, the stated reply latency, the faults injected on request (dropped frames, corrupt
//! frames, a stall, a joint that sticks, a weak motor, a disconnect) and the plant adapter (the
//! rapier world as [`RigHardware`]: encoder counts of the prototype's resolution, motor currents
//! with noise, tracked control points, a free-running µs clock).
//!
//! In real time the emulator runs its control periods on the host's clock, as a board does, and
//! can be measured first ([`measure_headroom`]: a period's cost against the period). In
//! lockstep ([`EmulatorSettings::lockstep`]) it advances one control period per `COMMAND` on a
//! clock of its own (periods × the period), says so in `HELLO_REPLY` (capability bit 1), and
//! serves scenes whose simulation runs slower than real time; the host then waits for each
//! answer without deadlines.
//!
//! With [`EmulatorSettings::instruments`] the rig has the paper's linear stage with the force
//! gauge on it (the probe) or the load cell of the pull (`instruments.rs`), described in
//! `HELLO_REPLY`, driven by `COMMAND`'s stage target and read in `STATE`.
//!
//! The core's servos run at every simulation step (its servo interval is the timestep): the
//! position loop is the core's, and the world realises the velocity loop as rapier's implicit
//! velocity motor with the core's gain and current limit, as the simulated rig's own servos do
//! (`servo.rs`), so the emulated plant behaves as the prototype's model does.

use super::instruments::{check_mount, EmulatedInstruments, InstrumentSettings};
use super::{SimRig, Simulation};
use flexloop_rig::protocol::{self, kind, FrameSplitter, PerJoint, PerRobot, TrackedPoints};
use flexloop_rig::realtime::{self, RealTimeGrant};
use flexloop_rig::transport::Transport;
use flexloop_rig::{RigError, RigPort};
use flexloop_rig_core::{
    Drive, ForceSample, FrameOutcome, Instruments, JointConfig, JointSensors, Rig, RigConfig,
    RigHardware, StageReading, StageTarget, WEAK_MOTOR_FACTOR,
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
    /// At this time the rig's own emergency-stop input trips (a button pressed on the rig).
    pub estop_at: Option<f64>,
    /// From the first time on, for the second's length, every frame the rig receives is lost
    /// (the link goes deaf one way); the rig's watchdog trips if the window outlasts it.
    pub deaf: Option<(f64, f64)>,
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
    /// One control period per `COMMAND`, on the emulator's own clock, instead of real time.
    pub lockstep: bool,
    /// Ask for real-time scheduling and locked memory for the serving thread (reported in
    /// [`EmulatorReport::realtime`]).
    pub realtime: bool,
    /// The instruments: a linear stage with the force gauge (a probe) or the load cell (a
    /// pull); `None` (the default): none.
    pub instruments: Option<InstrumentSettings>,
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
            lockstep: false,
            realtime: true,
            instruments: None,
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
    /// What the operating system granted the serving thread, if it was asked.
    pub realtime: Option<RealTimeGrant>,
}

/// How much time a scene's simulation leaves in each control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Headroom {
    /// The control period, s.
    pub period_s: f64,
    /// What one period's simulation (every step of it, the servos and the core's checks)
    /// cost on this host, s: the median over the periods measured.
    pub period_cost_s: f64,
    /// Periods measured.
    pub periods: usize,
}

impl Headroom {
    /// The period over its cost: above 1 the scene can be served in real time, and the
    /// excess is what the host's other work may take.
    pub fn ratio(&self) -> f64 {
        self.period_s / self.period_cost_s
    }
    /// Whether the scene can be served in real time: a period's cost within the period.
    pub fn serves_real_time(&self) -> bool {
        self.ratio() >= 1.0
    }
}

/// Control periods [`measure_headroom`] times: 0.2 s of rig time at 1 kHz, enough for a
/// median that one descheduling of the thread does not move.
pub const HEADROOM_PERIODS: usize = 200;

/// The rig emulator's clock, µs: the host's steady clock in real time, or in lockstep the
/// periods served.
enum RigClock {
    Wall(Instant),
    Lockstep(u64),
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
    clock: RigClock,
    resolution: f64,
    per_amp: f64,
    current_noise_ma: f64,
    tracker_noise_m: f64,
    dice: Dice,
    /// Encoder counts, velocities (counts/s) and currents (mA, without noise) at this step.
    sensed: Option<Vec<JointSensors>>,
    /// The instruments, if the rig has them.
    instruments: Option<EmulatedInstruments>,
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

    /// One simulation step (the stage moving on and acting first); the sensors are read again
    /// after it, the gauge when its period has come.
    fn step(&mut self) -> Result<(), RigError> {
        self.sensed = None;
        let dt = self.rig.simulation().settings().timestep;
        if let Some(i) = &mut self.instruments {
            i.step(&mut self.rig, dt)?;
        }
        self.rig.step()?;
        let now = self.now_us();
        if let Some(i) = &mut self.instruments {
            i.sample(&mut self.rig, now, self.dice.normal());
        }
        Ok(())
    }
}

impl RigHardware for Plant {
    fn now_us(&mut self) -> u64 {
        match self.clock {
            RigClock::Wall(start) => start.elapsed().as_micros() as u64,
            RigClock::Lockstep(us) => us,
        }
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
    fn stage(&mut self) -> Option<StageReading> {
        self.instruments.as_ref().map(EmulatedInstruments::stage)
    }
    fn drive_stage(&mut self, motion: Option<StageTarget>) {
        if let Some(i) = &mut self.instruments {
            i.drive(&mut self.rig, motion);
        }
    }
    fn gauge(&mut self) -> Option<ForceSample> {
        self.instruments
            .as_ref()
            .and_then(EmulatedInstruments::gauge)
    }
    fn load_cell(&mut self) -> Option<i32> {
        let noise = self.dice.normal();
        self.instruments.as_ref().and_then(|i| i.load_cell(noise))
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
        instruments: settings
            .instruments
            .map_or(Instruments::NONE, |i| i.descriptors()),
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
    /// The rig time of the first valid frame, µs (the faults' times count from it).
    first: Option<u64>,
    /// When the last valid frame came.
    last_valid: Option<Instant>,
    estop_arrived: Option<Instant>,
    trip_from: Option<Instant>,
    stick: Option<(usize, f64)>,
    weak: Option<(usize, f64)>,
    estop_at: Option<f64>,
}

impl Emulated {
    /// Rig seconds since the first valid frame (0 before it).
    fn t(&mut self) -> f64 {
        let now = self.plant.now_us();
        self.first
            .map_or(0.0, |s| now.saturating_sub(s) as f64 * 1e-6)
    }

    fn begun(&mut self, at: Option<f64>) -> bool {
        self.first.is_some() && at.is_some_and(|a| self.t() >= a)
    }

    /// Whether the injected deaf window is open now.
    fn deaf(&mut self) -> bool {
        match self.settings.faults.deaf {
            Some((from, length)) => {
                self.first.is_some() && (from..from + length).contains(&self.t())
            }
            None => false,
        }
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

    /// The injected faults whose time has come: a joint that sticks, a weak motor, the rig's
    /// own e-stop.
    fn inject(&mut self) {
        if self.begun(self.estop_at) {
            self.core.emergency_stop_input(&mut self.plant);
            self.estop_at = None;
        }
        if let Some((i, at)) = self.stick {
            if self.begun(Some(at)) {
                let per = self.per_robot();
                let sim = self.plant.rig.simulation();
                let angle = sim.robots[i / per].actuator_angles(&sim.world)[i % per];
                self.plant.rig.simulation_mut().robots[i / per].stuck[i % per] = Some(angle);
                self.stick = None;
            }
        }
        if let Some((i, at)) = self.weak {
            if self.begun(Some(at)) {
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
        self.inject();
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
        if let RigClock::Lockstep(us) = &mut self.plant.clock {
            *us += u64::from(self.settings.period_us);
        }
        if let Some(a) = self.estop_arrived.take() {
            self.report.estop_delays.push(a.elapsed().as_secs_f64());
        }
        if let Some(a) = self.trip_from.take() {
            self.report.watchdog_delays.push(a.elapsed().as_secs_f64());
        }
        Ok(())
    }

    /// Frames from the host: each one lost to the injected drop or deafness, or handed to the
    /// core; the number of `COMMAND`s the core took.
    fn receive(&mut self, splitter: &mut FrameSplitter, bytes: &[u8], stalled: bool) -> u64 {
        let mut frames = Vec::new();
        splitter.feed(bytes, |f| frames.push(f.to_vec()));
        let arrived = Instant::now();
        let commands = self.core.counters().commands;
        for f in frames {
            if stalled {
                continue;
            }
            let p = self.settings.faults.drop;
            if (p > 0.0 && self.link_dice.uniform() < p) || self.deaf() {
                self.report.dropped += 1;
                continue;
            }
            let mut sent = Vec::new();
            let outcome = self
                .core
                .frame(&mut self.plant, &f, &mut |f: &[u8]| sent.push(f.to_vec()));
            if let FrameOutcome::Handled(k) = outcome {
                let now_us = self.plant.now_us();
                self.first.get_or_insert(now_us);
                self.last_valid = Some(arrived);
                if k == kind::ESTOP {
                    self.estop_arrived = Some(arrived);
                }
            }
            self.queue(arrived, sent);
        }
        self.core.counters().commands - commands
    }

    /// Sends the frames due; `false` if the host closed the link.
    fn flush(&mut self, link: &mut dyn Transport, now: Instant, stalled: bool) -> bool {
        let (due, later): (Vec<_>, Vec<_>) = self.outbox.drain(..).partition(|(d, _)| *d <= now);
        self.outbox = later;
        due.into_iter()
            .all(|(_, frame)| stalled || link.send(&frame).is_ok())
    }

    /// Whether serving ends now, and why: asked to stop, or the injected disconnect's time.
    fn asked_to_end(&mut self, stop: &AtomicBool) -> Option<EmulatorEnd> {
        if stop.load(Ordering::SeqCst) {
            Some(EmulatorEnd::Stopped)
        } else if self.begun(self.settings.faults.disconnect_at) {
            Some(EmulatorEnd::Disconnected)
        } else {
            None
        }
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
/// injected disconnect, or `stop`: in real time, or in lockstep if the settings say so.
pub fn emulate(
    rig: SimRig,
    settings: EmulatorSettings,
    link: &mut dyn Transport,
    stop: &AtomicBool,
) -> Result<EmulatorReport, RigError> {
    flexloop_rig::transport::precise_timers();
    let realtime = settings.realtime.then(realtime::request_for_this_thread);
    let lockstep = settings.lockstep;
    let mut e = emulated(rig, settings)?;
    e.report.realtime = realtime;
    if lockstep {
        serve_lockstep(e, link, stop)
    } else {
        serve_real_time(e, link, stop)
    }
}

/// Real time: a control period on every period of the host's clock; frames answered as they
/// come, each after the latency.
fn serve_real_time(
    mut e: Emulated,
    link: &mut dyn Transport,
    stop: &AtomicBool,
) -> Result<EmulatorReport, RigError> {
    let period = Duration::from_micros(e.settings.period_us as u64);
    let mut splitter = FrameSplitter::default();
    let mut buf = [0u8; 4096];
    let mut deadline = Instant::now();
    loop {
        if let Some(end) = e.asked_to_end(stop) {
            return Ok(e.finish(end));
        }
        let stalled = e.begun(e.settings.faults.stall_at);
        // What came while this thread was away (descheduled on a loaded host) came in time: a
        // board takes its frames in an interrupt as they arrive, so the watchdog sees them
        // before it judges the silence.
        loop {
            let Ok(got) = link.recv(&mut buf, Duration::ZERO) else {
                return Ok(e.finish(EmulatorEnd::HostClosed));
            };
            if got == 0 {
                break;
            }
            e.receive(&mut splitter, &buf[..got], stalled);
        }
        e.period(Instant::now())?;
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

/// How long the lockstep loop waits for a frame before it looks at `stop` again.
const LOCKSTEP_POLL: Duration = Duration::from_millis(50);

/// Lockstep: each `COMMAND` is answered at once and then advances the rig one control period;
/// nothing else moves the rig's clock.
fn serve_lockstep(
    mut e: Emulated,
    link: &mut dyn Transport,
    stop: &AtomicBool,
) -> Result<EmulatorReport, RigError> {
    e.core.announce_lockstep();
    let mut splitter = FrameSplitter::default();
    let mut buf = [0u8; 4096];
    loop {
        if let Some(end) = e.asked_to_end(stop) {
            return Ok(e.finish(end));
        }
        let stalled = e.begun(e.settings.faults.stall_at);
        let Ok(got) = link.recv(&mut buf, LOCKSTEP_POLL) else {
            return Ok(e.finish(EmulatorEnd::HostClosed));
        };
        let commands = e.receive(&mut splitter, &buf[..got], stalled);
        // The answers go at once: the latency is a real-time figure.
        let far = Instant::now() + Duration::from_secs(3600);
        if !e.flush(link, far, stalled) {
            return Ok(e.finish(EmulatorEnd::HostClosed));
        }
        for _ in 0..commands {
            e.period(Instant::now())?;
            if !e.flush(link, far, stalled) {
                return Ok(e.finish(EmulatorEnd::HostClosed));
            }
        }
    }
}

/// What serving `rig` in real time would leave: [`HEADROOM_PERIODS`] control periods of its
/// world at rest, the motors off, timed one by one (the rig is used up). Contacts under a
/// grasp cost more than rest does, so a ratio near 1 is not enough: the emulator warns below
/// 2.
pub fn measure_headroom(rig: SimRig, settings: &EmulatorSettings) -> Result<Headroom, RigError> {
    let mut e = emulated(rig, settings.clone())?;
    let mut costs = Vec::with_capacity(HEADROOM_PERIODS);
    for _ in 0..HEADROOM_PERIODS {
        let t0 = Instant::now();
        e.period(t0)?;
        costs.push(t0.elapsed().as_secs_f64());
    }
    costs.sort_by(f64::total_cmp);
    Ok(Headroom {
        period_s: f64::from(settings.period_us) * 1e-6,
        period_cost_s: costs[costs.len() / 2],
        periods: costs.len(),
    })
}

/// The emulated rig of `rig`: the core on the plant, the motors off, the faults to inject.
fn emulated(rig: SimRig, settings: EmulatorSettings) -> Result<Emulated, RigError> {
    if let Some(i) = &settings.instruments {
        check_mount(&rig, &i.mount)?;
    }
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
    let estop_at = settings.faults.estop_at;
    let clock = if settings.lockstep {
        RigClock::Lockstep(0)
    } else {
        RigClock::Wall(Instant::now())
    };
    let mut rig = rig;
    rig.configure()?;
    rig.activate()?;
    let mut plant = Plant {
        resolution: core.config().resolution(),
        rig,
        clock,
        per_amp: settings.joint_torque_per_amp,
        current_noise_ma: settings.current_noise_ma,
        tracker_noise_m: settings.tracker_noise_m,
        dice: Dice(settings.seed.max(1)),
        sensed: None,
        instruments: settings.instruments.map(EmulatedInstruments::new),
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
            realtime: None,
        },
        first: None,
        last_valid: None,
        estop_arrived: None,
        trip_from: None,
        stick,
        weak,
        estop_at,
    })
}

/// The emulated rig of a world: every robot of `sim` named as in `names`, at 1 kHz.
pub fn emulated_rig(sim: Simulation, names: &[&str]) -> Result<SimRig, super::SimError> {
    SimRig::new(sim, names, 1e-3)
}
