//! Reading run logs back: the metadata checked (schema version, units), every channel decoded,
//! a truncated file read up to where it was cut (with the reason kept as a warning), and the
//! channels exported as CSV tables.

use super::cdr::{decode_joint_state, JointStateMsg};
use super::files::{write_csv, RecordError};
use super::log::{ControlPointsMsg, OutcomeMsg, RigStateMsg, SCHEMA_VERSION, UNITS};
use super::meta::{MetadataError, RunMetadata, METADATA_NAME};
use flexloop_experiment::{Event, ProbeReading, SeriesRow};
use flexloop_rig::Snapshot;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// What is wrong with a run log.
#[derive(Debug, Error)]
pub enum LogReadError {
    /// The file could not be read.
    #[error("{path}: cannot read the run log: {reason}; check the path")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// Compressed chunks, and this build reads none.
    #[error("{path}: its chunks are compressed with {compression}, and this flexloop was built without the `compression` feature; build it with `--features compression` (a default feature)")]
    Compressed {
        /// The file.
        path: PathBuf,
        /// The chunks' compression.
        compression: String,
    },
    /// Not an MCAP file, or cut before anything could be read.
    #[error("{path}: not a readable MCAP run log: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader said.
        reason: String,
    },
    /// The `flexloop` metadata record is missing.
    #[error("{path}: no `flexloop` metadata record: not a flexloop run log (or cut before it)")]
    NoMetadata {
        /// The file.
        path: PathBuf,
    },
    /// A schema version this reader does not read.
    #[error("{path}: run log schema version {found}, but this flexloop reads versions {OLDEST_READ_VERSION} to {SCHEMA_VERSION}; convert it or use the flexloop that wrote it")]
    Version {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: String,
    },
    /// Other units.
    #[error("{path}: the log's units are `{found}`, expected `{UNITS}`")]
    Units {
        /// The file.
        path: PathBuf,
        /// The units found.
        found: String,
    },
    /// A metadata entry that is missing or cannot be read.
    #[error("{path}: the `flexloop` metadata record's {source}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The entry and what is wrong with it.
        source: MetadataError,
    },
    /// A message that cannot be decoded.
    #[error("{path}: channel {topic}, message {index}: {reason}")]
    Message {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// The message's index on its channel, from 0.
        index: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The oldest schema version the reader reads: the messages of versions 1 and 2 are version 3's
/// (version 1's schema records differ, hand-written and without `/rig_state`'s `pull` and
/// `twist`; versions 1 and 2 put the rig's time in some publish times and the host's in
/// `/joint_commands`' stamps, which [`Stamped`] keeps as written).
pub const OLDEST_READ_VERSION: u32 = 1;

/// A joint-state or command message with its two times, as the file has them.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped<T> {
    /// The log time: the host's clock, s.
    pub log_time: f64,
    /// The publish time, s: the host's clock, the log time, from version 3; in versions 1 and
    /// 2 the rig's clock on `/joint_states` (its `header.stamp`) and the host's on
    /// `/joint_commands`.
    pub publish_time: f64,
    /// The message.
    pub message: T,
}

/// A run log, read back.
#[derive(Debug, Clone)]
pub struct RunLog {
    /// The file.
    pub path: PathBuf,
    /// The `flexloop` metadata record; `None` for a ROS 2 bag read as a log
    /// ([`read_bag`](crate::compare::read_bag)), which has none.
    pub metadata: Option<RunMetadata>,
    /// The joints' names, in the order of every joint message (the metadata's, or the scene's
    /// for a bag).
    pub joints: Vec<String>,
    /// `/joint_states`.
    pub states: Vec<Stamped<JointStateMsg>>,
    /// `/joint_commands`.
    pub commands: Vec<Stamped<JointStateMsg>>,
    /// `/rig_state`.
    pub rig_state: Vec<RigStateMsg>,
    /// `/control_points`.
    pub control_points: Vec<ControlPointsMsg>,
    /// `/snapshot`.
    pub snapshots: Vec<Snapshot>,
    /// `/grasp`.
    pub grasp: Vec<SeriesRow>,
    /// `/probe`.
    pub probe: Vec<ProbeReading>,
    /// `/events`.
    pub events: Vec<Event>,
    /// `/outcome`: how the run ended (`None` for a run cut off before it ended).
    pub outcome: Option<OutcomeMsg>,
    /// Why reading stopped before the file's end, if it did (a run cut off).
    pub truncated: Option<String>,
}

impl RunLog {
    /// A log of `path` with nothing in it yet.
    pub fn empty(path: &Path) -> Self {
        RunLog {
            path: path.to_path_buf(),
            metadata: None,
            joints: Vec::new(),
            states: Vec::new(),
            commands: Vec::new(),
            rig_state: Vec::new(),
            control_points: Vec::new(),
            snapshots: Vec::new(),
            grasp: Vec::new(),
            probe: Vec::new(),
            events: Vec::new(),
            outcome: None,
            truncated: None,
        }
    }
}

