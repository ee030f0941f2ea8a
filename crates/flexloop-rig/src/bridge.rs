//! The hardware bridge: the rig port over the rig protocol (`docs/rig-protocol.md`), on TCP or
//! a serial port. The experiments drive it exactly as they drive the model or the simulation.
//!
//! Safety, on the host:
//! - every command is checked against the scene's joint, speed and torque limits before anything
//!   is sent (refused, never clamped);
//! - a watchdog on the monotonic clock: each command should be answered within the control
//!   period. After [`BridgeSettings::stale_after`] periods in a row without an answer the state
//!   is stale: [`RigPort::tick`] says [`Tick::Stale`], the rig holds the last command and the
//!   experiment waits. It resumes when the rig answers again before the rig's own watchdog
//!   trips; silent for longer than that watchdog, the run ends with [`RigError::Silent`]. A run
//!   ends too when its budget of missed replies is spent ([`RigError::ErrorBudget`]);
//! - the rig's `STATE` mode is honoured: a rig that reports itself emergency-stopped or
//!   disabled (its watchdog, a fault) while the host drives it ends the run at once with
//!   [`RigError::StoppedByRig`], naming the rig time;
//! - a rig that says it runs in lockstep (`HELLO_REPLY` capability bit 1: it advances one
//!   control period per `COMMAND`, as `flexloop rig emulate --lockstep` does) is waited for
//!   without real-time deadlines;
//! - the exchange thread asks the operating system for real-time scheduling and locked memory
//!   at configuration ([`RigBridge::realtime`] says what was granted);
//! - an emergency stop (also from Ctrl-C through [`RigBridge::stop_flag`]) is sent at once and
//!   latches until [`RigPort::rearm`];
//! - corrupt frames are counted and dropped, never acted on;
//! - the rig's version (1 or 2: a version 1 rig is served, with no instruments), joint count,
//!   joint names and encoder resolution must match the scene, or it is not configured.
//!
//! A version 2 rig's instruments (a linear stage, a force gauge, a load cell) are as its
//! `HELLO_REPLY` describes them ([`RigBridge::instruments`]), their latest readings as the
//! latest `STATE` carried them ([`RigBridge::instrument_readings`]). A rig with a stage and a
//! gauge serves the [`ForceGauge`] port, one with a stage and a load cell the [`PullActuator`]
//! (`bridge/instruments.rs`); each `COMMAND` then carries the stage's target.

mod instruments;

use super::protocol::{
    self, kind, FrameSplitter, InstrumentReadings, Instruments, JointName, Message, PerJoint,
    PerRobot, TrackedPoints, WireJoint, OLDEST_PROTOCOL_VERSION, PROTOCOL_VERSION,
};
use super::realtime::{self, RealTimeGrant};
use super::transport::{RigAddress, Transport};
use super::{
    check_command, Backend, Clock, ClockKind, ForceGauge, JointCommand, JointInfo, JointReading,
    JointState, Lifecycle, LifecycleState, MonotonicClock, PointTracker, PullActuator, RigError,
    RigPort, RigStop, Tick, WorldObserver,
};
use flexloop_model::mechanism::{DriveModel, Point};
use protocol::{Mode, Refusal};
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Settings of the bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeSettings {
    /// Periods in a row without an answer after which the state is stale: the experiment waits
    /// and the rig holds the last command (3: 3 ms at 1 kHz).
    pub stale_after: u32,
    /// Commands a run may leave unanswered within their period before it ends (50).
    pub missed_reply_budget: u64,
    /// How long the rig waits for a valid frame before it zeroes its outputs, ms (10). The
    /// host gives up on a silent rig once this much time and [`SILENCE_MARGIN_PERIODS`] more
    /// have passed since its last answer: by then the rig's outputs are off.
    pub rig_watchdog_ms: u16,
    /// How long a handshake or an acknowledgement may take, s (1).
    pub handshake_timeout: f64,
    /// Joint torque per ampere of motor current: torque constant × gear ratio × efficiency,
    /// N·m/A.
    pub joint_torque_per_amp: f64,
    /// The force gauge's spring rate, N/m, as its datasheet states it: the probe subtracts the
    /// gauge's deflection with it ([`DEFAULT_GAUGE_STIFFNESS`]).
    pub gauge_stiffness: f64,
    /// The load cell's spring rate along the stage, N/m: the pulled point's travel is the
    /// stage's less the cell's stretch ([`DEFAULT_LOAD_CELL_STIFFNESS`]).
    pub load_cell_stiffness: f64,
    /// The pull's force loop: the stage's speed per newton of load still missing, m/s/N
    /// ([`DEFAULT_PULL_GAIN`]).
    pub pull_gain: f64,
}

