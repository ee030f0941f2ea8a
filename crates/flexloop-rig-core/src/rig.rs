//! The rig: modes, watchdog, e-stop latch, command checks (the joints' and the linear stage's),
//! servos, fault detection and `STATE` assembly (the instruments' readings included), as plain
//! state and pure steps over a [`RigHardware`].

use crate::faults::{self, JointWatch};
use crate::servo::{velocity_loop, PositionLoop};
use crate::{
    ConfigError, Drive, JointSensors, RigConfig, RigHardware, DEFAULT_WATCHDOG_MS,
    WATCHDOG_MARGIN_PERIODS,
};
use flexloop_rig_protocol::{
    capability, decode, encode, DecodeError, FaultKind, InstrumentReadings, JointName, Message,
    Mode, PerJoint, PerRobot, Refusal, StageTarget, WireJoint, MAX_WIRE, PROTOCOL_VERSION,
};

/// What the rig counted since power-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Valid frames received.
    pub frames: u64,
    /// Frames dropped unread: bad COBS or CRC, cut off, over-long, unknown type, wrong body.
    pub corrupt: u64,
    /// `COMMAND`s taken.
    pub commands: u64,
    /// Requests refused with a `NACK`.
    pub refused: u64,
    /// Times the watchdog zeroed the outputs.
    pub watchdog_trips: u64,
    /// `ESTOP`s taken.
    pub estops: u64,
    /// Faults raised (each joint's first).
    pub faults: u64,
}

/// What became of one frame's bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameOutcome {
    /// Valid, acted on; its type.
    Handled(u8),
    /// Not a frame of the protocol: dropped, counted, never acted on.
    Dropped(DecodeError),
}

/// One joint's running state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct JointRun {
    /// Position target, counts.
    target: i32,
    /// Velocity feed-forward, rad/s.
    velocity_ff: f64,
    /// Torque feed-forward, N·m.
    torque_ff: f64,
    /// Position loop.
    loop_: PositionLoop,
    /// The torque limit's share in force (1: the full limit; see [`Rig::derate`]).
    derate: f64,
    /// Whether the velocity loop asked for the limit or more at the last servo interval.
    saturated: bool,
    /// Fault detection.
    watch: JointWatch,
}

/// The rig's firmware logic.
#[derive(Debug, Clone)]
pub struct Rig {
    config: RigConfig,
    mode: Mode,
    watchdog_us: u64,
    last_valid_us: Option<u64>,
    seq: u32,
    joints: PerJoint<JointRun>,
    drives: PerJoint<Drive>,
    counters: Counters,
    out: [u8; MAX_WIRE],
    /// Whether this rig advances one period per `COMMAND` (an emulator's lockstep).
    lockstep: bool,
}

impl Rig {
    /// A rig of `config`, unconfigured, outputs off.
    pub fn new(config: RigConfig) -> Result<Self, ConfigError> {
        config.check()?;
        let run = JointRun {
            derate: 1.0,
            ..JointRun::default()
        };
        let mut joints = PerJoint::new();
        let mut drives = PerJoint::new();
        for _ in config.joints.iter() {
            // Capacity: the config's list has the same capacity.
            let _ = joints.push(run);
            let _ = drives.push(Drive::default());
        }
        Ok(Rig {
            config,
            mode: Mode::Unconfigured,
            watchdog_us: u64::from(DEFAULT_WATCHDOG_MS) * 1000,
            last_valid_us: None,
            seq: 0,
            joints,
            drives,
            counters: Counters::default(),
            out: [0; MAX_WIRE],
            lockstep: false,
        })
    }

    /// Announces in `HELLO_REPLY` that this rig advances one control period per `COMMAND`
    /// (capability bit 1): what an emulator that steps its plant on each command does. A
    /// board runs on its own clock and never says so.
    pub fn announce_lockstep(&mut self) {
        self.lockstep = true;
    }

    /// The rig's own emergency-stop input (a button on the rig, a safety relay): the outputs
    /// zero at once and the latch is set, as on an `ESTOP` frame; the next `STATE` says so.
    pub fn emergency_stop_input(&mut self, hw: &mut impl RigHardware) {
        self.counters.estops += 1;
        self.outputs_off(hw, Mode::EmergencyStopped);
    }

