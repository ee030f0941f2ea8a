//! Headless grasp regression runs: every scene of a directory with an `[expect]` section is run,
//! in parallel, and each metric is compared with its expectation.
//!
//! Expectations, per [`Metric`] name: `held = true`, `grasp_margin_n = { value =
//! 2.7, tolerance = 0.27 }`, `slip_m = { max = 0.006 }`, `contact_points = { min = 2 }`.
//! A scene that fails (bad file, blown-up simulation) is reported with its error; the others
//! still run. Results come back in file-name order whatever the number of jobs.

pub mod metric;
pub mod report;
pub mod study;
pub mod summary;
pub mod tables;

use flexloop_experiment::grasp::GraspMetrics;
use flexloop_log::{self as record, RecordError};
use flexloop_run::{run_recorded, RerunSinks};
use flexloop_scene as scene;
pub use metric::{Metric, MetricValue, Unit, UnknownMetric};
use std::path::{Path, PathBuf};
use std::sync::atomic::{self, AtomicUsize};
use std::sync::Mutex;
pub use summary::{
    Check, Distribution, ObjectKind, Ordering, SceneOutcome, StudyRow, Summary, UnknownDistribution,
};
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
    /// `min ≤ got ≤ max`.
    Within {
        /// Least allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// `got` above the same metric of the named scene of the suite.
    Above(String),
    /// `got` below the same metric of the named scene of the suite.
    Below(String),
}

impl std::fmt::Display for Expectation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Expectation::Is(b) => write!(f, "{b}"),
            Expectation::Near { value, tolerance } => write!(f, "{value} ± {tolerance}"),
            Expectation::AtLeast(v) => write!(f, "≥ {v}"),
            Expectation::AtMost(v) => write!(f, "≤ {v}"),
            Expectation::Within { min, max } => write!(f, "{min} … {max}"),
            Expectation::Above(scene) => write!(f, "> {scene}'s"),
            Expectation::Below(scene) => write!(f, "< {scene}'s"),
        }
    }
}

/// What is wrong with an `[expect]` entry.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExpectError {
    /// A key that names no metric.
    #[error("{}: [expect] names {source}", path.display())]
    UnknownMetric {
        /// The scene file.
        path: PathBuf,
        /// The name and the valid ones.
        source: UnknownMetric,
    },
    /// A flag's entry that is not `true` or `false`.
    #[error("{}: [expect] {metric} is a flag: write `{metric} = true` or `{metric} = false`", path.display())]
    FlagForm {
        /// The scene file.
        path: PathBuf,
        /// The metric.
        metric: Metric,
    },
    /// A number's entry in none of the forms.
    #[error("{}: [expect] {metric} is a number ({unit}): write {{ value = X, tolerance = T }}, {{ min = X }}, {{ max = X }}, {{ min = X, max = Y }}, {{ above = \"SCENE\" }} or {{ below = \"SCENE\" }}, or an array of these", path.display(), unit = metric.unit().symbol())]
    NumberForm {
        /// The scene file.
        path: PathBuf,
        /// The metric.
        metric: Metric,
    },
}

/// One `[expect]` value for `metric`, in the forms its kind allows (`None`: none of them).
fn parse_one(metric: Metric, v: &toml::Value) -> Option<Expectation> {
    let scene_name = |t: &toml::Table, k: &str| t.get(k).and_then(|v| v.as_str()).map(String::from);
    let num = |t: &toml::Table, k: &str| -> Option<f64> {
        t.get(k)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
    };
    let t = match (metric.unit(), v) {
        (Unit::Flag, toml::Value::Boolean(b)) => return Some(Expectation::Is(*b)),
        (Unit::Flag, _) => return None,
        (_, toml::Value::Table(t)) => t,
        _ => return None,
    };
    if t.len() == 1 {
        if let Some(s) = scene_name(t, "above") {
            return Some(Expectation::Above(s));
        }
        if let Some(s) = scene_name(t, "below") {
            return Some(Expectation::Below(s));
        }
    }
    match (
        num(t, "value"),
        num(t, "tolerance"),
        num(t, "min"),
        num(t, "max"),
    ) {
        (Some(value), Some(tolerance), None, None) if tolerance >= 0.0 => {
            Some(Expectation::Near { value, tolerance })
        }
        (None, None, Some(min), None) => Some(Expectation::AtLeast(min)),
        (None, None, None, Some(max)) => Some(Expectation::AtMost(max)),
        (None, None, Some(min), Some(max)) if min <= max => Some(Expectation::Within { min, max }),
        _ => None,
    }
}

