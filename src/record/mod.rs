//! Run logs: a JSON summary and a CSV time series per run, written so that a file is either
//! complete or absent (written to a temporary name, then renamed).

use crate::sim::grasp::{GraspMetrics, GraspRun};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a log could not be written.
#[derive(Debug, Error)]
pub enum RecordError {
    /// A file could not be written.
    #[error("cannot write {path}: {reason}; check that the directory is writable")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// Serialisation failed.
    #[error("cannot encode {path}: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RecordError> {
    let io = |reason| RecordError::Io {
        path: path.to_path_buf(),
        reason,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let tmp = path.with_extension("partial");
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Writes a value as pretty JSON.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), RecordError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| RecordError::Encode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    write_atomically(path, format!("{text}\n").as_bytes())
}

/// The JSON summary of one grasp run.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary<'a> {
    /// Scene name.
    pub scene: &'a str,
    /// Metrics.
    pub metrics: &'a GraspMetrics,
}

/// Writes `DIR/SCENE.json` (metrics) and `DIR/SCENE.csv` (time series).
pub fn write_run(dir: &Path, scene: &str, run: &GraspRun) -> Result<(), RecordError> {
    write_json(
        &dir.join(format!("{scene}.json")),
        &RunSummary {
            scene,
            metrics: &run.metrics,
        },
    )?;
    let mut csv = String::from(
        "time_s,phase,pull_n,object_x_m,object_y_m,slip_m,lower_contact_n,upper_contact_n\n",
    );
    for r in &run.series {
        csv.push_str(&format!(
            "{:.6},{},{:.6},{:.7},{:.7},{:.7},{:.6},{:.6}\n",
            r.time_s,
            r.phase,
            r.pull_n,
            r.object_x_m,
            r.object_y_m,
            r.slip_m,
            r.lower_contact_n,
            r.upper_contact_n
        ));
    }
    write_atomically(&dir.join(format!("{scene}.csv")), csv.as_bytes())
}
