//! The atlas against the physics: the far-target extremes bound every other plan at the same
//! held position, nudging the largest stiffness's plan along the main-point manifold within the
//! rules does not raise it, rows are finite and the same on every run, bad sections are refused.

mod common;

use common::{data, invalid_message};
use flexloop_control::constraints::slacks;
use flexloop_model::statics::{self, null_space_basis, sensitivity_for, SolveOptions, Start};
use flexloop_study::atlas::AtlasStudy;
use flexloop_study::{Study, StudyFile};
use nalgebra::DVector;

/// Relative slack allowed when comparing another plan's stiffness with the extremes: the
/// planner ends within its barrier's last weight (10⁻⁶) of a rule, and `ln s` of a far target
/// changes by far less than 10⁻⁶ across that gap.
const SHARE: f64 = 1e-6;
/// The nudge along the manifold's tangent, rad: large against the solver's 10⁻¹² convergence,
/// small against the 0.1 rad steps of the planner, so the second-order change stays below
/// the first-order change a non-extremum would show.
const NUDGE: f64 = 1e-3;

fn one() -> (StudyFile, AtlasStudy) {
    let file = StudyFile::load(&data("atlas-one.toml")).expect("test study loads");
    let study = AtlasStudy::new(&file).expect("atlas builds");
    (file, study)
}

/// Nudges `q` by `step` along the tangent, restores the main point by minimum-norm Newton
/// steps and returns the probe stiffness at `point` if every rule still holds.
fn nudged(
    file: &StudyFile,
    study: &AtlasStudy,
    q: &[f64],
    step: DVector<f64>,
    point: usize,
) -> Option<f64> {
    let mech = &file.scene.mechanism;
    let target = study.position(0);
    let main = study.main_point.index();
    let mut q: Vec<f64> = q.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
    for _ in 0..30 {
        mech.check_joint_limits(&q).ok()?;
        let eq = statics::solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).ok()?;
        let sens = sensitivity_for(mech, &eq, &[point]).ok()?;
        let geo = flexloop_model::mechanism::LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
        let e = geo.point_position(mech.control_points[main]) - target;
        if e.norm() < 1e-12 {
            let ok = eq.stable
                && slacks(mech, &file.scene.planner_limits, &eq, &sens)
                    .iter()
                    .all(|s| s.value > 0.0);
            let s = statics::probe_stiffness(&sens.compliance[point], study.direction)?;
            return ok.then_some(s);
        }
        let jm = &sens.positions[main];
        let dq = jm.transpose()
            * (jm * jm.transpose()).try_inverse()?
            * DVector::from_column_slice(e.as_slice());
        q.iter_mut().zip(dq.iter()).for_each(|(a, b)| *a -= b);
    }
    None
}

