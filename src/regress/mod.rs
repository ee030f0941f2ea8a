//! Headless grasp regression runs: every scene of a directory with an `[expect]` section is run,
//! in parallel, and each metric is compared with its expectation.
//!
//! Expectations, per metric name of [`GraspMetrics`]: `held = true`, `grasp_margin_n = { value =
//! 2.7, tolerance = 0.27 }`, `slip_m = { max = 0.006 }`, `contact_points = { min = 2 }`.
//! A scene that fails (bad file, blown-up simulation) is reported with its error; the others
//! still run. Results come back in file-name order whatever the number of jobs.

use crate::record::{self, RecordError};
use crate::scene;
use crate::sim::grasp::{run_grasp, GraspMetrics};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use thiserror::Error;

/// Why a suite could not run at all.
#[derive(Debug, Error)]
pub enum RegressError {
    /// The directory could not be read.
    #[error("cannot read the scene directory {path}: {reason}")]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// No scene has an `[expect]` section.
    #[error("no scene in {0} has an [expect] section; add one to the scenes to regress")]
    Empty(PathBuf),
    /// The summary could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// One expectation.
#[derive(Debug, Clone, PartialEq)]
pub enum Expectation {
    /// A boolean metric must equal this.
    Is(bool),
    /// `|got − value| ≤ tolerance`.
    Near {
        /// Expected value.
        value: f64,
        /// Allowed deviation.
        tolerance: f64,
    },
    /// `got ≥ min`.
    AtLeast(f64),
    /// `got ≤ max`.
    AtMost(f64),
}

impl std::fmt::Display for Expectation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Expectation::Is(b) => write!(f, "{b}"),
            Expectation::Near { value, tolerance } => write!(f, "{value} ± {tolerance}"),
            Expectation::AtLeast(v) => write!(f, "≥ {v}"),
            Expectation::AtMost(v) => write!(f, "≤ {v}"),
        }
    }
}

const METRICS: [&str; 8] = [
    "held",
    "grasp_margin_n",
    "margin_capped",
    "slip_m",
    "squeeze_force_n",
    "penetration_m",
    "compression_m",
    "contact_points",
];

enum Value {
    Bool(bool),
    Number(f64),
}

fn metric(m: &GraspMetrics, name: &str) -> Option<Value> {
    Some(match name {
        "held" => Value::Bool(m.held),
        "margin_capped" => Value::Bool(m.margin_capped),
        "grasp_margin_n" => Value::Number(m.grasp_margin_n),
        "slip_m" => Value::Number(m.slip_m),
        "squeeze_force_n" => Value::Number(m.squeeze_force_n),
        "penetration_m" => Value::Number(m.penetration_m),
        "compression_m" => Value::Number(m.compression_m),
        "contact_points" => Value::Number(m.contact_points as f64),
        _ => return None,
    })
}

/// Parses an `[expect]` table; errors name the file and the key.
pub fn parse_expectations(
    table: &toml::Table,
    path: &Path,
) -> Result<Vec<(String, Expectation)>, String> {
    let mut out = Vec::new();
    for (key, v) in table {
        if !METRICS.contains(&key.as_str()) {
            return Err(format!(
                "{}: [expect] names unknown metric `{key}`; the metrics are {}",
                path.display(),
                METRICS.join(", ")
            ));
        }
        let bad = || {
            format!("{}: [expect] {key}: write `true`/`false`, {{ value = X, tolerance = T }}, {{ min = X }} or {{ max = X }}", path.display())
        };
        let num = |t: &toml::Table, k: &str| -> Option<f64> {
            t.get(k)
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        };
        let e = match v {
            toml::Value::Boolean(b) => Expectation::Is(*b),
            toml::Value::Table(t) => match (
                num(t, "value"),
                num(t, "tolerance"),
                num(t, "min"),
                num(t, "max"),
            ) {
                (Some(value), Some(tolerance), None, None) if tolerance >= 0.0 => {
                    Expectation::Near { value, tolerance }
                }
                (None, None, Some(min), None) => Expectation::AtLeast(min),
                (None, None, None, Some(max)) => Expectation::AtMost(max),
                _ => return Err(bad()),
            },
            _ => return Err(bad()),
        };
        out.push((key.clone(), e));
    }
    Ok(out)
}

/// One metric's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// Metric name.
    pub metric: String,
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
    pub planned_stiffness: Vec<crate::sim::grasp::PlannedStiffness>,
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

