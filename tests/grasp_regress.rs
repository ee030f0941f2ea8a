//! Grasp scenes and the regression runner: the paper's sponge finding, determinism across runs
//! and job counts, and bad scenes ending with a clear error while the others still run.

mod common;

use common::{crate_path, flexloop};
use flexloop_experiment::{Event, Outcome, Phase, Recorder, RunInfo, Sample, TickRecord};
use flexloop_regress::{discover, run_suite};
use std::path::{Path, PathBuf};

fn paper_scenes() -> Vec<PathBuf> {
    [
        "grasp-octagon-i",
        "grasp-octagon-ii",
        "grasp-sponge-i",
        "grasp-sponge-ii",
    ]
    .iter()
    .map(|n| crate_path(&format!("scenes/{n}.toml")))
    .collect()
}

fn margin(summary: &flexloop_regress::Summary, scene: &str) -> f64 {
    let s = summary.scenes.iter().find(|s| s.scene == scene).unwrap();
    s.metrics.as_ref().unwrap().grasp_margin_n
}

#[test]
fn the_bundled_suite_passes_and_distribution_i_holds_the_sponge_better() {
    let summary = run_suite(&paper_scenes(), None, 2, None, &|_| {}).unwrap();
    for s in &summary.scenes {
        assert!(s.pass, "{}: {:?} {:?}", s.scene, s.error, s.checks);
        assert!(s.metrics.as_ref().unwrap().held);
    }
    // Every metric is read from the run's metrics as `summary.json` names them: a metric that
    // is not a derived ratio is the stored field of its name, with the same value.
    for s in &summary.scenes {
        let m = s.metrics.as_ref().unwrap();
        let json = serde_json::to_value(m).unwrap();
        for metric in flexloop_regress::Metric::ALL {
            let read = metric.read(m);
            match (json.get(metric.name()), read) {
                (Some(v), Some(flexloop_regress::MetricValue::Bool(b))) => {
                    assert_eq!(metric.unit(), flexloop_regress::Unit::Flag);
                    assert_eq!(v.as_bool(), Some(b), "{metric}");
                }
                (Some(v), Some(flexloop_regress::MetricValue::Number(x))) => {
                    assert_ne!(metric.unit(), flexloop_regress::Unit::Flag);
                    assert_eq!(v.as_f64(), Some(x), "{metric}");
                }
                (None, _) => assert_eq!(metric.unit(), flexloop_regress::Unit::Ratio, "{metric}"),
                (Some(_), None) => panic!("{metric}: a stored field read as undefined"),
            }
        }
    }
    // The paper: the sponge cube is held surely with (i), the narrow stiff centre squeezing it.
    assert!(margin(&summary, "grasp-sponge-i") > margin(&summary, "grasp-sponge-ii"));
    // Both pads press the sponge in and compress it.
    for name in ["grasp-sponge-i", "grasp-sponge-ii"] {
        let m = summary
            .scenes
            .iter()
            .find(|s| s.scene == name)
            .unwrap()
            .metrics
            .clone()
            .unwrap();
        assert!(
            m.compression_m > 5e-4 && m.squeeze_force_n > 0.5,
            "{name}: {m:?}"
        );
    }
}

#[test]
fn runs_are_identical_across_repeats_and_job_counts() {
    let files = paper_scenes();
    let a = serde_json::to_string(&run_suite(&files, None, 1, None, &|_| {}).unwrap()).unwrap();
    let b = serde_json::to_string(&run_suite(&files, None, 2, None, &|_| {}).unwrap()).unwrap();
    assert_eq!(a, b);
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexloop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("scenes/mechanisms")).unwrap();
    std::fs::create_dir_all(d.join("assets")).unwrap();
    // The files the scenes name, at the same places relative to them.
    for part in [
        "assets/materials.toml",
        "scenes/mechanisms/prototype-10r.toml",
    ] {
        std::fs::copy(crate_path(part), d.join(part)).unwrap();
    }
    d
}

