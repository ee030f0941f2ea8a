//! Headless grasp regression runs: every scene of a directory with an `[expect]` section is run,
//! in parallel, and each metric is compared with its expectation.
//!
//! Expectations, per metric name of [`GraspMetrics`]: `held = true`, `grasp_margin_n = { value =
//! 2.7, tolerance = 0.27 }`, `slip_m = { max = 0.006 }`, `contact_points = { min = 2 }`.
//! A scene that fails (bad file, blown-up simulation) is reported with its error; the others
//! still run. Results come back in file-name order whatever the number of jobs.

pub mod study;

use crate::experiment::grasp::{run_grasp, GraspMetrics, GraspPlan};
use crate::experiment::{Recorder, Recorders};
use crate::record::{self, RecordError, RunLogWriter};
pub use crate::record::{Check, SceneOutcome, Summary};
use crate::scene;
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

const METRICS: [&str; 14] = [
    "held",
    "grasp_margin_n",
    "margin_capped",
    "slip_m",
    "squeeze_force_n",
    "slip_normal_n",
    "normal_resistance_n",
    "coulomb_ratio",
    "margin_over_squeeze",
    "penetration_m",
    "compression_m",
    "contact_points",
    "centre_deflection_ratio",
    "centre_stiffness_ratio",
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
        "slip_normal_n" => Value::Number(m.slip_normal_n),
        "normal_resistance_n" => Value::Number(m.normal_resistance_n),
        "coulomb_ratio" => Value::Number(m.coulomb_ratio()?),
        "margin_over_squeeze" => Value::Number(m.margin_over_squeeze()?),
        "penetration_m" => Value::Number(m.penetration_m),
        "compression_m" => Value::Number(m.compression_m),
        "contact_points" => Value::Number(m.contact_points as f64),
        "centre_deflection_ratio" => Value::Number(m.centre_deflection_ratio()?),
        "centre_stiffness_ratio" => Value::Number(m.centre_stiffness_ratio()?),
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
            format!("{}: [expect] {key}: write `true`/`false`, {{ value = X, tolerance = T }}, {{ min = X }}, {{ max = X }}, {{ min = X, max = Y }}, {{ above = \"SCENE\" }} or {{ below = \"SCENE\" }}, or an array of these", path.display())
        };
        let scene_name =
            |t: &toml::Table, k: &str| t.get(k).and_then(|v| v.as_str()).map(String::from);
        let num = |t: &toml::Table, k: &str| -> Option<f64> {
            t.get(k)
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        };
        let one = |v: &toml::Value| -> Result<Expectation, String> {
            Ok(match v {
                toml::Value::Boolean(b) => Expectation::Is(*b),
                toml::Value::Table(t) if t.len() == 1 && scene_name(t, "above").is_some() => {
                    Expectation::Above(scene_name(t, "above").expect("checked"))
                }
                toml::Value::Table(t) if t.len() == 1 && scene_name(t, "below").is_some() => {
                    Expectation::Below(scene_name(t, "below").expect("checked"))
                }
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
                    (None, None, Some(min), Some(max)) if min <= max => {
                        Expectation::Within { min, max }
                    }
                    _ => return Err(bad()),
                },
                _ => return Err(bad()),
            })
        };
        // One expectation, or several for one metric as an array of them.
        match v {
            toml::Value::Array(items) if !items.is_empty() => {
                for item in items {
                    out.push((key.clone(), one(item)?));
                }
            }
            _ => out.push((key.clone(), one(v)?)),
        }
    }
    Ok(out)
}

