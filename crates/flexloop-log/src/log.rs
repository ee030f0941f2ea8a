//! Run log v3: one MCAP file per run, the same schema for the model, the simulation and the real
//! rig (`docs/run-log.md` describes it). Written as the run goes, in zstd-compressed chunks cut
//! at least every half second of wall time and every second of the rig's clock, so a run killed
//! at any point loses at most its last chunk.
//!
//! Channels: `/joint_states` and `/joint_commands` as ROS 2 `sensor_msgs/msg/JointState` in CDR
//! (every control tick, stamped with the rig's time, with the QoS metadata rosbag2 keeps); the
//! rest JSON with a JSON Schema: `/rig_state` (sequence number, both clocks, phase, saturation
//! and fault flags per joint, the pull or twist set, every tick), `/control_points`,
//! `/snapshot`, `/grasp`, `/probe` (every sample period, where known), `/events` and `/outcome`. Each JSON channel's schema is derived (schemars) from the type the
//! writer serialises on it ([`JsonMessage`]), so the two cannot drift. A metadata record
//! `flexloop` carries the schema version, flexloop's version, the backend, the clock, the units,
//! the joint names and the whole scene text with its SHA-256. Every message's log time and
//! publish time are the host's clock; the file claims no MCAP profile (the `ros2` one requires
//! every channel to be CDR).

use super::cdr::{encode_joint_state, joint_state_schema, JointStateMsg};
use super::meta::{RunMetadata, METADATA_NAME};
use flexloop_experiment::grasp::{GraspMetrics, PlannedStiffness, PullMeasurement};
use flexloop_experiment::TickRecord;
use flexloop_experiment::{Event, Outcome, ProbeReading, Recorder, RunInfo, Sample, SeriesRow};
use flexloop_model::mechanism::Point;
use flexloop_rig::Snapshot;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// The run log's schema version: 3 since every message's publish time is its log time, the
/// host's clock, and `/joint_commands`' `header.stamp` the rig's (versions 1 and 2 published
/// `/joint_states` and `/rig_state` at the rig's time and stamped the commands with the host's;
/// 2 derived the JSON channels' schemas from the messages, where 1's were written by hand and
/// `/rig_state`'s lacked `pull` and `twist`). The messages' fields are the same in all three.
pub const SCHEMA_VERSION: u32 = 3;

/// The units every number of a run log is in.
pub const UNITS: &str = "SI: s, m, rad, rad/s, N, N·m";

/// Why a run log could not be written.
#[derive(Debug, Error)]
pub enum LogWriteError {
    /// The file could not be created or written.
    #[error("cannot write the run log {path}: {reason}; check that the directory is writable")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// The per-tick flags of `/rig_state`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct RigStateMsg {
    /// The reading's sequence number.
    pub seq: u64,
    /// Ticks since activation.
    pub tick: u64,
    /// Host (experiment) time, s.
    pub host_time: f64,
    /// The rig's own time, s.
    pub rig_time: f64,
    /// The experiment's phase.
    pub phase: flexloop_experiment::Phase,
    /// Per joint: at its torque limit.
    pub saturated: Vec<bool>,
    /// Per joint: a fault, or `null`.
    #[schemars(with = "Vec<Option<flexloop_rig::FaultKindSchema>>")]
    pub fault: Vec<Option<flexloop_rig::FaultKind>>,
    /// The pull set on the object for the tick, `[x, y]` N, world frame (absent when none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<[f64; 2]>")]
    pub pull: Option<Point>,
    /// The torque set about the object's axis for the tick, N·m (absent when none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist: Option<f64>,
}

/// `/control_points`: every robot's control points, world frame.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct ControlPointsMsg {
    /// Time, s.
    pub time: f64,
    /// Ticks since activation.
    pub tick: u64,
    /// Per robot, the control points P1.., m.
    #[schemars(with = "Vec<Vec<[f64; 2]>>")]
    pub robots: Vec<Vec<Point>>,
}