#[test]
fn far_targets_give_extremes_no_other_plan_and_no_nudge_exceeds() {
    let (file, study) = one();
    let row = study.run(0).expect("grid run");
    assert_eq!(
        row["far_targets_are_extremes"], true,
        "an outline plan found a stiffness beyond the far targets: {row:#}"
    );
    let paper = study.run(1).expect("paper run");
    let (p2, p4) = (
        flexloop_model::mechanism::ControlPointId::new(2).unwrap(),
        flexloop_model::mechanism::ControlPointId::new(4).unwrap(),
    );
    let lo = |p| {
        study
            .extreme_plan(study.position(0), p, false)
            .map(|pl| study.stiffness_at_points(&pl))
            .unwrap()
    };
    let hi = |p| {
        study
            .extreme_plan(study.position(0), p, true)
            .map(|pl| study.stiffness_at_points(&pl))
            .unwrap()
    };
    let (lo2, hi2, lo4, hi4) = (
        lo(p2)[0].unwrap(),
        hi(p2)[0].unwrap(),
        lo(p4)[1].unwrap(),
        hi(p4)[1].unwrap(),
    );
    assert!(lo2 < hi2 && lo4 < hi4);
    // The distributions' plans (other targets, same held position) stay within the ranges.
    for d in paper["distributions"].as_array().unwrap() {
        for t in d["targets"].as_array().unwrap() {
            let s = t["achieved"].as_f64().unwrap();
            let (l, h) = match t["point"].as_u64() {
                Some(2) => (lo2, hi2),
                Some(4) => (lo4, hi4),
                _ => continue,
            };
            assert!(
                s >= l * (1.0 - SHARE) && s <= h * (1.0 + SHARE),
                "{} at P{}: {s} outside [{l}, {h}]",
                d["name"],
                t["point"]
            );
        }
    }
    // Nudges of the P2 maximum's plan along the manifold, in 8 tangent directions.
    let plan = study.extreme_plan(study.position(0), p2, true).unwrap();
    let mech = &file.scene.mechanism;
    let sens = sensitivity_for(mech, &plan.equilibrium, &[p2.index()]).unwrap();
    let z = null_space_basis(&sens.positions[study.main_point.index()]).unwrap();
    let mut feasible = 0;
    for k in 0..8 {
        let a = std::f64::consts::TAU * k as f64 / 8.0;
        let step = (z.column(0) * a.cos() + z.column(1) * a.sin()) * NUDGE;
        if let Some(s) = nudged(&file, &study, &plan.q, step, p2.index()) {
            feasible += 1;
            assert!(
                s <= hi2 * (1.0 + SHARE),
                "nudge {k} raises P2 to {s} above the maximum {hi2}"
            );
        }
    }
    assert!(
        feasible >= 3,
        "only {feasible} of 8 nudges kept the rules: the check says nothing"
    );
}

#[test]
fn rows_are_finite_deterministic_and_reported() {
    let (_, study) = one();
    assert_eq!(study.runs(), 2);
    let rows: Vec<_> = (0..study.runs()).map(|i| study.run(i).unwrap()).collect();
    let again = study.run(0).unwrap();
    assert_eq!(
        serde_json::to_string(&rows[0]).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
    let text = serde_json::to_string(&rows).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf"));
    let report = study.report(&rows).unwrap();
    assert_eq!(report.json["rows"].as_array().unwrap().len(), 2);
    assert!(
        report.markdown.contains("(i) is not reachable"),
        "{}",
        report.markdown
    );
    assert!(report.figures.iter().all(|f| f.svg.starts_with("<svg")));
}

#[test]
fn bad_atlas_sections_name_the_key_and_the_fix() {
    let m = invalid_message("atlas-bad.toml");
    assert!(m.contains("`nz`") && m.contains("remove or rename"), "{m}");
    let m = invalid_message("atlas-impossible.toml");
    assert!(m.contains("points") && m.contains("P1..P5"), "{m}");
}

#[test]
fn two_shards_merge_to_the_bytes_of_the_whole() {
    use flexloop_study::{merge, run_shard, write_report, Shard};
    let (file, study) = one();
    let root = std::env::temp_dir().join(format!("flexloop-study-atlas-{}", std::process::id()));
    let (whole, parts) = (root.join("whole"), root.join("parts"));
    let quiet = |_: usize, _: usize| {};
    run_shard(&file, &study, Shard::WHOLE, &whole, 1, &quiet).unwrap();
    for k in 0..2 {
        run_shard(&file, &study, Shard::new(k, 2).unwrap(), &parts, 1, &quiet).unwrap();
    }
    let reports: Vec<Vec<(String, Vec<u8>)>> = [&whole, &parts]
        .iter()
        .map(|dir| {
            let (_, rows) = merge(&[dir.to_path_buf()]).unwrap();
            let out = dir.join("report");
            let written = write_report(&out, &file, &study.report(&rows).unwrap()).unwrap();
            written
                .files
                .iter()
                .map(|f| {
                    (
                        f.file_name().unwrap().to_string_lossy().into_owned(),
                        std::fs::read(f).unwrap(),
                    )
                })
                .collect()
        })
        .collect();
    assert_eq!(reports[0], reports[1]);
    std::fs::remove_dir_all(&root).ok();
}