impl BridgeSettings {
    /// The defaults, with the torque per ampere of `drive`.
    pub fn for_drive(drive: &DriveModel) -> Self {
        BridgeSettings {
            stale_after: 3,
            missed_reply_budget: DEFAULT_MISSED_REPLY_BUDGET,
            rig_watchdog_ms: 10,
            handshake_timeout: 1.0,
            joint_torque_per_amp: drive.joint_torque_per_amp(),
            gauge_stiffness: DEFAULT_GAUGE_STIFFNESS,
            load_cell_stiffness: DEFAULT_LOAD_CELL_STIFFNESS,
            pull_gain: DEFAULT_PULL_GAIN,
        }
    }
}

/// The default budget of missed replies in a run: 50, which a 1 kHz run on a host with
/// real-time scheduling does not spend (it misses a few in a thousand under a parallel build)
/// and a rig that keeps failing its rate spends in a fraction of a second.
pub const DEFAULT_MISSED_REPLY_BUDGET: u64 = 50;

/// The force gauge's spring rate unless the settings say otherwise, N/m: 20 000, the simulated
/// probe's gauge (`flexloop-sim`'s `GaugeSpec`) and the emulator's.
pub const DEFAULT_GAUGE_STIFFNESS: f64 = 2e4;

/// The load cell's spring rate unless the settings say otherwise, N/m: 20 000, the emulator's
/// (stretched 0.3 mm by the grasp's largest pull of 6 N).
pub const DEFAULT_LOAD_CELL_STIFFNESS: f64 = 2e4;

/// The pull's force-loop gain unless the settings say otherwise, m/s/N: 0.02. Against the load
/// cell alone (20 000 N/m, the stiffest the loop meets) one 1 ms period then closes 0.4 of the
/// error, a stable integral loop with the one period the answer lags; against a held object
/// (the cell in series with the grasp, about 1000 N/m) the load follows within 50 ms, 0.1 N
/// behind the grasp's 2 N/s ramp.
pub const DEFAULT_PULL_GAIN: f64 = 0.02;

/// Periods beyond the rig's watchdog time that the host waits for a silent rig before it
/// gives it up as lost: the rig zeroes its outputs within its watchdog time, and a rig that
/// answers again in these periods says that it did (its `STATE` mode), which ends the run with
/// the rig's own account instead of a guess; ten periods leave a loaded host's scheduling room.
pub const SILENCE_MARGIN_PERIODS: u32 = 10;

/// What the bridge has counted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgeStats {
    /// Frames sent.
    pub sent: u64,
    /// Valid frames received.
    pub received: u64,
    /// Frames dropped for a bad CRC or a malformed body.
    pub corrupt: u64,
    /// Commands that got no answer within their period.
    pub missed: u64,
    /// Longest run of unanswered periods.
    pub longest_gap: u32,
    /// How many runs of unanswered periods in a row had each length (length → count).
    pub gaps: BTreeMap<u32, u64>,
    /// Periods the experiment waited on a stale state.
    pub stale_periods: u64,
    /// Round trips from a command to its answer, s.
    pub round_trips: Vec<f64>,
}

