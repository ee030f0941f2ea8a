//! The run log as ROS 2 tools read it: `/joint_states` and `/joint_commands` of a simulated
//! learning trial and of one on the real-time rig emulator are decoded with Python's
//! `mcap-ros2-support` (`tests/log_ros2.py`, run with `FLEXLOOP_PYTHON`, which `tests/run` sets
//! and installs the pinned decoder for) — a ROS 2 decoder that reads the ros2msg schema the file
//! carries, independent of flexloop's CDR code — and checked against the log's CSV export
//! (`flexloop_log::export_csv`): the joint names, `header.stamp` on the rig's clock, the log time
//! and the publish time of every message of every channel on the host's, monotone, and the
//! positions, velocities, efforts and commands to the bit; the CDR channels carry rosbag2's
//! `offered_qos_profiles` metadata, and the file claims no MCAP profile whose rules it breaks.
//! In the simulation the two clocks are one; on the emulated rig they differ, which is what
//! tells a publish time on the rig's clock from one on the host's.

mod common;
#[path = "common/in_process.rs"]
mod in_process;

use common::{crate_path, flexloop, path, scratch, trajectory_from};
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_rig::{joints_of, BridgeSettings, RigBridge, RigPort};
use serde_json::Value;
use std::path::Path;

/// The checks, in Python (see its docstring).
const CHECK_PY: &str = include_str!("log_ros2.py");

/// The trial: three trajectory points, each settled for 0.1 s (0.3 s of rig time at 1 kHz).
const POINTS: usize = 3;
const SETTLE_S: f64 = 0.1;

/// The Python that decodes: `FLEXLOOP_PYTHON`, with `mcap`, `mcap_ros2` and `yaml` importable.
/// Either missing is a failure that says to run the tests through `tests/run`.
fn python() -> String {
    let python = std::env::var("FLEXLOOP_PYTHON")
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| {
            panic!(
                "FLEXLOOP_PYTHON is not set: run the tests through tests/run, which installs \
                 Python's mcap, mcap-ros2-support and PyYAML (pinned) into .venv and sets it"
            )
        });
    let out = std::process::Command::new(&python)
        .args(["-c", "import mcap.reader, mcap_ros2.decoder, yaml"])
        .output()
        .unwrap_or_else(|e| panic!("FLEXLOOP_PYTHON={python} does not run ({e}): run tests/run"));
    assert!(
        out.status.success(),
        "FLEXLOOP_PYTHON={python} lacks the ROS 2 decoder: run tests/run, which installs \
         mcap, mcap-ros2-support and PyYAML (pinned) into .venv\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    python
}

/// The paper prototype's one robot's joints, as the scene names them.
fn joint_names() -> Vec<String> {
    let scene = flexloop_scene::load(crate_path("scenes/paper-10r.toml")).unwrap();
    scene.mechanism.actuated_joint_names()
}

