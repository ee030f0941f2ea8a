//! A conformance run of the rig protocol (`docs/rig-protocol.md`) against any rig — the
//! emulator, the reference firmware under QEMU, a lab's own board — frame by frame, as
//! `flexloop rig check` prints it: one [`Row`] per requirement of the page with its status and
//! the figure it measured.
//!
//! The run needs nothing from a scene: the rig's joints, resolution and period come from its
//! `HELLO_REPLY`. It steps the joints by [`CheckSettings::step_rad`] from where they are (three
//! e-stops' steps and the fault's; the other way where the rig refuses a target), so the rig
//! should stand clear of its travel's ends. It leaves the rig disabled. A rig that stops answering fails the row it was in, and the rows after it that need
//! an answer; nothing panics.

use crate::protocol::{
    self, cobs_encode, kind, FrameSplitter, Message, Mode, PerJoint, Refusal, WireJoint,
    OLDEST_PROTOCOL_VERSION, PROTOCOL_VERSION,
};
use crate::transport::{sleep_until, Transport};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use thiserror::Error;

/// The e-stop bound of the page: outputs zero within 2 ms of `ESTOP`, s.
pub const ESTOP_BOUND_S: f64 = 2e-3;
/// The share of `COMMAND`s that must be answered within their period for the rate to be held
/// (the host's watchdog ends a run only after 3 in a row; one in a hundred late is what a
/// loaded host's scheduler costs, not the rig's).
pub const RATE_SHARE: f64 = 0.99;
/// Missed periods in a row after which the host's state is stale (`BridgeSettings::stale_after`).
pub const MISSED_IN_ROW: u32 = 3;
/// How far the rig's clock may run from the host's over the rate run (2 %: a clock that counts
/// interrupts and loses ticks under load runs 2-30 % slow; the host's stamps of the exchange
/// add at most a period's jitter over the run's 2 s or more).
pub const CLOCK_TOLERANCE: f64 = 0.02;
/// Control periods a stuck joint's `FAULT` may take beyond the page's 50 after the step that
/// leaves it behind: a joint driven at its torque limit against what holds it may shake for a
/// while before it is still (the emulated stuck joint took 70 periods); a detector needing
/// twice the rule's time does not follow the rule.
pub const STUCK_SLACK_PERIODS: u32 = 50;
/// Periods of the page's stuck rule.
pub const STUCK_PERIODS: u32 = 50;
/// Silences probed between the watchdog's bracket and its bound when the halvings leave the
/// bound inside the bracket (each aims halfway from the longest enabled silence to the bound;
/// six bring a 2 ms gap to 30 µs, below the stamps' jitter; the rest absorb probes that a loaded
/// host lands off their aim, a silence costing only the watchdog's time).
pub const DECIDING_PROBES: u32 = 12;

/// What a conformance run asks of the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckSettings {
    /// The watchdog asked in `CONFIGURE`, ms; `None`: 10 ms (the host's), or eight periods
    /// where that is longer (a rig may trip up to two periods early, as the rig core does).
    pub watchdog_ms: Option<u16>,
    /// How long the rate is measured, s (at least 50 periods are run).
    pub rate_seconds: f64,
    /// A `|current|` at or below this counts as zero output, mA (10: above a current sense's
    /// noise, 2 % of the prototype's 460 mA limit).
    pub zero_current_ma: f64,
    /// The step the e-stop and the fault rows command, rad.
    pub step_rad: f64,
    /// A joint (by its `HELLO_REPLY` name) that holds still whatever is commanded (injected,
    /// as `flexloop rig emulate --stick`, or held): the rig must report it stuck.
    pub stuck_joint: Option<String>,
}

impl Default for CheckSettings {
    fn default() -> Self {
        CheckSettings {
            watchdog_ms: None,
            rate_seconds: 2.0,
            zero_current_ma: 10.0,
            step_rad: 0.05,
            stuck_joint: None,
        }
    }
}

/// Why a frame exchange failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CheckError {
    /// The link is gone.
    #[error("the link to the rig is lost: {0}")]
    LinkLost(String),
    /// No answer in time.
    #[error("the rig did not answer {what} within {waited_s:.3} s")]
    Silent {
        /// What was asked.
        what: &'static str,
        /// How long the check waited, s.
        waited_s: f64,
    },
    /// An answer of the wrong kind.
    #[error("the rig answered {what} with {got}")]
    Unexpected {
        /// What was asked.
        what: &'static str,
        /// What came.
        got: String,
    },
}

/// A row's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// The requirement holds.
    Pass,
    /// It does not (or the rig stopped answering).
    Fail,
    /// Not checked (the figure says why).
    NotRun,
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Status::Pass => "pass",
            Status::Fail => "FAIL",
            Status::NotRun => "not run",
        })
    }
}

/// One requirement of the protocol page and what the rig did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// A short identifier (`handshake`, `watchdog`, …).
    pub id: &'static str,
    /// The requirement, as the page states it.
    pub requirement: &'static str,
    /// Pass, fail or not run.
    pub status: Status,
    /// What was measured, in words.
    pub figure: String,
    /// The measured figures by name (units in the names).
    pub values: BTreeMap<&'static str, f64>,
}

/// The rig as its `HELLO_REPLY` describes it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigIdentity {
    /// Protocol version.
    pub version: u16,
    /// Joint names.
    pub joints: Vec<String>,
    /// Encoder counts per joint revolution.
    pub counts_per_rev: u32,
    /// Control period, µs.
    pub period_us: u16,
    /// Whether `STATE` carries tracked points.
    pub tracker: bool,
}

/// A conformance run's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The rig's address, as given.
    pub address: String,
    /// What the rig said it is (none without a `HELLO_REPLY`).
    pub rig: Option<RigIdentity>,
    /// The watchdog configured, ms.
    pub watchdog_ms: u16,
    /// One row per requirement.
    pub rows: Vec<Row>,
    /// How long the run took, s.
    pub seconds: f64,
}

impl Report {
    /// Whether no row failed.
    pub fn passed(&self) -> bool {
        self.rows.iter().all(|r| r.status != Status::Fail)
    }

    /// The rows as a Markdown table.
    pub fn table(&self) -> String {
        let mut s = String::from("| requirement | result | measured |\n|---|---|---|\n");
        for r in &self.rows {
            s += &format!(
                "| {} | {} | {} |\n",
                r.requirement,
                r.status,
                r.figure.replace('|', "/")
            );
        }
        s
    }

    /// One line on the rig (or why there is none).
    pub fn describe_rig(&self) -> String {
        match &self.rig {
            Some(r) => format!(
                "{}: protocol {}, {} joints ({}), {} counts per turn, period {} µs, watchdog {} ms{}",
                self.address,
                r.version,
                r.joints.len(),
                r.joints.join(", "),
                r.counts_per_rev,
                r.period_us,
                self.watchdog_ms,
                if r.tracker { ", tracker" } else { "" }
            ),
            None => format!("{}: no HELLO_REPLY", self.address),
        }
    }
}

/// One received frame, as the run saw it.
#[derive(Debug, Clone)]
struct Seen {
    at: Instant,
    seq: u32,
    msg: Message,
}

