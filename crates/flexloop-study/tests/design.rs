//! The design search against the physics: the designed scene loads from the folder it is
//! written to, its plan comes at least as close to the targets as the nominal design's, its
//! parameters keep their bounds, the accepted steps decrease the objective, the design
//! gradient predicts the objective's change, and bad sections are refused.

mod common;

use common::{data, invalid_message};
use flexloop_control::Planner;
use flexloop_study::design::DesignStudy;
use flexloop_study::{Study, StudyFile};

fn rates() -> (StudyFile, DesignStudy) {
    let file = StudyFile::load(&data("design-rates.toml")).expect("test study loads");
    let study = DesignStudy::new(&file).expect("design builds");
    (file, study)
}

/// The objective of a re-plan of the same design agrees with the search's to this share: the
/// planner is deterministic, and the written numbers round-trip (`{:?}` of f64), the rest
/// angles through degrees (a few ulp).
const SAME: f64 = 1e-9;

#[test]
fn designed_scene_loads_plans_no_worse_and_keeps_bounds() {
    let (file, study) = rates();
    assert_eq!(study.parameters.len(), 3, "six rates, mirrored pairs tied");
    let row = study.run(0).unwrap();
    assert!(row["error"].is_null(), "{row:#}");
    let history: Vec<f64> = row["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(history.len() >= 2, "no step was accepted: {history:?}");
    assert!(
        history.windows(2).all(|w| w[1] < w[0]),
        "objective not decreasing: {history:?}"
    );
    let report = study.report(std::slice::from_ref(&row)).unwrap();
    let (name, text) = &report.files[0];
    let dir = std::env::temp_dir().join(format!("flexloop-study-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), text).unwrap();
    let scene = flexloop_scene::load(dir.join(name)).expect("designed scene loads");
    let (nominal, designed) = (&file.scene.mechanism.spring, &scene.mechanism.spring);
    for (i, (&k, &k0)) in designed
        .spring_rates
        .iter()
        .zip(&nominal.spring_rates)
        .enumerate()
    {
        assert!(
            k >= 0.25 * k0 * (1.0 - SAME) && k <= 4.0 * k0 * (1.0 + SAME),
            "rate {i}: {k}"
        );
        assert_eq!(
            k,
            designed.spring_rates[designed.spring_rates.len() - 1 - i],
            "symmetry kept"
        );
    }
    assert_eq!(
        designed.link_lengths, nominal.link_lengths,
        "lengths not searched"
    );
    let d = scene.distributions.iter().find(|d| d.name == "i").unwrap();
    let plan = Planner::new(&scene.mechanism, scene.planner_limits)
        .plan(&d.request)
        .unwrap();
    let before = row["initial"]["objective"].as_f64().unwrap();
    let after = row["final"]["objective"].as_f64().unwrap();
    assert!(
        plan.objective <= before,
        "designed {} vs nominal {before}",
        plan.objective
    );
    assert!(
        (plan.objective - after).abs() <= SAME * after,
        "re-plan {} vs search {after}",
        plan.objective
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The gradient's prediction of a step's change and the planned change agree to this share:
/// the step (0.01 of the box) is ten times the difference step, so the second-order term is a
/// few per cent of the first-order one.
const PREDICTION: f64 = 0.2;

#[test]
fn design_gradient_predicts_the_planned_change() {
    let (_, study) = rates();
    let x = study.nominal();
    let mut plans = 0;
    let g = study.gradient(&x, &mut plans);
    let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(norm > 0.0);
    let eps = 0.01;
    let y: Vec<f64> = x.iter().zip(&g).map(|(a, b)| a - eps * b / norm).collect();
    let (f0, f1) = (
        study.plan(&x).unwrap().objective,
        study.plan(&y).unwrap().objective,
    );
    let (planned, predicted) = (f1 - f0, -eps * norm);
    assert!(
        (planned - predicted).abs() <= PREDICTION * predicted.abs(),
        "planned {planned}, predicted {predicted}"
    );
}

#[test]
fn bad_design_sections_name_the_key_and_the_fix() {
    let m = invalid_message("design-bad.toml");
    assert!(m.contains("rate_factor") && m.contains("low ≤ high"), "{m}");
    let m = invalid_message("design-unknown.toml");
    assert!(
        m.contains("distribution") && m.contains("\"iii\"") && m.contains("[\"i\", \"ii\"]"),
        "{m}"
    );
}

/// A designed grasp scene runs as a grasp (`flexloop run`'s path) from the folder its report is
/// written to: the mechanism inlined, the materials file written beside it.
#[test]
fn a_designed_grasp_scene_runs_from_its_own_folder() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/design-grasp.toml");
    let (_, study) = flexloop_study::load(&path).unwrap();
    let row = study.run(0).unwrap();
    assert!(row["error"].is_null(), "{row:#}");
    let report = study.report(std::slice::from_ref(&row)).unwrap();
    assert_eq!(report.files.len(), 2, "the scene and its materials");
    let dir = std::env::temp_dir().join(format!(
        "flexloop-study-design-grasp-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text) in &report.files {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let scene = flexloop_scene::load(dir.join(&report.files[0].0)).expect("designed scene loads");
    let grasp = scene.grasp.clone().expect("a grasp scene");
    let run = flexloop_run::simulate_grasp(&scene, &grasp, &mut flexloop_experiment::NoRecorder)
        .expect("the designed grasp runs");
    let m = run.metrics.expect("the simulation observes the grasp");
    assert!(
        m.grasp_margin_n.is_finite() && m.squeeze_force_n > 0.0,
        "{m:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