/// Sponge (i)'s scene without its comparison with (ii), which these suites do not hold.
fn sponge_text() -> String {
    std::fs::read_to_string(crate_path("scenes/grasp-sponge-i.toml"))
        .unwrap()
        .replace("grasp_margin_n = { above = \"grasp-sponge-ii\" }\n", "")
}

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join("scenes").join(name), text).unwrap();
}

#[test]
fn bad_scenes_end_with_a_clear_error_and_the_others_still_run() {
    let dir = temp_dir("bad");
    let good = sponge_text();
    write(&dir, "a-good.toml", &good);
    // The cube placed 3 cm low: it overlaps the lower robot at the start.
    write(
        &dir,
        "b-overlap.toml",
        &good
            .replace("name = \"grasp-sponge-i\"", "name = \"overlap\"")
            .replace("gap = 0.42", "gap = 0.42\nobject_offset = [0.0, -0.03]"),
    );
    write(
        &dir,
        "c-material.toml",
        &good
            .replace("name = \"grasp-sponge-i\"", "name = \"material\"")
            .replace(
                "material = \"polyurethane-sponge\"",
                "material = \"memory-foam\"",
            ),
    );
    // The cube 0.2 m to the side: the robots close on empty space.
    write(
        &dir,
        "d-never-closes.toml",
        &good
            .replace("name = \"grasp-sponge-i\"", "name = \"never-closes\"")
            .replace("gap = 0.42", "gap = 0.42\nobject_offset = [0.2, 0.0]"),
    );
    // A 10 ms step (the control loop ticking with it): the explicit springs of the light
    // links blow up.
    write(
        &dir,
        "e-blows-up.toml",
        &good
            .replace("name = \"grasp-sponge-i\"", "name = \"blows-up\"")
            .replace("timestep = 0.000125", "timestep = 0.01")
            .replace("rate_hz = 8000", "rate_hz = 100"),
    );
    write(&dir, "f-truncated.toml", &good[..good.len() / 2]);
    let out = dir.join("out");
    let files = discover(&dir.join("scenes")).unwrap();
    // The truncated file lost its [expect] section with its second half: it is not a regression
    // scene any more and is left out.
    assert_eq!(files.len(), 5, "{files:?}");
    let summary = run_suite(&files, Some(&out), 2, None, &|_| {}).unwrap();
    let get = |n: &str| {
        summary
            .scenes
            .iter()
            .find(|s| s.scene == n)
            .unwrap_or_else(|| panic!("{n} missing"))
    };
    assert!(get("grasp-sponge-i").pass);
    let overlap = get("overlap");
    assert!(
        !overlap.pass
            && overlap
                .error
                .as_ref()
                .unwrap()
                .contains("overlaps robot lower"),
        "{overlap:?}"
    );
    let material = summary
        .scenes
        .iter()
        .find(|s| s.scene == "c-material")
        .unwrap();
    let e = material.error.as_ref().unwrap();
    assert!(
        e.contains("c-material.toml:")
            && e.contains("unknown material `memory-foam`")
            && e.contains("polyurethane-sponge"),
        "{e}"
    );
    let never = get("never-closes");
    assert!(
        !never.pass
            && never
                .error
                .as_ref()
                .unwrap()
                .contains("did not hold: at the end of the hold neither"),
        "{never:?}"
    );
    assert!(never
        .checks
        .iter()
        .any(|c| c.metric == flexloop_regress::Metric::Held && !c.pass));
    let blown = get("blows-up");
    assert!(
        !blown.pass && blown.error.as_ref().unwrap().contains("blew up"),
        "{blown:?}"
    );
    // Everything that ran was written, and the summary lists every scene.
    assert!(out.join("grasp-sponge-i.json").exists() && out.join("grasp-sponge-i.csv").exists());
    assert!(out.join("never-closes.csv").exists());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["scenes"].as_array().unwrap().len(), 5);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn regress_cli_prints_the_table_and_exits_1_on_a_failure() {
    let dir = temp_dir("cli");
    write(&dir, "a-good.toml", &sponge_text());
    let (code, out, err) = flexloop(&[
        "regress",
        dir.join("scenes").to_str().unwrap(),
        "--jobs",
        "1",
    ]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(
        out.contains("margin_over_squeeze") && out.contains("1 of 1 scenes pass"),
        "{out}"
    );
    write(
        &dir,
        "b-never.toml",
        &sponge_text()
            .replace("name = \"grasp-sponge-i\"", "name = \"never\"")
            .replace("gap = 0.42", "gap = 0.42\nobject_offset = [0.2, 0.0]"),
    );
    let (code, out, _) = flexloop(&[
        "regress",
        dir.join("scenes").to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
        "--results",
        dir.join("results").to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("1 of 2 scenes pass"));
    assert!(dir.join("out/summary.json").exists());
    // The results document: headed by the command, the machine and the date, the figures those
    // of the run (the margin as summary.json has it), the scene that failed as an error row.
    let results = std::fs::read_to_string(dir.join("results/regress.md")).unwrap();
    assert!(
        results.starts_with("<!-- written by: flexloop regress -->\n"),
        "{results}"
    );
    assert!(
        results.contains(" (UTC), on ") && results.contains(" cores of "),
        "{results}"
    );
    assert!(results.contains("1 of 2 scenes pass"), "{results}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap())
            .unwrap();
    let good = summary["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["scene"] == "grasp-sponge-i")
        .unwrap();
    let margin = good["metrics"]["grasp_margin_n"].as_f64().unwrap();
    assert!(
        results.contains(&format!("| grasp-sponge-i | {margin:.3} N |")),
        "{margin} not in {results}"
    );
    assert!(results.contains("| never | error: "), "{results}");
    // The report: the table, the picture at the hold and the SVG plots of each scene that ran.
    let report = std::fs::read_to_string(dir.join("out/report.html")).unwrap();
    assert!(
        report.contains("1 of 2 scenes pass") && report.contains("<td>margin_over_squeeze</td>")
    );
    assert!(report.contains("<img src=\"grasp-sponge-i.png\""));
    assert!(
        report.matches("<svg").count() >= 3,
        "force, slip and stiffness plots"
    );
    assert!(dir.join("out/grasp-sponge-i.png").exists());
    let (code, out, err) = flexloop(&[
        "run",
        dir.join("scenes/a-good.toml").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["held"], true);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn contact_points_add_up_to_the_contact_forces_and_balance_on_the_held_octagon() {
    // While the octagon is held (table setting, no pull), the two robots' contact forces on it
    // are equal and opposite, less the table's sliding friction on a 2.5 g object (at most
    // 0.3 × 2.5e-3 kg × 9.81 m/s² = 7.4 mN; the scene's table friction is lower). Each contact
    // point's force, summed per robot, is the robot's total contact force to rounding.
    let scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let grasp = scene.grasp.clone().unwrap();
    /// Checks every sample's contacts against its series row.
    struct Balance {
        held_rows: usize,
    }
    impl Recorder for Balance {
        fn start(&mut self, _: &RunInfo<'_>) {}
        fn tick(&mut self, _: &TickRecord<'_>) {}
        fn event(&mut self, _: &Event) {}
        fn finish(&mut self, _: &Outcome<'_>) {}
        fn sample(&mut self, s: &Sample<'_>) {
            let (Some(snapshot), Some(row)) = (s.snapshot, s.grasp) else {
                panic!("the simulated rig observes every sample");
            };
            let per_robot = |r: usize| -> flexloop_model::mechanism::Point {
                snapshot
                    .contacts
                    .iter()
                    .filter(|c| c.robot == r)
                    .map(|c| c.force)
                    .sum()
            };
            let (lower, upper) = (per_robot(0), per_robot(1));
            assert!((lower.norm() - row.lower_contact_n).abs() < 1e-9 * (1.0 + lower.norm()));
            assert!((upper.norm() - row.upper_contact_n).abs() < 1e-9 * (1.0 + upper.norm()));
            if row.phase == Phase::Hold && row.lower_contact_n > 0.1 {
                self.held_rows += 1;
                let net = (lower + upper).norm();
                assert!(net < 7.4e-3, "t = {:.2} s: net {net:.2e} N", row.time_s);
                // The lower robot pushes up, the upper down.
                assert!(lower.y > 0.0 && upper.y < 0.0);
            }
        }
    }
    let mut balance = Balance { held_rows: 0 };
    flexloop_run::simulate_grasp(&scene, &grasp, &mut balance).unwrap();
    let held_rows = balance.held_rows;
    assert!(held_rows > 10, "{held_rows} rows of hold with contact");
}

#[test]
fn a_grasp_without_the_observer_runs_to_the_hold_and_says_what_it_skipped() {
    // What a real rig measures: joints and control points, no contacts and no object pose. The
    // protocol runs the same phases up to the hold, records every tick, and reports the pull as
    // skipped for want of the observer.
    use flexloop_experiment::grasp::{run_grasp, GraspPlan};
    use flexloop_rig::{RigPort, SensorKind, WithoutObserver};
    struct Events(Vec<Event>, usize);
    impl Recorder for Events {
        fn start(&mut self, _: &RunInfo<'_>) {}
        fn tick(&mut self, _: &TickRecord<'_>) {
            self.1 += 1;
        }
        fn sample(&mut self, s: &Sample<'_>) {
            assert!(s.snapshot.is_none() && s.grasp.is_none());
            assert_eq!(s.control_points.len(), 2);
        }
        fn event(&mut self, e: &Event) {
            self.0.push(e.clone());
        }
        fn finish(&mut self, _: &Outcome<'_>) {}
    }
    let scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let grasp = scene.grasp.clone().unwrap();
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let world = flexloop_sim::build_grasp_world(&scene, &grasp, &plan.q_start).unwrap();
    let rig =
        flexloop_sim::SimRig::new(world, &flexloop_sim::GRASP_ROBOTS, 1.0 / scene.control_rate)
            .unwrap();
    let mut blind = WithoutObserver(rig);
    let mut rec = Events(Vec::new(), 0);
    let run = run_grasp(&scene, &grasp, &plan, &mut blind, &mut rec).unwrap();
    assert!(run.metrics.is_none() && run.hold_snapshot.is_none());
    let p = grasp.protocol;
    let expected =
        ((p.settle_time + grasp.close_time + grasp.hold_time) * scene.control_rate).round();
    assert_eq!(run.ticks as f64, expected);
    assert_eq!(rec.1 as u64, run.ticks);
    assert!(rec.0.iter().any(|e| matches!(
        e,
        Event::Skipped {
            phase: Phase::Pull,
            missing: SensorKind::Observer,
            ..
        }
    )));
    assert!(rec.0.iter().any(|e| matches!(
        e,
        Event::Phase {
            phase: Phase::Hold,
            ..
        }
    )));
    // The rig is left inactive.
    assert_eq!(blind.lifecycle(), flexloop_rig::Lifecycle::Inactive);
}

#[test]
fn expectations_may_compare_scenes_and_name_a_missing_one() {
    // The octagon scenes with relations between them: (ii)'s margin above its own (false by
    // construction: a failing check), (i)'s squeeze above (ii)'s (true: its centre is stiffer),
    // and one naming a scene that is not in the suite.
    let dir = temp_dir("relations");
    let text = |n: &str| std::fs::read_to_string(crate_path(&format!("scenes/{n}.toml"))).unwrap();
    write(
        &dir,
        "grasp-octagon-i.toml",
        &text("grasp-octagon-i").replace(
            "contact_points = { min = 2 }",
            "contact_points = { min = 2 }\nsqueeze_force_n = { above = \"grasp-octagon-ii\" }\nslip_m = { below = \"grasp-octagon-iii\" }",
        ),
    );
    write(
        &dir,
        "grasp-octagon-ii.toml",
        &text("grasp-octagon-ii").replace(
            "contact_points = { min = 2 }",
            "contact_points = { min = 2 }\ngrasp_margin_n = [{ min = 0.5 }, { above = \"grasp-octagon-ii\" }]",
        ),
    );
    let files = discover(&dir.join("scenes")).unwrap();
    let summary = run_suite(&files, None, 2, None, &|_| {}).unwrap();
    let check = |scene: &str, metric: &str, expected: &str| {
        summary
            .scenes
            .iter()
            .find(|s| s.scene == scene)
            .unwrap()
            .checks
            .iter()
            .find(|c| c.metric.name() == metric && c.expected.contains(expected))
            .unwrap_or_else(|| panic!("{scene} {metric} {expected}"))
            .clone()
    };
    let squeeze = check("grasp-octagon-i", "squeeze_force_n", "grasp-octagon-ii");
    assert!(squeeze.pass, "{squeeze:?}");
    let missing = check("grasp-octagon-i", "slip_m", "grasp-octagon-iii");
    assert!(
        !missing.pass && missing.got.contains("not in this suite"),
        "{missing:?}"
    );
    let itself = check("grasp-octagon-ii", "grasp_margin_n", "grasp-octagon-ii");
    assert!(!itself.pass, "{itself:?}");
    // The bound still holds, and a failing relation fails the scene.
    assert!(check("grasp-octagon-ii", "grasp_margin_n", "≥").pass);
    for s in &summary.scenes {
        assert!(!s.pass, "{}", s.scene);
    }
}

#[test]
fn the_disturbance_study_keeps_coulomb_and_heads_the_report() {
    // The octagon scenes under the study's four disturbances: the tangential row is the scene's
    // own regression run (the same margin), every run that slid stays within Coulomb's bound
    // where it started to slide, and the report opens with the paper's-finding table.
    use flexloop_regress::study::{disturbance_study, orderings, StudyCase};
    let files: Vec<PathBuf> = ["grasp-octagon-i", "grasp-octagon-ii"]
        .iter()
        .map(|n| crate_path(&format!("scenes/{n}.toml")))
        .collect();
    let rows = disturbance_study(&files, 2);
    assert_eq!(rows.len(), 2 * StudyCase::ALL.len());
    let summary = run_suite(&files, None, 2, None, &|_| {}).unwrap();
    for r in &rows {
        let m = r
            .metrics
            .as_ref()
            .unwrap_or_else(|| panic!("{} / {}: {:?}", r.scene, r.disturbance, r.error));
        if let (Some(onset), Some(bound)) = (m.slide_onset_n, m.coulomb_bound_n) {
            assert!(
                onset <= bound,
                "{} / {}: {onset} > {bound}",
                r.scene,
                r.disturbance
            );
        }
        if r.disturbance == StudyCase::Tangential.label() {
            assert_eq!(m.grasp_margin_n, margin(&summary, &r.scene), "{}", r.scene);
        }
    }
    let order = orderings(&rows);
    assert_eq!(order.len(), StudyCase::ALL.len());
    assert!(order
        .iter()
        .all(|o| o.margins.len() == 2 && o.paper == flexloop_regress::Distribution::Ii));
    // The tie band is half a tick's pull growth of the scenes' (shared) pull rate and control
    // rate.
    let scene = flexloop_scene::load(&files[0]).unwrap();
    let tick_growth = scene.grasp.unwrap().load_rate / scene.control_rate;
    assert!(order.iter().all(|o| o.tie_band_n == 0.5 * tick_growth));
    let html =
        flexloop_regress::report::report_html_with_studies(&summary, Some((&rows, &order)), None);
    let study = html.find("The paper's finding under disturbances").unwrap();
    let suite = html.find("scenes pass").unwrap();
    assert!(study < suite, "the study's table comes first");
}

#[test]
fn the_size_study_scales_the_object_and_keeps_its_faces_where_the_plan_holds() {
    use flexloop_regress::study::{orderings, resized, size_in_links, size_study, SIZES_IN_LINKS};
    for name in ["grasp-octagon-i", "grasp-sponge-i"] {
        let scene = flexloop_scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap();
        let spec = scene.grasp.clone().unwrap();
        let link = scene.mechanism.spring.link_lengths[0];
        let face = |s: &flexloop_scene::GraspSpec| 0.5 * s.gap - s.half_height();
        for size in SIZES_IN_LINKS {
            let r = resized(&spec, size, link);
            assert!(
                (size_in_links(&r, link) - size).abs() < 1e-12,
                "{name} {size}"
            );
            assert!((face(&r) - face(&spec)).abs() < 1e-12, "{name} {size}");
            // The same density: mass goes as the area.
            let area_ratio = (size / size_in_links(&spec, link)).powi(2);
            let rel = r.object.mass() / spec.object.mass() / area_ratio - 1.0;
            assert!(rel.abs() < 1e-12, "{name} {size}: {rel}");
        }
    }
    // One scene through the study: every size runs and holds.
    let rows = size_study(&[crate_path("scenes/grasp-octagon-i.toml")], 2);
    assert_eq!(rows.len(), SIZES_IN_LINKS.len());
    for (r, size) in rows.iter().zip(SIZES_IN_LINKS) {
        assert!((r.size_in_links - size).abs() < 1e-12);
        let m = r
            .metrics
            .as_ref()
            .unwrap_or_else(|| panic!("{size}: {:?}", r.error));
        assert!(m.held, "{size}");
    }
    assert_eq!(orderings(&rows).len(), SIZES_IN_LINKS.len());
}

#[test]
fn a_malformed_relation_names_the_file_and_the_forms() {
    use flexloop_regress::{parse_expectations, Expectation};
    let path = Path::new("scenes/x.toml");
    for bad in [
        "grasp_margin_n = { above = 3 }",
        "grasp_margin_n = { above = \"grasp-sponge-ii\", value = 1.0 }",
        "grasp_margin_n = []",
        "grasp_margin_n = [true, { below = 2 }]",
    ] {
        let table: toml::Table = bad.parse().unwrap();
        let e = parse_expectations(&table, path).unwrap_err().to_string();
        assert!(
            e.contains("scenes/x.toml")
                && e.contains("grasp_margin_n")
                && e.contains("above = \"SCENE\""),
            "{bad}: {e}"
        );
    }
    let table: toml::Table =
        "grasp_margin_n = [{ value = 1.0, tolerance = 0.1 }, { below = \"b\" }]"
            .parse()
            .unwrap();
    let e = parse_expectations(&table, path).unwrap();
    assert_eq!(e.len(), 2);
    assert_eq!(e[1].1, Expectation::Below("b".into()));
}

#[test]
fn a_control_rate_that_is_no_whole_number_of_steps_is_refused() {
    // The octagon scenes step at 0.5 ms: a 4 kHz control loop would tick every half step.
    let mut scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    scene.control_rate = 4000.0;
    let grasp = scene.grasp.clone().unwrap();
    let err = flexloop_run::simulate_grasp(&scene, &grasp, &mut flexloop_experiment::NoRecorder)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("rate_hz") && err.contains("2000.0 Hz"),
        "{err}"
    );
}

#[test]
fn the_squeeze_is_the_centres_secant_stiffness_not_its_planned_k3() {
    // The octagon (i) grasp's centre point, on the analytic model alone: pushed back along the
    // squeeze axis by a small load it gives back the plan's K₃ (the secant tends to the tangent:
    // within 0.5 % at 1 mN, a finite-difference check of the probe stiffness), but the hold's
    // 1.82 N bends it 3.9 mm, where the arch has softened to less than half of K₃. That is why
    // a grasp's squeeze is not K₃ times the planned 4 mm, and the simulated hold says the same
    // (its centre_stiffness_ratio, measured 0.446; its centre_deflection_ratio is checked by
    // the scene's [expect]).
    use flexloop_experiment::grasp::GraspPlan;
    use flexloop_model::mechanism::{LoopGeometry, Point};
    use flexloop_model::statics::{
        control_point_stiffness, solve, PointLoad, SolveOptions, Start, StiffnessMethod,
    };
    let scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let spec = scene.grasp.clone().unwrap();
    let plan = GraspPlan::new(&scene, &spec).unwrap();
    let mech = &scene.mechanism;
    let main = spec.main_point;
    let options = SolveOptions::default();
    let free = solve(mech, &plan.q_grasp, Start::Scratch, &[], &options).unwrap();
    let k3 = control_point_stiffness(mech, &free, StiffnessMethod::Exact).unwrap()[main.index()]
        .probe(nalgebra::Vector2::new(0.0, 1.0))
        .unwrap();
    let height = |eq: &flexloop_model::statics::Equilibrium| {
        LoopGeometry::new(&mech.spring, eq.tips, &eq.theta)
            .point_position(mech.control_points[main.index()])
            .y
    };
    let secant = |load: f64| {
        let loads = [PointLoad {
            point: main,
            force: Point::new(0.0, -load),
        }];
        let bent = solve(
            mech,
            &plan.q_grasp,
            Start::Warm(&free.theta),
            &loads,
            &options,
        )
        .unwrap();
        let deflection = height(&free) - height(&bent);
        (load / deflection, deflection)
    };
    let (small, _) = secant(1e-3);
    let (held, deflection) = secant(1.82);
    println!(
        "K3 {k3:.1} N/m; secant at 1 mN {small:.1} N/m; at 1.82 N {held:.1} N/m over {:.2} mm ({:.3} of K3)",
        1e3 * deflection,
        held / k3
    );
    assert!(
        (small / k3 - 1.0).abs() < 5e-3,
        "secant {small} against K3 {k3}"
    );
    assert!(
        held < 0.5 * k3,
        "the held secant {held} N/m against K3 {k3} N/m"
    );
    assert!(
        (deflection - 3.9e-3).abs() < 0.2e-3,
        "deflection {deflection} m"
    );
}

#[test]
fn planning_around_the_object_gives_the_ceilings_plans() {
    // Planned around the object's outline (every spring link but the centre's kept outside it,
    // moved in by the squeeze for the grasp) instead of under the 3 mm ceiling, the bundled
    // scenes' grasps come out the same to within 1e-6 rad of every actuator angle (measured
    // under 1e-7: what is left is the two rules' barrier terms, whose weight ends at 1e-6):
    // neither rule binds, and what keeps the spring part flat is the stiffness targets, not
    // the ceiling.
    use flexloop_experiment::grasp::GraspPlan;
    for name in [
        "grasp-octagon-i",
        "grasp-octagon-ii",
        "grasp-sponge-i",
        "grasp-sponge-ii",
    ] {
        let scene = flexloop_scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap();
        let mut spec = scene.grasp.clone().unwrap();
        let under = GraspPlan::new(&scene, &spec).unwrap();
        spec.protocol.plan_around_object = true;
        let around = GraspPlan::new(&scene, &spec).unwrap();
        let diff = common::max_abs_diff(&under.q_grasp, &around.q_grasp);
        let start = common::max_abs_diff(&under.q_start, &around.q_start);
        println!("{name}: grasp {diff:.2e} rad, start {start:.2e} rad apart");
        assert!(
            diff < 1e-6 && start < 1e-6,
            "{name}: {diff} and {start} rad apart"
        );
    }
}

#[test]
fn closing_by_force_reaches_the_asked_squeeze() {
    // Octagon (i) closed to 1.5 N instead of by the 4 mm push: the model finds the push at
    // which its centre point, loaded by 1.5 N, comes back to the face; in the simulation the
    // hold then squeezes within 3 % of 1.5 N (measured 1.481 N, 1.3 % short: the 2.67 mm push
    // also sinks the link about 0.1 mm into the stiffened contact, which the model leaves out;
    // the arch's tangent stiffness there is below its secant, so that costs less than 0.1/2.67
    // of the force).
    use flexloop_experiment::grasp::GraspPlan;
    let scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let mut spec = scene.grasp.clone().unwrap();
    let by_position = GraspPlan::new(&scene, &spec).unwrap();
    spec.squeeze_force = Some(1.5);
    let by_force = GraspPlan::new(&scene, &spec).unwrap();
    println!(
        "push {:.3} mm by position, {:.3} mm for 1.5 N",
        1e3 * by_position.depth,
        1e3 * by_force.depth
    );
    assert!(
        by_force.depth < by_position.depth,
        "1.5 N asks less than the 1.82 N of 4 mm"
    );
    let run =
        flexloop_run::simulate_grasp(&scene, &spec, &mut flexloop_experiment::NoRecorder).unwrap();
    let squeeze = run.metrics.unwrap().squeeze_force_n;
    println!("squeeze {squeeze:.4} N");
    assert!((squeeze / 1.5 - 1.0).abs() < 0.03, "squeeze {squeeze} N");
}