/// The host's side of the link, frame by frame: what it sent and every frame that came back.
pub struct FrameLink {
    link: Box<dyn Transport>,
    splitter: FrameSplitter,
    seq: u32,
    inbox: Vec<Seen>,
    /// Frames received that did not decode.
    pub corrupt: u64,
    /// Valid frames received.
    pub received: u64,
    /// Answers (`ACK`, `NACK`, `STATE`) naming a sequence number never sent.
    pub misnamed: u64,
    /// Answers that came after the check stopped waiting for them.
    pub late: u64,
    /// The rig's own sequence numbers that did not follow the one before by 1.
    pub rig_seq_breaks: u64,
    /// `FAULT` frames: joint, fault, rig time.
    pub faults: Vec<(u8, protocol::FaultKind, u64)>,
    /// Answers not waited for (late, or to frames that should not be answered), with the
    /// rig's sequence number.
    pub stray: Vec<(u32, Message)>,
    last_rig_seq: Option<u32>,
}

impl FrameLink {
    /// The frame-level link over `link`.
    pub fn new(link: Box<dyn Transport>) -> Self {
        FrameLink {
            link,
            splitter: FrameSplitter::new(),
            seq: 0,
            inbox: Vec::new(),
            corrupt: 0,
            received: 0,
            misnamed: 0,
            late: 0,
            rig_seq_breaks: 0,
            faults: Vec::new(),
            stray: Vec::new(),
            last_rig_seq: None,
        }
    }

    /// The next frame of `msg`, numbered but not sent: its sequence number and bytes.
    pub fn frame(&mut self, msg: &Message) -> (u32, Vec<u8>) {
        self.seq = self.seq.wrapping_add(1);
        let mut buf = [0u8; protocol::MAX_WIRE];
        // Every message the check builds lists at most MAX_JOINTS joints and fits MAX_WIRE.
        let n = protocol::encode(self.seq, msg, &mut buf).unwrap_or(0);
        (self.seq, buf[..n].to_vec())
    }

    /// The next sequence number, for a frame built by hand.
    pub fn next_seq(&mut self) -> u32 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// Sends `bytes` as they are.
    pub fn send_bytes(&mut self, bytes: &[u8]) -> Result<(), CheckError> {
        self.link
            .send(bytes)
            .map_err(|e| CheckError::LinkLost(e.to_string()))
    }

    /// Sends `msg`; its sequence number.
    pub fn send(&mut self, msg: &Message) -> Result<u32, CheckError> {
        let (seq, bytes) = self.frame(msg);
        self.send_bytes(&bytes)?;
        Ok(seq)
    }

    /// Reads what arrives until `until` or the first valid frame, whichever is first.
    fn pump(&mut self, until: Instant) -> Result<(), CheckError> {
        let mut buf = [0u8; 2048];
        let before = self.inbox.len();
        loop {
            let wait = until.saturating_duration_since(Instant::now());
            let n = self
                .link
                .recv(&mut buf, wait)
                .map_err(|e| CheckError::LinkLost(e.to_string()))?;
            let at = Instant::now();
            let mut got = Vec::new();
            let mut bad = 0;
            self.splitter
                .feed(&buf[..n], |f| match protocol::decode(f) {
                    Ok(m) => got.push(m),
                    Err(_) => bad += 1,
                });
            self.corrupt += bad;
            for (seq, msg) in got {
                self.received += 1;
                if let Some(last) = self.last_rig_seq {
                    if seq != last.wrapping_add(1) {
                        self.rig_seq_breaks += 1;
                    }
                }
                self.last_rig_seq = Some(seq);
                let answers = match &msg {
                    Message::Ack { seq, .. } | Message::Nack { seq, .. } => Some(*seq),
                    Message::State { answers, .. } => Some(*answers),
                    _ => None,
                };
                if answers.is_some_and(|a| a == 0 || a > self.seq) {
                    self.misnamed += 1;
                }
                if let Message::Fault {
                    joint,
                    fault,
                    rig_time_us,
                } = msg
                {
                    self.faults.push((joint, fault, rig_time_us));
                }
                self.inbox.push(Seen { at, seq, msg });
            }
            if self.inbox.len() > before || Instant::now() >= until {
                return Ok(());
            }
        }
    }

    /// Waits for the answer to frame `seq` (for `HELLO`, the `HELLO_REPLY`) until `until`:
    /// the answer and when it arrived, or `None`. Answers to earlier frames are counted late
    /// and dropped; `FAULT`s are kept in [`FrameLink::faults`].
    fn answer_by(
        &mut self,
        seq: u32,
        hello: bool,
        until: Instant,
    ) -> Result<Option<(Message, Instant)>, CheckError> {
        loop {
            let found = self.inbox.iter().position(|s| match &s.msg {
                Message::Ack { seq: a, .. } | Message::Nack { seq: a, .. } => *a == seq,
                Message::State { answers, .. } => *answers == seq,
                Message::HelloReply { .. } => hello,
                _ => false,
            });
            // What came before the answer (or everything, if it has not come): answers to
            // other frames are stray; what comes after it waits for the next call.
            let upto = found.map_or(self.inbox.len(), |i| i + 1);
            let mut before: Vec<Seen> = self.inbox.drain(..upto).collect();
            let answer = found.and_then(|_| before.pop());
            for s in before {
                if matches!(
                    s.msg,
                    Message::Ack { .. } | Message::Nack { .. } | Message::State { .. }
                ) {
                    self.late += 1;
                    self.stray.push((s.seq, s.msg));
                }
            }
            if let Some(s) = answer {
                return Ok(Some((s.msg, s.at)));
            }
            if Instant::now() >= until {
                return Ok(None);
            }
            self.pump(until)?;
        }
    }

    /// Sends `msg` and waits up to `timeout` for its answer.
    pub fn ask(
        &mut self,
        msg: &Message,
        what: &'static str,
        timeout: Duration,
    ) -> Result<Message, CheckError> {
        let seq = self.send(msg)?;
        self.await_answer(seq, msg.kind() == kind::HELLO, what, timeout)
    }

    /// Waits up to `timeout` for the answer to frame `seq`.
    pub fn await_answer(
        &mut self,
        seq: u32,
        hello: bool,
        what: &'static str,
        timeout: Duration,
    ) -> Result<Message, CheckError> {
        match self.answer_by(seq, hello, Instant::now() + timeout)? {
            Some((m, _)) => Ok(m),
            None => Err(CheckError::Silent {
                what,
                waited_s: timeout.as_secs_f64(),
            }),
        }
    }

    /// Every answer that arrives within `wait` (to anything), and the `FAULT`s among them.
    pub fn collect(&mut self, wait: Duration) -> Result<Vec<Message>, CheckError> {
        let until = Instant::now() + wait;
        while Instant::now() < until {
            self.pump(until)?;
        }
        Ok(std::mem::take(&mut self.inbox)
            .into_iter()
            .map(|s| s.msg)
            .collect())
    }
}

/// A `STATE` in parts.
#[derive(Debug, Clone, PartialEq)]
pub struct StateView {
    /// The mode.
    pub mode: Mode,
    /// Rig time, µs.
    pub rig_time_us: u64,
    /// The joints.
    pub joints: Vec<WireJoint>,
}