/// Parses an `[expect]` table (of the scene file `path`, which errors name with the key and the
/// forms the metric allows).
pub fn parse_expectations(
    table: &toml::Table,
    path: &Path,
) -> Result<Vec<(Metric, Expectation)>, ExpectError> {
    let mut out = Vec::new();
    for (key, v) in table {
        let metric: Metric = key.parse().map_err(|source| ExpectError::UnknownMetric {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = || match metric.unit() {
            Unit::Flag => ExpectError::FlagForm {
                path: path.to_path_buf(),
                metric,
            },
            _ => ExpectError::NumberForm {
                path: path.to_path_buf(),
                metric,
            },
        };
        // One expectation, or several for one metric as an array of them.
        let items = match v {
            toml::Value::Array(items) if items.is_empty() => return Err(bad()),
            toml::Value::Array(items) => items.as_slice(),
            _ => std::slice::from_ref(v),
        };
        for item in items {
            out.push((metric, parse_one(metric, item).ok_or_else(bad)?));
        }
    }
    Ok(out)
}

/// What the table says of a metric that is undefined for a run.
const UNDEFINED: &str = "undefined for this run (the object did not slide, there was no squeeze, or a robot touched nothing or touched with an actuator link)";

/// `metric` of a run's `metrics` against the expectation `e` (not a relation to another scene).
fn check(metrics: &GraspMetrics, metric: Metric, e: &Expectation) -> Check {
    let (pass, got) = match metric.read(metrics) {
        None => (false, UNDEFINED.to_string()),
        Some(MetricValue::Bool(g)) => (matches!(e, Expectation::Is(b) if *b == g), g.to_string()),
        Some(MetricValue::Number(g)) => {
            let pass = match e {
                Expectation::Near { value, tolerance } => (g - value).abs() <= *tolerance,
                Expectation::AtLeast(v) => g >= *v,
                Expectation::AtMost(v) => g <= *v,
                Expectation::Within { min, max } => (min..=max).contains(&&g),
                Expectation::Is(_) | Expectation::Above(_) | Expectation::Below(_) => false,
            };
            (pass, format!("{g:.4}"))
        }
    };
    Check {
        metric,
        expected: e.to_string(),
        got,
        pass,
    }
}

/// Runs one scene file and checks it against its expectations; writes its logs to `out` and
/// streams it, as a recording named after the scene, to `rerun`.
fn run_scene(
    path: &Path,
    out: Option<&Path>,
    rerun: Option<&RerunSinks>,
) -> (SceneOutcome, Relations) {
    let stem = path
        .file_stem()
        .map_or("?".into(), |s| s.to_string_lossy().into_owned());
    let fail = |scene: String, error: String| -> (SceneOutcome, Relations) {
        (
            SceneOutcome {
                scene,
                pass: false,
                error: Some(error),
                metrics: None,
                checks: Vec::new(),
                picture_error: None,
                stream_error: None,
                planned_stiffness: Vec::new(),
                pull: Vec::new(),
            },
            Vec::new(),
        )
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
        Some(Err(e)) => return fail(scene.name, e.to_string()),
        None => Vec::new(),
    };
    let (run, stream_error) = match run_recorded(&scene, grasp, out, rerun) {
        Ok((run, e)) => (run, e.map(|e| e.to_string())),
        Err(e) => return fail(scene.name, format!("{}: {e}", path.display())),
    };
    let Some(metrics) = run.metrics.clone() else {
        return fail(
            scene.name,
            format!("{}: the simulated rig observed nothing", path.display()),
        );
    };
    let mut picture_error = None;
    if let Some(dir) = out {
        if let Err(e) = record::write_run(dir, &scene.name, &run) {
            return fail(scene.name, e.to_string());
        }
        if let Some(snapshot) = &run.hold_snapshot {
            let png = dir.join(format!("{}.png", scene.name));
            let mut frame = flexloop_viz::Frame::at_hold(
                snapshot,
                &scene.mechanism,
                &metrics.contacts,
                grasp.protocol.contact_threshold,
            );
            frame.caption = Some(flexloop_viz::Caption {
                title: scene.name.clone(),
                time_s: Some(snapshot.time),
            });
            picture_error = draw_picture(&frame, &png).err();
        }
    }
    let (relations, expectations): (Vec<_>, Vec<_>) = expectations
        .into_iter()
        .partition(|(_, e)| matches!(e, Expectation::Above(_) | Expectation::Below(_)));
    let checks: Vec<Check> = expectations
        .iter()
        .map(|(metric, e)| check(&metrics, *metric, e))
        .collect();
    let error = (!metrics.held).then(|| {
        format!(
            "{}: the grasp did not hold: at the end of the hold {} of the robots touched the object",
            path.display(),
            ["neither", "one", "both"][metrics.touching.min(2)]
        )
    });
    let outcome = SceneOutcome {
        scene: scene.name,
        pass: error.is_none() && checks.iter().all(|c| c.pass),
        error,
        pull: run
            .series
            .iter()
            .filter(|r| r.phase == flexloop_experiment::Phase::Pull)
            .map(|r| (r.time_s, r.pull_n, r.slip_m))
            .collect(),
        planned_stiffness: run.planned_stiffness,
        metrics: Some(metrics),
        checks,
        picture_error,
        stream_error,
    };
    (outcome, relations)
}

/// Checks the expectations that compare a scene's metric with another scene's of the suite
/// (`{ above = "SCENE" }`, `{ below = "SCENE" }`), once every scene has run.
fn check_relations(scenes: &mut [SceneOutcome], relations: &[Relations]) {
    let number = |o: &SceneOutcome, metric: Metric| -> Result<f64, String> {
        let m = o
            .metrics
            .as_ref()
            .ok_or_else(|| format!("{} did not run", o.scene))?;
        match metric.read(m) {
            Some(MetricValue::Number(v)) => Ok(v),
            _ => Err(format!("{metric} is not a number for {}", o.scene)),
        }
    };
    for (i, relations) in relations.iter().enumerate() {
        for &(metric, ref e) in relations {
            let (scene, above) = match e {
                Expectation::Above(s) => (s.as_str(), true),
                Expectation::Below(s) => (s.as_str(), false),
                _ => continue,
            };
            let mine = number(&scenes[i], metric);
            let other = scenes
                .iter()
                .find(|o| o.scene == scene)
                .ok_or_else(|| {
                    format!("{scene} is not in this suite; run the suite over the directory that holds both scenes")
                })
                .and_then(|o| number(o, metric));
            let (pass, got) = match (mine, other) {
                (Ok(a), Ok(b)) => (
                    if above { a > b } else { a < b },
                    format!("{a:.4} vs {b:.4}"),
                ),
                (Err(e), _) | (_, Err(e)) => (false, e),
            };
            scenes[i].checks.push(Check {
                metric,
                expected: e.to_string(),
                got,
                pass,
            });
            scenes[i].pass &= pass;
        }
    }
}

/// A scene's `[expect]` entries that compare with another scene (metric, expectation).
type Relations = Vec<(Metric, Expectation)>;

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

/// `work(item)` for every item on `jobs` threads, each taking the next item as it finishes one;
/// the results in the items' order.
pub(crate) fn in_parallel<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    work: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(items.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, atomic::Ordering::SeqCst);
                let Some(item) = items.get(i) else { break };
                let r = work(item);
                results.lock().expect("no thread panicked holding the lock")[i] = Some(r);
            });
        }
    });
    results
        .into_inner()
        .expect("no thread panicked holding the lock")
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