/// What `tests/log_ros2.py` found in `log`, against its CSV export (in `log`'s directory): the
/// failures asserted empty, the ticks decoded checked against flexloop's own reading; returns
/// the largest difference of the two clocks over the ticks, s.
fn check(python: &str, log: &Path) -> f64 {
    let run = flexloop_log::read_log(log).unwrap();
    let dir = log.parent().unwrap().join("csv");
    flexloop_log::export_csv(&run, &dir).unwrap();
    let joints = joint_names();
    assert_eq!(run.joints, joints);
    let out = std::process::Command::new(python)
        .args(["-c", CHECK_PY])
        .arg(log)
        .arg(dir.join("joints.csv"))
        .arg(serde_json::to_string(&joints).unwrap())
        .output()
        .unwrap_or_else(|e| panic!("{python}: {e}"));
    assert!(
        out.status.success(),
        "{python} could not decode {}: {}",
        log.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "the decoder printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    let failures = report["failures"].as_array().unwrap();
    assert!(
        failures.is_empty(),
        "{}: {}",
        log.display(),
        failures
            .iter()
            .map(|f| f.as_str().unwrap_or_default())
            .collect::<Vec<_>>()
            .join("\n")
    );
    // Every tick of the trial decoded on both channels: at least the settles' ticks.
    let ticks = run.states.len() as u64;
    let period = run.metadata.as_ref().unwrap().control_period_s;
    assert!(
        ticks >= (POINTS as f64 * SETTLE_S / period).round() as u64,
        "{ticks} ticks of {period} s"
    );
    assert_eq!(report["csv_ticks"], ticks);
    assert_eq!(report["ticks"]["/joint_states"], ticks);
    assert_eq!(report["ticks"]["/joint_commands"], ticks);
    assert_eq!(report["profile"], "", "the file claims no MCAP profile");
    let offset = report["max_clock_offset_ns"].as_f64().unwrap() * 1e-9;
    println!(
        "{}: {ticks} ticks decoded on /joint_states and /joint_commands; the clocks differ by up to {offset:.6} s",
        log.display()
    );
    offset
}

#[test]
fn a_simulated_runs_joint_channels_decode_as_ros_2_messages() {
    let python = python();
    let dir = scratch("ros2-sim");
    let settle = SETTLE_S.to_string();
    let points = POINTS.to_string();
    let scene = crate_path("scenes/paper-10r.toml");
    let learn = [
        "learn",
        path(&scene),
        "--distribution",
        "i",
        "--trials",
        "1",
        "--points",
        &points,
        "--span",
        "0.002,0.001",
        "--settle",
        &settle,
        "--backend",
        "sim",
        "--out",
        path(&dir),
    ];
    let (code, _, err) = flexloop(&learn);
    assert_eq!(code, 0, "{err}");
    let offset = check(&python, &dir.join("paper-10r-trial-0.mcap"));
    // The simulation's rig time is its host time.
    assert_eq!(offset, 0.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// One learning trial of the scene's controller on the rig emulator (in lockstep, over
/// loopback TCP), logged to `log`.
fn emulated_trial(log: &Path) {
    let scene = flexloop_scene::load(crate_path("scenes/paper-10r.toml")).unwrap();
    let world = flexloop_run::emulated_world(&scene).unwrap();
    // In lockstep: the rig's clock is its periods, apart from the host's, and a loaded
    // machine cannot end the trial.
    let mut settings =
        flexloop_sim::emulator::EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    settings.lockstep = true;
    let emulator = in_process::Emulator::serve(world, settings);
    let mut rig = RigBridge::connect(
        &emulator.address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        BridgeSettings::for_drive(&scene.drive),
    )
    .unwrap();
    let dist = scene.distributions.iter().find(|d| d.name == "i").unwrap();
    let q0 = scene.robots[0].q.clone();
    let trajectory = trajectory_from(&scene.mechanism, &q0, 2, Point::new(0.002, 0.001), POINTS);
    let mut ctl = flexloop_control::OnlineController::new(
        &scene.mechanism,
        ControlPointId::new(3).unwrap(),
        dist.request.targets.clone(),
        trajectory,
        &q0,
        Default::default(),
        Default::default(),
    )
    .unwrap();
    let mut writer = flexloop_log::RunLogWriter::create(log).unwrap();
    let settings = flexloop_experiment::learning::TrialSettings {
        settle_time: SETTLE_S,
        ..Default::default()
    };
    flexloop_experiment::learning::run_trial(&scene, &mut ctl, &settings, &mut rig, &mut writer)
        .unwrap();
    writer.close().unwrap();
    rig.shutdown().unwrap();
    drop(rig);
    emulator.join();
}

#[test]
fn an_emulated_rigs_joint_channels_decode_as_ros_2_messages_on_the_hosts_clock() {
    let python = python();
    let dir = scratch("ros2-rig");
    let log = dir.join("rig.mcap");
    emulated_trial(&log);
    let offset = check(&python, &log);
    // The rig's clock is not the host's here (more than the checks' 1 ns), so a publish time or
    // a log time on the rig's clock, or a stamp on the host's, fails the checks above.
    assert!(offset > 1e-6, "{offset}");
    std::fs::remove_dir_all(&dir).unwrap();
}