/// The last `STATE`: rig time (µs), the joints, the tracked points (µm).
type WireState = (u64, PerJoint<WireJoint>, PerRobot<TrackedPoints>);

/// The most commands the bridge waits on at once: an answer to any of them is the rig's latest
/// state (a rig that answers late still answers), older ones are forgotten.
const OUTSTANDING: usize = 64;

/// The rig port over the rig protocol.
pub struct RigBridge {
    address: RigAddress,
    link: Box<dyn Transport>,
    splitter: FrameSplitter,
    inbox: Vec<(u32, Message)>,
    joints: Vec<JointInfo>,
    counts_per_rev: u32,
    settings: BridgeSettings,
    lifecycle: LifecycleState,
    clock: MonotonicClock,
    period: f64,
    deadline: Option<Instant>,
    seq: u32,
    /// Commands sent and not yet answered, oldest first, with when they were sent.
    outstanding: VecDeque<(u32, Instant)>,
    last_answer: Instant,
    missed_in_row: u32,
    state: Option<WireState>,
    /// The mode of the last `STATE`.
    rig_mode: Mode,
    lockstep: bool,
    realtime: Option<RealTimeGrant>,
    readings: u64,
    targets: Vec<f64>,
    tracker: bool,
    stop: Arc<AtomicBool>,
    stats: BridgeStats,
    faults: Vec<(usize, super::FaultKind)>,
    /// The rig's protocol version, once it has answered `HELLO`.
    rig_version: Option<u16>,
    /// The rig's instruments, as its `HELLO_REPLY` describes them.
    instruments: Instruments,
    /// The instruments' readings in the latest `STATE`.
    instrument_readings: InstrumentReadings,
    /// The stage, as the gauge or the pull port drives it.
    stage: instruments::StageControl,
}

impl RigBridge {
    /// Connects to the rig at `address` for the scene's `joints` and `drive`.
    pub fn connect(
        address: &RigAddress,
        joints: Vec<JointInfo>,
        drive: &DriveModel,
        settings: BridgeSettings,
    ) -> Result<Self, RigError> {
        let link = super::transport::open(address).map_err(|e| RigError::Unreachable {
            address: address.to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self::over(address.clone(), link, joints, drive, settings))
    }

    /// The bridge over an open transport.
    pub fn over(
        address: RigAddress,
        link: Box<dyn Transport>,
        joints: Vec<JointInfo>,
        drive: &DriveModel,
        settings: BridgeSettings,
    ) -> Self {
        let n = joints.len();
        RigBridge {
            address,
            link,
            splitter: FrameSplitter::default(),
            inbox: Vec::new(),
            joints,
            counts_per_rev: drive.counts_per_joint_turn().round() as u32,
            settings,
            lifecycle: LifecycleState::default(),
            clock: MonotonicClock::default(),
            period: 1e-3,
            deadline: None,
            seq: 0,
            outstanding: VecDeque::new(),
            last_answer: Instant::now(),
            missed_in_row: 0,
            state: None,
            rig_mode: Mode::Unconfigured,
            lockstep: false,
            realtime: None,
            readings: 0,
            targets: vec![0.0; n],
            tracker: false,
            stop: Arc::new(AtomicBool::new(false)),
            stats: BridgeStats::default(),
            faults: Vec::new(),
            rig_version: None,
            instruments: Instruments::NONE,
            instrument_readings: InstrumentReadings::NONE,
            stage: instruments::StageControl::default(),
        }
    }

    /// The rig's protocol version (1 or 2), once it has answered `HELLO`.
    pub fn rig_version(&self) -> Option<u16> {
        self.rig_version
    }

    /// The rig's instruments (a linear stage, a force gauge, a load cell), as its
    /// `HELLO_REPLY` describes them: none from a version 1 rig or before `configure`.
    pub fn instruments(&self) -> &Instruments {
        &self.instruments
    }

    /// The instruments' readings in the latest `STATE` received (stage position µm, end stops,
    /// moving; the gauge's force µN and its sample's rig time µs; the load cell's force µN):
    /// none before the first `STATE`, or from a rig without them.
    pub fn instrument_readings(&self) -> &InstrumentReadings {
        &self.instrument_readings
    }

    /// A flag that, once set (by a Ctrl-C handler, say), emergency-stops the rig at the next
    /// command or tick.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// What the bridge has counted.
    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    /// Where the rig is.
    pub fn address(&self) -> &RigAddress {
        &self.address
    }

    /// What the operating system granted the exchange thread at configuration (real-time
    /// scheduling, locked memory); `None` before.
    pub fn realtime(&self) -> Option<&RealTimeGrant> {
        self.realtime.as_ref()
    }

    /// Whether the rig advances one period per command (and is waited for without deadlines).
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }

