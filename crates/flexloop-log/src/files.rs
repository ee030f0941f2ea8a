//! Whole files written so that each is either complete or absent (written to a temporary
//! name, then renamed): JSON summaries, CSV tables, reports.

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

/// Writes rows as CSV (the header from the rows' field names).
pub fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<(), RecordError> {
    let encode = |e: csv::Error| RecordError::Encode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(encode)?;
    }
    let bytes = w.into_inner().map_err(|e| encode(e.into_error().into()))?;
    write_atomically(path, &bytes)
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
