//! The run log's `flexloop` metadata record as a type: the writer builds the record from a
//! [`RunMetadata`] and the reader returns one, so the keys and their forms are written down once.
//!
//! An MCAP metadata record is a map of strings; each field is one key, numbers as Rust prints
//! them, the enums by their `snake_case` names, lists as JSON (`docs/run-log.md` lists the keys).

use super::log::{SCHEMA_VERSION, UNITS};
use flexloop_experiment::{RunInfo, RunKind};
use flexloop_model::mechanism::ControlPointId;
use flexloop_rig::{Backend, ClockKind, JointInfo};
use serde::de::DeserializeOwned;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::PathBuf;
use thiserror::Error;

/// The name of the metadata record.
pub const METADATA_NAME: &str = "flexloop";

/// A key of the metadata record that is missing or cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("`{key}` {problem}")]
pub struct MetadataError {
    /// The key.
    pub key: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

/// The scene a run was made in, as the log keeps it.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedScene {
    /// Its name.
    pub name: String,
    /// The file it was read from.
    pub path: PathBuf,
    /// The SHA-256 of its text, lower-case hex.
    pub sha256: String,
    /// Its whole text.
    pub text: String,
}

/// The `flexloop` metadata record of a run log.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetadata {
    /// The log's schema version.
    pub schema_version: u32,
    /// The version of the flexloop that wrote it.
    pub flexloop_version: String,
    /// The experiment.
    pub kind: RunKind,
    /// What stood behind the rig port.
    pub backend: Backend,
    /// The clock of the log's times.
    pub clock: ClockKind,
    /// The control period, s.
    pub control_period_s: f64,
    /// The joints' names, in the order of every joint message.
    pub joints: Vec<String>,
    /// The joints with their limits.
    pub joint_limits: Vec<JointInfo>,
    /// The robots' names, in the joints' order.
    pub robots: Vec<String>,
    /// The main control point, where the experiment holds one (its number in the log, from 1).
    pub main_point: Option<ControlPointId>,
    /// The scene.
    pub scene: LoggedScene,
}

/// The name a unit-variant enum of the metadata is logged as (`sim`, `monotonic`, `grasp`).
pub fn name_of<T: Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        other => unreachable!("a unit variant serialises to its name, not {other:?}"),
    }
}

fn json_of<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("names and numbers serialise")
}

impl RunMetadata {
    /// The metadata of a run this flexloop writes, from what the run's recorders learn at its
    /// start.
    pub fn of_run(info: &RunInfo<'_>) -> RunMetadata {
        let scene = info.scene;
        let hash = Sha256::digest(scene.text.as_bytes());
        RunMetadata {
            schema_version: SCHEMA_VERSION,
            flexloop_version: env!("CARGO_PKG_VERSION").to_string(),
            kind: info.kind,
            backend: info.backend,
            clock: info.clock,
            control_period_s: info.period,
            joints: info.joints.iter().map(|j| j.name.clone()).collect(),
            joint_limits: info.joints.to_vec(),
            robots: info.robots.to_vec(),
            main_point: info.main_point,
            scene: LoggedScene {
                name: scene.name.clone(),
                path: scene.path.clone(),
                sha256: hash.iter().map(|b| format!("{b:02x}")).collect(),
                text: scene.text.clone(),
            },
        }
    }

