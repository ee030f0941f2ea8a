//! `flexloop stiffness` end to end: JSON schema, table, and exit status 2 on bad input.

mod common;

use common::flexloop;
use serde_json::Value;

const SCENE: &str = "scenes/paper-10r.toml";

#[test]
fn json_output_is_one_object_with_the_documented_fields() {
    let (code, out, err) =
        flexloop(&["stiffness", SCENE, "--q", "80,-20,95,40", "--deg", "--json"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.trim().lines().count(), 1);
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["q"].as_array().unwrap().len(), 4);
    assert!((v["q"][0].as_f64().unwrap() - 80f64.to_radians()).abs() < 1e-15);
    assert_eq!(v["theta_e"].as_array().unwrap().len(), 6);
    assert!(v["energy"].as_f64().unwrap() > 0.0);
    assert_eq!(v["internal_force"].as_array().unwrap().len(), 2);
    assert_eq!(v["stable"], Value::Bool(true));
    assert!(v["iterations"].as_u64().is_some());
    let points = v["control_points"].as_array().unwrap();
    assert_eq!(points.len(), 5);
    for (i, p) in points.iter().enumerate() {
        assert_eq!(p["index"].as_u64().unwrap() as usize, i + 1);
        assert_eq!(p["position"].as_array().unwrap().len(), 2);
        assert_eq!(p["compliance"].as_array().unwrap().len(), 2);
        assert!(p["probe_stiffness_y"].as_f64().unwrap() > 0.0);
        let end = i == 0 || i == 4;
        assert_eq!(p["stiffness"].is_null(), end, "P{}", i + 1);
    }
}

#[test]
fn degrees_and_radians_give_the_same_answer() {
    let q_rad: Vec<String> = [80.0f64, -20.0, 95.0, 40.0]
        .iter()
        .map(|d| d.to_radians().to_string())
        .collect();
    let (_, a, _) = flexloop(&["stiffness", SCENE, "--q", &q_rad.join(","), "--json"]);
    let (_, b, _) = flexloop(&["stiffness", SCENE, "--q", "80,-20,95,40", "--deg", "--json"]);
    let (a, b): (Value, Value) = (
        serde_json::from_str(&a).unwrap(),
        serde_json::from_str(&b).unwrap(),
    );
    let ta = a["theta_e"][2].as_f64().unwrap();
    let tb = b["theta_e"][2].as_f64().unwrap();
    assert!((ta - tb).abs() < 1e-12);
}

#[test]
fn paper_eq12_mode_is_named_and_differs_from_exact() {
    let (code, out, err) = flexloop(&[
        "stiffness",
        SCENE,
        "--q",
        "80,-20,95,40",
        "--deg",
        "--method",
        "paper-eq12",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["method"], "paper-eq12");
    let (_, exact, _) = flexloop(&["stiffness", SCENE, "--q", "80,-20,95,40", "--deg", "--json"]);
    let e: Value = serde_json::from_str(&exact).unwrap();
    let s12 = v["control_points"][2]["probe_stiffness_y"]
        .as_f64()
        .unwrap();
    let se = e["control_points"][2]["probe_stiffness_y"]
        .as_f64()
        .unwrap();
    // The internal force of 2 N is not negligible: dropping it changes the centre's stiffness.
    assert!((s12 - se).abs() / se > 0.01, "eq12 {s12} vs exact {se}");
}

#[test]
fn table_output_lists_every_control_point() {
    let (code, out, _) = flexloop(&["stiffness", SCENE, "--q", "90,-30,90,30", "--deg"]);
    assert_eq!(code, 0);
    for p in ["P1", "P2", "P3", "P4", "P5", "internal force", "stable"] {
        assert!(out.contains(p), "missing {p} in\n{out}");
    }
}

fn assert_invalid(args: &[&str], needle: &str) {
    let (code, out, err) = flexloop(args);
    assert_eq!(code, 2, "stdout {out} stderr {err}");
    assert!(out.is_empty(), "nothing on stdout: {out}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    assert_invalid(
        &["stiffness", SCENE, "--q", "180,0,0,0", "--deg"],
        "cannot close",
    );
    assert_invalid(&["stiffness", SCENE, "--q", "1,x,1,1"], "entry 2 `x`");
    assert_invalid(&["stiffness", SCENE, "--q", "1,1,1"], "4 actuated joints");
    assert_invalid(&["stiffness", SCENE, "--q", "-10,0,90,0", "--deg"], "L1");
    assert_invalid(&["stiffness", "nope.toml", "--q", "1,1,1,1"], "nope.toml");
}

/// Where `value` stands on the first line of `text` that holds `line_with`, as `line:column`
/// (1-based).
fn position(text: &str, line_with: &str, value: &str) -> String {
    let (n, line) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.contains(line_with))
        .expect("line in text");
    format!(
        "{}:{}",
        n + 1,
        line.find(value).expect("value on the line") + 1
    )
}