impl StateView {
    /// The largest `|current|`, mA.
    pub fn max_current_ma(&self) -> i32 {
        self.joints
            .iter()
            .map(|j| i32::from(j.current_ma).abs())
            .max()
            .unwrap_or(0)
    }
}

/// The `STATE` in `m`, or what came instead.
pub fn state_of(m: Message, what: &'static str) -> Result<StateView, CheckError> {
    match m {
        Message::State {
            mode,
            rig_time_us,
            joints,
            ..
        } => Ok(StateView {
            mode,
            rig_time_us,
            joints: joints.as_slice().to_vec(),
        }),
        other => Err(CheckError::Unexpected {
            what,
            got: describe(&other),
        }),
    }
}

/// A message in a few words.
pub fn describe(m: &Message) -> String {
    match m {
        Message::Ack { .. } => "ACK".into(),
        Message::Nack { reason, .. } => format!("NACK {} ({reason:?})", *reason as u8),
        Message::State { mode, .. } => format!("STATE ({mode:?})"),
        Message::HelloReply { .. } => "HELLO_REPLY".into(),
        Message::Fault { joint, fault, .. } => format!("FAULT {fault:?} of joint {joint}"),
        other => format!("{other:?}"),
    }
}

/// A frame built by hand: `type_`, `seq`, `body` and the CRC XOR `crc_xor` (0: a valid CRC),
/// COBS-encoded with its closing zero.
fn raw_frame(type_: u8, seq: u32, body: &[u8], crc_xor: u32) -> Vec<u8> {
    let mut raw = vec![type_];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(body);
    let crc = crc32fast::hash(&raw) ^ crc_xor;
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut out = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = cobs_encode(&raw, &mut out).unwrap_or(0);
    out.truncate(n);
    out
}

/// The run's state.
struct Checker {
    link: FrameLink,
    settings: CheckSettings,
    rig: Option<RigIdentity>,
    watchdog_ms: u16,
    rows: Vec<Row>,
    /// States seen with a fault set or `FAULT`s before the fault row (spurious ones).
    states: u64,
    spurious: Vec<String>,
    saturated_seen: bool,
    /// STATEs listing another joint count than HELLO_REPLY.
    wrong_joint_count: u64,
    /// The latest STATE.
    last: Option<StateView>,
    /// The jitter row, measured with the rate.
    jitter: Option<Measured>,
    /// Whether the fault row has begun (a stuck joint's fault is expected from then).
    fault_row: bool,
    /// The targets of the latest step, counts.
    last_step: Vec<i32>,
}

