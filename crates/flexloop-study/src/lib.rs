//! Studies a lab runs before it builds: over many plans or simulated grasps of one scene, which
//! stiffness distributions the mechanism can reach (the atlas), which link lengths, spring rates
//! and rest angles reach a wanted one (the design search), and how a grasp's margin spreads over
//! friction, materials, placement and tolerances (robustness).
//!
//! A study is a list of runs, each a pure function of its index and the study file (seeded by
//! index where it draws numbers), and a report made from every run's row in index order. So a
//! study shards by run index ([`Shard`]): each shard writes its rows to a file headed by the
//! shard count and a hash of the study, a merge checks that every shard is there once and makes
//! the report from the rows — the same bytes as the unsharded run, which is itself one shard
//! merged.

pub mod atlas;
pub mod design;
mod file;
mod output;
pub mod robustness;
mod section;
mod shard;

pub use file::{RunDice, StudyFile, StudyKind};
pub use output::{write_report, ReportFiles};
pub use shard::{
    merge, read_shard, run_shard, shard_file_name, Shard, ShardFromEnv, ShardHeader, ShardOutcome,
    ShardRows,
};

use std::path::PathBuf;
use thiserror::Error;

/// One run's result: a JSON object (the row of the study's table).
pub type Row = serde_json::Value;

/// A study, ready to run: how many runs it has, each run, and the report of all rows.
pub trait Study: Sync {
    /// The number of runs.
    fn runs(&self) -> usize;
    /// Runs number `index` (`0..runs()`): the same row for the same study file and index.
    fn run(&self, index: usize) -> Result<Row, StudyError>;
    /// The report made from every run's row, in index order; its JSON holds the rows as
    /// `rows`.
    fn report(&self, rows: &[Row]) -> Result<StudyReport, StudyError>;
}

/// What a study reports: its tables and statement (Markdown), its JSON, its figures and any
/// files it makes (the design search's scene).
#[derive(Debug, Clone, PartialEq)]
pub struct StudyReport {
    /// The report's title.
    pub title: String,
    /// The tables and the statement, Markdown (no heading: [`write_report`] adds it).
    pub markdown: String,
    /// The study's result as JSON, written to `DIR/<kind>.json`.
    pub json: serde_json::Value,
    /// Figures, each written to `DIR/<file>`.
    pub figures: Vec<Figure>,
    /// Other files the study makes, `(file name, text)`, written to `DIR/<file name>`.
    pub files: Vec<(String, String)>,
}

/// A figure of a report: an SVG plot and its caption.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name, ending `.svg`.
    pub file: String,
    /// What it shows.
    pub caption: String,
    /// The SVG text.
    pub svg: String,
}

/// Why a study could not be read, run or merged.
#[derive(Debug, Error)]
pub enum StudyError {
    /// The study file could not be read.
    #[error("cannot read study file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The study file is not a valid study.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong and the fix.
        message: String,
    },
    /// The study's scene could not be loaded.
    #[error("study {study}: {source}")]
    Scene {
        /// The study file.
        study: PathBuf,
        /// Why the scene failed.
        source: flexloop_scene::SceneError,
    },
    /// A run failed in a way that is not a row (a row records a failed plan or grasp itself).
    #[error("run {index}: {message}")]
    Run {
        /// The run's index.
        index: usize,
        /// What failed.
        message: String,
    },
    /// The shard or the result could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A shard file is corrupt, of another study, or the shards do not add up.
    #[error("{path}: {message}")]
    Shard {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong and the fix.
        message: String,
    },
    /// The shard asked for (or read from the environment) is not one.
    #[error("{0}")]
    ShardSpec(String),
}

/// Loads the study file at `path` and builds its study.
pub fn load(path: &std::path::Path) -> Result<(StudyFile, Box<dyn Study>), StudyError> {
    let file = StudyFile::load(path)?;
    let study = file.build()?;
    Ok((file, study))
}