    fn resolution(&self) -> f64 {
        std::f64::consts::TAU / self.counts_per_rev as f64
    }

    fn send(&mut self, msg: &Message) -> Result<u32, RigError> {
        self.seq = self.seq.wrapping_add(1);
        let mut frame = [0u8; protocol::MAX_WIRE];
        // A frame buffer of MAX_WIRE bytes holds every message, and the host builds its
        // commands with one entry per joint, so encoding cannot fail here.
        let n = protocol::encode(self.seq, msg, &mut frame).map_err(|_| RigError::JointCount {
            got: self.joints.len(),
            expected: protocol::MAX_JOINTS,
        })?;
        self.link
            .send(&frame[..n])
            .map_err(|_| RigError::LinkLost)?;
        self.stats.sent += 1;
        Ok(self.seq)
    }

    /// Reads frames until `until`, keeping the valid ones; corrupt ones are counted and dropped.
    fn receive(&mut self, until: Instant) -> Result<(), RigError> {
        let mut buf = [0u8; 2048];
        loop {
            let now = Instant::now();
            let wait = until.saturating_duration_since(now);
            let n = self
                .link
                .recv(&mut buf, wait)
                .map_err(|_| RigError::LinkLost)?;
            let (mut good, mut bad) = (Vec::new(), 0u64);
            self.splitter
                .feed(&buf[..n], |f| match protocol::decode(f) {
                    Ok(m) => good.push(m),
                    Err(_) => bad += 1,
                });
            self.stats.corrupt += bad;
            self.stats.received += good.len() as u64;
            for (seq, m) in good {
                if let Message::Fault { joint, fault, .. } = m {
                    self.faults.push((joint as usize, fault));
                }
                if let Message::State { instruments, .. } = &m {
                    self.instrument_readings = *instruments;
                }
                self.inbox.push((seq, m));
            }
            if n == 0 || !self.inbox.is_empty() || Instant::now() >= until {
                return Ok(());
            }
        }
    }

    /// Waits for the answer (`ACK`, `NACK` or, for `want_state`, a `STATE`) to message `seq`.
    fn await_answer(&mut self, seq: u32, kind_sent: u8) -> Result<Message, RigError> {
        let until = Instant::now() + Duration::from_secs_f64(self.settings.handshake_timeout);
        loop {
            if let Some(i) = self.inbox.iter().position(|(_, m)| match m {
                Message::Ack { seq: s, .. } | Message::Nack { seq: s, .. } => *s == seq,
                Message::State { answers, .. } => *answers == seq,
                Message::HelloReply { .. } => kind_sent == kind::HELLO,
                _ => false,
            }) {
                return Ok(self.inbox.remove(i).1);
            }
            self.inbox.clear();
            if Instant::now() >= until {
                return Err(RigError::Timeout {
                    waited_s: self.settings.handshake_timeout,
                });
            }
            self.receive(until)?;
        }
    }

    /// Sends a lifecycle message and expects its `ACK`.
    fn request(&mut self, msg: Message, action: &'static str) -> Result<(), RigError> {
        let k = msg.kind();
        let seq = self.send(&msg)?;
        match self.await_answer(seq, k)? {
            Message::Ack { .. } => Ok(()),
            Message::Nack { reason, .. } => Err(RigError::Refused { action, reason }),
            _ => Err(RigError::Refused {
                action,
                reason: protocol::Refusal::UnknownMessage,
            }),
        }
    }