    /// The configuration.
    pub fn config(&self) -> &RigConfig {
        &self.config
    }
    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// What the rig counted.
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// The watchdog's time, µs (as configured; 10 ms before `CONFIGURE`).
    pub fn watchdog_us(&self) -> u64 {
        self.watchdog_us
    }
    /// When the last valid frame arrived, µs on the hardware clock.
    pub fn last_valid_us(&self) -> Option<u64> {
        self.last_valid_us
    }
    /// Joint `j`'s target, counts.
    pub fn target(&self, j: usize) -> Option<i32> {
        self.joints.get(j).map(|r| r.target)
    }
    /// Joint `j`'s fault, if one is set.
    pub fn fault(&self, j: usize) -> Option<FaultKind> {
        self.joints.get(j).and_then(|r| r.watch.fault)
    }
    /// Whether joint `j` is at its torque limit.
    pub fn saturated(&self, j: usize) -> bool {
        self.joints.get(j).is_some_and(|r| r.saturated)
    }

    /// Scales joint `j`'s torque limit by `factor` (0..=1) from now on: a drive derated (hot,
    /// or a weak motor, as the emulator injects with [`crate::WEAK_MOTOR_FACTOR`]). A factor
    /// outside 0..=1 or not finite is refused (`false`).
    pub fn derate(&mut self, j: usize, factor: f64) -> bool {
        match self.joints.get_mut(j) {
            Some(r) if factor.is_finite() && (0.0..=1.0).contains(&factor) => {
                r.derate = factor;
                true
            }
            _ => false,
        }
    }

    /// One frame's bytes (between two zeros, as [`flexloop_rig_protocol::FrameSplitter`] gives
    /// them): decoded, acted on and answered through `out` (each answer a complete frame), or
    /// dropped and counted.
    pub fn frame(
        &mut self,
        hw: &mut impl RigHardware,
        bytes: &[u8],
        out: &mut impl FnMut(&[u8]),
    ) -> FrameOutcome {
        match decode(bytes) {
            Ok((seq, msg)) => {
                let kind = msg.kind();
                self.counters.frames += 1;
                self.last_valid_us = Some(hw.now_us());
                self.handle(hw, seq, msg, out);
                FrameOutcome::Handled(kind)
            }
            Err(e) => {
                self.counters.corrupt += 1;
                FrameOutcome::Dropped(e)
            }
        }
    }

    /// Acts on one valid message and answers it.
    fn handle(
        &mut self,
        hw: &mut impl RigHardware,
        seq: u32,
        msg: Message,
        out: &mut impl FnMut(&[u8]),
    ) {
        let kind = msg.kind();
        let answer = match msg {
            Message::Hello { .. } => Answer::Hello,
            Message::Configure {
                period_us,
                watchdog_ms,
            } => self.configure(period_us, watchdog_ms),
            Message::Enable => self.enable(hw),
            Message::Disable => {
                if self.mode == Mode::Enabled {
                    self.outputs_off(hw, Mode::Disabled);
                }
                Answer::Ack
            }
            Message::EmergencyStop => {
                self.counters.estops += 1;
                self.outputs_off(hw, Mode::EmergencyStopped);
                Answer::Ack
            }
            Message::Rearm => {
                if self.mode == Mode::EmergencyStopped {
                    self.mode = Mode::Disabled;
                }
                Answer::Ack
            }
            Message::Command {
                targets,
                velocities,
                torques,
                stage,
            } => self.command(
                hw,
                &targets,
                velocities.as_deref(),
                torques.as_deref(),
                stage,
            ),
            Message::Heartbeat => Answer::State,
            // A rig-to-host message sent to the rig.
            _ => Answer::Nack(Refusal::UnknownMessage),
        };
        let message = match answer {
            Answer::Ack => Message::Ack { kind, seq },
            Answer::Nack(reason) => {
                self.counters.refused += 1;
                Message::Nack { kind, seq, reason }
            }
            Answer::State => self.state(hw, seq),
            Answer::Hello => self.hello_reply(),
        };
        self.send(&message, out);
    }

    /// `HELLO_REPLY`: the rig's identity, its instruments' descriptors.
    fn hello_reply(&self) -> Message {
        let mut joints: PerJoint<JointName> = PerJoint::new();
        for j in self.config.joints.iter() {
            let _ = joints.push(j.name);
        }
        Message::HelloReply {
            version: PROTOCOL_VERSION,
            counts_per_rev: self.config.counts_per_rev,
            period_us: self.config.period_us,
            capabilities: if self.config.tracker {
                capability::TRACKER
            } else {
                0
            } | if self.lockstep {
                capability::LOCKSTEP
            } else {
                0
            } | self.config.instruments.capability_bits(),
            joints,
            instruments: self.config.instruments,
        }
    }

    /// `CONFIGURE`: the period must be the rig's own, the watchdog at least 1 ms.
    fn configure(&mut self, period_us: u16, watchdog_ms: u16) -> Answer {
        if period_us != self.config.period_us || watchdog_ms == 0 {
            return Answer::Nack(Refusal::BadValue);
        }
        self.watchdog_us = u64::from(watchdog_ms) * 1000;
        if self.mode == Mode::Unconfigured {
            self.mode = Mode::Disabled;
        }
        Answer::Ack
    }