/// `/outcome`: how the run ended, tagged by `kind`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum OutcomeMsg {
    /// A grasp.
    Grasp {
        /// Its metrics (`null` on a rig without an observer).
        metrics: Option<GraspMetrics>,
        /// What the pull measured through the rig's load cell, on a rig without an observer
        /// (`null` otherwise, and absent in logs written before it was recorded).
        #[serde(default)]
        pull: Option<PullMeasurement>,
        /// The plan's stiffness targets and planned values.
        planned_stiffness: Vec<PlannedStiffness>,
        /// When it ended, s.
        time_s: f64,
    },
    /// A probe measurement.
    Probe {
        /// The control point probed, counted from 1 (the paper's P`point`); absent in logs
        /// written before it was recorded.
        #[serde(default)]
        point: Option<usize>,
        /// The stiffness the gauge measured, N/m.
        measured_stiffness: f64,
        /// The model's, N/m, where known.
        analytic_stiffness: Option<f64>,
        /// Whether the push stayed within the encoders' resolution.
        beyond_resolution: bool,
        /// Whether a servo reached its torque limit.
        torque_saturated: bool,
        /// `[displacement m, force N]` per sample.
        samples: Vec<[f64; 2]>,
    },
    /// A learning trial.
    Trial {
        /// The trial, from 0.
        trial: usize,
        /// Its largest tracking error, m.
        max_error_m: f64,
        /// The error at each trajectory point, `[x, y]` m.
        #[schemars(with = "Vec<[f64; 2]>")]
        errors: Vec<Point>,
    },
}

impl OutcomeMsg {
    /// The message of an experiment's outcome.
    pub fn of(outcome: &Outcome<'_>) -> OutcomeMsg {
        match outcome {
            Outcome::Grasp(r) => OutcomeMsg::Grasp {
                metrics: r.metrics.clone(),
                pull: r.pull,
                planned_stiffness: r.planned_stiffness.clone(),
                time_s: r.time_s,
            },
            Outcome::Probe(m) => OutcomeMsg::Probe {
                point: Some(m.point.number()),
                measured_stiffness: m.measured_stiffness,
                analytic_stiffness: m.analytic_stiffness,
                beyond_resolution: m.beyond_resolution,
                torque_saturated: m.torque_saturated,
                samples: m.samples.iter().map(|&(d, f)| [d, f]).collect(),
            },
            Outcome::Trial(t) => OutcomeMsg::Trial {
                trial: t.trial,
                max_error_m: t.max_error,
                errors: t.errors.clone(),
            },
        }
    }
}

/// A message of a JSON channel: the type fixes the channel it is written on, and the channel's
/// schema is derived from the type.
pub trait JsonMessage: Serialize + JsonSchema {
    /// The channel's topic.
    const TOPIC: &'static str;
    /// The name of its schema record.
    const SCHEMA_NAME: &'static str;
}

macro_rules! json_message {
    ($($t:ty => $topic:literal, $name:literal;)*) => {
        $(impl JsonMessage for $t {
            const TOPIC: &'static str = $topic;
            const SCHEMA_NAME: &'static str = $name;
        })*
    };
}

json_message! {
    RigStateMsg => "/rig_state", "flexloop.RigState";
    ControlPointsMsg => "/control_points", "flexloop.ControlPoints";
    Snapshot => "/snapshot", "flexloop.Snapshot";
    SeriesRow => "/grasp", "flexloop.GraspSample";
    ProbeReading => "/probe", "flexloop.ProbeReading";
    Event => "/events", "flexloop.Event";
    OutcomeMsg => "/outcome", "flexloop.Outcome";
}

/// A JSON channel of the run log: its topic, its schema record's name and its JSON Schema.
#[derive(Debug, Clone, Copy)]
pub struct JsonChannel {
    /// The topic.
    pub topic: &'static str,
    /// The schema record's name.
    pub schema_name: &'static str,
    schema: fn() -> schemars::Schema,
}

impl JsonChannel {
    /// The channel of message type `T`.
    const fn of<T: JsonMessage>() -> JsonChannel {
        JsonChannel {
            topic: T::TOPIC,
            schema_name: T::SCHEMA_NAME,
            schema: serialised_schema::<T>,
        }
    }

    /// Its JSON Schema (draft 2020-12), derived from the message type.
    pub fn schema(&self) -> schemars::Schema {
        (self.schema)()
    }
}

/// `T`'s JSON Schema (draft 2020-12) as `T` is serialised (not as it would be read back, which
/// may default what the writer always writes).
fn serialised_schema<T: JsonSchema>() -> schemars::Schema {
    schemars::generate::SchemaSettings::draft2020_12()
        .for_serialize()
        .into_generator()
        .into_root_schema_for::<T>()
}

/// Every JSON channel of a run log, in the order they are declared.
pub const JSON_CHANNELS: [JsonChannel; 7] = [
    JsonChannel::of::<RigStateMsg>(),
    JsonChannel::of::<ControlPointsMsg>(),
    JsonChannel::of::<Snapshot>(),
    JsonChannel::of::<SeriesRow>(),
    JsonChannel::of::<ProbeReading>(),
    JsonChannel::of::<Event>(),
    JsonChannel::of::<OutcomeMsg>(),
];