/// A row's verdict, figure and named values, before it is a [`Row`].
type Measured = (Status, String, Vec<(&'static str, f64)>);

/// One row's outcome.
type Outcome = Result<Measured, CheckError>;

/// Runs the conformance check over `link` (the address is for the report).
pub fn check(link: Box<dyn Transport>, address: &str, settings: CheckSettings) -> Report {
    crate::transport::precise_timers();
    let t0 = Instant::now();
    let mut c = Checker {
        link: FrameLink::new(link),
        settings,
        rig: None,
        watchdog_ms: 0,
        rows: Vec::new(),
        states: 0,
        spurious: Vec::new(),
        saturated_seen: false,
        wrong_joint_count: 0,
        last: None,
        jitter: None,
        fault_row: false,
        last_step: Vec::new(),
    };
    c.run();
    Report {
        address: address.to_string(),
        rig: c.rig,
        watchdog_ms: c.watchdog_ms,
        rows: c.rows,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// The rows, in order: identifier, requirement.
const REQUIREMENTS: [(&str, &str); 13] = [
    ("handshake", "HELLO answered by HELLO_REPLY: version 1 or 2, 1-16 named joints, counts per turn and period"),
    ("unconfigured", "before CONFIGURE: ENABLE refused with NACK 1, COMMAND with NACK 5"),
    ("configure", "CONFIGURE with the rig's period: ACK, mode disabled; COMMAND refused (NACK 5); ENABLE: ACK, mode enabled, joints held"),
    ("joint_count", "a COMMAND with another joint count refused (NACK 3)"),
    ("unknown", "a frame of unknown type dropped or refused with NACK 4, never acted on"),
    ("crc", "frames with a bad CRC, cut off or over 1 024 bytes dropped, never acted on; the next frame answered"),
    ("rate", "one STATE per COMMAND within the rig's period, never 3 periods in a row missed"),
    ("jitter", "answers' round trip within the period (99th percentile); rig time keeps the host's within 2 %"),
    ("watchdog", "no valid frame for watchdog_ms: outputs zero, mode disabled, within that time"),
    ("estop", "ESTOP during a step: outputs zero within 2 ms (beyond the link's own carriage of the frames)"),
    ("estop_latch", "e-stopped: COMMAND and ENABLE refused (NACK 2) until REARM; REARM leaves the motors off"),
    ("faults", "faults reported: a stuck joint's FAULT once, then in every STATE; none on a healthy rig"),
    ("sequence", "every answer names the frame it answers; the rig numbers its frames 1, 2, … in order"),
];

impl Checker {
    fn period(&self) -> Duration {
        Duration::from_micros(self.rig.as_ref().map_or(1000, |r| u64::from(r.period_us)))
    }

    /// How long a request may take to be answered: 1 s, or 10 periods where longer.
    fn timeout(&self) -> Duration {
        (10 * self.period()).max(Duration::from_secs(1))
    }

    fn run(&mut self) {
        let mut lost: Option<String> = None;
        for (id, requirement) in REQUIREMENTS {
            let outcome = if let Some(why) = &lost {
                Ok((Status::NotRun, why.clone(), Vec::new()))
            } else if self.rig.is_none() && id != "handshake" {
                Ok((Status::NotRun, "no handshake".to_string(), Vec::new()))
            } else {
                self.row(id)
            };
            let (status, figure, values) = match outcome {
                Ok(o) => o,
                Err(e) => {
                    if matches!(e, CheckError::LinkLost(_)) {
                        lost = Some(format!("not run: {e}"));
                    }
                    (Status::Fail, e.to_string(), Vec::new())
                }
            };
            self.rows.push(Row {
                id,
                requirement,
                status,
                figure,
                values: values.into_iter().collect(),
            });
        }
        if lost.is_none() && self.rig.is_some() {
            // Leave the motors off.
            let _ = self.link.ask(&Message::Disable, "DISABLE", self.timeout());
        }
    }

    fn row(&mut self, id: &str) -> Outcome {
        match id {
            "handshake" => self.handshake(),
            "unconfigured" => self.unconfigured(),
            "configure" => self.configure(),
            "joint_count" => self.joint_count(),
            "unknown" => self.unknown(),
            "crc" => self.crc(),
            "rate" => self.rate(),
            "jitter" => {
                Ok(self
                    .jitter
                    .take()
                    .unwrap_or((Status::NotRun, "no rate run".into(), Vec::new())))
            }
            "watchdog" => self.watchdog(),
            "estop" => self.estop(),
            "estop_latch" => self.estop_latch(),
            "faults" => self.faults(),
            _ => Ok(self.sequence()),
        }
    }
}

/// The refusal in `m`, if it is a `NACK`.
fn refusal(m: &Message) -> Option<Refusal> {
    match m {
        Message::Nack { reason, .. } => Some(*reason),
        _ => None,
    }
}

fn is_ack(m: &Message) -> bool {
    matches!(m, Message::Ack { .. })
}

/// Milliseconds of a duration.
fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The `q`-quantile of sorted `v` (nearest rank).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

fn verdict(ok: bool) -> Status {
    if ok {
        Status::Pass
    } else {
        Status::Fail
    }
}

impl Checker {
    fn ask(&mut self, msg: &Message, what: &'static str) -> Result<Message, CheckError> {
        let t = self.timeout();
        self.link.ask(msg, what, t)
    }

    /// Notes a `STATE`: joint count, faults that nothing asked for, saturation.
    fn note(&mut self, s: &StateView) {
        self.states += 1;
        let n = self.rig.as_ref().map_or(0, |r| r.joints.len());
        if s.joints.len() != n {
            self.wrong_joint_count += 1;
        }
        let stuck = self.stuck_index();
        for (j, w) in s.joints.iter().enumerate() {
            self.saturated_seen |= w.saturated;
            let expected = self.fault_row && Some(j) == stuck;
            if let (Some(f), false) = (w.fault, expected) {
                let what = format!("{f:?} on joint {j}");
                if !self.spurious.contains(&what) {
                    self.spurious.push(what);
                }
            }
        }
        self.last = Some(s.clone());
    }

    fn stuck_index(&self) -> Option<usize> {
        let name = self.settings.stuck_joint.as_ref()?;
        self.rig.as_ref()?.joints.iter().position(|j| j == name)
    }

    fn heartbeat(&mut self) -> Result<StateView, CheckError> {
        let m = self.ask(&Message::Heartbeat, "HEARTBEAT")?;
        let s = state_of(m, "HEARTBEAT")?;
        self.note(&s);
        Ok(s)
    }

    /// The joints' present positions, counts (from the latest STATE).
    fn present(&self) -> Vec<i32> {
        self.last
            .as_ref()
            .map_or_else(Vec::new, |s| s.joints.iter().map(|j| j.position).collect())
    }

    fn command(targets: &[i32]) -> Message {
        Message::Command {
            targets: PerJoint::try_from_iter(targets.iter().copied()).unwrap_or_default(),
            velocities: None,
            torques: None,
            stage: None,
        }
    }

    /// The e-stop's and the fault's step, counts.
    fn step_counts(&self) -> i32 {
        let cpr = self.rig.as_ref().map_or(1, |r| r.counts_per_rev);
        (self.settings.step_rad / std::f64::consts::TAU * f64::from(cpr)).round() as i32
    }

    /// Makes sure the motors are on (ENABLE when the latest STATE says otherwise).
    fn ensure_enabled(&mut self) -> Result<(), CheckError> {
        if self.last.as_ref().map(|s| s.mode) != Some(Mode::Enabled) {
            let m = self.ask(&Message::Enable, "ENABLE")?;
            if !is_ack(&m) {
                return Err(CheckError::Unexpected {
                    what: "ENABLE",
                    got: describe(&m),
                });
            }
        }
        Ok(())
    }

    /// Commands `offset` counts from the present positions on the joints `on` (all when
    /// `None`), the other way when the rig refuses it as a bad value (a travel's end); the
    /// STATE that answers.
    fn step(&mut self, on: Option<usize>) -> Result<StateView, CheckError> {
        let present = self.present();
        let step = self.step_counts();
        for sign in [1, -1] {
            let targets: Vec<i32> = present
                .iter()
                .enumerate()
                .map(|(j, &p)| {
                    if on.is_none_or(|k| k == j) {
                        p.saturating_add(sign * step)
                    } else {
                        p
                    }
                })
                .collect();
            let m = self.ask(&Self::command(&targets), "a COMMAND")?;
            if refusal(&m) == Some(Refusal::BadValue) && sign == 1 {
                continue;
            }
            let s = state_of(m, "a COMMAND")?;
            self.note(&s);
            self.last_step = targets;
            return Ok(s);
        }
        Err(CheckError::Unexpected {
            what: "a step either way",
            got: "NACK 6 (BadValue) both ways".into(),
        })
    }

    fn handshake(&mut self) -> Outcome {
        let t0 = Instant::now();
        // A rig that has just been powered may miss the first HELLO: three, a second apart.
        let mut reply = None;
        for attempt in 1..=3 {
            let seq = self.link.send(&Message::Hello {
                version: PROTOCOL_VERSION,
            })?;
            match self
                .link
                .await_answer(seq, true, "HELLO", Duration::from_secs(1))
            {
                Ok(m) => {
                    reply = Some((m, attempt));
                    break;
                }
                Err(CheckError::Silent { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        let Some((m, attempt)) = reply else {
            return Err(CheckError::Silent {
                what: "three HELLOs",
                waited_s: t0.elapsed().as_secs_f64(),
            });
        };
        let Message::HelloReply {
            version,
            counts_per_rev,
            period_us,
            capabilities,
            joints,
            ..
        } = m
        else {
            return Err(CheckError::Unexpected {
                what: "HELLO",
                got: describe(&m),
            });
        };
        let names: Vec<String> = joints.iter().map(|j| j.as_str().to_string()).collect();
        let mut problems = Vec::new();
        if !protocol::version_served(version) {
            problems.push(format!(
                "version {version}, not {OLDEST_PROTOCOL_VERSION} to {PROTOCOL_VERSION}"
            ));
        }
        if names.is_empty() {
            problems.push("no joints".into());
        }
        if names.iter().any(String::is_empty) {
            problems.push("an unnamed joint".into());
        }
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        if sorted.len() != names.len() {
            problems.push("two joints of one name".into());
        }
        if counts_per_rev == 0 {
            problems.push("0 counts per turn".into());
        }
        if period_us == 0 {
            problems.push("a period of 0 µs".into());
        }
        let took = t0.elapsed();
        let figure = format!(
            "version {version}, {} joints ({}), {counts_per_rev} counts per turn, period {period_us} µs; answered in {:.1} ms{}{}",
            names.len(),
            names.join(", "),
            ms(took),
            if attempt > 1 { format!(" (HELLO {attempt})") } else { String::new() },
            if problems.is_empty() { String::new() } else { format!("; {}", problems.join(", ")) }
        );
        let values = vec![
            ("joints", names.len() as f64),
            ("counts_per_rev", f64::from(counts_per_rev)),
            ("period_us", f64::from(period_us)),
            ("answer_ms", ms(took)),
        ];
        if !problems.is_empty() {
            return Ok((Status::Fail, figure, values));
        }
        self.watchdog_ms = self.settings.watchdog_ms.unwrap_or_else(|| {
            let eight = (8 * u32::from(period_us)).div_ceil(1000);
            eight.clamp(10, u32::from(u16::MAX)) as u16
        });
        self.rig = Some(RigIdentity {
            version,
            joints: names,
            counts_per_rev,
            period_us,
            tracker: capabilities & protocol::capability::TRACKER != 0,
        });
        Ok((Status::Pass, figure, values))
    }

    fn unconfigured(&mut self) -> Outcome {
        let s = self.heartbeat()?;
        if s.mode != Mode::Unconfigured {
            return Ok((
                Status::NotRun,
                format!(
                    "the rig was configured already (mode {:?}): power it up afresh to check",
                    s.mode
                ),
                Vec::new(),
            ));
        }
        let e = self.ask(&Message::Enable, "ENABLE")?;
        let present = self.present();
        let c = self.ask(&Self::command(&present), "a COMMAND")?;
        let ok = refusal(&e) == Some(Refusal::NotConfigured)
            && matches!(
                refusal(&c),
                Some(Refusal::NotEnabled | Refusal::NotConfigured)
            );
        Ok((
            verdict(ok),
            format!(
                "mode unconfigured; ENABLE: {}; COMMAND: {}",
                describe(&e),
                describe(&c)
            ),
            Vec::new(),
        ))
    }

    fn configure(&mut self) -> Outcome {
        let period_us = self.rig.as_ref().map_or(0, |r| r.period_us);
        let a = self.ask(
            &Message::Configure {
                period_us,
                watchdog_ms: self.watchdog_ms,
            },
            "CONFIGURE",
        )?;
        let disabled = self.heartbeat()?;
        let present = self.present();
        let c = self.ask(&Self::command(&present), "a COMMAND")?;
        let e = self.ask(&Message::Enable, "ENABLE")?;
        let enabled = self.heartbeat()?;
        // Held: after two periods (or a quarter of the watchdog, if shorter) the joints are
        // where ENABLE found them, within the page's stuck distance (0.01 rad).
        let wait = (2 * self.period()).min(Duration::from_millis(u64::from(self.watchdog_ms) / 4));
        sleep_until(Instant::now() + wait);
        let held = self.heartbeat()?;
        let res =
            std::f64::consts::TAU / f64::from(self.rig.as_ref().map_or(1, |r| r.counts_per_rev));
        let drift = enabled
            .joints
            .iter()
            .zip(&held.joints)
            .map(|(a, b)| f64::from(a.position.abs_diff(b.position)) * res)
            .fold(0.0, f64::max);
        let ok = is_ack(&a)
            && disabled.mode == Mode::Disabled
            && refusal(&c) == Some(Refusal::NotEnabled)
            && is_ack(&e)
            && enabled.mode == Mode::Enabled
            && held.mode == Mode::Enabled
            && drift <= 0.01;
        Ok((
            verdict(ok),
            format!(
                "CONFIGURE ({period_us} µs, watchdog {} ms): {}, mode {:?}; COMMAND: {}; ENABLE: {}, mode {:?}; held within {:.2} mrad over {:.0} ms",
                self.watchdog_ms,
                describe(&a),
                disabled.mode,
                describe(&c),
                describe(&e),
                held.mode,
                drift * 1e3,
                ms(wait)
            ),
            vec![("drift_mrad", drift * 1e3)],
        ))
    }

    fn joint_count(&mut self) -> Outcome {
        let mut targets = self.present();
        if targets.len() < protocol::MAX_JOINTS {
            targets.push(targets.first().copied().unwrap_or(0));
        } else {
            targets.pop();
        }
        let m = self.ask(&Self::command(&targets), "a COMMAND")?;
        let after = self.heartbeat()?;
        let ok = refusal(&m) == Some(Refusal::JointCount) && after.mode == Mode::Enabled;
        Ok((
            verdict(ok),
            format!(
                "{} joints for {}: {}; mode {:?} after",
                targets.len(),
                after.joints.len(),
                describe(&m),
                after.mode
            ),
            Vec::new(),
        ))
    }

    fn unknown(&mut self) -> Outcome {
        self.link.stray.clear();
        let seq = self.link.next_seq();
        let frame = raw_frame(0x7E, seq, &[], 0);
        self.link.send_bytes(&frame)?;
        let after = self.heartbeat()?;
        let answers: Vec<Message> = self
            .link
            .stray
            .iter()
            .map(|(_, m)| m.clone())
            .filter(|m| match m {
                Message::Ack { seq: s, .. } | Message::Nack { seq: s, .. } => *s == seq,
                Message::State { answers, .. } => *answers == seq,
                _ => false,
            })
            .collect();
        let ok = after.mode == Mode::Enabled
            && answers
                .iter()
                .all(|m| refusal(m) == Some(Refusal::UnknownMessage));
        let how = match answers.first() {
            None => "dropped".to_string(),
            Some(m) => describe(m),
        };
        Ok((
            verdict(ok),
            format!(
                "type 0x7E: {how}; mode {:?}, the next HEARTBEAT answered",
                after.mode
            ),
            Vec::new(),
        ))
    }

    fn crc(&mut self) -> Outcome {
        self.link.stray.clear();
        let mut seqs = Vec::new();
        // An ESTOP with its CRC off by one bit, then one cut off halfway and a zero.
        let s = self.link.next_seq();
        seqs.push(s);
        let mut bytes = raw_frame(kind::ESTOP, s, &[], 1);
        let (s, whole) = self.link.frame(&Message::EmergencyStop);
        seqs.push(s);
        bytes.extend_from_slice(&whole[..whole.len() / 2]);
        bytes.push(0);
        self.link.send_bytes(&bytes)?;
        let short = self.heartbeat()?;
        // An ESTOP of more than 1 024 bytes (a valid CRC). Over a slow link (QEMU's USART
        // carries about 2 bytes a ms) its carriage may outlast the watchdog, which invalid
        // bytes do not feed: the rig may then be disabled by its watchdog, never e-stopped.
        let s = self.link.next_seq();
        seqs.push(s);
        let long = raw_frame(kind::ESTOP, s, &[0x55; 1030], 0);
        let t0 = Instant::now();
        self.link.send_bytes(&long)?;
        let after = self.heartbeat()?;
        let took = t0.elapsed();
        let answered = self
            .link
            .stray
            .iter()
            .filter(|(_, m)| match m {
                Message::Ack { seq, .. } | Message::Nack { seq, .. } => seqs.contains(seq),
                Message::State { answers, .. } => seqs.contains(answers),
                _ => false,
            })
            .count();
        let watchdog_share = ms(took) / f64::from(self.watchdog_ms);
        let long_ok =
            after.mode == Mode::Enabled || (after.mode == Mode::Disabled && watchdog_share >= 0.5);
        let ok = answered == 0 && short.mode == Mode::Enabled && long_ok;
        let figure = format!(
            "ESTOPs with a bad CRC and cut off: mode {:?} after; one of 1 039 bytes: mode {:?} after, the next HEARTBEAT answered in {:.1} ms{}; {answered} of the three answered",
            short.mode,
            after.mode,
            ms(took),
            if after.mode == Mode::Disabled {
                " (its carriage outlasted the watchdog)"
            } else {
                ""
            }
        );
        self.ensure_enabled()?;
        self.heartbeat()?;
        Ok((
            verdict(ok),
            figure,
            vec![("answered", answered as f64), ("long_frame_ms", ms(took))],
        ))
    }

    fn rate(&mut self) -> Outcome {
        let period = self.period();
        let n = ((self.settings.rate_seconds / period.as_secs_f64()).ceil() as usize).max(50);
        self.ensure_enabled()?;
        self.heartbeat()?;
        let hold = self.present();
        let cmd = Self::command(&hold);
        let (mut answered, mut missed_row, mut longest_row, mut refused) = (0usize, 0u32, 0u32, 0);
        let mut round_trips = Vec::with_capacity(n);
        let mut stamps: Vec<(f64, f64)> = Vec::with_capacity(n);
        let start = Instant::now();
        let mut next = start;
        let mut longest_gap = Duration::ZERO;
        let mut last_sent: Option<Instant> = None;
        for _ in 0..n {
            let sent = Instant::now();
            if let Some(l) = last_sent {
                longest_gap = longest_gap.max(sent - l);
            }
            last_sent = Some(sent);
            let seq = self.link.send(&cmd)?;
            // Answered within its period: from when it was sent (a host that sent late does
            // not shorten the rig's time).
            let deadline = sent + period;
            match self.link.answer_by(seq, false, deadline)? {
                Some((m, at)) => {
                    let rt = at - sent;
                    match state_of(m, "a COMMAND") {
                        Ok(s) => {
                            answered += 1;
                            missed_row = 0;
                            round_trips.push(rt.as_secs_f64());
                            let mid = (sent - start).as_secs_f64() + rt.as_secs_f64() / 2.0;
                            stamps.push((mid, s.rig_time_us as f64 * 1e-6));
                            self.note(&s);
                        }
                        Err(_) => refused += 1,
                    }
                }
                None => {
                    missed_row += 1;
                    longest_row = longest_row.max(missed_row);
                }
            }
            let now = Instant::now();
            // A fixed-rate schedule, as the bridge keeps; a stall of ten periods restarts it.
            next = if now > next + 10 * period {
                now
            } else {
                next + period
            };
            sleep_until(next);
        }
        let wall = start.elapsed();
        let share = answered as f64 / n as f64;
        let ok = share >= RATE_SHARE && longest_row < MISSED_IN_ROW && refused == 0;
        let rate_hz = n as f64 / wall.as_secs_f64();
        let rate_row = (
            verdict(ok),
            format!(
                "{answered}/{n} answered within {:.1} ms ({:.1} Hz over {:.2} s); longest run unanswered {longest_row}; {refused} refused; longest host gap between commands {:.1} ms",
                ms(period),
                rate_hz,
                wall.as_secs_f64(),
                ms(longest_gap)
            ),
            vec![
                ("answered_share", share),
                ("rate_hz", rate_hz),
                ("longest_unanswered_run", f64::from(longest_row)),
                ("longest_host_gap_ms", ms(longest_gap)),
            ],
        );
        round_trips.sort_by(f64::total_cmp);
        let (p50, p99, max) = (
            quantile(&round_trips, 0.5),
            quantile(&round_trips, 0.99),
            round_trips.last().copied().unwrap_or(f64::NAN),
        );
        // The rig's clock against the host's, over the run; and the spread of the rig's
        // stamps between consecutive answers about the host's.
        let ratio = match (stamps.first(), stamps.last()) {
            (Some(a), Some(b)) if b.0 > a.0 => (b.1 - a.1) / (b.0 - a.0),
            _ => f64::NAN,
        };
        let d: Vec<f64> = stamps
            .windows(2)
            .map(|w| (w[1].1 - w[0].1) - (w[1].0 - w[0].0))
            .collect();
        let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
        let spread =
            (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len().max(1) as f64).sqrt();
        let ok = p99 <= period.as_secs_f64() && (ratio - 1.0).abs() <= CLOCK_TOLERANCE;
        self.jitter = Some((
            verdict(ok),
            format!(
                "round trip p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; rig clock {ratio:.4}× the host's, its stamps' spread {:.3} ms",
                p50 * 1e3,
                p99 * 1e3,
                max * 1e3,
                spread * 1e3
            ),
            vec![
                ("round_trip_p50_ms", p50 * 1e3),
                ("round_trip_p99_ms", p99 * 1e3),
                ("round_trip_max_ms", max * 1e3),
                ("rig_clock_ratio", ratio),
                ("stamp_spread_ms", spread * 1e3),
            ],
        ));
        Ok(rate_row)
    }

    /// Silent for `silence` with the motors on: the rig's own measure of the silence (µs,
    /// between the STATEs either side of it) and the STATE after it.
    fn silent(&mut self, silence: Duration) -> Result<(f64, StateView), CheckError> {
        self.ensure_enabled()?;
        let before = self.heartbeat()?;
        if before.mode != Mode::Enabled {
            return Err(CheckError::Unexpected {
                what: "HEARTBEAT after ENABLE",
                got: format!("STATE ({:?})", before.mode),
            });
        }
        sleep_until(Instant::now() + silence);
        let after = self.heartbeat()?;
        let gap = after.rig_time_us.saturating_sub(before.rig_time_us) as f64 * 1e-3;
        Ok((gap, after))
    }

    fn watchdog(&mut self) -> Outcome {
        let w = f64::from(self.watchdog_ms);
        let zero = self.settings.zero_current_ma;
        let off = |s: &StateView| s.mode == Mode::Disabled && f64::from(s.max_current_ma()) <= zero;
        // Silent for half the watchdog: still enabled.
        let half = Duration::from_secs_f64(w * 0.5e-3);
        let (g_half, s_half) = self.silent(half)?;
        // The exchange's own share of the rig's measure.
        let overhead = (g_half - ms(half)).max(0.0);
        let (mut lo, mut hi) = (f64::NAN, f64::NAN);
        let mut early = false;
        let mut not_zero = Vec::new();
        let mut note = |g: f64, s: &StateView, lo: &mut f64, hi: &mut f64| {
            if s.mode == Mode::Enabled {
                *lo = if lo.is_nan() { g } else { lo.max(g) };
            } else {
                *hi = if hi.is_nan() { g } else { hi.min(g) };
                if !off(s) {
                    not_zero.push(format!("{:?} at {} mA", s.mode, s.max_current_ma()));
                }
            }
        };
        if s_half.mode == Mode::Enabled {
            note(g_half, &s_half, &mut lo, &mut hi);
        } else {
            early = true;
            note(g_half, &s_half, &mut lo, &mut hi);
        }
        // Silent for the watchdog's time at least, as the rig measures it (its measure spans
        // the two HEARTBEATs' arrivals, so it is never shorter than the host's sleep).
        let full = Duration::from_secs_f64(w * 1e-3);
        let (g, s) = self.silent(full)?;
        note(g, &s, &mut lo, &mut hi);
        // Narrow the bracket: four halvings.
        for _ in 0..4 {
            if lo.is_nan() || hi.is_nan() {
                break;
            }
            let mid = 0.5 * (lo + hi);
            let (g, s) =
                self.silent(Duration::from_secs_f64(((mid - overhead) * 1e-3).max(0.0)))?;
            note(g, &s, &mut lo, &mut hi);
        }
        // The halvings place the trip but need not decide the bound: the probe of the full
        // time is never measured shorter than `w` plus the exchange's overhead, so a rig that
        // trips in time may still show no off state at `w` or less. Probe between the last
        // enabled measure and `w` until one side of the bound is seen.
        // Each aim corrects the sleep by the median overhead seen so far: on a loaded host the
        // exchange's share varies by a period or more from one silence to the next.
        let mut overheads = vec![overhead];
        let mut deciding = 0;
        while !lo.is_nan() && !hi.is_nan() && lo < w && hi > w && deciding < DECIDING_PROBES {
            let aim = 0.5 * (lo + w);
            overheads.sort_by(f64::total_cmp);
            let sleep = (aim - overheads[overheads.len() / 2]).max(0.0);
            let (g, s) = self.silent(Duration::from_secs_f64(sleep * 1e-3))?;
            overheads.push(g - sleep);
            note(g, &s, &mut lo, &mut hi);
            deciding += 1;
        }
        let undecided = lo < w && hi > w;
        let ok = !early && not_zero.is_empty() && lo >= 0.5 * w && hi <= w;
        let figure = format!(
            "watchdog {w:.0} ms: enabled after {g_half:.1} ms of silence; outputs zero (disabled) after {hi:.1} ms; trips between {lo:.1} and {hi:.1} ms (rig time){}{}",
            if undecided { format!("; undecided after {DECIDING_PROBES} probes below {w:.0} ms") } else { String::new() },
            if not_zero.is_empty() { String::new() } else { format!("; not zero: {}", not_zero.join(", ")) }
        );
        // Leave the motors on for the rows after.
        self.last = None;
        self.ensure_enabled()?;
        self.heartbeat()?;
        Ok((
            verdict(ok),
            figure,
            vec![("watchdog_ms", w), ("trip_lo_ms", lo), ("trip_hi_ms", hi)],
        ))
    }

    /// One burst: HEARTBEAT, then `middle`, then four HEARTBEATs, in one write. The rig time
    /// from the first STATE (stamped just before `middle` arrives) to the first after it that
    /// shows the outputs off (`off`), s, polling on one by one after the burst for up to 50
    /// times the e-stop's bound; the answer to `middle` and the STATEs either side.
    fn burst(
        &mut self,
        middle: &Message,
        off: &dyn Fn(&StateView) -> bool,
    ) -> Result<(Option<f64>, Message, StateView, StateView), CheckError> {
        let (s0, mut bytes) = self.link.frame(&Message::Heartbeat);
        let (sm, e) = self.link.frame(middle);
        bytes.extend_from_slice(&e);
        let mut after_seqs = Vec::new();
        for _ in 0..4 {
            let (s, b) = self.link.frame(&Message::Heartbeat);
            after_seqs.push(s);
            bytes.extend_from_slice(&b);
        }
        self.link.send_bytes(&bytes)?;
        let t = self.timeout();
        let before = state_of(
            self.link.await_answer(s0, false, "HEARTBEAT", t)?,
            "HEARTBEAT",
        )?;
        self.note(&before);
        let answer = self
            .link
            .await_answer(sm, false, "the burst's middle frame", t)?;
        let mut first_off = None;
        let mut last = before.clone();
        for seq in after_seqs {
            let s = state_of(
                self.link.await_answer(seq, false, "HEARTBEAT", t)?,
                "HEARTBEAT",
            )?;
            self.note(&s);
            if first_off.is_none() && off(&s) {
                first_off = Some(s.clone());
            }
            last = s;
        }
        while first_off.is_none()
            && last.rig_time_us.saturating_sub(before.rig_time_us) as f64 * 1e-6
                < 50.0 * ESTOP_BOUND_S
        {
            let s = self.heartbeat()?;
            if off(&s) {
                first_off = Some(s.clone());
            }
            last = s;
        }
        let dt = first_off
            .as_ref()
            .map(|s| s.rig_time_us.saturating_sub(before.rig_time_us) as f64 * 1e-6);
        Ok((dt, answer, before, last))
    }

    fn estop(&mut self) -> Outcome {
        // The rig's time from the STATE just before an ESTOP to the first STATE with the outputs
        // off includes the link's carriage of the ESTOP and of the HEARTBEAT that observes it
        // (QEMU's emulated USART takes about 0.4 ms a byte); the same burst with a HEARTBEAT in
        // the ESTOP's place measures that carriage. The rig must be off within 2 ms beyond it.
        // Three of each, the fastest of each kept: the link's jitter only adds.
        let zero_ma = self.settings.zero_current_ma;
        let is_off = move |s: &StateView| {
            s.mode == Mode::EmergencyStopped && f64::from(s.max_current_ma()) <= zero_ma
        };
        let mut link = f64::INFINITY;
        for _ in 0..3 {
            let (dt, _, _, _) = self.burst(&Message::Heartbeat, &|_| true)?;
            link = link.min(dt.unwrap_or(f64::INFINITY));
        }
        let mut fastest: Option<(f64, i32)> = None;
        let mut problems = Vec::new();
        for attempt in 0..3 {
            if attempt > 0 {
                let r = self.ask(&Message::Rearm, "REARM")?;
                if !is_ack(&r) {
                    problems.push(format!("REARM: {}", describe(&r)));
                }
                self.last = None;
            }
            self.ensure_enabled()?;
            self.heartbeat()?;
            self.step(None)?;
            // Let the servo take up the step (a period, 5 ms at most: the motors still drive
            // toward it when the ESTOP arrives).
            sleep_until(Instant::now() + self.period().min(Duration::from_millis(5)));
            let (dt, ack, before, last) = self.burst(&Message::EmergencyStop, &is_off)?;
            if f64::from(before.max_current_ma()) <= zero_ma {
                problems.push(format!(
                    "no current to stop ({} mA) after the step",
                    before.max_current_ma()
                ));
            }
            if !is_ack(&ack) {
                problems.push(format!("ESTOP: {}", describe(&ack)));
            }
            match dt {
                Some(d) => {
                    if fastest.is_none_or(|(f, _)| d < f) {
                        fastest = Some((d, before.max_current_ma()));
                    }
                }
                None => problems.push(format!(
                    "{} mA, mode {:?} {:.3} ms after the ESTOP",
                    last.max_current_ma(),
                    last.mode,
                    last.rig_time_us.saturating_sub(before.rig_time_us) as f64 * 1e-3
                )),
            }
        }
        let Some((d, current)) = fastest else {
            return Ok((
                Status::Fail,
                format!("outputs never off: {}", problems.join("; ")),
                Vec::new(),
            ));
        };
        let beyond = (d - link).max(0.0);
        let ok = problems.is_empty() && beyond <= ESTOP_BOUND_S;
        Ok((
            verdict(ok),
            format!(
                "outputs {current} mA → 0 (≤ {zero_ma:.0} mA), e-stopped, {:.3} ms after the STATE before the ESTOP (rig time, fastest of 3); the link carries the same frames in {:.3} ms: {:.3} ms beyond it{}",
                d * 1e3,
                link * 1e3,
                beyond * 1e3,
                if problems.is_empty() { String::new() } else { format!("; {}", problems.join("; ")) }
            ),
            vec![
                ("estop_ms", d * 1e3),
                ("link_ms", link * 1e3),
                ("estop_beyond_link_ms", beyond * 1e3),
                ("current_before_ma", f64::from(current)),
            ],
        ))
    }

    fn estop_latch(&mut self) -> Outcome {
        let zero = self.settings.zero_current_ma;
        let present = self.present();
        let c = self.ask(&Self::command(&present), "a COMMAND")?;
        let e = self.ask(&Message::Enable, "ENABLE")?;
        sleep_until(Instant::now() + (2 * self.period()));
        let still = self.heartbeat()?;
        let r = self.ask(&Message::Rearm, "REARM")?;
        let rearmed = self.heartbeat()?;
        let e2 = self.ask(&Message::Enable, "ENABLE")?;
        let enabled = self.heartbeat()?;
        let ok = refusal(&c) == Some(Refusal::EmergencyStopped)
            && refusal(&e) == Some(Refusal::EmergencyStopped)
            && still.mode == Mode::EmergencyStopped
            && f64::from(still.max_current_ma()) <= zero
            && is_ack(&r)
            && rearmed.mode == Mode::Disabled
            && f64::from(rearmed.max_current_ma()) <= zero
            && is_ack(&e2)
            && enabled.mode == Mode::Enabled;
        Ok((
            verdict(ok),
            format!(
                "COMMAND: {}; ENABLE: {}; {:?} at {} mA after {:.0} ms; REARM: {}, {:?} at {} mA; ENABLE: {}, {:?}",
                describe(&c),
                describe(&e),
                still.mode,
                still.max_current_ma(),
                ms(2 * self.period()),
                describe(&r),
                rearmed.mode,
                rearmed.max_current_ma(),
                describe(&e2),
                enabled.mode
            ),
            Vec::new(),
        ))
    }

    fn faults(&mut self) -> Outcome {
        let spurious_before: Vec<String> = self.spurious.clone();
        let faults_before = self.link.faults.len();
        let Some(name) = self.settings.stuck_joint.clone() else {
            let ok = spurious_before.is_empty() && faults_before == 0;
            return Ok((
                verdict(ok),
                format!(
                    "no stuck joint to check (give one that holds still); {} FAULTs and {} over {} STATEs; saturation flag {}",
                    faults_before,
                    if spurious_before.is_empty() { "no fault set".to_string() } else { spurious_before.join(", ") },
                    self.states,
                    if self.saturated_seen { "seen on the e-stop's step" } else { "never set" }
                ),
                vec![("faults", faults_before as f64)],
            ));
        };
        let Some(j) = self.stuck_index() else {
            return Ok((
                Status::Fail,
                format!("the rig has no joint named {name}"),
                Vec::new(),
            ));
        };
        self.fault_row = true;
        self.ensure_enabled()?;
        self.heartbeat()?;
        let first = self.step(Some(j))?;
        let t0 = first.rig_time_us;
        // Keep commanding the step at the period until the FAULT comes, up to the page's 50
        // periods and the slack.
        let period = self.period();
        let budget = (STUCK_PERIODS + STUCK_SLACK_PERIODS + 2) as usize;
        let step_targets = self.last_step.clone();
        let cmd = Self::command(&step_targets);
        let mut fault = None;
        let mut next = Instant::now();
        for _ in 0..budget * 2 {
            next += period;
            let m = self.ask(&cmd, "a COMMAND")?;
            if let Ok(s) = state_of(m, "a COMMAND") {
                self.note(&s);
            }
            if let Some(f) = self.link.faults[faults_before..]
                .iter()
                .find(|f| usize::from(f.0) == j)
            {
                fault = Some(*f);
                break;
            }
            sleep_until(next);
        }
        let Some((_, kind_, at)) = fault else {
            return Ok((
                Status::Fail,
                format!(
                    "no FAULT for {name} after {} periods of a {:.3} rad step",
                    budget * 2,
                    self.settings.step_rad
                ),
                Vec::new(),
            ));
        };
        // Then in every STATE, and sent once.
        let mut carried = true;
        for _ in 0..3 {
            sleep_until(Instant::now() + period);
            let s = self.heartbeat()?;
            carried &= s.joints.get(j).and_then(|w| w.fault) == Some(protocol::FaultKind::Stuck);
        }
        let sent = self.link.faults[faults_before..]
            .iter()
            .filter(|f| usize::from(f.0) == j)
            .count();
        let detect = at.saturating_sub(t0) as f64 * 1e-6;
        let periods = detect / period.as_secs_f64();
        let others: Vec<String> = self.spurious.clone();
        let ok = kind_ == protocol::FaultKind::Stuck
            && carried
            && sent == 1
            && periods <= f64::from(STUCK_PERIODS + STUCK_SLACK_PERIODS)
            && periods >= f64::from(STUCK_PERIODS) - 1.0
            && periods.is_finite()
            && others.is_empty();
        Ok((
            verdict(ok),
            format!(
                "{name}: FAULT {kind_:?} {:.1} ms ({periods:.1} periods) after the step, sent {sent}×, in every STATE after: {carried}; other faults: {}",
                detect * 1e3,
                if others.is_empty() { "none".to_string() } else { others.join(", ") }
            ),
            vec![("detect_ms", detect * 1e3), ("detect_periods", periods)],
        ))
    }

    fn sequence(&mut self) -> Measured {
        let l = &self.link;
        let ok = l.misnamed == 0 && l.rig_seq_breaks == 0 && self.wrong_joint_count == 0;
        (
            verdict(ok),
            format!(
                "{} frames received: {} answers naming no frame sent, {} breaks in the rig's numbering, {} STATEs of another joint count, {} corrupt, {} answered after the check stopped waiting",
                l.received, l.misnamed, l.rig_seq_breaks, self.wrong_joint_count, l.corrupt, l.late
            ),
            vec![
                ("received", l.received as f64),
                ("misnamed", l.misnamed as f64),
                ("rig_seq_breaks", l.rig_seq_breaks as f64),
                ("corrupt", l.corrupt as f64),
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decoded(wire: &[u8]) -> Result<(u32, Message), protocol::DecodeError> {
        // The splitter's view: the bytes before the closing zero.
        let (last, body) = wire.split_last().expect("a frame");
        assert_eq!(*last, 0);
        protocol::decode(body)
    }

    #[test]
    fn frames_built_by_hand_are_what_they_claim() {
        // A valid CRC: the codec reads an ESTOP of sequence number 7.
        assert_eq!(
            decoded(&raw_frame(kind::ESTOP, 7, &[], 0)),
            Ok((7, Message::EmergencyStop))
        );
        // One bit of the CRC off, an unknown type, a body too long: all refused by the codec.
        assert!(decoded(&raw_frame(kind::ESTOP, 7, &[], 1)).is_err());
        assert!(decoded(&raw_frame(0x7E, 7, &[], 0)).is_err());
        let long = raw_frame(kind::ESTOP, 7, &[0x55; 1030], 0);
        assert!(long.len() > protocol::MAX_FRAME);
        assert!(decoded(&long).is_err());
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v[..50], 0.99), 50.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn a_report_fails_on_one_failing_row_not_on_rows_not_run() {
        let row = |status| Row {
            id: "x",
            requirement: "r",
            status,
            figure: "a | b".into(),
            values: BTreeMap::new(),
        };
        let mut r = Report {
            address: "tcp://h:1".into(),
            rig: None,
            watchdog_ms: 10,
            rows: vec![row(Status::Pass), row(Status::NotRun)],
            seconds: 0.0,
        };
        assert!(r.passed());
        // The figure's bar does not break the table.
        assert!(r.table().contains("| r | not run | a / b |"));
        r.rows.push(row(Status::Fail));
        assert!(!r.passed());
        assert!(r.table().contains("| r | FAIL | a / b |"));
    }
}
