//! The paper's instruments through the rig protocol: the emulator's linear stage with its force
//! gauge (the probe) or its load cell (the pull), served to the experiments by the bridge's
//! `ForceGauge` and `PullActuator` ports. The stiffness experiment on the prototype at P2, P3
//! and P4 through the emulated rig agrees with the simulated probe; `flexloop compare` of the
//! two probe logs reports both stiffnesses; a rig without a gauge refuses the probe by name; a
//! grasp runs whole through the emulated rig, its pull through the load cell, and its margin
//! agrees with the simulated grasp's.
//! Every emulator here runs in lockstep, so the machine's load cannot break the tests.

mod common;
#[path = "common/in_process.rs"]
mod in_process;

use common::{crate_path, flexloop, path};
use flexloop_experiment::grasp::{run_grasp, GraspPlan};
use flexloop_experiment::probe::{run_probe, ProbeMeasurement, ProbeRequest, ProbeSettings};
use flexloop_experiment::{ExperimentError, NoRecorder};
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_rig::{
    joints_of, BridgeSettings, JointCommand, RigBridge, RigError, RigPort, SensorKind,
    DEFAULT_GAUGE_STIFFNESS,
};
use flexloop_scene::Scene;
use flexloop_sim::emulator::EmulatorSettings;
use flexloop_sim::instruments::InstrumentSettings;
use in_process::Emulator;
use std::path::Path;

/// Serves `scene`'s emulated world with `instruments`, in lockstep.
fn lockstep(scene: &Scene, instruments: Option<InstrumentSettings>) -> Emulator {
    let rig = flexloop_run::emulated_world(scene).unwrap();
    let mut settings = EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    settings.lockstep = true;
    settings.realtime = false;
    settings.instruments = instruments;
    Emulator::serve(rig, settings)
}

/// The bridge to `emulator` for `robots` robots of the scene.
fn bridge(emulator: &Emulator, scene: &Scene, robots: &[&str]) -> RigBridge {
    let names: Vec<String> = robots.iter().map(|s| s.to_string()).collect();
    RigBridge::connect(
        &emulator.address,
        joints_of(&scene.mechanism, &scene.drive, &names),
        &scene.drive,
        BridgeSettings::for_drive(&scene.drive),
    )
    .unwrap()
}

fn scene(name: &str) -> Scene {
    flexloop_scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap()
}

/// The prototype's rest configuration, as `scenes/paper-10r.toml` places its robot, rad.
fn rest_q(scene: &Scene) -> Vec<f64> {
    scene.robots[0].q.clone()
}

/// The paper's push: perpendicular to the ground link.
const PUSH: Point = Point::new(0.0, 1.0);

/// The probe of `point` through the emulated rig in lockstep, its log written to `dir`.
fn rig_probe(scene: &Scene, point: ControlPointId, dir: &Path) -> ProbeMeasurement {
    let q = rest_q(scene);
    let instruments = flexloop_run::emulated_instruments(scene, Some((point, PUSH)));
    let emulator = lockstep(scene, instruments);
    let mut rig = bridge(&emulator, scene, &["robot0"]);
    let name = format!("rig-probe-{point}");
    let (m, _) = flexloop_run::with_recorders(&name, &scene.mechanism, Some(dir), None, |rec| {
        let req = ProbeRequest {
            mechanism: &scene.mechanism,
            q: &q,
            robot: 0,
            point,
            direction: PUSH,
        };
        Ok(run_probe(
            scene,
            &req,
            &ProbeSettings::default(),
            &mut rig,
            rec,
        )?)
    })
    .unwrap();
    rig.shutdown().unwrap();
    emulator.report();
    m
}

/// The simulated probe of `point` (what `flexloop probe` runs on its default backend), its
/// log written to `dir`.
fn sim_probe(scene: &Scene, point: ControlPointId, dir: &Path) -> ProbeMeasurement {
    let q = rest_q(scene);
    let name = format!("sim-probe-{point}");
    let (m, _) = flexloop_run::with_recorders(&name, &scene.mechanism, Some(dir), None, |rec| {
        flexloop_run::simulate_probe(
            scene,
            &scene.drive,
            &q,
            point,
            PUSH,
            &ProbeSettings::default(),
            rec,
        )
    })
    .unwrap();
    m
}