/// The channel-metadata key under which rosbag2 keeps a topic's QoS profiles, on every CDR
/// channel of the log.
pub const OFFERED_QOS_PROFILES: &str = "offered_qos_profiles";

/// The QoS profiles offered on `/joint_states` and `/joint_commands`, in the YAML form rosbag2
/// writes them (a list of profiles, each policy by name, each duration as `sec`/`nsec`, no
/// trailing newline): one publisher of ROS 2's default QoS (reliable, volatile) as a recorder
/// sees it offered, with the history unknown and the depth 0 (the offer does not carry them;
/// playback keeps the last ten) and the deadline, lifespan and liveliness lease infinite
/// (`9223372036 s 854775807 ns`), liveliness automatic.
pub const OFFERED_QOS: &str = "\
- history: unknown
  depth: 0
  reliability: reliable
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false";

/// Seconds to MCAP nanoseconds.
fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// A run log being written.
pub struct RunLogWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, (u16, u32)>,
    joint_names: Vec<String>,
    error: Option<LogWriteError>,
    last_flush_wall: Instant,
    last_flush_time: f64,
    last_time: f64,
}

/// The log's chunks compressed with zstd, on the writing thread (the `compression` feature).
#[cfg(feature = "compression")]
fn chunk_options(options: mcap::WriteOptions) -> mcap::WriteOptions {
    options
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
}

/// Without the `compression` feature the chunks are stored as they are (the file stays a valid
/// MCAP that every reader takes, a few times larger).
#[cfg(not(feature = "compression"))]
fn chunk_options(options: mcap::WriteOptions) -> mcap::WriteOptions {
    options.compression(None)
}

impl RunLogWriter {
    /// Creates the log file (and its directory).
    pub fn create(path: &Path) -> Result<Self, LogWriteError> {
        let io = |reason: String| LogWriteError::Io {
            path: path.to_path_buf(),
            reason,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
        }
        let file = File::create(path).map_err(|e| io(e.to_string()))?;
        // No MCAP profile: the `ros2` profile requires every channel to be CDR, and the JSON
        // channels are not (docs/decisions/0025-no-ros2-profile.md).
        let writer = chunk_options(mcap::WriteOptions::new())
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::new(file))
            .map_err(|e| io(e.to_string()))?;
        Ok(RunLogWriter {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels: BTreeMap::new(),
            joint_names: Vec::new(),
            error: None,
            last_flush_wall: Instant::now(),
            last_flush_time: 0.0,
            last_time: 0.0,
        })
    }

    /// The first error met while writing, if any (writing stops there; what was written stays).
    pub fn error(&self) -> Option<&LogWriteError> {
        self.error.as_ref()
    }

    /// Where the log is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Finishes the file (its summary and footer); returns the first error of the run, if any.
    pub fn close(mut self) -> Result<(), LogWriteError> {
        if let Some(mut w) = self.writer.take() {
            if let Err(e) = w.finish() {
                self.fail(e.to_string());
            }
        }
        match self.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn fail(&mut self, reason: String) {
        if self.error.is_none() {
            self.error = Some(LogWriteError::Io {
                path: self.path.clone(),
                reason,
            });
        }
        // A failed writer is poisoned: stop writing, keep what is on disk.
        self.writer = None;
    }

    fn with_writer(
        &mut self,
        f: impl FnOnce(&mut mcap::Writer<BufWriter<File>>) -> Result<(), mcap::McapError>,
    ) {
        if let Some(w) = self.writer.as_mut() {
            if let Err(e) = f(w) {
                self.fail(e.to_string());
            }
        }
    }

    /// Writes `data` on `topic` at `host_time`, the host's (experiment's) clock: the log time
    /// and the publish time of every message of every channel are that one clock, so a viewer
    /// that plots by either lines the channels up; the rig's clock is in the messages
    /// (`header.stamp`, `/rig_state`'s `rig_time`).
    fn write(&mut self, topic: &'static str, host_time: f64, data: &[u8]) {
        let Some(&(id, seq)) = self.channels.get(topic) else {
            return;
        };
        self.channels.insert(topic, (id, seq.wrapping_add(1)));
        let time = ns(host_time);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time: time,
            publish_time: time,
        };
        self.with_writer(|w| w.write_to_known_channel(&header, data));
    }

    /// Writes `value` on its type's channel at `host_time`.
    fn write_json<T: JsonMessage>(&mut self, host_time: f64, value: &T) {
        match serde_json::to_vec(value) {
            Ok(bytes) => self.write(T::TOPIC, host_time, &bytes),
            Err(e) => self.fail(format!("cannot encode a {} message: {e}", T::TOPIC)),
        }
    }

    /// Cuts the chunk every half second of wall time or second of the rig's clock.
    fn maybe_flush(&mut self, time: f64) {
        if self.last_flush_wall.elapsed().as_secs_f64() >= 0.5 || time - self.last_flush_time >= 1.0
        {
            self.last_flush_wall = Instant::now();
            self.last_flush_time = time;
            self.with_writer(|w| w.flush());
        }
    }
}

