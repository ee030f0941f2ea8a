//! Replay and comparison of runs: a simulated run's replay is the run again to the bit; a log
//! compared with itself gives zero difference and zero lag; shifted copies give their shifts
//! back; a hand-made ROS 2 JointState bag is read and compared; an emulated rig whose springs are
//! 10 % stiffer than the scene's, replayed in the scene's simulation, differs where stiffer
//! springs act (efforts, the spring part's shape) and not where they do not (commands); bad
//! inputs are named.

mod common;
#[path = "common/in_process.rs"]
mod in_process;

use common::{crate_path, flexloop, path, scratch};
use flexloop_log::compare::{compare, read_bag, signals, CompareError, Trace};
use flexloop_log::{read_log, OutcomeMsg, RunLogWriter};
use flexloop_model::mechanism::ControlPointId;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The emulated rig runs in real time on a 1 ms schedule: on a 2-core machine the other tests
/// of this file, run alongside, would starve it (missed periods shift its log's clock). Every
/// test here takes this lock, so they run one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `scene` (file stem `stem`) into `dir`, replays its log in the same scene, and checks
/// the replay is the run again to the bit.
fn replay_is_the_run(scene: &Path, stem: &str, dir: &Path) {
    let (code, _, err) = flexloop(&["run", path(scene), "--out", path(dir)]);
    assert_eq!(code, 0, "{err}");
    let log = dir.join(format!("{stem}.mcap"));
    let (code, out, err) = flexloop(&["replay", path(scene), path(&log), "--out", path(dir)]);
    assert_eq!(code, 0, "{err}");
    let a = read_log(&log).unwrap();
    let b = read_log(&dir.join(format!("{stem}-replay.mcap"))).unwrap();
    // Every tick of the run is replayed (the pull grows until the object slips).
    assert!(
        out.contains(&format!("replayed {} ticks", a.states.len())),
        "{out}"
    );
    assert_eq!(a.states.len(), b.states.len());
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in a.states.iter().zip(&b.states) {
        // The grasp's pull (or twist) comes back too: it is logged with every tick.
        assert_eq!(bits(&x.message.position), bits(&y.message.position));
        assert_eq!(bits(&x.message.velocity), bits(&y.message.velocity));
        assert_eq!(bits(&x.message.effort), bits(&y.message.effort));
        assert_eq!(x.log_time.to_bits(), y.log_time.to_bits());
    }
    assert_eq!(a.control_points, b.control_points);
    let (ma, mb) = (a.metadata.as_ref().unwrap(), b.metadata.as_ref().unwrap());
    assert_eq!(ma.backend, flexloop_rig::Backend::Sim);
    assert_eq!(mb.kind, flexloop_experiment::RunKind::Replay);
    assert_eq!(mb.control_period_s, ma.control_period_s);
}

