//! `flexloop plan` end to end.

mod common;

use common::flexloop;
use serde_json::Value;

const SCENE: &str = "scenes/paper-10r.toml";

#[test]
fn json_plan_has_the_documented_fields_and_holds_the_main_point() {
    let (code, out, err) = flexloop(&[
        "plan", SCENE, "--main", "3", "--at", "0,0.185", "--target", "2:y=1000", "--target",
        "3:y=500", "--target", "4:y=1000", "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["q"].as_array().unwrap().len(), 4);
    assert_eq!(v["main_point"]["index"], 3);
    assert!(v["main_point"]["error"].as_f64().unwrap() < 1e-6);
    let targets = v["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 3);
    for (t, (k, s)) in targets.iter().zip([(2, 1000.0), (3, 500.0), (4, 1000.0)]) {
        assert_eq!(t["index"], k);
        assert_eq!(t["direction"], serde_json::json!([0.0, 1.0]));
        assert_eq!(t["target"].as_f64().unwrap(), s);
        assert!(t["achieved"].as_f64().unwrap() > 0.0);
        assert!(t["met"].is_boolean());
    }
    assert!(v["all_met"].is_boolean());
    assert!(v["iterations"].as_u64().unwrap() > 0);
    // The planned q reproduces its achieved stiffness through `flexloop stiffness`.
    let q: Vec<String> = v["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap().to_string())
        .collect();
    let (code, out, _) = flexloop(&["stiffness", SCENE, "--q", &q.join(","), "--json"]);
    assert_eq!(code, 0);
    let s: Value = serde_json::from_str(&out).unwrap();
    let achieved = targets[0]["achieved"].as_f64().unwrap();
    let again = s["control_points"][1]["probe_stiffness_y"]
        .as_f64()
        .unwrap();
    assert!((achieved - again).abs() < 1e-8 * achieved);
}

#[test]
fn named_distribution_and_weights_and_directions_parse() {
    let (code, out, err) = flexloop(&["plan", SCENE, "--distribution", "ii"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("main point P3") && out.contains("binding limits"));
    let (code, _, err) = flexloop(&[
        "plan",
        SCENE,
        "--main",
        "3",
        "--at",
        "0,0.2",
        "--target",
        "2:n=0,1=300@2",
        "--target",
        "4:K=800,0,900",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn bad_plan_input_exits_2_with_one_line() {
    for (args, needle) in [
        (
            vec!["--main", "3", "--at", "0,0.6", "--target", "2:y=10"],
            "cannot be held",
        ),
        (
            vec!["--main", "3", "--at", "0,0.2", "--target", "2:z=10"],
            "unknown kind `z`",
        ),
        (
            vec!["--main", "3", "--at", "0,0.2", "--target", "9:y=10"],
            "P9",
        ),
        (
            vec!["--main", "3", "--at", "0", "--target", "2:y=10"],
            "--at takes X,Y",
        ),
        (vec!["--distribution", "iii"], "no distribution `iii`"),
    ] {
        let mut full = vec!["plan", SCENE];
        full.extend(args);
        let (code, out, err) = flexloop(&full);
        assert_eq!(code, 2, "{full:?}: {out} {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{full:?}: {err}");
    }
}
