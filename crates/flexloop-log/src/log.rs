//! Run log v1: one MCAP file per run, the same schema for the model, the simulation and the real
//! rig (`docs/run-log.md` describes it). Written as the run goes, in zstd-compressed chunks cut
//! at least every half second of wall time and every second of the rig's clock, so a run killed
//! at any point loses at most its last chunk.
//!
//! Channels: `/joint_states` and `/joint_commands` as ROS 2 `sensor_msgs/msg/JointState` in CDR
//! (every control tick); the rest JSON with a JSON Schema: `/rig_state` (sequence number, both
//! clocks, phase, saturation and fault flags per joint, every tick), `/control_points`,
//! `/snapshot`, `/grasp`, `/probe` (every sample period, where known), `/events` and
//! `/outcome`. A metadata record `flexloop` carries the schema version, flexloop's version, the
//! backend, the clock, the units, the joint names and the whole scene text with its SHA-256.

use super::cdr::{encode_joint_state, joint_state_schema, JointStateMsg};
use flexloop_experiment::{Event, Outcome, Recorder, RunInfo, Sample, TickRecord};
use flexloop_model::mechanism::Point;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// The run log's schema version.
pub const SCHEMA_VERSION: u32 = 1;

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
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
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
    pub fault: Vec<Option<flexloop_rig::FaultKind>>,
    /// The pull set on the object for the tick, `[x, y]` N, world frame (absent when none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pull: Option<Point>,
    /// The torque set about the object's axis for the tick, N·m (absent when none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist: Option<f64>,
}

/// `/control_points`: every robot's control points, world frame.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct ControlPointsMsg {
    /// Time, s.
    pub time: f64,
    /// Ticks since activation.
    pub tick: u64,
    /// Per robot, the control points P1.., m.
    pub robots: Vec<Vec<Point>>,
}

/// The channels of a run log: topic, message encoding, schema name, schema encoding, schema.
struct ChannelSpec {
    topic: &'static str,
    schema_name: &'static str,
    json_schema: &'static str,
}

