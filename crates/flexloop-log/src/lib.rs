//! Records of runs: the MCAP run log (one schema for model, simulated and hardware runs), its
//! reader and CSV export, the summaries of runs and suites, and files written whole.

pub mod cdr;
pub mod compare;
mod files;
pub mod log;
pub mod meta;
pub mod read;
pub mod results;

pub use files::{write_atomically, write_csv, write_json, RecordError};
pub use log::{
    JsonChannel, JsonMessage, LogWriteError, OutcomeMsg, RunLogWriter, JSON_CHANNELS,
    SCHEMA_VERSION, UNITS,
};
pub use meta::{LoggedScene, MetadataError, RunMetadata};
pub use read::{export_csv, read_log, LogReadError, RunLog, OLDEST_READ_VERSION};

use flexloop_experiment::grasp::{GraspMetrics, GraspRun};
use serde::Serialize;
use std::path::Path;

/// The JSON summary of one grasp run (`SCENE.json`).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary<'a> {
    /// Scene name.
    pub scene: &'a str,
    /// Metrics.
    pub metrics: Option<&'a GraspMetrics>,
}

/// Writes `DIR/SCENE.json` (metrics) and `DIR/SCENE.csv` (the time series).
pub fn write_run(dir: &Path, scene: &str, run: &GraspRun) -> Result<(), RecordError> {
    write_json(
        &dir.join(format!("{scene}.json")),
        &RunSummary {
            scene,
            metrics: run.metrics.as_ref(),
        },
    )?;
    write_csv(&dir.join(format!("{scene}.csv")), &run.series)
}