/// Runs every scene of `files` on `jobs` threads; `progress` is called as each finishes (before
/// the expectations that compare scenes with each other are checked, which the summary holds).
/// Writes `out/summary.json` (and each run's logs) when `out` is given; streams every scene, one
/// recording each, to `rerun` when given.
pub fn run_suite(
    files: &[PathBuf],
    out: Option<&Path>,
    jobs: usize,
    rerun: Option<&RerunSinks>,
    progress: &(dyn Fn(&SceneOutcome) + Sync),
) -> Result<Summary, RegressError> {
    let (mut scenes, relations): (Vec<SceneOutcome>, Vec<Relations>) =
        in_parallel(files, jobs, |file| {
            let (outcome, relations) = run_scene(file, out, rerun);
            progress(&outcome);
            (outcome, relations)
        })
        .into_iter()
        .unzip();
    check_relations(&mut scenes, &relations);
    let summary = Summary { scenes };
    if let Some(dir) = out {
        record::write_json(&dir.join("summary.json"), &summary)?;
        record::write_atomically(
            &dir.join("report.html"),
            report::report_html(&summary).as_bytes(),
        )?;
    }
    Ok(summary)
}

/// The picture of a run's hold, `PICTURE_WIDTH` × `PICTURE_HEIGHT` pixels, as a PNG.
#[cfg(feature = "render")]
fn draw_picture(frame: &flexloop_viz::Frame, png: &Path) -> Result<(), String> {
    flexloop_viz::Renderer::new()
        .and_then(|r| r.render(frame, PICTURE_WIDTH, PICTURE_HEIGHT))
        .and_then(|img| img.save_png(png))
        .map_err(|e| e.to_string())
}