#[test]
fn a_simulated_runs_replay_is_the_run_again_to_the_bit() {
    let _serial = one_at_a_time();
    let dir = scratch("cmp-replay");
    replay_is_the_run(
        &crate_path("scenes/grasp-octagon-i.toml"),
        "grasp-octagon-i",
        &dir,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_twisted_runs_replay_is_the_run_again_to_the_bit() {
    // The octagon (i) scene with a twist about the object's axis instead of the pull: the
    // torque of every tick is logged with it and played back.
    let _serial = one_at_a_time();
    let dir = scratch("cmp-replay-twist");
    let text = std::fs::read_to_string(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let materials = crate_path("assets/materials.toml");
    let mechanism = crate_path("scenes/mechanisms/prototype-10r.toml");
    let text = text
        .replace(
            "materials = \"../assets/materials.toml\"",
            &format!("materials = {:?}", path(&materials)),
        )
        .replace(
            "mechanism = \"mechanisms/prototype-10r.toml\"",
            &format!("mechanism = {:?}", path(&mechanism)),
        )
        .replace(
            "name = \"grasp-octagon-i\"",
            "name = \"grasp-octagon-twist\"",
        )
        .replace("pull_direction = [1.0, 0.0]\n", "disturbance = \"twist\"\n");
    assert!(text.contains("disturbance = \"twist\""));
    let scene = dir.join("grasp-octagon-twist.toml");
    std::fs::write(&scene, text).unwrap();
    replay_is_the_run(&scene, "grasp-octagon-twist", &dir);
    let log = read_log(&dir.join("grasp-octagon-twist.mcap")).unwrap();
    assert!(
        log.rig_state
            .iter()
            .any(|f| f.twist.is_some_and(|t| t > 0.0)),
        "the run twisted the object"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A model-rig learning trial's log of the prototype (four joints, commands that move), from
/// distribution (i), whose plan leaves the motors a wide torque margin.
fn learning_log(dir: &Path) -> PathBuf {
    let (code, _, err) = flexloop(&[
        "learn",
        path(&crate_path("scenes/paper-10r.toml")),
        "--distribution",
        "i",
        "--trials",
        "1",
        "--points",
        "4",
        "--span",
        "0.002,0.001",
        "--settle",
        "0.05",
        "--backend",
        "model",
        "--out",
        path(dir),
    ]);
    assert_eq!(code, 0, "{err}");
    dir.join("paper-10r-trial-0.mcap")
}

#[test]
fn a_log_compared_with_itself_differs_nowhere_and_shifted_copies_give_their_shifts() {
    let _serial = one_at_a_time();
    let dir = scratch("cmp-self");
    let log = read_log(&learning_log(&dir)).unwrap();
    let a = signals(&log);
    let same = compare("a", &a, "a", &a, 2.0).unwrap();
    assert_eq!(same.lag_s, 0.0);
    assert!(same.signals.iter().all(|s| s.rms == 0.0 && s.max == 0.0));
    assert!(same.signals.len() >= 16);
    // The CLI says the same, and passes the tightest gate.
    let file = dir.join("paper-10r-trial-0.mcap");
    let plots = dir.join("plots");
    let rrd = dir.join("cmp.rrd");
    let (code, out, err) = flexloop(&[
        "compare",
        path(&file),
        path(&file),
        "--max",
        "position=0",
        "--out",
        path(&plots),
        "--rerun",
        &format!("save={}", path(&rrd)),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("lag 0.0000 s"), "{out}");
    let html = std::fs::read_to_string(plots.join("compare.html")).unwrap();
    assert!(html.contains("position_L1.svg") && plots.join("effort_R2.svg").exists());
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    // A difference beyond a gate exits 1.
    let (code, out, _) = flexloop(&[
        "compare",
        path(&file),
        path(&dir.join("paper-10r-trial-0.mcap")),
        "--max",
        "position=-1",
    ]);
    assert_eq!(code, 2, "a negative gate is refused: {out}");
    for shift in [0.0123, -0.25, 0.9] {
        let shifted: BTreeMap<String, Trace> = a
            .iter()
            .map(|(k, t)| {
                (
                    k.clone(),
                    Trace {
                        times: t.times.iter().map(|x| x + shift).collect(),
                        values: t.values.clone(),
                    },
                )
            })
            .collect();
        let c = compare("a", &a, "b", &shifted, 2.0).unwrap();
        println!("shifted by {shift} s: lag {:.6} s", c.lag_s);
        // Within a hundredth of the model rig's 0.25 ms tick.
        assert!((c.lag_s - shift).abs() < 2.5e-6, "{shift}: {}", c.lag_s);
        // The lag is found to 2.5e-8 s (a ten-thousandth of a tick); the model rig's positions
        // jump by up to ~1e-3 rad per tick, so what is left is below 1e-7 rad.
        let pos = c
            .signals
            .iter()
            .find(|s| s.signal == "position/L1")
            .unwrap();
        assert!(pos.rms < 1e-7, "{}", pos.rms);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_ros2_joint_state_bag_is_read_and_compared() {
    let _serial = one_at_a_time();
    let dir = scratch("cmp-bag");
    let log_path = learning_log(&dir);
    let log = read_log(&log_path).unwrap();
    // The bag a ROS 2 rig would record: its own joint names, its own clock (0.5 s later).
    let names = ["joint_a", "joint_b", "joint_c", "joint_d"];
    let bag = dir.join("rig.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&bag).unwrap(),
    ))
    .unwrap();
    let schema = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            flexloop_log::cdr::joint_state_schema().as_bytes(),
        )
        .unwrap();
    let ch = w
        .add_channel(schema, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    for (i, s) in log.states.iter().enumerate() {
        let mut m = s.message.clone();
        m.name = names.map(String::from).to_vec();
        // A ROS 2 driver lists its joints in its own order.
        m.position.swap(0, 3);
        m.name.swap(0, 3);
        let t = ((s.log_time + 0.5) * 1e9) as u64;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: t,
                publish_time: t,
            },
            &flexloop_log::cdr::encode_joint_state(&m),
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let scene = crate_path("scenes/paper-10r.toml");
    let map = "joint_a=L1,joint_b=L2,joint_c=R1,joint_d=R2";
    let (code, out, err) = flexloop(&[
        "compare",
        path(&log_path),
        path(&bag),
        "--scene",
        path(&scene),
        "--map",
        map,
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let lag = v["comparison"]["lag_s"].as_f64().unwrap();
    assert!((lag - 0.5).abs() < 2.5e-6, "{lag}");
    assert_eq!(v["comparison"]["aligned_on"], "joint positions");
    for s in v["comparison"]["signals"].as_array().unwrap() {
        if s["signal"].as_str().unwrap().starts_with("position/") {
            assert!(s["rms"].as_f64().unwrap() < 1e-9, "{s}");
        }
    }
    // A joint that maps to nothing is named.
    let joints: Vec<String> = ["L1", "L2", "R1", "R2"].map(String::from).to_vec();
    let mut partial = BTreeMap::new();
    partial.insert("joint_a".to_string(), "L1".to_string());
    let e = read_bag(&bag, &partial, &joints).unwrap_err();
    assert!(
        e.to_string().contains("`L2`") && e.to_string().contains("joint_b"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_inputs_are_named() {
    let _serial = one_at_a_time();
    let mut a = BTreeMap::new();
    a.insert(
        "command/L1".to_string(),
        Trace {
            times: vec![0.0, 0.1, 0.05, 0.2],
            values: vec![0.0; 4],
        },
    );
    let e = compare("a.mcap", &a, "b.mcap", &a, 1.0).unwrap_err();
    assert!(
        matches!(&e, CompareError::NonMonotonic { signal, index: 2, .. } if signal == "command/L1"),
        "{e}"
    );
    assert!(e.to_string().contains("a.mcap"));
    let mut b = BTreeMap::new();
    b.insert(
        "effort/X".to_string(),
        Trace {
            times: vec![0.0, 1.0],
            values: vec![0.0, 1.0],
        },
    );
    let mut c = BTreeMap::new();
    c.insert(
        "effort/Y".to_string(),
        Trace {
            times: vec![0.0, 1.0],
            values: vec![0.0, 1.0],
        },
    );
    assert!(matches!(
        compare("b", &b, "c", &c, 1.0),
        Err(CompareError::NothingInCommon { .. })
    ));
    // A cut-off log is compared over the common span, with a warning.
    let dir = scratch("cmp-cut");
    let full = learning_log(&dir);
    let bytes = std::fs::read(&full).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let (code, _, err) = flexloop(&["compare", path(&full), path(&cut)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("cut off") && err.contains("common span"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The worst RMS differences (commands, positions, efforts, control points), the lag found
/// and the two logs' clock offset, of one real-time learning trial on an emulated rig whose
/// springs are 10 % stiffer than the scene's, logged to `dir/rig.mcap`, against its replay in
/// the scene's simulation (`dir/paper-10r-replay.mcap`).
struct Mismatch {
    cmd: f64,
    pos: f64,
    eff: f64,
    pts: f64,
    lag: f64,
    offset: f64,
    /// Periods the trial waited on a stale state (a late answer: this machine stalled).
    stale: u64,
    /// The bridge's longest run of unanswered periods.
    longest_gap: u32,
}

fn stiffer_rig_trial(dir: &Path) -> Mismatch {
    let rig_log = dir.join("rig.mcap");
    use flexloop_rig::{joints_of, BridgeSettings, RigBridge, RigPort};
    // The rig as built: every spring 10 % stiffer than the scene says.
    let scene = flexloop_scene::load(crate_path("scenes/paper-10r.toml")).unwrap();
    let mut built = scene.clone();
    built
        .mechanism
        .spring
        .spring_rates
        .iter_mut()
        .for_each(|k| *k *= 1.1);
    let world = flexloop_run::emulated_world(&built).unwrap();
    let settings =
        flexloop_sim::emulator::EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    let emulator = in_process::Emulator::serve(world, settings);
    let mut rig = RigBridge::connect(
        &emulator.address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        BridgeSettings {
            // This test compares logs, not the link's deadlines: a stall of this shared 2-core
            // machine (tens of ms, seen in the soak) must not zero the rig's outputs and end
            // the trial (the watchdogs have tests of their own, in tests/rig_bridge.rs).
            missed_reply_budget: u64::MAX,
            rig_watchdog_ms: 250,
            ..BridgeSettings::for_drive(&scene.drive)
        },
    )
    .unwrap();
    // A learning trial of the controller (the scene's model) on the rig, logged.
    let dist = scene.distributions.iter().find(|d| d.name == "ii").unwrap();
    let q0 = scene.robots[0].q.clone();
    let trajectory = common::trajectory_from(
        &scene.mechanism,
        &q0,
        2,
        flexloop_model::mechanism::Point::new(0.004, 0.002),
        4,
    );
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
    let mut log = RunLogWriter::create(&rig_log).unwrap();
    let settings = flexloop_experiment::learning::TrialSettings {
        settle_time: 0.3,
        ..Default::default()
    };
    flexloop_experiment::learning::run_trial(&scene, &mut ctl, &settings, &mut rig, &mut log)
        .unwrap();
    log.close().unwrap();
    let (stale, longest_gap) = (rig.stats().stale_periods, rig.stats().longest_gap);
    rig.shutdown().unwrap();
    drop(rig);
    emulator.join();
    // Replayed in the scene's simulation (springs as drawn), then compared.
    let (code, _, err) = flexloop(&[
        "replay",
        path(&crate_path("scenes/paper-10r.toml")),
        path(&rig_log),
        "--out",
        path(dir),
    ]);
    assert_eq!(code, 0, "{err}");
    let a = signals(&read_log(&rig_log).unwrap());
    let b = signals(&read_log(&dir.join("paper-10r-replay.mcap")).unwrap());
    let c = compare("rig", &a, "sim", &b, 1.0).unwrap();
    let worst = |prefix: &str| {
        c.signals
            .iter()
            .filter(|s| s.signal.starts_with(prefix))
            .map(|s| s.rms)
            .fold(0.0, f64::max)
    };
    let (cmd, pos, eff, pts) = (
        worst("command/"),
        worst("position/"),
        worst("effort/"),
        worst("point/"),
    );
    println!(
        "lag {:.2e} s; worst RMS: commands {cmd:.2e} rad, positions {pos:.2e} rad, efforts {eff:.3e} N·m, control points {pts:.2e} m",
        c.lag_s
    );
    let offset = b["command/L1"].times[0] - a["command/L1"].times[0];
    println!("clock offset {offset:.6} s, lag found {:.6} s", c.lag_s);
    Mismatch {
        cmd,
        pos,
        eff,
        pts,
        lag: c.lag_s,
        offset,
        stale,
        longest_gap,
    }
}

#[test]
fn an_emulated_rig_with_stiffer_springs_differs_where_springs_act() {
    let _serial = one_at_a_time();
    let dir = scratch("cmp-mismatch");
    let rig_log = dir.join("rig.mcap");
    // Both follow the same commands (the replay's are the rig's), to the tick: the lag is the
    // offset of the two clocks (the rig's from the bridge's start, the replay's from zero), to
    // half a tick, and the commands agree once aligned. Those two are timing checks of a trial
    // run in real time; the physics checks hold on every trial. A trial whose bridge waited on a stale state (an answer late by three periods or more:
    // a stall measured by the bridge) holds a command for periods the replay does not, and
    // the timing checks say nothing about it; such a trial is run again, up to three in all.
    // A trial without a stale period must pass them.
    let mut m = stiffer_rig_trial(&dir);
    let mut stalled = Vec::new();
    for attempt in 1..=3 {
        if attempt > 1 {
            m = stiffer_rig_trial(&dir);
        }
        // Stiffer springs need more holding torque and bend the spring part differently.
        assert!(m.eff > 5e-3, "{}", m.eff);
        assert!(m.pts > 2e-5, "{}", m.pts);
        assert!(m.pos.is_finite());
        // To half a tick: the two clocks tick 1 ms apart each, at phases of their own. The
        // commands are the same; what differs is their interpolation across a step between
        // ticks of two clocks a fraction of a tick apart.
        let timing_ok = (m.lag - m.offset).abs() < 5e-4 && m.cmd < 1e-4;
        if timing_ok {
            break;
        }
        assert!(
            m.stale > 0,
            "no stall measured, yet lag {} vs offset {}, commands {}",
            m.lag,
            m.offset,
            m.cmd
        );
        println!(
            "attempt {attempt}: a timing check missed after a measured stall (lag {} vs offset {}, commands {}; {} stale periods, longest gap {})",
            m.lag, m.offset, m.cmd, m.stale, m.longest_gap
        );
        stalled.push(m.stale);
    }
    if stalled.len() == 3 {
        println!(
            "the timing checks were not decided: every trial waited on stale states ({stalled:?} periods)"
        );
    }
    // As a regression gate: the commands pass a tight bound, the efforts fail one (exit 1).
    let replayed = dir.join("paper-10r-replay.mcap");
    let gate = |max: &str| flexloop(&["compare", path(&rig_log), path(&replayed), "--max", max]).0;
    assert_eq!(gate("command=1e-4"), 0);
    assert_eq!(gate("effort=1e-3"), 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_probe_runs_log_carries_the_stiffness_it_measured() {
    let _serial = one_at_a_time();
    let dir = scratch("cmp-probe");
    let (code, out, err) = flexloop(&[
        "probe",
        path(&crate_path("scenes/paper-10r.toml")),
        "--q",
        "90,-30,90,30",
        "--deg",
        "--point",
        "3",
        "--json",
        "--out",
        path(&dir),
    ]);
    assert_eq!(code, 0, "{err}");
    let measured: serde_json::Value = serde_json::from_str(&out).unwrap();
    let log = dir.join("paper-10r-probe-P3.mcap");
    let l = read_log(&log).unwrap();
    let meta = l.metadata.as_ref().unwrap();
    assert_eq!(meta.kind, flexloop_experiment::RunKind::Probe);
    assert_eq!(meta.schema_version, flexloop_log::SCHEMA_VERSION);
    assert!(!l.probe.is_empty());
    let Some(OutcomeMsg::Probe {
        measured_stiffness, ..
    }) = l.outcome
    else {
        panic!("a probe's outcome: {:?}", l.outcome)
    };
    assert_eq!(
        Some(measured_stiffness),
        measured["measured_stiffness"].as_f64()
    );
    let (code, out, err) = flexloop(&["compare", path(&log), path(&log)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("probe stiffness at P3: A") && out.contains("(+0.000 %)"),
        "{out}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