    /// `ENABLE`: the motors take over holding the joints' present positions, the integrators
    /// empty, no feed-forward.
    fn enable(&mut self, hw: &mut impl RigHardware) -> Answer {
        match self.mode {
            Mode::Unconfigured => return Answer::Nack(Refusal::NotConfigured),
            Mode::EmergencyStopped => return Answer::Nack(Refusal::EmergencyStopped),
            Mode::Enabled => return Answer::Ack,
            Mode::Disabled => {}
        }
        for (j, r) in self.joints.iter_mut().enumerate() {
            let s = hw.sense(j);
            r.target = s.counts;
            r.velocity_ff = 0.0;
            r.torque_ff = 0.0;
            r.loop_.reset();
            r.watch.restart(s.counts);
        }
        self.mode = Mode::Enabled;
        Answer::Ack
    }

    /// `COMMAND`: refused whole (e-stopped, not enabled, joint count, a value out of the
    /// firmware's range; a stage target to a rig without a stage, beyond an end stop or at a
    /// speed of 0 or over the limit), or taken: the joints' targets for the servos, the stage
    /// target handed to the stage at once.
    fn command(
        &mut self,
        hw: &mut impl RigHardware,
        targets: &[i32],
        velocities: Option<&[i32]>,
        torques: Option<&[i16]>,
        stage: Option<StageTarget>,
    ) -> Answer {
        match self.mode {
            Mode::EmergencyStopped => return Answer::Nack(Refusal::EmergencyStopped),
            Mode::Enabled => {}
            _ => return Answer::Nack(Refusal::NotEnabled),
        }
        if targets.len() != self.joints.len() {
            return Answer::Nack(Refusal::JointCount);
        }
        let res = self.config.resolution();
        for (i, j) in self.config.joints.iter().enumerate() {
            let t = targets.get(i).copied().unwrap_or_default();
            let v = velocities
                .and_then(|v| v.get(i))
                .map_or(0.0, |&v| f64::from(v) * res);
            let tau = torques
                .and_then(|t| t.get(i))
                .map_or(0.0, |&t| f64::from(t) * 1e-3);
            if t < j.min_counts
                || t > j.max_counts
                || v.abs() > j.servo.speed_limit
                || tau.abs() > j.servo.torque_limit
            {
                return Answer::Nack(Refusal::BadValue);
            }
        }
        if let Some(t) = stage {
            let Some(d) = self.config.instruments.stage else {
                return Answer::Nack(Refusal::NoStage);
            };
            if let Some(reason) = d.refusal(&t) {
                return Answer::Nack(reason);
            }
        }
        for (i, r) in self.joints.iter_mut().enumerate() {
            r.target = targets.get(i).copied().unwrap_or(r.target);
            r.velocity_ff = velocities
                .and_then(|v| v.get(i))
                .map_or(0.0, |&v| f64::from(v) * res);
            r.torque_ff = torques
                .and_then(|t| t.get(i))
                .map_or(0.0, |&t| f64::from(t) * 1e-3);
        }
        if stage.is_some() {
            hw.drive_stage(stage);
        }
        self.counters.commands += 1;
        Answer::State
    }

    /// `STATE`, sampled now, answering `answers`.
    fn state(&mut self, hw: &mut impl RigHardware, answers: u32) -> Message {
        let mut joints = PerJoint::new();
        for (j, r) in self.joints.iter().enumerate() {
            let s = hw.sense(j);
            let _ = joints.push(WireJoint {
                position: s.counts,
                velocity: s.velocity,
                current_ma: s.current_ma,
                saturated: r.saturated,
                fault: r.watch.fault,
            });
        }
        let mut tracked = PerRobot::new();
        if self.config.tracker {
            hw.track(&mut tracked);
        }
        let has = &self.config.instruments;
        let instruments = InstrumentReadings {
            stage: has.stage.and_then(|_| hw.stage()),
            gauge: has.gauge.and_then(|_| hw.gauge()),
            load_cell_un: has.load_cell.and_then(|_| hw.load_cell()),
        };
        Message::State {
            answers,
            rig_time_us: hw.now_us(),
            mode: self.mode,
            joints,
            tracked,
            instruments,
        }
    }

    /// Zeroes every output at once (the motors off, the linear stage stopped where it is) and
    /// enters `mode`.
    fn outputs_off(&mut self, hw: &mut impl RigHardware, mode: Mode) {
        hw.drive(None);
        if self.config.instruments.stage.is_some() {
            hw.drive_stage(None);
        }
        for r in self.joints.iter_mut() {
            r.saturated = false;
        }
        self.mode = mode;
    }