/// Built without the `render` feature there is no renderer: the run's picture is not drawn, and
/// the summary says why.
#[cfg(not(feature = "render"))]
fn draw_picture(_: &flexloop_viz::Frame, png: &Path) -> Result<(), String> {
    Err(format!(
        "{} not drawn: flexloop was built without the `render` feature (wgpu); build with `--features render`",
        png.display()
    ))
}

/// The size of a run's picture in the suite's output, pixels.
#[cfg(feature = "render")]
const PICTURE_WIDTH: u32 = 800;
/// See [`PICTURE_WIDTH`].
#[cfg(feature = "render")]
const PICTURE_HEIGHT: u32 = 600;

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<(Metric, Expectation)>, ExpectError> {
        let table: toml::Table = text.parse().expect("valid TOML");
        parse_expectations(&table, Path::new("scenes/x.toml"))
    }

    #[test]
    fn an_unknown_metric_is_refused_with_the_file_and_every_metric() {
        let e = parse("grasp_margin = { min = 1 }").unwrap_err().to_string();
        assert!(e.starts_with("scenes/x.toml: [expect] names unknown metric `grasp_margin`"));
        for m in Metric::ALL {
            assert!(e.contains(m.name()), "{e}");
        }
    }

    #[test]
    fn a_flag_takes_true_or_false_and_a_number_takes_the_numeric_forms() {
        assert_eq!(
            parse("held = true").unwrap(),
            vec![(Metric::Held, Expectation::Is(true))]
        );
        for bad in [
            "held = { min = 1 }",
            "held = { above = \"s\" }",
            "margin_capped = 0",
        ] {
            let e = parse(bad).unwrap_err();
            assert!(matches!(e, ExpectError::FlagForm { .. }), "{bad}: {e}");
            assert!(e.to_string().contains("= true` or `"), "{e}");
        }
        let e = parse("slip_m = true").unwrap_err().to_string();
        assert!(
            e.contains("slip_m is a number (m)") && e.contains("{ max = X }"),
            "{e}"
        );
        assert_eq!(
            parse("contact_points = { min = 2, max = 6 }").unwrap(),
            vec![(
                Metric::ContactPoints,
                Expectation::Within { min: 2.0, max: 6.0 }
            )]
        );
    }
}