impl Recorder for RunLogWriter {
    fn start(&mut self, info: &RunInfo<'_>) {
        let meta = RunMetadata::of_run(info);
        self.joint_names = meta.joints.clone();
        let meta = meta.to_record();
        self.with_writer(|w| {
            w.write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.into(),
                metadata: meta,
            })
        });
        let schema = joint_state_schema();
        let mut ids = Vec::new();
        self.with_writer(|w| {
            let js = w.add_schema("sensor_msgs/msg/JointState", "ros2msg", schema.as_bytes())?;
            let qos = BTreeMap::from([(OFFERED_QOS_PROFILES.to_string(), OFFERED_QOS.to_string())]);
            for topic in ["/joint_states", "/joint_commands"] {
                ids.push((topic, w.add_channel(js, topic, "cdr", &qos)?));
            }
            for c in &JSON_CHANNELS {
                let schema = serde_json::to_vec(&c.schema()).expect("a schema is plain JSON");
                let s = w.add_schema(c.schema_name, "jsonschema", &schema)?;
                ids.push((
                    c.topic,
                    w.add_channel(s, c.topic, "json", &BTreeMap::new())?,
                ));
            }
            Ok(())
        });
        for (topic, id) in ids {
            self.channels.insert(topic, (id, 0));
        }
    }

    fn tick(&mut self, t: &TickRecord<'_>) {
        let s = t.state;
        self.last_time = s.host_time;
        let state = JointStateMsg {
            stamp: s.rig_time,
            frame_id: String::new(),
            name: self.joint_names.clone(),
            position: s.positions(),
            velocity: s.joints.iter().map(|j| j.velocity).collect(),
            effort: s.joints.iter().map(|j| j.effort).collect(),
        };
        self.write("/joint_states", s.host_time, &encode_joint_state(&state));
        // Stamped, like the state of the same tick, on the rig's clock: a viewer that plots by
        // `header.stamp` lines commands and states up as one that plots by log time does.
        let command = JointStateMsg {
            stamp: s.rig_time,
            frame_id: String::new(),
            name: self.joint_names.clone(),
            position: t.command.targets.clone(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        self.write(
            "/joint_commands",
            s.host_time,
            &encode_joint_state(&command),
        );
        let flags = RigStateMsg {
            seq: s.seq,
            tick: t.tick,
            host_time: s.host_time,
            rig_time: s.rig_time,
            phase: t.phase,
            saturated: s.joints.iter().map(|j| j.saturated).collect(),
            fault: s.joints.iter().map(|j| j.fault).collect(),
            pull: t.pull,
            twist: t.twist,
        };
        self.write_json(s.host_time, &flags);
        self.maybe_flush(s.host_time);
    }

    fn sample(&mut self, s: &Sample<'_>) {
        if !s.control_points.is_empty() {
            let points = ControlPointsMsg {
                time: s.time,
                tick: s.tick,
                robots: s.control_points.to_vec(),
            };
            self.write_json(s.time, &points);
        }
        if let Some(snapshot) = s.snapshot {
            self.write_json(s.time, snapshot);
        }
        if let Some(row) = s.grasp {
            self.write_json(s.time, row);
        }
        if let Some(p) = s.probe {
            self.write_json(s.time, p);
        }
    }

    fn event(&mut self, e: &Event) {
        let time = match e {
            Event::Phase { time, .. }
            | Event::Saturation { time, .. }
            | Event::Fault { time, .. }
            | Event::Skipped { time, .. }
            | Event::Failed { time, .. } => *time,
        };
        self.write_json(time, e);
        // A failure is the last thing a run says: it reaches the disk at once.
        if matches!(e, Event::Failed { .. }) {
            self.with_writer(|w| w.flush());
        }
    }

    fn finish(&mut self, outcome: &Outcome<'_>) {
        let time = match outcome {
            Outcome::Grasp(r) => r.time_s,
            Outcome::Probe(_) | Outcome::Trial(_) => self.last_time,
        };
        self.write_json(time, &OutcomeMsg::of(outcome));
        self.with_writer(|w| w.flush());
    }
}