    fn check_stop(&mut self) -> Result<(), RigError> {
        if self.stop.load(Ordering::SeqCst) && self.lifecycle.get() != Lifecycle::EmergencyStopped {
            self.emergency_stop();
        }
        if self.lifecycle.get() == Lifecycle::EmergencyStopped {
            return Err(RigError::EmergencyStopped);
        }
        Ok(())
    }

    fn take_state(&mut self, m: Message) {
        if let Message::State {
            rig_time_us,
            mode,
            joints,
            tracked,
            ..
        } = m
        {
            self.rig_mode = mode;
            self.state = Some((rig_time_us, joints, tracked));
        }
    }

    /// The rig time of the last `STATE`, s (0 before one).
    fn rig_time_s(&self) -> f64 {
        self.state.as_ref().map_or(0.0, |s| s.0 as f64 * 1e-6)
    }

    /// While the host drives the motors, a rig that reports itself stopped ends the run.
    fn honour_mode(&mut self) -> Result<(), RigError> {
        if self.lifecycle.get() != Lifecycle::Active {
            return Ok(());
        }
        let stop = match self.rig_mode {
            Mode::EmergencyStopped => {
                self.lifecycle.emergency_stop();
                RigStop::EmergencyStop
            }
            Mode::Disabled | Mode::Unconfigured => {
                self.lifecycle.deactivate().ok();
                RigStop::Disabled
            }
            Mode::Enabled => return Ok(()),
        };
        self.outstanding.clear();
        Err(RigError::StoppedByRig {
            stop,
            rig_time_s: self.rig_time_s(),
        })
    }

    /// Takes the newest `STATE` that answers an outstanding command; whether there was one.
    /// A refusal of a command ends the run.
    fn take_answers(&mut self) -> Result<bool, RigError> {
        let mut answered = false;
        for (_, m) in std::mem::take(&mut self.inbox) {
            match m {
                Message::State { answers, .. } => {
                    let Some(i) = self.outstanding.iter().position(|(s, _)| *s == answers) else {
                        continue;
                    };
                    let (_, sent) = self.outstanding[i];
                    self.outstanding.drain(..=i);
                    self.stats.round_trips.push(sent.elapsed().as_secs_f64());
                    self.last_answer = Instant::now();
                    self.take_state(m);
                    answered = true;
                }
                Message::Nack {
                    kind: k, reason, ..
                } => return Err(self.refusal(k, reason)),
                _ => {}
            }
        }
        Ok(answered)
    }

    /// The error for a refused command. A rig that refuses because it is no longer enabled
    /// stopped itself: its `STATE`, asked for with a heartbeat, says how and at what rig time.
    fn refusal(&mut self, refused_kind: u8, reason: Refusal) -> RigError {
        let refused = RigError::Refused {
            action: "take a command",
            reason,
        };
        let stopped_itself = matches!(reason, Refusal::NotEnabled | Refusal::EmergencyStopped);
        if refused_kind != kind::COMMAND || !stopped_itself {
            return refused;
        }
        let Ok(seq) = self.send(&Message::Heartbeat) else {
            return refused;
        };
        match self.await_answer(seq, kind::HEARTBEAT) {
            Ok(m @ Message::State { .. }) => {
                self.take_state(m);
                self.honour_mode().err().unwrap_or(refused)
            }
            _ => refused,
        }
    }