/// Reads a run log, checking its version and units.
pub fn read_log(path: &Path) -> Result<RunLog, LogReadError> {
    let buf = std::fs::read(path).map_err(|reason| LogReadError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    let not_mcap = |reason: String| LogReadError::NotMcap {
        path: path.to_path_buf(),
        reason,
    };
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let records = mcap::read::ChunkFlattener::new_with_options(&buf, options)
        .map_err(|e| not_mcap(e.to_string()))?;
    let mut log = RunLog::empty(path);
    let mut flexloop_record: Option<BTreeMap<String, String>> = None;
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut counts: HashMap<u16, usize> = HashMap::new();
    let mut seen_any = false;
    let mut ended = false;
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(mcap::McapError::UnsupportedCompression(compression)) => {
                return Err(LogReadError::Compressed {
                    path: path.to_path_buf(),
                    compression,
                })
            }
            Err(e) => {
                if !seen_any {
                    return Err(not_mcap(e.to_string()));
                }
                log.truncated = Some(e.to_string());
                break;
            }
        };
        seen_any = true;
        use mcap::records::Record;
        match record {
            Record::Metadata(m) if m.name == METADATA_NAME => flexloop_record = Some(m.metadata),
            Record::DataEnd(_) | Record::Footer(_) => ended = true,
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let topic = topics.get(&header.channel_id).cloned().unwrap_or_default();
                let index = *counts
                    .entry(header.channel_id)
                    .and_modify(|c| *c += 1)
                    .or_insert(0);
                let bad = |reason: String| LogReadError::Message {
                    path: path.to_path_buf(),
                    topic: topic.clone(),
                    index,
                    reason,
                };
                let times = (
                    header.log_time as f64 * 1e-9,
                    header.publish_time as f64 * 1e-9,
                );
                decode(&mut log, &topic, times, &data).map_err(bad)?;
            }
            _ => {}
        }
    }
    if !seen_any {
        return Err(not_mcap("the file holds no MCAP record".into()));
    }
    if !ended && log.truncated.is_none() {
        log.truncated = Some("the file ends without MCAP's data end and footer".into());
    }
    let Some(version) = flexloop_record
        .as_ref()
        .and_then(|r| r.get("schema_version"))
    else {
        return Err(LogReadError::NoMetadata {
            path: path.to_path_buf(),
        });
    };
    let readable = version
        .parse::<u32>()
        .is_ok_and(|v| (OLDEST_READ_VERSION..=SCHEMA_VERSION).contains(&v));
    if !readable {
        return Err(LogReadError::Version {
            path: path.to_path_buf(),
            found: version.clone(),
        });
    }
    let record = flexloop_record.unwrap_or_default();
    let units = record.get("units").map_or("", String::as_str);
    if units != UNITS {
        return Err(LogReadError::Units {
            path: path.to_path_buf(),
            found: units.to_string(),
        });
    }
    let metadata = RunMetadata::from_record(&record).map_err(|source| LogReadError::Metadata {
        path: path.to_path_buf(),
        source,
    })?;
    log.joints = metadata.joints.clone();
    log.metadata = Some(metadata);
    Ok(log)
}

fn json<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| e.to_string())
}

fn decode(log: &mut RunLog, topic: &str, times: (f64, f64), data: &[u8]) -> Result<(), String> {
    let stamped = |message| Stamped {
        log_time: times.0,
        publish_time: times.1,
        message,
    };
    match topic {
        "/joint_states" => log.states.push(stamped(
            decode_joint_state(data).map_err(|e| e.to_string())?,
        )),
        "/joint_commands" => log.commands.push(stamped(
            decode_joint_state(data).map_err(|e| e.to_string())?,
        )),
        "/rig_state" => log.rig_state.push(json(data)?),
        "/control_points" => log.control_points.push(json(data)?),
        "/snapshot" => log.snapshots.push(json(data)?),
        "/grasp" => log.grasp.push(json(data)?),
        "/probe" => log.probe.push(json(data)?),
        "/events" => log.events.push(json(data)?),
        "/outcome" => log.outcome = Some(json(data)?),
        // Channels of later versions or other tools are left alone.
        _ => {}
    }
    Ok(())
}

/// One joint at one tick: a row of `joints.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct JointRow<'a> {
    /// The reading's sequence number.
    pub seq: u64,
    /// Host time, s.
    pub host_time_s: f64,
    /// Rig time, s.
    pub rig_time_s: f64,
    /// Phase.
    pub phase: &'static str,
    /// Joint name.
    pub joint: &'a str,
    /// Commanded target, rad (empty where the message lacks it).
    pub command_rad: Option<f64>,
    /// Encoder position, rad.
    pub position_rad: Option<f64>,
    /// Velocity, rad/s.
    pub velocity_rad_s: Option<f64>,
    /// Effort, N·m.
    pub effort_nm: Option<f64>,
    /// At its torque limit.
    pub saturated: bool,
    /// Fault, empty if none.
    pub fault: String,
}