/// Why a simulated run could not be made.
#[derive(Debug, Error)]
pub enum RunError {
    /// Planning or running the experiment failed.
    #[error(transparent)]
    Experiment(#[from] crate::experiment::ExperimentError),
    /// The simulated world could not be built or run.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The run log could not be written.
    #[error(transparent)]
    Log(#[from] record::LogWriteError),
}

/// Plans a grasp scene, builds its simulated world with both robots at the start and runs the
/// grasp through the rig port at the scene's control rate, recording to `rec`.
pub fn simulate_grasp(
    scene: &scene::Scene,
    grasp: &scene::GraspSpec,
    rec: &mut dyn Recorder,
) -> Result<crate::experiment::grasp::GraspRun, RunError> {
    let plan = GraspPlan::new(scene, grasp)?;
    let world = crate::sim::build_grasp_world(scene, grasp, &plan.q_start)?;
    let mut rig =
        crate::sim::SimRig::new(world, &crate::sim::GRASP_ROBOTS, 1.0 / scene.control_rate)?;
    Ok(run_grasp(scene, grasp, &plan, &mut rig, rec)?)
}

/// How fast a grasp scene simulates: the grasp is planned (timed apart), then its world built
/// and the whole protocol (approach, close, hold, disturbances) run through the rig port with
/// nothing recorded; steps are the run's simulated time over the scene's step.
pub fn grasp_speed(
    scene: &scene::Scene,
    grasp: &scene::GraspSpec,
) -> Result<crate::sim::SpeedReport, RunError> {
    let start = std::time::Instant::now();
    let plan = GraspPlan::new(scene, grasp)?;
    let planning = start.elapsed().as_secs_f64();
    let start = std::time::Instant::now();
    let world = crate::sim::build_grasp_world(scene, grasp, &plan.q_start)?;
    let mut rig =
        crate::sim::SimRig::new(world, &crate::sim::GRASP_ROBOTS, 1.0 / scene.control_rate)?;
    let run = run_grasp(
        scene,
        grasp,
        &plan,
        &mut rig,
        &mut crate::experiment::NoRecorder,
    )?;
    let dt = scene.simulation.timestep;
    let steps = (run.time_s / dt).round() as u64;
    let mut report =
        crate::sim::SpeedReport::from_wall_time(steps, dt, start.elapsed().as_secs_f64());
    report.planning_s = Some(planning);
    Ok(report)
}

/// Builds one robot of the scene's mechanism driven by `drive`, at rest holding `q`, in the
/// scene's simulated world, and runs the force-gauge probe of control point `point` (0-based)
/// along `direction` through the rig port at the scene's control rate, recording to `rec`.
pub fn simulate_probe(
    scene: &scene::Scene,
    drive: &crate::mechanism::DriveModel,
    q: &[f64],
    point: usize,
    direction: crate::mechanism::Point,
    settings: &crate::experiment::probe::ProbeSettings,
    rec: &mut dyn Recorder,
) -> Result<crate::experiment::probe::ProbeMeasurement, RunError> {
    let mut sim = crate::sim::Simulation::new(scene.simulation);
    sim.add_robot(
        &scene.mechanism,
        drive,
        crate::mechanism::Placement::default(),
        q,
    )?;
    let mut rig = crate::sim::SimRig::new(sim, &["robot0"], 1.0 / scene.control_rate)?;
    let req = crate::experiment::probe::ProbeRequest {
        mechanism: &scene.mechanism,
        q,
        robot: 0,
        point,
        direction,
    };
    Ok(crate::experiment::probe::run_probe(
        scene, &req, settings, &mut rig, rec,
    )?)
}

/// Runs `run` with the run log `out/NAME.mcap` (when `out` is given) and a Rerun recording
/// `NAME` (when `rerun` is given) as its recorders. Returns what `run` returned and the stream's
/// error, if any: a failed stream loses nothing of the run, and the log is closed (readable)
/// whatever happened.
pub fn with_recorders<T>(
    name: &str,
    mechanism: &crate::mechanism::Mechanism,
    out: Option<&Path>,
    rerun: Option<&crate::viz::RerunSinks>,
    run: impl FnOnce(&mut dyn Recorder) -> Result<T, RunError>,
) -> Result<(T, Option<crate::viz::VizError>), RunError> {
    let mut log = match out {
        Some(dir) => Some(RunLogWriter::create(&dir.join(format!("{name}.mcap")))?),
        None => None,
    };
    let mut stream_error = None;
    let mut stream = match rerun.map(|sinks| sinks.recording(name)) {
        Some(Ok(s)) => Some(crate::viz::RerunRecorder::new(s, mechanism.clone())),
        Some(Err(e)) => {
            stream_error = Some(e);
            None
        }
        None => None,
    };
    let mut recorders: Vec<&mut dyn Recorder> = Vec::new();
    if let Some(l) = log.as_mut() {
        recorders.push(l);
    }
    if let Some(s) = stream.as_mut() {
        recorders.push(s);
    }
    let ran = run(&mut Recorders(recorders));
    let closed = log.map(RunLogWriter::close);
    if let Some(s) = stream {
        if let Err(e) = s.close() {
            stream_error.get_or_insert(e);
        }
    }
    let value = ran?;
    if let Some(Err(e)) = closed {
        return Err(e.into());
    }
    Ok((value, stream_error))
}

/// A grasp scene's simulated run with its run log (`out/SCENE.mcap`, when `out` is given) and
/// its Rerun recording (when `rerun` is given) as recorders.
pub fn run_recorded(
    scene: &scene::Scene,
    grasp: &scene::GraspSpec,
    out: Option<&Path>,
    rerun: Option<&crate::viz::RerunSinks>,
) -> Result<
    (
        crate::experiment::grasp::GraspRun,
        Option<crate::viz::VizError>,
    ),
    RunError,
> {
    with_recorders(&scene.name, &scene.mechanism, out, rerun, |rec| {
        simulate_grasp(scene, grasp, rec)
    })
}

/// The world of a scene for the rig emulator, as a rig at its home pose: a grasp scene's two
/// robots at the start of its planned grasp, or the scene's `[[robots]]`.
pub fn emulated_world(scene: &scene::Scene) -> Result<crate::sim::SimRig, RunError> {
    match &scene.grasp {
        Some(grasp) => {
            let plan = GraspPlan::new(scene, grasp)?;
            let world = crate::sim::build_grasp_world(scene, grasp, &plan.q_start)?;
            Ok(crate::sim::emulator::emulated_rig(
                world,
                &crate::sim::GRASP_ROBOTS,
            )?)
        }
        None => {
            let world = crate::sim::Simulation::from_scene(scene)?;
            let names: Vec<&str> = scene.robots.iter().map(|r| r.name.as_str()).collect();
            Ok(crate::sim::emulator::emulated_rig(world, &names)?)
        }
    }
}

/// Why a log cannot be played back.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// The log's joints are not the scene's.
    #[error("{log}: its joints ({log_joints}) are not the scene's ({scene_joints}); replay it with the scene it was run with")]
    Joints {
        /// The log.
        log: PathBuf,
        /// Its joints.
        log_joints: String,
        /// The scene's.
        scene_joints: String,
    },
    /// The log has no control period.
    #[error("{0}: the log's metadata has no control_period_s")]
    NoPeriod(PathBuf),
    /// Building or running the replay.
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Plays a run log's commands (and pulls) back in the scene's simulation, at the log's control
/// period, from the log's first command; writes the replay's own log to `out/NAME.mcap`.
pub fn replay_log(
    log: &record::RunLog,
    scene: &scene::Scene,
    out: Option<&Path>,
    name: &str,
) -> Result<crate::experiment::replay::ReplayRun, ReplayError> {
    use crate::experiment::replay::{replay, RecordedTick};
    let period: f64 = log
        .meta("control_period_s")
        .and_then(|p| p.parse().ok())
        .ok_or_else(|| ReplayError::NoPeriod(log.path.clone()))?;
    let names: Vec<String> = match &scene.grasp {
        Some(_) => crate::sim::GRASP_ROBOTS.map(String::from).to_vec(),
        None => scene.robots.iter().map(|r| r.name.clone()).collect(),
    };
    let joints = crate::rig::joints_of(&scene.mechanism, &scene.drive, &names);
    let scene_joints: Vec<String> = joints.iter().map(|j| j.name.clone()).collect();
    if log.joints != scene_joints {
        return Err(ReplayError::Joints {
            log: log.path.clone(),
            log_joints: log.joints.join(", "),
            scene_joints: scene_joints.join(", "),
        });
    }
    let ticks: Vec<RecordedTick> = log
        .commands
        .iter()
        .zip(&log.rig_state)
        .map(|(c, f)| RecordedTick {
            command: crate::rig::JointCommand::positions(c.message.position.clone()),
            pull: f.pull,
            twist: f.twist,
            phase: f.phase,
        })
        .collect();
    let first = ticks
        .first()
        .map(|t| t.command.targets.clone())
        .unwrap_or_default();
    let per_robot = scene.mechanism.actuated_joint_count();
    let world = match &scene.grasp {
        Some(grasp) => {
            crate::sim::build_grasp_world(scene, grasp, &first[..per_robot.min(first.len())])
                .map_err(RunError::from)?
        }
        None => {
            let mut sim = crate::sim::Simulation::new(scene.simulation);
            for (r, robot) in scene.robots.iter().enumerate() {
                let q = first
                    .get(r * per_robot..(r + 1) * per_robot)
                    .unwrap_or(&robot.q);
                sim.add_robot(&scene.mechanism, &scene.drive, robot.placement, q)
                    .map_err(RunError::from)?;
            }
            sim
        }
    };
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut rig = crate::sim::SimRig::new(world, &refs, period).map_err(RunError::from)?;
    let sample = scene
        .grasp
        .as_ref()
        .map_or(0.01, |g| g.protocol.sample_period);
    let (run, _) = with_recorders(name, &scene.mechanism, out, None, |rec| {
        Ok(replay(scene, &names, &ticks, sample, &mut rig, rec)?)
    })?;
    Ok(run)
}

/// Runs one scene file and checks it against its expectations; writes its logs to `out` and
/// streams it, as a recording named after the scene, to `rerun`.
fn run_scene(
    path: &Path,
    out: Option<&Path>,
    rerun: Option<&crate::viz::RerunSinks>,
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
        Some(Err(e)) => return fail(scene.name, e),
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
            let mut frame = crate::viz::Frame::at_hold(
                snapshot,
                &scene.mechanism,
                &metrics.contacts,
                grasp.protocol.contact_threshold,
            );
            frame.caption = Some(crate::viz::Caption {
                title: scene.name.clone(),
                time_s: Some(snapshot.time),
            });
            let drawn = crate::viz::Renderer::new()
                .and_then(|r| r.render(&frame, 800, 600))
                .and_then(|img| img.save_png(&png));
            picture_error = drawn.err().map(|e| e.to_string());
        }
    }
    let (relations, expectations): (Vec<_>, Vec<_>) = expectations
        .into_iter()
        .partition(|(_, e)| matches!(e, Expectation::Above(_) | Expectation::Below(_)));
    let checks: Vec<Check> = expectations
        .iter()
        .map(|(name, e)| {
            let Some(got) = metric(&metrics, name) else {
                return Check {
                    metric: name.clone(),
                    expected: e.to_string(),
                    got:
                        "undefined for this run (the object did not slide, there was no squeeze, or a robot touched nothing or touched with an actuator link)"
                            .into(),
                    pass: false,
                };
            };
            let (pass, text) = match (&got, e) {
                (Value::Bool(g), Expectation::Is(b)) => (g == b, g.to_string()),
                (Value::Number(g), Expectation::Near { value, tolerance }) => {
                    ((g - value).abs() <= *tolerance, format!("{g:.4}"))
                }
                (Value::Number(g), Expectation::AtLeast(v)) => (g >= v, format!("{g:.4}")),
                (Value::Number(g), Expectation::AtMost(v)) => (g <= v, format!("{g:.4}")),
                (Value::Number(g), Expectation::Within { min, max }) => {
                    ((min..=max).contains(&g), format!("{g:.4}"))
                }
                (Value::Bool(g), _) => (false, g.to_string()),
                (Value::Number(g), _) => (false, format!("{g:.4}")),
            };
            Check {
                metric: name.clone(),
                expected: e.to_string(),
                got: text,
                pass,
            }
        })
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
            .filter(|r| r.phase == crate::experiment::Phase::Pull)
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
    let number = |o: &SceneOutcome, name: &str| -> Result<f64, String> {
        let m = o
            .metrics
            .as_ref()
            .ok_or_else(|| format!("{} did not run", o.scene))?;
        match metric(m, name) {
            Some(Value::Number(v)) => Ok(v),
            _ => Err(format!("{name} is not a number for {}", o.scene)),
        }
    };
    for (i, relations) in relations.iter().enumerate() {
        for (name, e) in relations {
            let (scene, above) = match e {
                Expectation::Above(s) => (s.as_str(), true),
                Expectation::Below(s) => (s.as_str(), false),
                _ => continue,
            };
            let mine = number(&scenes[i], name);
            let other = scenes
                .iter()
                .find(|o| o.scene == scene)
                .ok_or_else(|| {
                    format!("{scene} is not in this suite; run the suite over the directory that holds both scenes")
                })
                .and_then(|o| number(o, name));
            let (pass, got) = match (mine, other) {
                (Ok(a), Ok(b)) => (
                    if above { a > b } else { a < b },
                    format!("{a:.4} vs {b:.4}"),
                ),
                (Err(e), _) | (_, Err(e)) => (false, e),
            };
            scenes[i].checks.push(Check {
                metric: name.clone(),
                expected: e.to_string(),
                got,
                pass,
            });
            scenes[i].pass &= pass;
        }
    }
}

/// A scene's `[expect]` entries that compare with another scene (metric, expectation).
type Relations = Vec<(String, Expectation)>;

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
                let i = next.fetch_add(1, Ordering::SeqCst);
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
    rerun: Option<&crate::viz::RerunSinks>,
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
            crate::viz::report::report_html(&summary).as_bytes(),
        )?;
    }
    Ok(summary)
}