    /// Counts a period with or without an answer; the tick's outcome, or the error that ends
    /// the run (the budget spent, a rig silent past its watchdog).
    fn account(&mut self, answered: bool) -> Result<Tick, RigError> {
        if answered {
            self.end_gap();
            return Ok(Tick::Fresh);
        }
        self.stats.missed += 1;
        self.missed_in_row += 1;
        self.stats.longest_gap = self.stats.longest_gap.max(self.missed_in_row);
        if self.stats.missed > self.settings.missed_reply_budget {
            self.give_up();
            return Err(RigError::ErrorBudget {
                missed: self.stats.missed,
                budget: self.settings.missed_reply_budget,
                rig_time_s: self.rig_time_s(),
            });
        }
        let silent_s = self.last_answer.elapsed().as_secs_f64();
        let watchdog_s = f64::from(self.settings.rig_watchdog_ms) * 1e-3;
        if silent_s > watchdog_s + f64::from(SILENCE_MARGIN_PERIODS) * self.period {
            self.give_up();
            return Err(RigError::Silent {
                silent_s,
                watchdog_s,
                rig_time_s: self.rig_time_s(),
            });
        }
        if self.missed_in_row >= self.settings.stale_after {
            self.stats.stale_periods += 1;
            return Ok(Tick::Stale {
                missed_in_row: self.missed_in_row,
            });
        }
        Ok(Tick::Fresh)
    }

    /// A run of unanswered periods ends: counted by its length.
    fn end_gap(&mut self) {
        let gap = std::mem::take(&mut self.missed_in_row);
        if gap > 0 {
            *self.stats.gaps.entry(gap).or_default() += 1;
        }
    }

    /// Ends the run from the host's side: the motors off, nothing more waited for.
    fn give_up(&mut self) {
        let _ = self.send(&Message::Disable);
        self.lifecycle.deactivate().ok();
        self.outstanding.clear();
        self.end_gap();
    }

    /// The next deadline of the fixed-rate schedule: a late tick is caught up by the next
    /// ones, so the average rate holds; only a stall of ten periods starts it again from now.
    fn next_deadline(&mut self) -> Instant {
        let now = Instant::now();
        let period = Duration::from_secs_f64(self.period);
        let deadline = match self.deadline {
            Some(d) if d + 10 * period > now => d + period,
            _ => now + period,
        };
        self.deadline = Some(deadline);
        deadline
    }

    /// A lockstep tick: the rig advances one period on the command and answers; no deadline
    /// but the handshake's, which only a lost rig misses.
    fn tick_lockstep(&mut self) -> Result<Tick, RigError> {
        let until = Instant::now() + Duration::from_secs_f64(self.settings.handshake_timeout);
        let mut answered = self.outstanding.is_empty();
        while !answered {
            self.receive(until)?;
            answered = self.take_answers()?;
            if !answered && Instant::now() >= until {
                self.give_up();
                return Err(RigError::Timeout {
                    waited_s: self.settings.handshake_timeout,
                });
            }
        }
        self.fault()?;
        self.honour_mode()?;
        Ok(Tick::Fresh)
    }

    /// A fault the rig reported, as an error naming the joint.
    fn fault(&mut self) -> Result<(), RigError> {
        if let Some((j, kind)) = self.faults.first().copied() {
            self.faults.clear();
            let joint = self
                .joints
                .get(j)
                .map_or_else(|| format!("#{j}"), |i| i.name.clone());
            return Err(RigError::Fault { joint, kind });
        }
        Ok(())
    }
}

impl Clock for RigBridge {
    fn now(&self) -> f64 {
        self.clock.now()
    }
    fn clock_kind(&self) -> ClockKind {
        ClockKind::Monotonic
    }
}