    /// Encodes `msg` with the next sequence number and hands the frame to `out`.
    fn send(&mut self, msg: &Message, out: &mut impl FnMut(&[u8])) {
        self.seq = self.seq.wrapping_add(1);
        // Every message fits a MAX_WIRE buffer (the protocol's capacities, checked at compile
        // time); a frame that did not would be dropped, not sent cut.
        if let Ok(n) = encode(self.seq, msg, &mut self.out) {
            out(self.out.get(..n).unwrap_or_default());
        }
    }

    /// One control period's checks, to call once per `period_us`: the watchdog (outputs zero
    /// once no valid frame has come for the watchdog's time, less
    /// [`WATCHDOG_MARGIN_PERIODS`] periods, so they are zero within it whatever the phase of
    /// the loop) and the faults that count periods (stuck, over-torque), each joint's first
    /// fault sent once as `FAULT`.
    pub fn period(&mut self, hw: &mut impl RigHardware, out: &mut impl FnMut(&[u8])) {
        let now = hw.now_us();
        if let (Mode::Enabled, Some(last)) = (self.mode, self.last_valid_us) {
            let margin = u64::from(WATCHDOG_MARGIN_PERIODS) * u64::from(self.config.period_us);
            if now.saturating_sub(last) + margin >= self.watchdog_us {
                self.counters.watchdog_trips += 1;
                self.outputs_off(hw, Mode::Disabled);
            }
        }
        let enabled = self.mode == Mode::Enabled;
        let res = self.config.resolution();
        let mut stop = false;
        for j in 0..self.joints.len() {
            let s = hw.sense(j);
            let (Some(r), Some(c)) = (self.joints.get_mut(j), self.config.joints.get(j)) else {
                continue;
            };
            let limit_ma = c.servo.torque_limit * r.derate / self.config.joint_torque_per_amp * 1e3;
            let raised = enabled && r.watch.period(r.target, s, res, limit_ma);
            stop |= raised && faults::stops_the_motors(r.watch.fault);
        }
        if stop {
            self.outputs_off(hw, Mode::Disabled);
        }
        self.report_faults(now, out);
    }

    /// Sends `FAULT` for every joint whose fault is set and not yet reported.
    fn report_faults(&mut self, now: u64, out: &mut impl FnMut(&[u8])) {
        for j in 0..self.joints.len() {
            let Some(r) = self.joints.get_mut(j) else {
                continue;
            };
            let Some(fault) = r.watch.unreported() else {
                continue;
            };
            self.counters.faults += 1;
            let msg = Message::Fault {
                joint: j as u8,
                fault,
                rig_time_us: now,
            };
            self.send(&msg, out);
        }
    }

    /// One servo interval of `dt` s: while enabled, every joint's position and velocity loops
    /// from its sensors, the drives handed to the hardware; otherwise outputs zero. An encoder
    /// that jumps further than its joint can turn in `dt` is a fault and stops the motors.
    pub fn servo(&mut self, hw: &mut impl RigHardware, dt: f64) {
        if self.mode != Mode::Enabled {
            hw.drive(None);
            return;
        }
        let res = self.config.resolution();
        let mut encoder_fault = false;
        for j in 0..self.joints.len() {
            let s: JointSensors = hw.sense(j);
            let (Some(r), Some(c), Some(d)) = (
                self.joints.get_mut(j),
                self.config.joints.get(j),
                self.drives.get_mut(j),
            ) else {
                continue;
            };
            let mut settings = c.servo;
            settings.torque_limit *= r.derate;
            encoder_fault |= r.watch.encoder(s.counts, settings.speed_limit * dt / res);
            let target = f64::from(r.target) * res;
            let reading = f64::from(s.counts) * res;
            let command = r.loop_.velocity_command(&settings, target, reading, dt);
            let command =
                (command + r.velocity_ff).clamp(-settings.speed_limit, settings.speed_limit);
            let (torque, saturated) =
                velocity_loop(&settings, command, f64::from(s.velocity) * res, r.torque_ff);
            r.saturated = saturated;
            *d = Drive {
                torque,
                velocity: command,
                velocity_gain: settings.velocity_gain,
                torque_limit: settings.torque_limit,
            };
        }
        if encoder_fault {
            self.outputs_off(hw, Mode::Disabled);
        } else {
            hw.drive(Some(&self.drives));
        }
    }
}

/// How the rig answers a request.
enum Answer {
    Ack,
    Nack(Refusal),
    State,
    Hello,
}
