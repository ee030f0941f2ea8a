//! The glue of a simulated run: plan an experiment from a scene, build its simulated (or
//! emulated) world, and run it through the rig port with its recorders (the run log and, with
//! the `rerun` feature, a Rerun stream). The CLI, the regression suite and the studies all run
//! experiments through these functions, so the plan → world → rig sequence is written once.

pub mod modes;

use flexloop_experiment::grasp::{run_grasp, GraspPlan};
#[cfg(not(feature = "rerun"))]
use flexloop_experiment::NoRecorder;
use flexloop_experiment::{Recorder, Recorders};
use flexloop_log::{self as record, RunLogWriter};
use flexloop_scene as scene;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Where a run's Rerun stream goes (the viewer, a `.rrd` file).
#[cfg(feature = "rerun")]
pub use flexloop_viz::RerunSinks;

/// Where a run's Rerun stream would go: built without the `rerun` feature this type has no
/// value, so no stream can be asked for (the CLI refuses `--rerun` and names the feature).
#[cfg(not(feature = "rerun"))]
#[derive(Debug)]
pub enum RerunSinks {}

/// Why a simulated run could not be made.
#[derive(Debug, Error)]
pub enum RunError {
    /// Planning or running the experiment failed.
    #[error(transparent)]
    Experiment(#[from] flexloop_experiment::ExperimentError),
    /// The simulated world could not be built or run.
    #[error(transparent)]
    Sim(#[from] flexloop_sim::SimError),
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
) -> Result<flexloop_experiment::grasp::GraspRun, RunError> {
    simulate_grasp_as_built((scene, grasp), (scene, grasp), rec)
}

/// As [`simulate_grasp`], with the world built from `built` (a scene and grasp as made: other
/// spring rates, servo gains, friction, object or placement) while the plan and the protocol
/// are those of `nominal`, as a lab's controller knows the robot: the robustness study's run.
pub fn simulate_grasp_as_built(
    nominal: (&scene::Scene, &scene::GraspSpec),
    built: (&scene::Scene, &scene::GraspSpec),
    rec: &mut dyn Recorder,
) -> Result<flexloop_experiment::grasp::GraspRun, RunError> {
    let (scene, grasp) = nominal;
    let plan = GraspPlan::new(scene, grasp)?;
    let world = flexloop_sim::build_grasp_world(built.0, built.1, &plan.q_start)?;
    let mut rig =
        flexloop_sim::SimRig::new(world, &flexloop_sim::GRASP_ROBOTS, 1.0 / scene.control_rate)?;
    Ok(run_grasp(scene, grasp, &plan, &mut rig, rec)?)
}

/// How fast a grasp scene simulates: the grasp is planned (timed apart), then its world built
/// and the whole protocol (approach, close, hold, disturbances) run through the rig port with
/// nothing recorded; steps are the run's simulated time over the scene's step.
pub fn grasp_speed(
    scene: &scene::Scene,
    grasp: &scene::GraspSpec,
) -> Result<flexloop_sim::SpeedReport, RunError> {
    let start = std::time::Instant::now();
    let plan = GraspPlan::new(scene, grasp)?;
    let planning = start.elapsed().as_secs_f64();
    let start = std::time::Instant::now();
    let world = flexloop_sim::build_grasp_world(scene, grasp, &plan.q_start)?;
    let mut rig =
        flexloop_sim::SimRig::new(world, &flexloop_sim::GRASP_ROBOTS, 1.0 / scene.control_rate)?;
    let run = run_grasp(
        scene,
        grasp,
        &plan,
        &mut rig,
        &mut flexloop_experiment::NoRecorder,
    )?;
    let dt = scene.simulation.timestep;
    let steps = (run.time_s / dt).round() as u64;
    let mut report =
        flexloop_sim::SpeedReport::from_wall_time(steps, dt, start.elapsed().as_secs_f64());
    report.planning_s = Some(planning);
    Ok(report)
}

/// Builds one robot of the scene's mechanism driven by `drive`, at rest holding `q`, in the
/// scene's simulated world, and runs the force-gauge probe of control point `point`
/// along `direction` through the rig port at the scene's control rate, recording to `rec`.
pub fn simulate_probe(
    scene: &scene::Scene,
    drive: &flexloop_model::mechanism::DriveModel,
    q: &[f64],
    point: flexloop_model::mechanism::ControlPointId,
    direction: flexloop_model::mechanism::Point,
    settings: &flexloop_experiment::probe::ProbeSettings,
    rec: &mut dyn Recorder,
) -> Result<flexloop_experiment::probe::ProbeMeasurement, RunError> {
    let mut sim = flexloop_sim::Simulation::new(scene.simulation);
    sim.add_robot(
        &scene.mechanism,
        drive,
        flexloop_model::mechanism::Placement::default(),
        q,
    )?;
    let mut rig = flexloop_sim::SimRig::new(sim, &["robot0"], 1.0 / scene.control_rate)?;
    let req = flexloop_experiment::probe::ProbeRequest {
        mechanism: &scene.mechanism,
        q,
        robot: 0,
        point,
        direction,
    };
    Ok(flexloop_experiment::probe::run_probe(
        scene, &req, settings, &mut rig, rec,
    )?)
}

/// Runs `run` with the run log `out/NAME.mcap` (when `out` is given) and a Rerun recording
/// `NAME` (when `rerun` is given) as its recorders. Returns what `run` returned and the stream's
/// error, if any: a failed stream loses nothing of the run, and the log is closed (readable)
/// whatever happened.
pub fn with_recorders<T>(
    name: &str,
    mechanism: &flexloop_model::mechanism::Mechanism,
    out: Option<&Path>,
    rerun: Option<&RerunSinks>,
    run: impl FnOnce(&mut dyn Recorder) -> Result<T, RunError>,
) -> Result<(T, Option<flexloop_viz::VizError>), RunError> {
    let mut log = match out {
        Some(dir) => Some(RunLogWriter::create(&dir.join(format!("{name}.mcap")))?),
        None => None,
    };
    let (mut stream, mut stream_error) = open_stream(name, mechanism, rerun);
    let mut recorders: Vec<&mut dyn Recorder> = Vec::new();
    if let Some(l) = log.as_mut() {
        recorders.push(l);
    }
    if let Some(s) = stream.as_mut() {
        recorders.push(s);
    }
    let ran = run(&mut Recorders(recorders));
    let closed = log.map(RunLogWriter::close);
    if let Some(e) = close_stream(stream) {
        stream_error.get_or_insert(e);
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
    rerun: Option<&RerunSinks>,
) -> Result<
    (
        flexloop_experiment::grasp::GraspRun,
        Option<flexloop_viz::VizError>,
    ),
    RunError,
> {
    with_recorders(&scene.name, &scene.mechanism, out, rerun, |rec| {
        simulate_grasp(scene, grasp, rec)
    })
}

/// The world of a scene for the rig emulator, as a rig at its home pose: a grasp scene's two
/// robots at the start of its planned grasp, or the scene's `[[robots]]`.
pub fn emulated_world(scene: &scene::Scene) -> Result<flexloop_sim::SimRig, RunError> {
    match &scene.grasp {
        Some(grasp) => {
            let plan = GraspPlan::new(scene, grasp)?;
            let world = flexloop_sim::build_grasp_world(scene, grasp, &plan.q_start)?;
            Ok(flexloop_sim::emulator::emulated_rig(
                world,
                &flexloop_sim::GRASP_ROBOTS,
            )?)
        }
        None => {
            let world = flexloop_sim::Simulation::from_scene(scene)?;
            let names: Vec<&str> = scene.robots.iter().map(|r| r.name.as_str()).collect();
            Ok(flexloop_sim::emulator::emulated_rig(world, &names)?)
        }
    }
}

/// The emulated rig's instruments for `scene`: on a grasp scene whose disturbance is a pull, the
/// stage pulls the object along the pull's direction through the load cell; otherwise, with
/// `probe` (a control point and a push direction), the stage pushes that point of the first
/// robot through the force gauge; else none. The settings' other values are the defaults
/// ([`flexloop_sim::instruments::InstrumentSettings::new`]).
pub fn emulated_instruments(
    scene: &scene::Scene,
    probe: Option<(
        flexloop_model::mechanism::ControlPointId,
        flexloop_model::mechanism::Point,
    )>,
) -> Option<flexloop_sim::instruments::InstrumentSettings> {
    use flexloop_sim::instruments::{InstrumentSettings, StageMount};
    let mount = match (&scene.grasp, probe) {
        (Some(g), _) => match g.disturbance {
            scene::Disturbance::Pull { direction } => StageMount::Pull { direction },
            _ => return None,
        },
        (None, Some((point, direction))) => StageMount::Probe {
            robot: 0,
            point,
            direction: direction.try_normalize(1e-12)?,
        },
        (None, None) => return None,
    };
    Some(InstrumentSettings::new(mount))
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
    /// The log has no control period: a ROS 2 bag, without flexloop's metadata.
    #[error("{0}: no flexloop metadata, so no control period to replay at (a ROS 2 bag?); replay a flexloop run log")]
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
) -> Result<flexloop_experiment::replay::ReplayRun, ReplayError> {
    use flexloop_experiment::replay::{replay, RecordedTick};
    let period = log
        .metadata
        .as_ref()
        .map(|m| m.control_period_s)
        .ok_or_else(|| ReplayError::NoPeriod(log.path.clone()))?;
    let names: Vec<String> = match &scene.grasp {
        Some(_) => flexloop_sim::GRASP_ROBOTS.map(String::from).to_vec(),
        None => scene.robots.iter().map(|r| r.name.clone()).collect(),
    };
    let joints = flexloop_rig::joints_of(&scene.mechanism, &scene.drive, &names);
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
            command: flexloop_rig::JointCommand::positions(c.message.position.clone()),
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
            flexloop_sim::build_grasp_world(scene, grasp, &first[..per_robot.min(first.len())])
                .map_err(RunError::from)?
        }
        None => {
            let mut sim = flexloop_sim::Simulation::new(scene.simulation);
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
    let mut rig = flexloop_sim::SimRig::new(world, &refs, period).map_err(RunError::from)?;
    let sample = scene
        .grasp
        .as_ref()
        .map_or(0.01, |g| g.protocol.sample_period);
    let (run, _) = with_recorders(name, &scene.mechanism, out, None, |rec| {
        Ok(replay(scene, &names, &ticks, sample, &mut rig, rec)?)
    })?;
    Ok(run)
}

#[cfg(feature = "rerun")]
type Stream = flexloop_viz::RerunRecorder;
/// Built without the `rerun` feature there is no stream.
#[cfg(not(feature = "rerun"))]
type Stream = NoRecorder;

/// The run's Rerun recording `name`, or the error that kept it from opening (the run goes on).
#[cfg(feature = "rerun")]
fn open_stream(
    name: &str,
    mechanism: &flexloop_model::mechanism::Mechanism,
    rerun: Option<&RerunSinks>,
) -> (Option<Stream>, Option<flexloop_viz::VizError>) {
    match rerun.map(|sinks| sinks.recording(name)) {
        Some(Ok(s)) => (Some(Stream::new(s, mechanism.clone())), None),
        Some(Err(e)) => (None, Some(e)),
        None => (None, None),
    }
}

#[cfg(not(feature = "rerun"))]
fn open_stream(
    _: &str,
    _: &flexloop_model::mechanism::Mechanism,
    rerun: Option<&RerunSinks>,
) -> (Option<Stream>, Option<flexloop_viz::VizError>) {
    match rerun {
        Some(never) => match *never {},
        None => (None, None),
    }
}

/// Closes the stream, flushing what it holds; its error, if any.
#[cfg(feature = "rerun")]
fn close_stream(stream: Option<Stream>) -> Option<flexloop_viz::VizError> {
    stream.and_then(|s| s.close().err())
}

#[cfg(not(feature = "rerun"))]
fn close_stream(_: Option<Stream>) -> Option<flexloop_viz::VizError> {
    None
}