/// How far the emulated rig's probe may be from the simulated one: 1 %. Both push the same
/// simulated gauge into the same world; they differ in what holds the joints (the rig core's
/// servos on encoder counts, commanded at the rig's 1 kHz, against the simulated rig's servos
/// at the scene's 4 kHz) and in what the probe reads (the protocol's 1 µm tracker steps, up to
/// 2 % of the first 27 µm sample's displacement, which the cubic fit's slope at zero weighs
/// most, and the gauge's 0.1 mN steps). Measured: P2 −0.67 %, P3 +0.50 %, P4 −0.71 %. The
/// simulated probe itself comes within 0.03 % of the analytic value here, so 1 % still fails a
/// gauge read with the wrong scale or zero, a stage that stops short of its targets, or a
/// force sample of another time than the point's reading.
const RIG_PROBE_AGREEMENT: f64 = 0.01;

#[test]
fn the_probe_through_the_rig_agrees_with_the_simulated_probe_at_p2_p3_p4() {
    let scene = scene("paper-10r");
    let dir = std::env::temp_dir().join(format!("flexloop-rig-probe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for n in [2, 3, 4] {
        let point = ControlPointId::new(n).unwrap();
        let sim = sim_probe(&scene, point, &dir);
        let rig = rig_probe(&scene, point, &dir);
        let error =
            (rig.measured_stiffness - sim.measured_stiffness).abs() / sim.measured_stiffness;
        println!(
            "{point}: rig {:.2} N/m, sim {:.2} N/m, analytic {:.2?} N/m: {:.3} % apart",
            rig.measured_stiffness,
            sim.measured_stiffness,
            sim.analytic_stiffness,
            100.0 * error
        );
        assert!(!rig.beyond_resolution && !rig.torque_saturated, "{rig:?}");
        assert!(
            error < RIG_PROBE_AGREEMENT,
            "{point}: {:.3} %",
            100.0 * error
        );
        // `flexloop compare` of the simulated probe's log (A) and the rig's (B).
        let log = |kind: &str| dir.join(format!("{kind}-probe-{point}.mcap"));
        let (a, b) = (log("sim"), log("rig"));
        let (code, out, err) = flexloop(&["compare", path(&a), path(&b)]);
        assert_eq!(code, 0, "{err}");
        let line = format!(
            "probe stiffness at {point}: A {:.2} N/m, B {:.2} N/m",
            sim.measured_stiffness, rig.measured_stiffness
        );
        assert!(out.contains(&line), "{line} in:\n{out}");
        let (code, out, err) = flexloop(&["compare", "--json", path(&a), path(&b)]);
        assert_eq!(code, 0, "{err}");
        let json: serde_json::Value = serde_json::from_str(&out).unwrap();
        let probe = &json["probe_stiffness"];
        assert_eq!(probe["points"], serde_json::json!([n, n]), "{probe}");
        assert_eq!(probe["b_n_per_m"].as_f64(), Some(rig.measured_stiffness));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_rig_without_a_gauge_refuses_the_probe_by_name() {
    let scene = scene("paper-10r");
    let q = rest_q(&scene);
    let emulator = lockstep(&scene, None);
    let mut rig = bridge(&emulator, &scene, &["robot0"]);
    let point = ControlPointId::new(3).unwrap();
    let req = ProbeRequest {
        mechanism: &scene.mechanism,
        q: &q,
        robot: 0,
        point,
        direction: PUSH,
    };
    let mut rec = NoRecorder;
    let settings = ProbeSettings {
        settle_max_time: 0.01,
        ..ProbeSettings::default()
    };
    let e = run_probe(&scene, &req, &settings, &mut rig, &mut rec).unwrap_err();
    assert!(
        matches!(
            e,
            ExperimentError::NoSensor {
                sensor: SensorKind::ForceGauge,
                ..
            }
        ),
        "{e}"
    );
    assert!(rig.gauge().is_none() && rig.pull().is_none());
    rig.shutdown().unwrap();
    emulator.report();
}

/// How far the grasp margin through the emulated rig may be from the simulated grasp's: 2 %.
/// The margin is friction-limited (the pads' 2 μ times the squeeze, which both share); the rig
/// reads it on the load cell (1 mN steps) at the peak of a pull its bridge holds with a force
/// loop through the cell's spring, commanded at 1 kHz against the simulated rig's force at the
/// scene's 2 kHz, and tells the slip from its stage's travel and the tracker's 1 µm pads.
/// Measured: 0.999 N against 1.002 N, 0.3 %; 2 % still fails a load cell read with the wrong
/// scale, a slip told from the wrong end of the travel, or a pull that never reached the object.
const RIG_MARGIN_AGREEMENT: f64 = 0.02;

#[test]
fn a_grasp_runs_whole_through_the_rig_and_its_pull_reports_the_margin() {
    let scene = scene("grasp-octagon-ii");
    let grasp = scene.grasp.clone().unwrap();
    let sim = flexloop_run::simulate_grasp(&scene, &grasp, &mut NoRecorder).unwrap();
    let sim_margin = sim.metrics.unwrap().grasp_margin_n;
    let emulator = lockstep(&scene, flexloop_run::emulated_instruments(&scene, None));
    let mut rig = bridge(&emulator, &scene, &flexloop_sim::GRASP_ROBOTS);
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let run = run_grasp(&scene, &grasp, &plan, &mut rig, &mut NoRecorder).unwrap();
    rig.shutdown().unwrap();
    emulator.report();
    assert!(run.metrics.is_none(), "a rig observes no contacts");
    let pull = run.pull.expect("the rig's stage and load cell pull");
    let error = (pull.grasp_margin_n - sim_margin).abs() / sim_margin;
    println!(
        "margin: rig {:.3} N (slip {:.2} mm), sim {sim_margin:.3} N: {:.2} % apart",
        pull.grasp_margin_n,
        pull.slip_m * 1e3,
        100.0 * error
    );
    assert!(!pull.margin_capped, "{pull:?}");
    assert!(pull.slip_m > grasp.slip_distance, "{pull:?}");
    assert!(error < RIG_MARGIN_AGREEMENT, "{:.2} %", 100.0 * error);
}

#[test]
fn a_rig_without_a_load_cell_runs_the_grasp_without_its_pull() {
    let scene = scene("grasp-octagon-ii");
    let grasp = scene.grasp.clone().unwrap();
    let emulator = lockstep(&scene, None);
    let mut rig = bridge(&emulator, &scene, &flexloop_sim::GRASP_ROBOTS);
    assert!(rig.pull().is_none() && rig.gauge().is_none());
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let run = run_grasp(&scene, &grasp, &plan, &mut rig, &mut NoRecorder).unwrap();
    rig.shutdown().unwrap();
    emulator.report();
    assert!(run.metrics.is_none() && run.pull.is_none());
}

#[test]
fn the_rig_describes_its_stage_and_gauge_and_the_stage_follows_its_targets() {
    let scene = scene("paper-10r");
    let point = ControlPointId::new(3).unwrap();
    let instruments = flexloop_run::emulated_instruments(&scene, Some((point, PUSH)));
    let emulator = lockstep(&scene, instruments);
    let mut rig = bridge(&emulator, &scene, &["robot0"]);
    rig.configure().unwrap();
    rig.activate().unwrap();
    // The emulator's defaults (`InstrumentSettings::new`): ±20 mm at up to 20 mm/s, a 0.1 mN
    // gauge sampled every 1 ms, no load cell on a probe.
    let described = *rig.instruments();
    let stage = described.stage.unwrap();
    assert_eq!(
        (stage.travel_min_um, stage.travel_max_um),
        (-20_000, 20_000)
    );
    assert_eq!(stage.speed_limit_um_s, 20_000);
    let gauge = described.gauge.unwrap();
    assert_eq!((gauge.resolution_un, gauge.sample_period_us), (100, 1000));
    assert!(described.load_cell.is_none() && rig.pull().is_none());
    let hold = JointCommand::positions(rig.read().unwrap().positions());
    let g = rig.gauge().unwrap();
    assert_eq!(g.engage(0, point, PUSH).unwrap(), DEFAULT_GAUGE_STIFFNESS);
    // 100 µm in 50 ticks of 1 ms (2 mm/s, the probe's stage speed), then held for 50 more.
    for k in 1..=100u32 {
        let target = 2e-6 * f64::from(k.min(50));
        rig.gauge().unwrap().set_stage(target).unwrap();
        rig.write(&hold).unwrap();
        rig.tick().unwrap();
    }
    let reading = rig.instrument_readings().stage.unwrap();
    assert_eq!(reading.position_um, 100);
    assert!(!reading.moving && !reading.at_max_stop);
    // Pushed 100 µm through the 20 000 N/m gauge into a point not yet at rest: a push (the
    // gauge positive in compression), less than the 2 N the gauge alone would read against a
    // rigid point and more than it would against one of 1000 N/m (0.095 N).
    let force = rig.gauge().unwrap().read().unwrap().force_n;
    assert!((0.095..2.0).contains(&force), "{force} N");
    let beyond = rig.gauge().unwrap().set_stage(0.03).unwrap_err();
    assert!(matches!(beyond, RigError::StageTravel { .. }), "{beyond}");
    rig.shutdown().unwrap();
    emulator.report();
}