/// One control point at one sample: a row of `control_points.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct PointRow {
    /// Time, s.
    pub time_s: f64,
    /// Robot, from 0.
    pub robot: usize,
    /// Control point, from 1.
    pub point: usize,
    /// Position, m.
    pub x_m: f64,
    /// Position, m.
    pub y_m: f64,
}

/// One event: a row of `events.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct EventRow {
    /// Time, s.
    pub time_s: f64,
    /// Kind.
    pub kind: &'static str,
    /// The phase, joint or error it concerns.
    pub detail: String,
}

/// A probe reading as a flat row of `probe.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeRow {
    /// Stage, m.
    pub stage_m: f64,
    /// Force, N.
    pub force_n: f64,
    /// Tip, m.
    pub tip_x_m: f64,
    /// Tip, m.
    pub tip_y_m: f64,
    /// The point's displacement along the push, m.
    pub point_displacement_m: f64,
}

/// Writes the log's channels as CSV tables in `dir`: `joints.csv` (one row per joint per tick:
/// command, position, velocity, effort, flags), `control_points.csv`, `grasp.csv`, `probe.csv`
/// and `events.csv` (those with rows). Returns the files written.
pub fn export_csv(log: &RunLog, dir: &Path) -> Result<Vec<PathBuf>, RecordError> {
    let mut written = Vec::new();
    let ticks = log
        .states
        .len()
        .min(log.commands.len())
        .min(log.rig_state.len());
    let mut joints = Vec::with_capacity(ticks * log.joints.len());
    for ((s, c), f) in log
        .states
        .iter()
        .zip(&log.commands)
        .zip(&log.rig_state)
        .take(ticks)
    {
        for (k, name) in log.joints.iter().enumerate() {
            let at = |v: &[f64]| v.get(k).copied();
            joints.push(JointRow {
                seq: f.seq,
                host_time_s: f.host_time,
                rig_time_s: f.rig_time,
                phase: f.phase.name(),
                joint: name,
                command_rad: at(&c.message.position),
                position_rad: at(&s.message.position),
                velocity_rad_s: at(&s.message.velocity),
                effort_nm: at(&s.message.effort),
                saturated: f.saturated.get(k).copied().unwrap_or(false),
                fault: f
                    .fault
                    .get(k)
                    .copied()
                    .flatten()
                    .map_or(String::new(), |x| x.to_string()),
            });
        }
    }
    let mut put = |name: &str, write: &dyn Fn(&Path) -> Result<(), RecordError>| {
        let path = dir.join(name);
        write(&path)?;
        written.push(path);
        Ok::<(), RecordError>(())
    };
    put("joints.csv", &|p| write_csv(p, &joints))?;
    let points: Vec<PointRow> = log
        .control_points
        .iter()
        .flat_map(|m| {
            m.robots.iter().enumerate().flat_map(move |(robot, pts)| {
                pts.iter().enumerate().map(move |(k, p)| PointRow {
                    time_s: m.time,
                    robot,
                    point: k + 1,
                    x_m: p.x,
                    y_m: p.y,
                })
            })
        })
        .collect();
    if !points.is_empty() {
        put("control_points.csv", &|p| write_csv(p, &points))?;
    }
    if !log.grasp.is_empty() {
        put("grasp.csv", &|p| write_csv(p, &log.grasp))?;
    }
    if !log.probe.is_empty() {
        let rows: Vec<ProbeRow> = log
            .probe
            .iter()
            .map(|r| ProbeRow {
                stage_m: r.stage_m,
                force_n: r.force_n,
                tip_x_m: r.tip.x,
                tip_y_m: r.tip.y,
                point_displacement_m: r.point_displacement_m,
            })
            .collect();
        put("probe.csv", &|p| write_csv(p, &rows))?;
    }
    let events: Vec<EventRow> = log
        .events
        .iter()
        .map(|e| match e {
            Event::Phase { time, phase } => EventRow {
                time_s: *time,
                kind: "phase",
                detail: phase.name().into(),
            },
            Event::Saturation { time, joint } => EventRow {
                time_s: *time,
                kind: "saturation",
                detail: joint.clone(),
            },
            Event::Fault { time, joint, fault } => EventRow {
                time_s: *time,
                kind: "fault",
                detail: format!("{joint}: {fault}"),
            },
            Event::Skipped {
                time,
                phase,
                missing,
            } => EventRow {
                time_s: *time,
                kind: "skipped",
                detail: format!("{phase}: no {missing}"),
            },
            Event::Failed { time, error } => EventRow {
                time_s: *time,
                kind: "failed",
                detail: error.clone(),
            },
        })
        .collect();
    if !events.is_empty() {
        put("events.csv", &|p| write_csv(p, &events))?;
    }
    Ok(written)
}