const JSON_CHANNELS: [ChannelSpec; 7] = [
    ChannelSpec {
        topic: "/rig_state",
        schema_name: "flexloop.RigState",
        json_schema: r#"{"type":"object","properties":{"seq":{"type":"integer"},"tick":{"type":"integer"},"host_time":{"type":"number"},"rig_time":{"type":"number"},"phase":{"type":"string"},"saturated":{"type":"array","items":{"type":"boolean"}},"fault":{"type":"array","items":{"type":["string","null"]}}}}"#,
    },
    ChannelSpec {
        topic: "/control_points",
        schema_name: "flexloop.ControlPoints",
        json_schema: r#"{"type":"object","properties":{"time":{"type":"number"},"tick":{"type":"integer"},"robots":{"type":"array","items":{"type":"array","items":{"type":"array","items":{"type":"number"}}}}}}"#,
    },
    ChannelSpec {
        topic: "/snapshot",
        schema_name: "flexloop.Snapshot",
        json_schema: r#"{"type":"object","properties":{"time":{"type":"number"},"step":{"type":"integer"},"robots":{"type":"array"},"objects":{"type":"array"},"contacts":{"type":"array"}}}"#,
    },
    ChannelSpec {
        topic: "/grasp",
        schema_name: "flexloop.GraspSample",
        json_schema: r#"{"type":"object","properties":{"time_s":{"type":"number"},"phase":{"type":"string"},"pull_n":{"type":"number"},"object_x_m":{"type":"number"},"object_y_m":{"type":"number"},"slip_m":{"type":"number"},"lower_contact_n":{"type":"number"},"upper_contact_n":{"type":"number"}}}"#,
    },
    ChannelSpec {
        topic: "/probe",
        schema_name: "flexloop.ProbeReading",
        json_schema: r#"{"type":"object","properties":{"stage_m":{"type":"number"},"force_n":{"type":"number"},"tip":{"type":"array","items":{"type":"number"}},"direction":{"type":"array","items":{"type":"number"}},"point_displacement_m":{"type":"number"}}}"#,
    },
    ChannelSpec {
        topic: "/events",
        schema_name: "flexloop.Event",
        json_schema: r#"{"type":"object","properties":{"kind":{"type":"string"},"time":{"type":"number"}}}"#,
    },
    ChannelSpec {
        topic: "/outcome",
        schema_name: "flexloop.Outcome",
        json_schema: r#"{"type":"object","properties":{"kind":{"type":"string"}}}"#,
    },
];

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
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(256 * 1024))
            .profile("ros2")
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

    fn write(&mut self, topic: &'static str, host_time: f64, rig_time: f64, data: &[u8]) {
        let Some(&(id, seq)) = self.channels.get(topic) else {
            return;
        };
        self.channels.insert(topic, (id, seq.wrapping_add(1)));
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time: ns(host_time),
            publish_time: ns(rig_time),
        };
        self.with_writer(|w| w.write_to_known_channel(&header, data));
    }

    fn write_json<T: Serialize>(&mut self, topic: &'static str, time: f64, value: &T) {
        match serde_json::to_vec(value) {
            Ok(bytes) => self.write(topic, time, time, &bytes),
            Err(e) => self.fail(format!("cannot encode a {topic} message: {e}")),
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
        self.joint_names = info.joints.iter().map(|j| j.name.clone()).collect();
        let scene = info.scene;
        let hash = Sha256::digest(scene.text.as_bytes());
        let hex: String = hash.iter().map(|b| format!("{b:02x}")).collect();
        fn text<T: Serialize + ?Sized>(v: &T) -> String {
            serde_json::to_string(v).unwrap_or_default()
        }
        let meta: BTreeMap<String, String> = [
            ("schema_version", SCHEMA_VERSION.to_string()),
            ("flexloop_version", env!("CARGO_PKG_VERSION").to_string()),
            ("backend", info.backend.to_string()),
            ("clock", text(&info.clock).trim_matches('"').to_string()),
            ("kind", text(&info.kind).trim_matches('"').to_string()),
            ("units", UNITS.to_string()),
            ("control_period_s", info.period.to_string()),
            ("joints", text(&self.joint_names)),
            ("joint_limits", text(&info.joints)),
            ("robots", text(&info.robots)),
            (
                "main_point",
                info.main_point
                    .map_or(String::new(), |p| p.number().to_string()),
            ),
            ("scene_name", scene.name.clone()),
            ("scene_path", scene.path.display().to_string()),
            ("scene_sha256", hex),
            ("scene_text", scene.text.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        self.with_writer(|w| {
            w.write_metadata(&mcap::records::Metadata {
                name: "flexloop".into(),
                metadata: meta,
            })
        });
        let schema = joint_state_schema();
        let mut ids = Vec::new();
        self.with_writer(|w| {
            let js = w.add_schema("sensor_msgs/msg/JointState", "ros2msg", schema.as_bytes())?;
            for topic in ["/joint_states", "/joint_commands"] {
                ids.push((topic, w.add_channel(js, topic, "cdr", &BTreeMap::new())?));
            }
            for c in &JSON_CHANNELS {
                let s = w.add_schema(c.schema_name, "jsonschema", c.json_schema.as_bytes())?;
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
            position: s.joints.iter().map(|j| j.position).collect(),
            velocity: s.joints.iter().map(|j| j.velocity).collect(),
            effort: s.joints.iter().map(|j| j.effort).collect(),
        };
        self.write(
            "/joint_states",
            s.host_time,
            s.rig_time,
            &encode_joint_state(&state),
        );
        let command = JointStateMsg {
            stamp: s.host_time,
            frame_id: String::new(),
            name: self.joint_names.clone(),
            position: t.command.targets.clone(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        self.write(
            "/joint_commands",
            s.host_time,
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
        match serde_json::to_vec(&flags) {
            Ok(bytes) => self.write("/rig_state", s.host_time, s.rig_time, &bytes),
            Err(e) => self.fail(format!("cannot encode /rig_state: {e}")),
        }
        self.maybe_flush(s.host_time);
    }

    fn sample(&mut self, s: &Sample<'_>) {
        if !s.control_points.is_empty() {
            self.write_json(
                "/control_points",
                s.time,
                &ControlPointsMsg {
                    time: s.time,
                    tick: s.tick,
                    robots: s.control_points.to_vec(),
                },
            );
        }
        if let Some(snapshot) = s.snapshot {
            self.write_json("/snapshot", s.time, snapshot);
        }
        if let Some(row) = s.grasp {
            self.write_json("/grasp", s.time, row);
        }
        if let Some(p) = s.probe {
            self.write_json("/probe", s.time, p);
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
        self.write_json("/events", time, e);
        // A failure is the last thing a run says: it reaches the disk at once.
        if matches!(e, Event::Failed { .. }) {
            self.with_writer(|w| w.flush());
        }
    }

    fn finish(&mut self, outcome: &Outcome<'_>) {
        #[derive(Serialize)]
        #[serde(tag = "kind", rename_all = "snake_case")]
        enum OutcomeMsg<'a> {
            Grasp {
                metrics: Option<&'a flexloop_experiment::grasp::GraspMetrics>,
                planned_stiffness: &'a [flexloop_experiment::grasp::PlannedStiffness],
                time_s: f64,
            },
            Probe {
                measured_stiffness: f64,
                analytic_stiffness: Option<f64>,
                beyond_resolution: bool,
                torque_saturated: bool,
                samples: Vec<[f64; 2]>,
            },
            Trial {
                trial: usize,
                max_error_m: f64,
                errors: Vec<Point>,
            },
        }
        let (time, msg) = match outcome {
            Outcome::Grasp(r) => (
                r.time_s,
                OutcomeMsg::Grasp {
                    metrics: r.metrics.as_ref(),
                    planned_stiffness: &r.planned_stiffness,
                    time_s: r.time_s,
                },
            ),
            Outcome::Probe(m) => (
                self.last_time,
                OutcomeMsg::Probe {
                    measured_stiffness: m.measured_stiffness,
                    analytic_stiffness: m.analytic_stiffness,
                    beyond_resolution: m.beyond_resolution,
                    torque_saturated: m.torque_saturated,
                    samples: m.samples.iter().map(|&(d, f)| [d, f]).collect(),
                },
            ),
            Outcome::Trial(t) => (
                self.last_time,
                OutcomeMsg::Trial {
                    trial: t.trial,
                    max_error_m: t.max_error,
                    errors: t.errors.clone(),
                },
            ),
        };
        self.write_json("/outcome", time, &msg);
        self.with_writer(|w| w.flush());
    }
}