#[test]
fn malformed_scene_exits_2_naming_file_line_and_column() {
    // The paper's scene copied with its mechanism file, a fault in each in turn.
    let dir = std::env::temp_dir().join(format!("flexloop-cli-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("mechanisms")).unwrap();
    let path = dir.join("bad.toml");
    let mechanism = dir.join(common::PROTOTYPE_MECHANISM);
    let read = |rel: &str| std::fs::read_to_string(common::crate_path(rel)).unwrap();
    let scene_text = read(SCENE);
    let mechanism_text = read(&format!("scenes/{}", common::PROTOTYPE_MECHANISM));
    let (p, m) = (path.to_str().unwrap(), mechanism.to_str().unwrap());
    let args = ["stiffness", p, "--q", "1,1,1,1"];
    // In the scene: the scene's line and column.
    let text = scene_text.replace("stability_margin = 0.01", "stability_margin = -1");
    std::fs::write(&path, &text).unwrap();
    std::fs::write(&mechanism, &mechanism_text).unwrap();
    assert_invalid(
        &args,
        &format!("{p}:{}", position(&text, "stability_margin", "-1")),
    );
    // In the mechanism file: the mechanism file's line and column.
    let text = mechanism_text.replace("base_width = 0.25", "base_width = -1");
    std::fs::write(&path, &scene_text).unwrap();
    std::fs::write(&mechanism, &text).unwrap();
    assert_invalid(
        &args,
        &format!("{m}:{}", position(&text, "base_width", "-1")),
    );
    // The mechanism file missing: named, with the scene's line that names it.
    std::fs::remove_file(&mechanism).unwrap();
    let at = position(&scene_text, "mechanism = ", "mechanism");
    let line = at.split(':').next().unwrap();
    assert_invalid(
        &args,
        &format!("the mechanism file {m} named by {p} line {line} does not exist"),
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// One convention for the scene across subcommands: a command that needs a scene takes it as
/// a positional argument (its usage line names `<SCENE>` and no `--scene`); only `compare`,
/// which needs one just to read a ROS 2 bag, has it as an option.
#[test]
fn every_command_that_needs_a_scene_takes_it_as_an_argument() {
    for command in [
        &["stiffness"][..],
        &["plan"],
        &["probe"],
        &["learn"],
        &["speed"],
        &["run"],
        &["render"],
        &["replay"],
        &["rig", "emulate"],
    ] {
        let mut args = command.to_vec();
        args.push("--help");
        let (code, out, err) = flexloop(&args);
        assert_eq!(code, 0, "{command:?}: {err}");
        let usage = out
            .lines()
            .find(|l| l.starts_with("Usage:"))
            .unwrap_or_else(|| panic!("{command:?} --help has no usage line: {out}"));
        assert!(
            usage.contains("<SCENE>") && !usage.contains("--scene"),
            "{command:?}: {usage}"
        );
        assert!(
            !out.contains("--scene"),
            "{command:?} still offers --scene: {out}"
        );
    }
    let (_, out, _) = flexloop(&["compare", "--help"]);
    assert!(out.contains("--scene"), "{out}");
}

/// A reader that closes the pipe before the command prints (`flexloop … | head`, `| true`)
/// ends it quietly by SIGPIPE, as it ends `ls`; Rust's default would panic in `println!`.
#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_the_command_without_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_flexloop"))
        .arg("run")
        .arg(common::crate_path("scenes/grasp-octagon-ii.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The grasp takes a second to simulate: the pipe is closed long before the first line.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {stderr}",
        out.status
    );
}