    /// The metadata record's entries.
    pub fn to_record(&self) -> BTreeMap<String, String> {
        [
            ("schema_version", self.schema_version.to_string()),
            ("flexloop_version", self.flexloop_version.clone()),
            ("backend", name_of(&self.backend)),
            ("clock", name_of(&self.clock)),
            ("kind", name_of(&self.kind)),
            ("units", UNITS.to_string()),
            ("control_period_s", self.control_period_s.to_string()),
            ("joints", json_of(&self.joints)),
            ("joint_limits", json_of(&self.joint_limits)),
            ("robots", json_of(&self.robots)),
            (
                "main_point",
                self.main_point
                    .map_or(String::new(), |p| p.number().to_string()),
            ),
            ("scene_name", self.scene.name.clone()),
            ("scene_path", self.scene.path.display().to_string()),
            ("scene_sha256", self.scene.sha256.clone()),
            ("scene_text", self.scene.text.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// Reads the record's entries (a version's and the units' checks are the reader's, before
    /// this: [`read_log`](crate::read_log)). Every key is required; `main_point` may be empty.
    pub fn from_record(record: &BTreeMap<String, String>) -> Result<RunMetadata, MetadataError> {
        let get = |key: &'static str| {
            record.get(key).map(String::as_str).ok_or(MetadataError {
                key,
                problem: "is missing".into(),
            })
        };
        let bad = |key: &'static str, value: &str, what: &str| MetadataError {
            key,
            problem: format!("is `{}`, not {what}", shorten(value)),
        };
        let number = |key: &'static str| -> Result<f64, MetadataError> {
            let v = get(key)?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
                .ok_or_else(|| bad(key, v, "a positive number"))
        };
        fn named<T: DeserializeOwned>(
            key: &'static str,
            value: &str,
            names: &str,
        ) -> Result<T, MetadataError> {
            serde_json::from_value(serde_json::Value::String(value.into())).map_err(|_| {
                MetadataError {
                    key,
                    problem: format!("is `{}`, not one of {names}", shorten(value)),
                }
            })
        }
        fn listed<T: DeserializeOwned>(key: &'static str, value: &str) -> Result<T, MetadataError> {
            serde_json::from_str(value).map_err(|e| MetadataError {
                key,
                problem: format!("is not the JSON list it should be: {e}"),
            })
        }
        let version = get("schema_version")?;
        let main_point = match get("main_point")? {
            "" => None,
            v => Some(
                v.parse::<ControlPointId>()
                    .map_err(|_| bad("main_point", v, "empty or a point counted from 1"))?,
            ),
        };
        Ok(RunMetadata {
            schema_version: version
                .parse()
                .map_err(|_| bad("schema_version", version, "a whole number"))?,
            flexloop_version: get("flexloop_version")?.to_string(),
            kind: named("kind", get("kind")?, "grasp, probe, learning, replay")?,
            backend: named("backend", get("backend")?, "model, sim, rig")?,
            clock: named("clock", get("clock")?, "simulation, monotonic")?,
            control_period_s: number("control_period_s")?,
            joints: listed("joints", get("joints")?)?,
            joint_limits: listed("joint_limits", get("joint_limits")?)?,
            robots: listed("robots", get("robots")?)?,
            main_point,
            scene: LoggedScene {
                name: get("scene_name")?.to_string(),
                path: PathBuf::from(get("scene_path")?),
                sha256: get("scene_sha256")?.to_string(),
                text: get("scene_text")?.to_string(),
            },
        })
    }
}

/// A value as an error quotes it: its first 40 characters.
fn shorten(value: &str) -> String {
    match value.char_indices().nth(40) {
        Some((i, _)) => format!("{}…", &value[..i]),
        None => value.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RunMetadata {
        RunMetadata {
            schema_version: SCHEMA_VERSION,
            flexloop_version: "0.1.0".into(),
            kind: RunKind::Probe,
            backend: Backend::Sim,
            clock: ClockKind::Simulation,
            control_period_s: 0.00025,
            joints: vec!["L1".into(), "R1".into()],
            joint_limits: vec![JointInfo {
                name: "L1".into(),
                min: -1.5,
                max: 1.5,
                torque_limit: 0.6,
                speed_limit: 6.0,
                resolution: 1e-4,
            }],
            robots: vec!["robot0".into()],
            main_point: ControlPointId::new(3),
            scene: LoggedScene {
                name: "paper-10r".into(),
                path: "scenes/paper-10r.toml".into(),
                sha256: "ab".repeat(32),
                text: "[scene]\nname = \"paper-10r\"\n".into(),
            },
        }
    }

    #[test]
    fn the_record_reads_back_as_written() {
        let m = sample();
        let record = m.to_record();
        assert_eq!(record["kind"], "probe");
        assert_eq!(record["backend"], "sim");
        assert_eq!(record["clock"], "simulation");
        assert_eq!(record["main_point"], "3");
        assert_eq!(record["units"], UNITS);
        assert_eq!(RunMetadata::from_record(&record), Ok(m.clone()));
        let none = RunMetadata {
            main_point: None,
            ..m
        };
        let record = none.to_record();
        assert_eq!(record["main_point"], "");
        assert_eq!(RunMetadata::from_record(&record), Ok(none));
    }

    #[test]
    fn a_missing_or_bad_key_is_named() {
        let record = sample().to_record();
        let with = |key: &str, value: Option<&str>| {
            let mut r = record.clone();
            match value {
                Some(v) => r.insert(key.into(), v.into()),
                None => r.remove(key),
            };
            RunMetadata::from_record(&r).unwrap_err().to_string()
        };
        assert_eq!(with("clock", None), "`clock` is missing");
        assert_eq!(
            with("backend", Some("ros")),
            "`backend` is `ros`, not one of model, sim, rig"
        );
        assert_eq!(
            with("control_period_s", Some("-1")),
            "`control_period_s` is `-1`, not a positive number"
        );
        assert_eq!(
            with("main_point", Some("0")),
            "`main_point` is `0`, not empty or a point counted from 1"
        );
        assert!(with("joints", Some("[1, 2")).starts_with("`joints` is not the JSON list"));
        let long = "x".repeat(100);
        assert_eq!(
            with("kind", Some(&long)),
            format!(
                "`kind` is `{}…`, not one of grasp, probe, learning, replay",
                "x".repeat(40)
            )
        );
    }
}