impl RigPort for RigBridge {
    fn joints(&self) -> &[JointInfo] {
        &self.joints
    }
    fn backend(&self) -> Backend {
        Backend::Rig
    }
    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle.get()
    }

    fn configure(&mut self) -> Result<(), RigError> {
        super::transport::precise_timers();
        self.realtime = Some(realtime::request_for_this_thread());
        if self.lifecycle.get() != Lifecycle::Unconfigured {
            return self.lifecycle.configure();
        }
        let seq = self.send(&Message::Hello {
            version: PROTOCOL_VERSION,
        })?;
        let Message::HelloReply {
            version,
            counts_per_rev,
            period_us,
            capabilities,
            joints,
            instruments,
        } = self.await_answer(seq, kind::HELLO)?
        else {
            return Err(RigError::Mismatch {
                what: "handshake",
                rig: "no HELLO_REPLY".into(),
                scene: "HELLO_REPLY".into(),
            });
        };
        let names: Vec<&str> = self.joints.iter().map(|j| j.name.as_str()).collect();
        let mismatch = if !protocol::version_served(version) {
            Some((
                "protocol version",
                version.to_string(),
                format!("{OLDEST_PROTOCOL_VERSION} to {PROTOCOL_VERSION}"),
            ))
        } else if joints.len() != names.len() {
            Some((
                "joint count",
                joints.len().to_string(),
                names.len().to_string(),
            ))
        } else if joints
            .iter()
            .map(JointName::as_str)
            .ne(names.iter().copied())
        {
            Some(("joint names", joints.join(", "), names.join(", ")))
        } else if counts_per_rev != self.counts_per_rev {
            Some((
                "encoder counts per joint turn",
                counts_per_rev.to_string(),
                self.counts_per_rev.to_string(),
            ))
        } else if period_us == 0 {
            Some(("control period", "0 µs".into(), "more than 0 µs".into()))
        } else {
            None
        };
        if let Some((what, rig, scene)) = mismatch {
            return Err(RigError::Mismatch { what, rig, scene });
        }
        self.period = period_us as f64 * 1e-6;
        self.tracker = capabilities & protocol::capability::TRACKER != 0;
        self.lockstep = capabilities & protocol::capability::LOCKSTEP != 0;
        self.rig_version = Some(version);
        self.instruments = instruments;
        self.request(
            Message::Configure {
                period_us,
                watchdog_ms: self.settings.rig_watchdog_ms,
            },
            "configure",
        )?;
        self.lifecycle.configure()
    }

    fn activate(&mut self) -> Result<(), RigError> {
        self.check_stop()?;
        if self.lifecycle.get() != Lifecycle::Inactive {
            return self.lifecycle.activate();
        }
        self.request(Message::Enable, "enable the motors")?;
        self.missed_in_row = 0;
        self.deadline = None;
        // The ACK says the motors are on: a state read before it no longer speaks for them.
        self.rig_mode = Mode::Enabled;
        self.lifecycle.activate()
    }

    fn deactivate(&mut self) -> Result<(), RigError> {
        self.lifecycle.deactivate()?;
        self.request(Message::Disable, "disable the motors")
    }

    fn shutdown(&mut self) -> Result<(), RigError> {
        if self.lifecycle.get() == Lifecycle::Active {
            let _ = self.request(Message::Disable, "disable the motors");
        }
        self.lifecycle.shutdown();
        Ok(())
    }

    fn emergency_stop(&mut self) {
        // Sent at once and not waited for: the rig stops on the frame itself.
        let _ = self.send(&Message::EmergencyStop);
        self.lifecycle.emergency_stop();
        self.outstanding.clear();
    }

    fn rearm(&mut self) -> Result<(), RigError> {
        self.stop.store(false, Ordering::SeqCst);
        if self.lifecycle.get() != Lifecycle::EmergencyStopped {
            return self.lifecycle.rearm();
        }
        self.request(Message::Rearm, "re-arm")?;
        self.lifecycle.rearm()
    }

    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError> {
        self.check_stop()?;
        self.lifecycle.require_active("write a command")?;
        check_command(&self.joints, cmd)?;
        let res = self.resolution();
        let counts = |v: f64| (v / res).round() as i32;
        let too_many = |_| RigError::JointCount {
            got: cmd.targets.len(),
            expected: protocol::MAX_JOINTS,
        };
        self.pull_step();
        let stage = self.instruments.stage.and_then(|s| self.stage.command(&s));
        let msg = Message::Command {
            targets: PerJoint::try_from_iter(cmd.targets.iter().map(|&t| counts(t)))
                .map_err(too_many)?,
            velocities: cmd
                .velocities
                .as_ref()
                .map(|v| PerJoint::try_from_iter(v.iter().map(|&x| counts(x))))
                .transpose()
                .map_err(too_many)?,
            torques: cmd
                .torques
                .as_ref()
                .map(|t| PerJoint::try_from_iter(t.iter().map(|&x| (x * 1e3).round() as i16)))
                .transpose()
                .map_err(too_many)?,
            stage,
        };
        let seq = self.send(&msg)?;
        if self.outstanding.len() == OUTSTANDING {
            self.outstanding.pop_front();
        }
        self.outstanding.push_back((seq, Instant::now()));
        self.targets.clone_from(&cmd.targets);
        Ok(())
    }

    fn read(&mut self) -> Result<JointState, RigError> {
        if self.state.is_none() {
            // Before the first tick: ask.
            let seq = self.send(&Message::Heartbeat)?;
            let m = self.await_answer(seq, kind::HEARTBEAT)?;
            self.take_state(m);
            if self.state.is_none() {
                return Err(RigError::Timeout {
                    waited_s: self.settings.handshake_timeout,
                });
            }
            let (_, joints, _) = self.state.as_ref().expect("just read");
            let res = self.resolution();
            self.targets = joints.iter().map(|j| j.position as f64 * res).collect();
        }
        let (rig_us, wire, _) = self.state.as_ref().expect("a state");
        let res = self.resolution();
        let per_amp = self.settings.joint_torque_per_amp;
        let joints = wire
            .iter()
            .zip(&self.targets)
            .map(|(j, &target)| JointReading {
                target,
                position: j.position as f64 * res,
                velocity: j.velocity as f64 * res,
                effort: j.current_ma as f64 * 1e-3 * per_amp,
                saturated: j.saturated,
                fault: j.fault,
            })
            .collect();
        let state = JointState {
            seq: self.readings,
            host_time: self.clock.now(),
            rig_time: *rig_us as f64 * 1e-6,
            joints,
        };
        self.readings += 1;
        Ok(state)
    }

    fn tick(&mut self) -> Result<Tick, RigError> {
        self.check_stop()?;
        if self.lockstep {
            return self.tick_lockstep();
        }
        let deadline = self.next_deadline();
        let mut answered = self.outstanding.is_empty();
        while !answered {
            self.receive(deadline)?;
            answered = self.take_answers()?;
            if Instant::now() >= deadline {
                break;
            }
        }
        self.fault()?;
        self.honour_mode()?;
        let tick = self.account(answered)?;
        super::transport::sleep_until(deadline);
        Ok(tick)
    }

    fn period(&self) -> f64 {
        self.period
    }
    fn tracker(&mut self) -> Option<&mut dyn PointTracker> {
        if self.tracker {
            Some(self)
        } else {
            None
        }
    }
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge> {
        let has = &self.instruments;
        if has.stage.is_some() && has.gauge.is_some() {
            Some(self)
        } else {
            None
        }
    }
    fn pull(&mut self) -> Option<&mut dyn PullActuator> {
        let has = &self.instruments;
        if has.stage.is_some() && has.load_cell.is_some() {
            Some(self)
        } else {
            None
        }
    }
    fn observer(&self) -> Option<&dyn WorldObserver> {
        None
    }
}

impl PointTracker for RigBridge {
    fn control_points(&mut self, robot: usize) -> Result<Vec<Point>, RigError> {
        let (_, _, tracked) = self
            .state
            .as_ref()
            .ok_or(RigError::NoSensor(super::SensorKind::Tracker))?;
        Ok(tracked
            .get(robot)
            .map(|pts| {
                pts.iter()
                    .map(|&(x, y)| Point::new(x as f64 * 1e-6, y as f64 * 1e-6))
                    .collect()
            })
            .unwrap_or_default())
    }
}
