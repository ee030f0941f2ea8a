//! `flexloop probe` and `flexloop speed` end to end.

mod common;

use common::flexloop;
use serde_json::Value;

#[test]
fn probe_json_reports_measured_and_analytic_stiffness() {
    let (code, out, err) = flexloop(&[
        "probe",
        "scenes/paper-10r.toml",
        "--q",
        "90,-30,90,30",
        "--deg",
        "--point",
        "2",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["point"], 2);
    assert_eq!(v["direction"], serde_json::json!([0.0, 1.0]));
    let measured = v["measured_stiffness"].as_f64().unwrap();
    let analytic = v["analytic_stiffness"].as_f64().unwrap();
    assert!((measured - analytic).abs() / analytic < 0.01);
    assert!(v["relative_error"].as_f64().unwrap() < 0.01);
    let samples = v["samples"].as_array().unwrap();
    assert!(samples.len() >= 5);
    assert!(samples.iter().all(|s| s.as_array().unwrap().len() == 2));
    // `flexloop stiffness` gives the same analytic value.
    let (_, s, _) = flexloop(&[
        "stiffness",
        "scenes/paper-10r.toml",
        "--q",
        "90,-30,90,30",
        "--deg",
        "--json",
    ]);
    let s: Value = serde_json::from_str(&s).unwrap();
    let again = s["control_points"][1]["probe_stiffness_y"]
        .as_f64()
        .unwrap();
    assert!((again - analytic).abs() < 1e-9 * analytic);
}

#[test]
fn speed_json_has_the_documented_fields() {
    let (code, out, err) = flexloop(&[
        "speed",
        "scenes/bench-two-robots-box.toml",
        "--steps",
        "200",
        "--warmup",
        "10",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["steps"], 200);
    assert!(v["steps_per_second"].as_f64().unwrap() > 0.0);
    assert!(v["time_per_step_us"].as_f64().unwrap() > 0.0);
    assert!(v["realtime_factor"].as_f64().unwrap() > 0.0);
    assert_eq!(v["timestep_s"].as_f64().unwrap(), 0.001);
}

#[test]
fn speed_runs_a_grasp_scenes_whole_protocol() {
    // A [grasp] scene is timed over its whole protocol: settle, close and hold (0.3 + 1.0 +
    // 0.5 s in the octagon scene) and the pull after them, at the scene's 0.5 ms step.
    let (code, out, err) = flexloop(&["speed", "scenes/grasp-octagon-i.toml", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    let dt = v["timestep_s"].as_f64().unwrap();
    assert_eq!(dt, 5e-4);
    let simulated = v["steps"].as_f64().unwrap() * dt;
    assert!(simulated > 1.8, "the protocol ran {simulated} s");
    let (rate, factor) = (
        v["steps_per_second"].as_f64().unwrap(),
        v["realtime_factor"].as_f64().unwrap(),
    );
    assert!((factor / rate - dt).abs() < 1e-12 && factor > 0.0);
    assert!(v["planning_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_probe_and_speed_input_exits_2() {
    for (args, needle) in [
        (
            vec![
                "probe",
                "scenes/paper-10r.toml",
                "--q",
                "90,-30,90,30",
                "--deg",
                "--point",
                "9",
            ],
            "--point 9",
        ),
        (
            vec![
                "probe",
                "scenes/paper-10r.toml",
                "--q",
                "90,-30,90,30",
                "--deg",
                "--point",
                "2",
                "--dir",
                "0,0",
            ],
            "--dir",
        ),
        (
            vec![
                "probe",
                "scenes/paper-10r.toml",
                "--q",
                "190,-30,90,30",
                "--deg",
                "--point",
                "2",
            ],
            "L1",
        ),
        (vec!["speed", "scenes/nope.toml"], "nope.toml"),
    ] {
        let (code, _, err) = flexloop(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

/// `flexloop rig emulate` says at start how much of each period a scene's simulation leaves,
/// and refuses in real time a scene whose period costs more than the period, naming
/// `--lockstep`; in lockstep it serves it. The sponge costs about 1.2 periods per period on
/// this 2-core machine, the prototype alone about a tenth: both sides of the rule are checked
/// on whichever side each scene falls here.
#[test]
fn the_emulator_states_its_headroom_and_refuses_what_it_cannot_serve_in_time() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let emulate = |scene: &str, lockstep: bool| {
        let mut args = vec!["rig", "emulate", scene, "--once", "--listen", "127.0.0.1:0"];
        if lockstep {
            args.push("--lockstep");
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_flexloop"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Until it serves (its stdout's first line) or exits.
        let mut err = String::new();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let served = loop {
            let Some(Ok(line)) = lines.next() else {
                break false;
            };
            err.push_str(&line);
            err.push('\n');
            if line.starts_with("headroom:") || line.starts_with("lockstep:") {
                break true;
            }
        };
        let exited = child.try_wait().unwrap();
        let _ = child.kill();
        let status = child.wait().unwrap();
        (served, exited.unwrap_or(status), err)
    };
    for scene in ["scenes/paper-10r.toml", "scenes/grasp-sponge-ii.toml"] {
        let (said, status, err) = emulate(scene, false);
        if said {
            // Served: the ratio it states is at least 1.
            let ratio: f64 = err
                .lines()
                .find(|l| l.starts_with("headroom:"))
                .and_then(|l| l.split("; ").next())
                .and_then(|l| l.rsplit(", ").next())
                .and_then(|r| r.trim_end_matches('x').parse().ok())
                .unwrap_or_else(|| panic!("{err}"));
            assert!(ratio >= 1.0, "{err}");
        } else {
            assert!(!status.success(), "{err}");
            assert!(err.contains("cannot be served in real time"), "{err}");
            assert!(err.contains("--lockstep"), "{err}");
            // In lockstep the same scene is served.
            let (said, _, err) = emulate(scene, true);
            assert!(said, "{err}");
        }
    }
}
