//! The summaries of runs: one scene's outcome in a regression suite and the suite's summary
//! (`summary.json`), as the report and the regression gate read them.

use crate::metric::Metric;
use flexloop_experiment::grasp::{GraspMetrics, PlannedStiffness};
use serde::Serialize;

/// One metric's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// The metric (its name in `summary.json`).
    pub metric: Metric,
    /// The expectation, as text.
    pub expected: String,
    /// What the run measured, as text.
    pub got: String,
    /// Whether it meets the expectation.
    pub pass: bool,
}

/// One scene's outcome (an entry of `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SceneOutcome {
    /// Scene name (the file stem if the file could not be read).
    pub scene: String,
    /// Whether every expectation was met.
    pub pass: bool,
    /// Why the scene could not be run, if it could not.
    pub error: Option<String>,
    /// The metrics, if it ran.
    pub metrics: Option<GraspMetrics>,
    /// Per metric.
    pub checks: Vec<Check>,
    /// Why the picture at the hold could not be drawn, if it could not (the checks stand).
    pub picture_error: Option<String>,
    /// Why streaming the run to Rerun failed, if it did (the checks stand).
    pub stream_error: Option<String>,
    /// The grasp plan's stiffness targets and planned values.
    pub planned_stiffness: Vec<PlannedStiffness>,
    /// `(time s, pull N, slip m)` during the pull, for the report.
    #[serde(skip)]
    pub pull: Vec<(f64, f64, f64)>,
}

/// The suite's summary (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Per scene, in file-name order.
    pub scenes: Vec<SceneOutcome>,
}

impl Summary {
    /// Whether every scene passed.
    pub fn all_pass(&self) -> bool {
        self.scenes.iter().all(|s| s.pass)
    }
}

/// One grasp scene under one disturbance (a row of the disturbance study).
#[derive(Debug, Clone, Serialize)]
pub struct StudyRow {
    /// The scene.
    pub scene: String,
    /// The object (`sponge`, `octagon`).
    pub object: String,
    /// The stiffness distribution both robots planned for.
    pub distribution: String,
    /// The disturbance (see `regress::study::Disturbance`).
    pub disturbance: String,
    /// The object's size in spring-link lengths: the octagon's face, the sponge's side.
    pub size_in_links: f64,
    /// Why the run could not be made, if it could not.
    pub error: Option<String>,
    /// The metrics, if it ran.
    pub metrics: Option<flexloop_experiment::grasp::GraspMetrics>,
}

/// For one object and disturbance: which distribution bore more, and whether that is the
/// paper's finding.
#[derive(Debug, Clone, Serialize)]
pub struct Ordering {
    /// The object.
    pub object: String,
    /// The disturbance.
    pub disturbance: String,
    /// `(distribution, margin N)` for each distribution that ran, in scene order.
    pub margins: Vec<(String, f64)>,
    /// The distribution with the larger margin.
    pub better: String,
    /// The distribution the paper finds holds this object better.
    pub paper: String,
}

impl Ordering {
    /// Whether the simulation orders the distributions as the paper does.
    pub fn agrees(&self) -> bool {
        self.better == self.paper
    }
}
