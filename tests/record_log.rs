//! The MCAP run log: a grasp run logs command, position, velocity and effort of every actuated
//! joint at every control tick; a run killed halfway leaves a log readable up to the kill; the
//! JointState encoding is ROS 2's to the byte; bad files are refused with the file and reason;
//! the CSV export and Rerun's MCAP importer read what flexloop writes.

mod common;

use common::{crate_path, flexloop, path, scratch};
use flexloop_log::cdr::{decode_joint_state, encode_joint_state, JointStateMsg};
use flexloop_log::{read_log, LogReadError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[test]
fn joint_state_is_encoded_as_ros2_cdr() {
    // Computed independently of this code, from the CDR rules (alignment from the byte after the
    // encapsulation header; a float64 sequence aligns only when it has elements).
    let msg = JointStateMsg {
        stamp: 1.5,
        frame_id: String::new(),
        name: vec!["j0".into(), "j1".into()],
        position: vec![0.1, 0.2],
        velocity: vec![],
        effort: vec![],
    };
    let want: Vec<u8> = [
        "00 01 00 00",
        "01 00 00 00 00 65 cd 1d",
        "01 00 00 00 00 00 00 00",
        "02 00 00 00",
        "03 00 00 00 6a 30 00 00",
        "03 00 00 00 6a 31 00 00",
        "02 00 00 00",
        "9a 99 99 99 99 99 b9 3f",
        "9a 99 99 99 99 99 c9 3f",
        "00 00 00 00 00 00 00 00",
    ]
    .join(" ")
    .split(' ')
    .map(|b| u8::from_str_radix(b, 16).unwrap())
    .collect();
    let bytes = encode_joint_state(&msg);
    assert_eq!(bytes, want);
    assert_eq!(decode_joint_state(&bytes).unwrap(), msg);
    // A frame id whose end leaves the sequence count off the 8-byte grid gets padding.
    let odd = JointStateMsg {
        frame_id: "world".into(),
        name: vec![],
        position: vec![3.0],
        velocity: vec![-1.0],
        effort: vec![0.25],
        ..msg
    };
    assert_eq!(decode_joint_state(&encode_joint_state(&odd)).unwrap(), odd);
    // Cut anywhere, it is an error naming the field, never a panic.
    let full = encode_joint_state(&odd);
    for n in 0..full.len() {
        assert!(decode_joint_state(&full[..n]).is_err(), "{n} bytes");
    }
}

/// Runs the sponge grasp with `--out` and returns the directory.
fn logged_run(tag: &str) -> PathBuf {
    let dir = scratch(&format!("log-{tag}"));
    let out = dir.to_str().unwrap();
    let (code, _, err) = flexloop(&[
        "run",
        crate_path("scenes/grasp-sponge-i.toml").to_str().unwrap(),
        "--out",
        out,
    ]);
    assert_eq!(code, 0, "{err}");
    dir
}

#[test]
fn a_grasp_run_logs_every_joint_at_every_control_tick() {
    let dir = logged_run("full");
    let log = read_log(&dir.join("grasp-sponge-i.mcap")).unwrap();
    assert!(log.truncated.is_none(), "{:?}", log.truncated);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("grasp-sponge-i.json")).unwrap())
            .unwrap();
    // The scene ticks with every simulation step: one state, one command and one flag record
    // per step.
    let steps = summary["metrics"]["steps"].as_u64().unwrap() as usize;
    assert_eq!(log.states.len(), steps);
    assert_eq!(log.commands.len(), steps);
    assert_eq!(log.rig_state.len(), steps);
    assert_eq!(log.joints.len(), 8);
    assert_eq!(log.joints[0], "lower/L1");
    for (i, ((s, c), f)) in log
        .states
        .iter()
        .zip(&log.commands)
        .zip(&log.rig_state)
        .enumerate()
    {
        assert_eq!(s.message.name, log.joints);
        for v in [&s.message.position, &s.message.velocity, &s.message.effort] {
            assert_eq!(v.len(), 8);
            assert!(v.iter().all(|x| x.is_finite()));
        }
        assert_eq!(c.message.position.len(), 8);
        assert_eq!(f.seq, i as u64 + 1, "sequence numbers follow the ticks");
        assert_eq!(f.tick, i as u64 + 1);
        assert!((s.log_time - f.host_time).abs() < 1e-9);
        // Efforts are motor torques within the drive's 0.389 N·m.
        assert!(s.message.effort.iter().all(|e| e.abs() <= 0.3891));
    }
    // Times increase by the control period.
    for w in log.rig_state.windows(2) {
        assert!((w[1].host_time - w[0].host_time - 1.25e-4).abs() < 1e-9);
    }
    // The commands ramp from the start to the grasp while the phase is `close`.
    let close: Vec<_> = log
        .rig_state
        .iter()
        .zip(&log.commands)
        .filter(|(f, _)| f.phase == flexloop_experiment::Phase::Close)
        .map(|(_, c)| c.message.position[0])
        .collect();
    assert!(close.len() > 1000 && close.first() != close.last());
    // Provenance.
    let text = std::fs::read_to_string(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let meta = log.metadata.as_ref().unwrap();
    assert_eq!(meta.schema_version, flexloop_log::SCHEMA_VERSION);
    assert_eq!(meta.scene.text, text);
    assert_eq!(meta.scene.name, "grasp-sponge-i");
    assert_eq!(meta.backend, flexloop_rig::Backend::Sim);
    assert_eq!(meta.clock, flexloop_rig::ClockKind::Simulation);
    assert_eq!(meta.kind, flexloop_experiment::RunKind::Grasp);
    assert_eq!(meta.scene.sha256.len(), 64);
    assert_eq!(meta.joints, log.joints);
    assert_eq!(meta.joint_limits.len(), log.joints.len());
    // The outcome carries the same metrics as SCENE.json.
    let Some(flexloop_log::OutcomeMsg::Grasp { metrics, .. }) = &log.outcome else {
        panic!("a grasp's outcome: {:?}", log.outcome)
    };
    assert_eq!(serde_json::to_value(metrics).unwrap(), summary["metrics"]);
    // The series, a snapshot every 10 ms (80 steps of 0.125 ms).
    assert_eq!(log.grasp.len(), log.snapshots.len());
    assert!(log.grasp.len() >= steps / 80);

    // The CSV export: one row per joint per tick.
    let csv = dir.join("csv");
    let (code, out, err) = flexloop(&[
        "log",
        "export",
        dir.join("grasp-sponge-i.mcap").to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("joints.csv"));
    let joints = std::fs::read_to_string(csv.join("joints.csv")).unwrap();
    let mut lines = joints.lines();
    assert_eq!(
        lines.next().unwrap(),
        "seq,host_time_s,rig_time_s,phase,joint,command_rad,position_rad,velocity_rad_s,effort_nm,saturated,fault"
    );
    assert_eq!(lines.count(), 8 * steps);
    assert!(csv.join("grasp.csv").exists() && csv.join("events.csv").exists());

    // Rerun's MCAP importer reads it: the joint states become plots by joint name.
    if let Some(rerun) = rerun_command() {
        let rrd = dir.join("run.rrd");
        let (ok, stderr) = run(
            &rerun,
            &[
                "mcap",
                "convert",
                path(&dir.join("grasp-sponge-i.mcap")),
                "-o",
                path(&rrd),
            ],
        );
        assert!(ok, "{stderr}");
        assert!(stderr.contains("/joint_states/position"), "{stderr}");
        assert!(std::fs::metadata(&rrd).unwrap().len() > 100_000);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The `rerun` command the tests were given (`tests/run` sets it), if any.
fn rerun_command() -> Option<String> {
    std::env::var("FLEXLOOP_RERUN")
        .ok()
        .filter(|s| !s.is_empty())
}

fn run(cmd: &str, args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(cmd).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_run_killed_halfway_leaves_a_log_readable_up_to_the_kill() {
    let dir = scratch("log-killed");
    let log_path = dir.join("grasp-sponge-i.mcap");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_flexloop"))
        .args([
            "run",
            path(&crate_path("scenes/grasp-sponge-i.toml")),
            "--out",
            path(&dir),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it (SIGKILL: no chance to finish the file) once about a third of a full log
    // (3.6 MB) is on disk, mid-run.
    let start = std::time::Instant::now();
    loop {
        let size = std::fs::metadata(&log_path).map_or(0, |m| m.len());
        if size > 1_200_000 {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before the kill"
        );
        assert!(start.elapsed().as_secs() < 120, "the log does not grow");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let log = read_log(&log_path).unwrap();
    let reason = log.truncated.clone().expect("a cut-off log says so");
    println!(
        "killed at {} bytes: {} ticks read back, up to {:.3} s of simulated time ({reason})",
        std::fs::metadata(&log_path).unwrap().len(),
        log.states.len(),
        log.states.last().unwrap().log_time
    );
    // Everything read is whole and in order, from the first tick on.
    assert!(log.states.len() > 1000);
    for (i, f) in log.rig_state.iter().enumerate() {
        assert_eq!(f.seq, i as u64 + 1);
    }
    assert!(log.outcome.is_none(), "the run never finished");
    assert!(!log.events.is_empty() && log.grasp.len() > 10);
    // The CLI reads it with a warning, and exports it.
    let (code, _, err) = flexloop(&[
        "log",
        "export",
        path(&log_path),
        "--csv",
        path(&dir.join("csv")),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("ends early") && err.contains("cut off"),
        "{err}"
    );
    if let Some(rerun) = rerun_command() {
        let (ok, stderr) = run(
            &rerun,
            &[
                "mcap",
                "convert",
                "--recover",
                path(&log_path),
                "-o",
                path(&dir.join("cut.rrd")),
            ],
        );
        assert!(ok, "{stderr}");
        assert!(stderr.contains("/joint_states/position"), "{stderr}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An MCAP file with a `flexloop` metadata record of the given entries.
fn write_mcap(path: &Path, meta: &[(&str, &str)]) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let metadata: BTreeMap<String, String> = meta
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    w.write_metadata(&mcap::records::Metadata {
        name: "flexloop".into(),
        metadata,
    })
    .unwrap();
    w.finish().unwrap();
}

fn write_mcap_owned(path: &Path, meta: &[(String, String)]) {
    let borrowed: Vec<(&str, &str)> = meta.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    write_mcap(path, &borrowed);
}

/// A whole metadata record of this version, as the writer writes one.
fn full_metadata() -> Vec<(String, String)> {
    let meta = flexloop_log::RunMetadata {
        schema_version: flexloop_log::SCHEMA_VERSION,
        flexloop_version: "0.1.0".into(),
        kind: flexloop_experiment::RunKind::Grasp,
        backend: flexloop_rig::Backend::Rig,
        clock: flexloop_rig::ClockKind::Monotonic,
        control_period_s: 0.001,
        joints: vec!["lower/L1".into()],
        joint_limits: Vec::new(),
        robots: vec!["lower".into()],
        main_point: None,
        scene: flexloop_log::LoggedScene {
            name: "x".into(),
            path: "x.toml".into(),
            sha256: "0".repeat(64),
            text: "[scene]\nname = \"x\"\n".into(),
        },
    };
    meta.to_record().into_iter().collect()
}

/// A run log written by flexloop 0.1.0 before version 2 (its `flexloop learn --backend model`,
/// one trial of 4 points, `--settle 0.05`): version 1's schema records, the same messages.
const V1_LOG: &str = "tests/data/run-log-v1-learning-trial.mcap";

#[test]
fn a_version_1_log_reads_with_its_metadata_and_outcome() {
    let path = crate_path(V1_LOG);
    // It is a version 1 file: its /rig_state schema is the hand-written one, without `pull`.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let rig_state = summary
        .channels
        .values()
        .find(|c| c.topic == "/rig_state")
        .unwrap();
    let schema = String::from_utf8(rig_state.schema.as_ref().unwrap().data.to_vec()).unwrap();
    assert!(
        schema.contains("\"saturated\"") && !schema.contains("\"pull\""),
        "{schema}"
    );

    let log = read_log(&path).unwrap();
    assert!(log.truncated.is_none());
    let meta = log.metadata.as_ref().unwrap();
    assert_eq!(meta.schema_version, 1);
    assert_eq!(meta.kind, flexloop_experiment::RunKind::Learning);
    assert_eq!(meta.backend, flexloop_rig::Backend::Model);
    assert_eq!(meta.clock, flexloop_rig::ClockKind::Simulation);
    assert_eq!(meta.control_period_s, 0.00025);
    assert_eq!(meta.scene.name, "paper-10r");
    assert_eq!(meta.joints, ["L1", "L2", "R1", "R2"]);
    assert_eq!(log.joints, meta.joints);
    assert_eq!(meta.joint_limits.len(), 4);
    assert_eq!(log.states.len(), 800);
    assert_eq!(log.rig_state.len(), 800);
    assert!(!log.control_points.is_empty() && !log.events.is_empty());
    let Some(flexloop_log::OutcomeMsg::Trial {
        trial,
        max_error_m,
        errors,
    }) = &log.outcome
    else {
        panic!("a learning trial's outcome: {:?}", log.outcome)
    };
    assert_eq!(*trial, 0);
    assert_eq!(errors.len(), 4);
    assert!(*max_error_m > 0.0 && *max_error_m < 1e-4, "{max_error_m}");
    // The CLI reads it too.
    let (code, out, err) = flexloop(&["log", "info", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("schema_version     1") && out.contains("kind               learning"),
        "{out}"
    );
}

#[test]
fn bad_logs_are_refused_with_the_file_and_the_reason() {
    let dir = scratch("log-bad");
    let text = dir.join("scene.mcap");
    std::fs::write(&text, "[scene]\nname = \"x\"\n").unwrap();
    let e = read_log(&text).unwrap_err();
    assert!(matches!(e, LogReadError::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains("scene.mcap"), "{e}");

    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, "").unwrap();
    assert!(matches!(
        read_log(&empty).unwrap_err(),
        LogReadError::NotMcap { .. }
    ));

    let missing = dir.join("absent.mcap");
    let e = read_log(&missing).unwrap_err();
    assert!(matches!(e, LogReadError::Io { .. }) && e.to_string().contains("absent.mcap"));

    let other = dir.join("other.mcap");
    write_mcap(&other, &[]);
    assert!(matches!(
        read_log(&other).unwrap_err(),
        LogReadError::NoMetadata { .. }
    ));

    // A version after this flexloop's.
    let later = (flexloop_log::SCHEMA_VERSION + 1).to_string();
    let v_next = dir.join("v-next.mcap");
    write_mcap(
        &v_next,
        &[("schema_version", &later), ("units", flexloop_log::UNITS)],
    );
    let e = read_log(&v_next).unwrap_err();
    assert!(matches!(e, LogReadError::Version { .. }), "{e}");
    assert!(
        e.to_string().contains(&format!("version {later}"))
            && e.to_string().contains("v-next.mcap"),
        "{e}"
    );

    let v0 = dir.join("v0.mcap");
    write_mcap(
        &v0,
        &[("schema_version", "0"), ("units", flexloop_log::UNITS)],
    );
    assert!(matches!(
        read_log(&v0).unwrap_err(),
        LogReadError::Version { .. }
    ));

    // This version's metadata with one entry missing, then one that does not read.
    let full = full_metadata();
    let entries = |skip: &str, replace: Option<(&str, &str)>| -> Vec<(String, String)> {
        full.iter()
            .filter(|(k, _)| k != skip)
            .map(|(k, v)| match replace {
                Some((rk, rv)) if rk == k => (k.clone(), rv.to_string()),
                _ => (k.clone(), v.clone()),
            })
            .collect()
    };
    let no_clock = dir.join("no-clock.mcap");
    write_mcap_owned(&no_clock, &entries("clock", None));
    let e = read_log(&no_clock).unwrap_err();
    assert!(matches!(e, LogReadError::Metadata { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        format!(
            "{}: the `flexloop` metadata record's `clock` is missing",
            no_clock.display()
        )
    );
    let bad_backend = dir.join("bad-backend.mcap");
    write_mcap_owned(&bad_backend, &entries("", Some(("backend", "hardware"))));
    let e = read_log(&bad_backend).unwrap_err();
    assert!(
        e.to_string().contains("bad-backend.mcap")
            && e.to_string()
                .contains("`backend` is `hardware`, not one of model, sim, rig"),
        "{e}"
    );
    // And the whole record reads.
    let whole = dir.join("whole.mcap");
    write_mcap_owned(&whole, &full);
    let meta = read_log(&whole).unwrap().metadata.unwrap();
    assert_eq!(
        meta.to_record(),
        full.into_iter().collect::<BTreeMap<_, _>>()
    );

    let mm = dir.join("mm.mcap");
    write_mcap(&mm, &[("schema_version", "2"), ("units", "mm, deg")]);
    let e = read_log(&mm).unwrap_err();
    assert!(matches!(e, LogReadError::Units { .. }), "{e}");
    assert!(e.to_string().contains("mm, deg"), "{e}");

    // The CLI says the same and exits 2.
    let (code, _, err) = flexloop(&["log", "info", path(&v_next)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains(&format!("schema version {later}")), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