/// Runs one scene file and checks it against its expectations; writes its logs to `out` and
/// streams it, as a recording named after the scene, to `rerun`.
pub fn run_scene(
    path: &Path,
    out: Option<&Path>,
    rerun: Option<&crate::viz::RerunSinks>,
) -> SceneOutcome {
    let stem = path
        .file_stem()
        .map_or("?".into(), |s| s.to_string_lossy().into_owned());
    let fail = |scene: String, error: String| SceneOutcome {
        scene,
        pass: false,
        error: Some(error),
        metrics: None,
        checks: Vec::new(),
        picture_error: None,
        stream_error: None,
        planned_stiffness: Vec::new(),
        pull: Vec::new(),
    };
    let scene = match scene::load(path) {
        Ok(s) => s,
        Err(e) => return fail(stem, e.to_string()),
    };
    let Some(grasp) = scene.grasp.as_ref() else {
        return fail(
            scene.name,
            format!(
                "{}: the scene has no [grasp] section to run",
                path.display()
            ),
        );
    };
    let expectations = match scene.expect.as_ref().map(|t| parse_expectations(t, path)) {
        Some(Ok(e)) => e,
        Some(Err(e)) => return fail(scene.name, e),
        None => Vec::new(),
    };
    let ran = match rerun.map(|sinks| sinks.recording(&scene.name)) {
        None => run_grasp(&scene, grasp).map(|run| (run, None)),
        Some(Ok(stream)) => {
            let stream = stream.with_main_point(grasp.main_point);
            crate::viz::stream::run_grasp_streamed(&scene, grasp, &stream)
                .map(|(run, failed)| (run, failed.map(|e| e.to_string())))
        }
        Some(Err(e)) => run_grasp(&scene, grasp).map(|run| (run, Some(e.to_string()))),
    };
    let (run, stream_error) = match ran {
        Ok(r) => r,
        Err(e) => return fail(scene.name, format!("{}: {e}", path.display())),
    };
    let mut picture_error = None;
    if let Some(dir) = out {
        if let Err(e) = record::write_run(dir, &scene.name, &run) {
            return fail(scene.name, e.to_string());
        }
        let png = dir.join(format!("{}.png", scene.name));
        let drawn = crate::viz::Renderer::new()
            .and_then(|r| r.render(&run.hold_frame, 800, 600))
            .and_then(|img| img.save_png(&png));
        picture_error = drawn.err().map(|e| e.to_string());
    }
    let checks: Vec<Check> = expectations
        .iter()
        .map(|(name, e)| {
            let got = metric(&run.metrics, name).expect("validated metric name");
            let (pass, text) = match (&got, e) {
                (Value::Bool(g), Expectation::Is(b)) => (g == b, g.to_string()),
                (Value::Number(g), Expectation::Near { value, tolerance }) => {
                    ((g - value).abs() <= *tolerance, format!("{g:.4}"))
                }
                (Value::Number(g), Expectation::AtLeast(v)) => (g >= v, format!("{g:.4}")),
                (Value::Number(g), Expectation::AtMost(v)) => (g <= v, format!("{g:.4}")),
                (Value::Bool(g), _) => (false, g.to_string()),
                (Value::Number(g), Expectation::Is(_)) => (false, format!("{g:.4}")),
            };
            Check {
                metric: name.clone(),
                expected: e.to_string(),
                got: text,
                pass,
            }
        })
        .collect();
    let error = (!run.metrics.held).then(|| {
        format!(
            "{}: the grasp did not hold: at the end of the hold {} of the robots touched the object",
            path.display(),
            ["neither", "one", "both"][run.metrics.touching.min(2)]
        )
    });
    SceneOutcome {
        scene: scene.name,
        pass: error.is_none() && checks.iter().all(|c| c.pass),
        error,
        pull: run
            .series
            .iter()
            .filter(|r| r.phase == "pull")
            .map(|r| (r.time_s, r.pull_n, r.slip_m))
            .collect(),
        planned_stiffness: run.planned_stiffness,
        metrics: Some(run.metrics),
        checks,
        picture_error,
        stream_error,
    }
}

/// The scene files of `dir` that have an `[expect]` section, sorted by file name.
pub fn discover(dir: &Path) -> Result<Vec<PathBuf>, RegressError> {
    let entries = std::fs::read_dir(dir).map_err(|reason| RegressError::Dir {
        path: dir.to_path_buf(),
        reason,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| {
            std::fs::read_to_string(p)
                .map(|t| t.lines().any(|l| l.trim() == "[expect]"))
                .unwrap_or(false)
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(RegressError::Empty(dir.to_path_buf()));
    }
    Ok(files)
}

/// Runs every scene of `files` on `jobs` threads; `progress` is called as each finishes.
/// Writes `out/summary.json` (and each run's logs) when `out` is given; streams every scene, one
/// recording each, to `rerun` when given.
pub fn run_suite(
    files: &[PathBuf],
    out: Option<&Path>,
    jobs: usize,
    rerun: Option<&crate::viz::RerunSinks>,
    progress: &(dyn Fn(&SceneOutcome) + Sync),
) -> Result<Summary, RegressError> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<SceneOutcome>>> = Mutex::new(vec![None; files.len()]);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(files.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= files.len() {
                    break;
                }
                let outcome = run_scene(&files[i], out, rerun);
                progress(&outcome);
                results.lock().expect("no thread panicked holding the lock")[i] = Some(outcome);
            });
        }
    });
    let summary = Summary {
        scenes: results
            .into_inner()
            .expect("no thread panicked holding the lock")
            .into_iter()
            .map(|o| o.expect("every scene ran"))
            .collect(),
    };
    if let Some(dir) = out {
        record::write_json(&dir.join("summary.json"), &summary)?;
        record::write_atomically(
            &dir.join("report.html"),
            crate::viz::report::report_html(&summary).as_bytes(),
        )?;
    }
    Ok(summary)
}
