//! The hardware bridge against the rig emulator over loopback (TCP and a pseudo-terminal pair):
//! a grasp completes with its log; every injected fault is handled as the protocol states; limits
//! are refused before anything is sent; a rig that does not match the scene is not enabled (an
//! unknown protocol version named); a version 1 rig is served without instruments, a version 2
//! rig's instruments and readings kept; the emergency stop latches; a stale state is waited
//! out, a rig that stops itself ends the run with its own account, the budget of missed
//! replies holds; a scene served in lockstep needs no timing. The tests of this file run one
//! at a time (the emulator is real time).

mod common;
#[path = "common/in_process.rs"]
mod in_process;

use common::crate_path;
use flexloop_experiment::grasp::{run_grasp, GraspPlan};
use flexloop_experiment::ExperimentError;
use flexloop_log::{read_log, RunLogWriter};
use flexloop_model::mechanism::ControlPointId;
use flexloop_rig::protocol::{self, Message};
use flexloop_rig::transport::{FdTransport, RigAddress, Transport};
use flexloop_rig::{
    joints_of, BridgeSettings, FaultKind, JointCommand, LimitKind, RigBridge, RigError, RigPort,
    RigStop, Tick,
};
use flexloop_scene::Scene;
use flexloop_sim::emulator::{emulate, EmulatorSettings, FaultPlan};
use in_process::Emulator;
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One emulator at a time: they run in real time on a 2-core machine.
static SERIAL: Mutex<()> = Mutex::new(());

/// Serves `scene`'s emulated world in real time with `faults`.
fn real_time(scene: &Scene, faults: FaultPlan) -> Emulator {
    serve(scene, faults, false)
}

/// Serves `scene`'s emulated world in lockstep with `faults`: for the tests that need no
/// timing, which a loaded machine then cannot break.
fn lockstep(scene: &Scene, faults: FaultPlan) -> Emulator {
    serve(scene, faults, true)
}

fn serve(scene: &Scene, faults: FaultPlan, lockstep: bool) -> Emulator {
    let rig = flexloop_run::emulated_world(scene).unwrap();
    let mut settings = EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    settings.faults = faults;
    settings.lockstep = lockstep;
    Emulator::serve(rig, settings)
}

fn scene(name: &str) -> Scene {
    flexloop_scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap()
}

/// The bridge to `emulator` for `robots` robots of the scene.
fn bridge(
    scene: &Scene,
    emulator: &Emulator,
    robots: &[&str],
    settings: BridgeSettings,
) -> RigBridge {
    let names: Vec<String> = robots.iter().map(|s| s.to_string()).collect();
    RigBridge::connect(
        &emulator.address,
        joints_of(&scene.mechanism, &scene.drive, &names),
        &scene.drive,
        settings,
    )
    .unwrap()
}

/// The bridge's settings for the tests that are not about its watchdogs: this 2-core machine,
/// running the emulator's physics in a test build beside the host, can miss three answers in a
/// row now and then (the soak benchmark counts how often); fifty (50 ms) keep those tests
/// about what they test. For the same reason the rig's own watchdog waits 250 ms instead of
/// 10 ms before it zeroes the outputs: a stall of the host thread of tens of ms (seen in a
/// full test run) must not end a learning trial. The watchdogs' own test uses the defaults.
fn tolerant(scene: &Scene) -> BridgeSettings {
    BridgeSettings {
        missed_reply_budget: u64::MAX,
        rig_watchdog_ms: 250,
        ..BridgeSettings::for_drive(&scene.drive)
    }
}

/// The bridge to `emulator` for the scene's one robot, configured and active.
fn active(scene: &Scene, emulator: &Emulator, settings: BridgeSettings) -> RigBridge {
    let mut rig = bridge(scene, emulator, &["robot0"], settings);
    rig.configure().unwrap();
    rig.activate().unwrap();
    rig
}

/// Holds the present targets for `ticks` fresh ticks (a stale one, where the rig has not
/// answered for a while, does not count: the experiments wait it out the same way); the first
/// error, if any.
fn hold(rig: &mut RigBridge, ticks: usize) -> Result<(), RigError> {
    let start = rig.read()?;
    let cmd = JointCommand::positions(start.positions());
    let mut fresh = 0;
    while fresh < ticks {
        rig.write(&cmd)?;
        if rig.tick()? == Tick::Fresh {
            fresh += 1;
        }
    }
    Ok(())
}

#[test]
fn a_grasp_through_the_emulator_completes_with_its_log() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("grasp-octagon-i");
    let grasp = scene.grasp.clone().unwrap();
    let emulator = real_time(&scene, FaultPlan::default());
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let mut rig = bridge(
        &scene,
        &emulator,
        &flexloop_sim::GRASP_ROBOTS,
        tolerant(&scene),
    );
    let dir = std::env::temp_dir().join(format!("flexloop-rig-grasp-{}", std::process::id()));
    let path = dir.join("grasp.mcap");
    let mut log = RunLogWriter::create(&path).unwrap();
    let run = run_grasp(&scene, &grasp, &plan, &mut rig, &mut log).unwrap();
    log.close().unwrap();
    rig.shutdown().unwrap();
    let stats = rig.stats().clone();
    let report = emulator.report();
    // At 1 kHz: settle, close and hold, one command and one answer per tick, and the command
    // held once more for each period the state was stale.
    let p = grasp.protocol;
    let ticks = ((p.settle_time + grasp.close_time + grasp.hold_time) * 1000.0).round() as u64;
    assert_eq!(run.ticks, ticks);
    assert!(run.metrics.is_none(), "a rig observes no contacts");
    assert_eq!(report.commands, ticks + stats.stale_periods);
    assert_eq!(stats.corrupt, 0);
    let log = read_log(&path).unwrap();
    assert!(log.truncated.is_none());
    let meta = log.metadata.as_ref().unwrap();
    assert_eq!(meta.backend, flexloop_rig::Backend::Rig);
    assert_eq!(meta.clock, flexloop_rig::ClockKind::Monotonic);
    assert_eq!(log.states.len() as u64, ticks);
    assert_eq!(log.joints.len(), 8);
    // The tracker's control points arrive with the states.
    assert!(!log.control_points.is_empty());
    assert_eq!(log.control_points[0].robots.len(), 2);
    // The run closed on the object: the centre points came toward each other.
    let gap = |i: usize| {
        let r = &log.control_points[i].robots;
        (r[1][grasp.main_point.index()] - r[0][grasp.main_point.index()]).norm()
    };
    assert!(gap(log.control_points.len() - 1) < gap(0) - 0.01);
    let mut rt: Vec<f64> = stats.round_trips.clone();
    rt.sort_by(f64::total_cmp);
    println!(
        "{} ticks, {} unanswered in their period; round trip p50 {:.0} µs, p99 {:.0} µs; emulator overruns {}",
        run.ticks,
        stats.missed,
        1e6 * rt[rt.len() / 2],
        1e6 * rt[rt.len() * 99 / 100],
        report.overruns
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupt_and_lost_frames_are_dropped_counted_and_survived() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = real_time(
        &scene,
        FaultPlan {
            corrupt: 0.03,
            drop: 0.03,
            ..FaultPlan::default()
        },
    );
    // Three unanswered periods in a row would end the run; with 6 % of answers lost that
    // happens every 5 000 periods: the tolerant settings.
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    hold(&mut rig, 600).unwrap();
    let stats = rig.stats().clone();
    rig.shutdown().unwrap();
    let report = emulator.report();
    println!(
        "host: {} sent, {} received, {} corrupt dropped, {} unanswered (longest run {}); rig: {} sent corrupted, {} lost",
        stats.sent, stats.received, stats.corrupt, stats.missed, stats.longest_gap, report.corrupted_sent, report.dropped
    );
    assert!(report.corrupted_sent > 0 && report.dropped > 0);
    // Every corrupted frame was counted and dropped (a flipped bit that makes a zero byte splits
    // one frame into two bad ones).
    assert!(stats.corrupt >= report.corrupted_sent && stats.corrupt <= 2 * report.corrupted_sent);
    // Each lost or corrupted answer is one unanswered period, and the run went on.
    assert!(stats.missed >= report.dropped);
}

/// Holding the targets until the run ends: how many periods after its last answer the host
/// first called the state stale (`None` if it never did), and the error that ended the run.
fn hold_until_it_ends(rig: &mut RigBridge) -> (Option<u32>, RigError) {
    let cmd = JointCommand::positions(rig.read().unwrap().positions());
    let (mut since_answer, mut stale) = (0, None);
    loop {
        let missed = rig.stats().missed;
        let tick = rig.write(&cmd).and_then(|()| rig.tick());
        since_answer += 1;
        match tick {
            Err(e) => return (stale, e),
            // An answer: the stale state (if any) before it is over.
            Ok(Tick::Fresh) if rig.stats().missed == missed => {
                since_answer = 0;
                stale = None;
            }
            Ok(Tick::Stale { .. }) => {
                stale.get_or_insert(since_answer);
            }
            Ok(Tick::Fresh) => {}
        }
    }
}

#[test]
fn a_stalled_rig_trips_the_watchdogs_on_both_sides_in_time() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let settings = BridgeSettings::for_drive(&scene.drive);
    // This machine can stall a thread for tens of ms now and then (the soak benchmark counts
    // it); the run may then rightly end before the injected stall. Such a run says nothing
    // about the stall: it is run again, at most three times.
    for attempt in 0..3 {
        let stall_at = 0.1;
        let emulator = real_time(
            &scene,
            FaultPlan {
                stall_at: Some(stall_at),
                ..FaultPlan::default()
            },
        );
        let mut rig = active(&scene, &emulator, settings);
        let (stale, err) = hold_until_it_ends(&mut rig);
        // On the rig's clock, which starts before the rig's first frame, from which the stall
        // counts: a last answer two periods or more before the stall's rig time means a stall
        // of this machine ended the run.
        let last_answer = match &err {
            RigError::Silent { rig_time_s, .. } => *rig_time_s,
            _ => 0.0,
        };
        if last_answer < stall_at - 2e-3 {
            println!("attempt {attempt}: the run ended before the injected stall: {err}");
            emulator.report();
            continue;
        }
        // The state goes stale on the third period in a row without an answer.
        println!("host marked the state stale {stale:?} periods after the last answer");
        assert_eq!(stale, Some(settings.stale_after));
        // Silent past the rig's watchdog and the margin: the rig is given up, the motors
        // disabled from the host's side too.
        let RigError::Silent {
            silent_s,
            watchdog_s,
            ..
        } = err
        else {
            panic!("{err}")
        };
        let give_up = watchdog_s + f64::from(flexloop_rig::bridge::SILENCE_MARGIN_PERIODS) * 1e-3;
        println!(
            "host gave the rig up {:.2} ms after its last answer",
            silent_s * 1e3
        );
        assert!(
            silent_s > give_up && silent_s <= give_up + 1.5e-3,
            "{silent_s}"
        );
        assert_eq!(rig.lifecycle(), flexloop_rig::Lifecycle::Inactive);
        // The rig's own watchdog zeroes its outputs within 10 ms of the last valid frame (2 ms
        // more when the emulator itself overran a period meanwhile).
        let report = emulator.report();
        println!(
            "rig zeroed its outputs {:?} s after the last valid frame ({} overruns)",
            report.watchdog_delays, report.overruns
        );
        assert_eq!(report.watchdog_trips, 1);
        let bound = if report.overruns == 0 { 0.010 } else { 0.012 };
        assert!(
            report.watchdog_delays[0] <= bound,
            "{:?}",
            report.watchdog_delays
        );
        return;
    }
    panic!("three runs ended before the injected stall");
}

#[test]
fn a_rig_that_answers_again_before_its_watchdog_resumes_the_run() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    // Deaf for 5 ms: five commands lost, the state stale for two or three periods, and the
    // rig's 10 ms watchdog (which trips 2 periods early) not reached.
    let emulator = real_time(
        &scene,
        FaultPlan {
            deaf: Some((0.1, 0.005)),
            ..FaultPlan::default()
        },
    );
    let settings = BridgeSettings {
        missed_reply_budget: u64::MAX,
        ..BridgeSettings::for_drive(&scene.drive)
    };
    let mut rig = active(&scene, &emulator, settings);
    hold(&mut rig, 300).unwrap();
    let stats = rig.stats().clone();
    rig.shutdown().unwrap();
    let report = emulator.report();
    println!(
        "{} lost, {} unanswered, {} periods stale, runs of misses {:?}",
        report.dropped, stats.missed, stats.stale_periods, stats.gaps
    );
    assert!(report.dropped >= 4, "{}", report.dropped);
    assert!(stats.stale_periods >= 1);
    assert_eq!(report.watchdog_trips, 0);
}

#[test]
fn a_rig_whose_watchdog_tripped_ends_the_run_saying_so() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    // Deaf for 14 ms: the rig's 10 ms watchdog trips (2 periods early), and its answers resume
    // before the host gives it up (10 ms and 10 periods after its last answer).
    let (from, length) = (0.1, 0.014);
    // A stall of this machine's host thread over the rig's 10 ms watchdog (see
    // `a_stalled_rig_trips_the_watchdogs_on_both_sides_in_time`) trips it before the deaf
    // window: measured by the trip's rig time, such a run says nothing about the window and
    // is run again, at most three times.
    for attempt in 1..=3 {
        let emulator = real_time(
            &scene,
            FaultPlan {
                deaf: Some((from, length)),
                ..FaultPlan::default()
            },
        );
        let settings = BridgeSettings {
            missed_reply_budget: u64::MAX,
            ..BridgeSettings::for_drive(&scene.drive)
        };
        let mut rig = active(&scene, &emulator, settings);
        let first = rig.read().unwrap().rig_time;
        let err = hold(&mut rig, 5_000).unwrap_err();
        let report = emulator.report();
        println!("{err}");
        let RigError::StoppedByRig {
            stop: RigStop::Disabled,
            rig_time_s,
        } = err
        else {
            panic!("{err}")
        };
        // The STATE that said so came after the deaf window, before the host would give up
        // (10 ms and 10 periods after its last answer). The window counts from the rig's first
        // frame, which comes before the first state by the handshake (four round trips of
        // 100 µs and the host's scheduling: within 2 ms).
        let t = rig_time_s - first;
        if t < from - 2e-3 && attempt < 3 {
            println!("attempt {attempt}: the watchdog tripped at {t:.3} s, before the deaf window at {from} s: a stall of this machine; again");
            continue;
        }
        assert_eq!(report.watchdog_trips, 1);
        assert_eq!(rig.lifecycle(), flexloop_rig::Lifecycle::Inactive);
        assert!(t >= from + length - 2e-3 && t <= from + 0.02 + 1e-3, "{t}");
        return;
    }
}

#[test]
fn a_rig_side_emergency_stop_ends_the_run_at_once_naming_the_rig_time() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let estop_at = 0.1;
    let emulator = real_time(
        &scene,
        FaultPlan {
            estop_at: Some(estop_at),
            ..FaultPlan::default()
        },
    );
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    let first = rig.read().unwrap().rig_time;
    let err = hold(&mut rig, 5_000).unwrap_err();
    emulator.report();
    let RigError::StoppedByRig {
        stop: RigStop::EmergencyStop,
        rig_time_s,
    } = err
    else {
        panic!("{err}")
    };
    assert!(err.to_string().contains("emergency-stopped"), "{err}");
    // Latched on the host too, as after its own e-stop.
    assert_eq!(rig.lifecycle(), flexloop_rig::Lifecycle::EmergencyStopped);
    // The next answer after the e-stop says so: within a few periods of rig time. The e-stop's
    // time counts from the rig's first frame, before the first state by the handshake (within
    // 2 ms).
    let t = rig_time_s - first;
    assert!(t >= estop_at - 2e-3 && t <= estop_at + 5e-3, "{t}");
}

#[test]
fn the_missed_reply_budget_ends_the_run() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    // Deaf for 30 ms: thirty commands in a row lost, the budget of 20 spent at the 21st, long
    // before the rig's watchdog (250 ms here) would make it silent.
    let emulator = real_time(
        &scene,
        FaultPlan {
            deaf: Some((0.1, 0.03)),
            ..FaultPlan::default()
        },
    );
    let settings = BridgeSettings {
        missed_reply_budget: 20,
        ..tolerant(&scene)
    };
    let mut rig = active(&scene, &emulator, settings);
    let err = hold(&mut rig, 5_000).unwrap_err();
    emulator.report();
    let RigError::ErrorBudget { missed, budget, .. } = err else {
        panic!("{err}")
    };
    assert_eq!((missed, budget), (21, 20));
    assert_eq!(rig.lifecycle(), flexloop_rig::Lifecycle::Inactive);
    assert!(err.to_string().contains("--lockstep"), "{err}");
}

#[test]
fn the_sponge_grasp_completes_through_the_emulator_in_lockstep() {
    // The sponge's simulation runs slower than real time on this machine (the emulator refuses
    // to serve it in real time, see tests/cli_sim.rs): in lockstep the rig advances one period
    // per command, whatever the host and the simulation cost.
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("grasp-sponge-ii");
    let grasp = scene.grasp.clone().unwrap();
    let emulator = lockstep(&scene, FaultPlan::default());
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let settings = BridgeSettings {
        // No real-time deadline: every command must be answered.
        missed_reply_budget: 0,
        ..BridgeSettings::for_drive(&scene.drive)
    };
    let mut rig = bridge(&scene, &emulator, &flexloop_sim::GRASP_ROBOTS, settings);
    let run = run_grasp(
        &scene,
        &grasp,
        &plan,
        &mut rig,
        &mut flexloop_experiment::NoRecorder,
    )
    .unwrap();
    assert!(rig.lockstep());
    rig.shutdown().unwrap();
    let stats = rig.stats().clone();
    let report = emulator.report();
    let p = grasp.protocol;
    let ticks = ((p.settle_time + grasp.close_time + grasp.hold_time) * 1000.0).round() as u64;
    assert_eq!(run.ticks, ticks);
    assert_eq!(report.commands, ticks);
    assert_eq!(stats.missed, 0);
    // The rig's clock is its periods: one per command.
    assert!(
        (report.rig_time - ticks as f64 * 1e-3).abs() < 1e-9,
        "{}",
        report.rig_time
    );
    assert_eq!(report.overruns, 0);
}

#[test]
fn a_sticking_joint_is_detected_and_named() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = lockstep(
        &scene,
        FaultPlan {
            stick: Some(("L1".into(), 0.1)),
            ..FaultPlan::default()
        },
    );
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    let start: Vec<f64> = rig.read().unwrap().positions();
    // Turn L1 slowly by 0.1 rad over 0.5 s; the stuck joint cannot follow.
    let mut err = None;
    for i in 0..1000 {
        let mut q = start.clone();
        q[0] += 0.1 * (i as f64 / 500.0).min(1.0);
        if let Err(e) = rig
            .write(&JointCommand::positions(q))
            .and_then(|()| rig.tick())
        {
            err = Some(e);
            break;
        }
    }
    let err = err.expect("the stuck joint is reported");
    assert_eq!(
        err,
        RigError::Fault {
            joint: "L1".into(),
            kind: FaultKind::Stuck
        }
    );
    assert!(err.to_string().contains("L1"));
    rig.shutdown().unwrap();
    emulator.report();
}

#[test]
fn a_motor_at_its_torque_limit_reports_saturation() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = lockstep(
        &scene,
        FaultPlan {
            weak: Some(("L1".into(), 0.05)),
            ..FaultPlan::default()
        },
    );
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    hold(&mut rig, 400).unwrap();
    let s = rig.read().unwrap();
    // L1 holds 0.11 N·m of the loop's load; a fifth of 0.389 N·m does not.
    assert!(s.joints[0].saturated, "{:?}", s.joints[0]);
    assert!(!s.joints[2].saturated);
    rig.shutdown().unwrap();
    emulator.report();
}

#[test]
fn limits_are_refused_before_anything_is_sent() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = real_time(&scene, FaultPlan::default());
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    let q: Vec<f64> = rig.read().unwrap().positions();
    let sent = rig.stats().sent;
    let mut beyond = q.clone();
    beyond[1] = 3.2;
    let e = rig.write(&JointCommand::positions(beyond)).unwrap_err();
    assert!(
        matches!(&e, RigError::Limit { joint, limit: LimitKind::Max, .. } if joint == "L2"),
        "{e}"
    );
    let fast = JointCommand {
        targets: q.clone(),
        velocities: Some(vec![0.0, 0.0, 20.0, 0.0]),
        torques: None,
    };
    let e = rig.write(&fast).unwrap_err();
    assert!(
        matches!(&e, RigError::Limit { joint, limit: LimitKind::Speed, .. } if joint == "R1"),
        "{e}"
    );
    let strong = JointCommand {
        targets: q.clone(),
        velocities: None,
        torques: Some(vec![0.0, 0.0, 0.0, -0.5]),
    };
    let e = rig.write(&strong).unwrap_err();
    assert!(
        matches!(&e, RigError::Limit { joint, limit: LimitKind::Torque, .. } if joint == "R2"),
        "{e}"
    );
    let mut nan = q.clone();
    nan[0] = f64::NAN;
    assert!(matches!(
        rig.write(&JointCommand::positions(nan)),
        Err(RigError::NotFinite { .. })
    ));
    // Nothing of that reached the rig.
    assert_eq!(rig.stats().sent, sent);
    rig.shutdown().unwrap();
    let report = emulator.report();
    assert_eq!(report.commands, 0);
}

#[test]
fn a_rig_that_does_not_match_the_scene_is_not_enabled() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The emulator serves one robot; a host expecting the grasp's two is refused.
    let scene = scene("paper-10r");
    let emulator = real_time(&scene, FaultPlan::default());
    let mut rig = bridge(&scene, &emulator, &["lower", "upper"], tolerant(&scene));
    let e = rig.configure().unwrap_err();
    assert!(
        matches!(
            &e,
            RigError::Mismatch {
                what: "joint count",
                ..
            }
        ),
        "{e}"
    );
    assert!(matches!(rig.activate(), Err(RigError::WrongState { .. })));
    drop(rig);
    emulator.report();

    // Another encoder resolution.
    let emulator = real_time(&scene, FaultPlan::default());
    let mut other = scene.clone();
    other.drive.encoder_pulses_per_rev = 1024;
    let mut rig = bridge(&other, &emulator, &["robot0"], tolerant(&other));
    let e = rig.configure().unwrap_err();
    assert!(
        matches!(
            &e,
            RigError::Mismatch {
                what: "encoder counts per joint turn",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("204800") && e.to_string().contains("409600"),
        "{e}"
    );
    drop(rig);
    emulator.report();

    // Another protocol version, from a rig that is only a handshake.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = RigAddress::Tcp(listener.local_addr().unwrap().to_string());
    let fake = std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        let mut link = FdTransport::new(stream);
        let mut buf = [0u8; 256];
        while link.recv(&mut buf, Duration::from_millis(500)).unwrap_or(0) == 0 {}
        let mut frame = [0u8; protocol::MAX_WIRE];
        let names = ["L1", "L2", "R1", "R2"].map(|n| protocol::JointName::new(n).unwrap());
        let n = protocol::encode(
            1,
            &Message::HelloReply {
                version: 3,
                counts_per_rev: 204_800,
                period_us: 1000,
                capabilities: 0,
                joints: protocol::PerJoint::from_slice(&names).unwrap(),
                instruments: protocol::Instruments::NONE,
            },
            &mut frame,
        )
        .unwrap();
        link.send(&frame[..n]).unwrap();
        std::thread::sleep(Duration::from_millis(200));
    });
    let mut rig = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        tolerant(&scene),
    )
    .unwrap();
    let e = rig.configure().unwrap_err();
    assert!(
        matches!(
            &e,
            RigError::Mismatch {
                what: "protocol version",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("version is 3 but the scene's is 1 to 2"),
        "the versions are named: {e}"
    );
    fake.join().unwrap();
}

/// A raw frame (type, sequence number `seq`, `body`) with its CRC, COBS-encoded with its
/// closing zero: what a version 1 rig's own encoder wrote.
fn v1_frame(kind: u8, seq: u32, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![kind];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(body);
    raw.extend_from_slice(&crc32fast::hash(&raw).to_le_bytes());
    let mut out = vec![0u8; protocol::MAX_WIRE];
    let n = protocol::cobs_encode(&raw, &mut out).unwrap();
    out.truncate(n);
    out
}

/// A rig that is only a script on a loopback port: `HELLO` answered with `hello` (a complete
/// frame), `CONFIGURE`, `ENABLE` and `DISABLE` with `ACK`, `HEARTBEAT` with `state(seq)`
/// (a complete frame answering `seq`); it ends when the host closes the link.
fn scripted_rig(
    hello: Vec<u8>,
    state: impl Fn(u32) -> Vec<u8> + Send + 'static,
) -> (RigAddress, JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = RigAddress::Tcp(listener.local_addr().unwrap().to_string());
    let thread = std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        let mut link = FdTransport::new(stream);
        let mut splitter = protocol::FrameSplitter::default();
        let mut buf = [0u8; 1024];
        let until = Instant::now() + Duration::from_secs(20);
        let mut seq = 100;
        while Instant::now() < until {
            let Ok(n) = link.recv(&mut buf, Duration::from_millis(100)) else {
                return;
            };
            let mut frames = Vec::new();
            splitter.feed(&buf[..n], |f| frames.push(protocol::decode(f)));
            for (host_seq, m) in frames.into_iter().flatten() {
                seq += 1;
                let answer = match m {
                    Message::Hello { .. } => hello.clone(),
                    Message::Heartbeat => state(host_seq),
                    other => {
                        let mut body = vec![other.kind()];
                        body.extend_from_slice(&host_seq.to_le_bytes());
                        v1_frame(protocol::kind::ACK, seq, &body)
                    }
                };
                if link.send(&answer).is_err() {
                    return;
                }
            }
        }
    });
    (address, thread)
}

/// Joints L1, L2, R1, R2 as a `HELLO_REPLY` body lists them.
fn names_bytes() -> Vec<u8> {
    let mut b = vec![4];
    for n in ["L1", "L2", "R1", "R2"] {
        b.push(2);
        b.extend_from_slice(n.as_bytes());
    }
    b
}

/// A `STATE` body as version 1 wrote it: four joints at `position` counts, no tracked robot.
fn v1_state_body(answers: u32, position: i32) -> Vec<u8> {
    let mut b = answers.to_le_bytes().to_vec();
    b.extend_from_slice(&5_000u64.to_le_bytes());
    b.extend_from_slice(&[1, 4]); // disabled, four joints
    for _ in 0..4 {
        b.extend_from_slice(&position.to_le_bytes());
        b.extend_from_slice(&[0; 8]); // velocity, current, flags, fault
    }
    b.push(0);
    b
}

#[test]
fn a_version_1_rig_is_served_without_instruments() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let mut hello = 1u16.to_le_bytes().to_vec();
    hello.extend_from_slice(&204_800u32.to_le_bytes());
    hello.extend_from_slice(&1_000u16.to_le_bytes());
    hello.push(0); // capabilities: none
    hello.extend_from_slice(&names_bytes());
    let (address, fake) = scripted_rig(v1_frame(0x81, 1, &hello), |answers| {
        v1_frame(0x84, 2, &v1_state_body(answers, 2_048))
    });
    let mut rig = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        tolerant(&scene),
    )
    .unwrap();
    rig.configure().unwrap();
    assert_eq!(rig.rig_version(), Some(1));
    assert_eq!(rig.instruments(), &protocol::Instruments::NONE);
    let state = rig.read().unwrap();
    let turn = 2_048.0 / 204_800.0 * std::f64::consts::TAU;
    assert!(state.positions().iter().all(|&q| (q - turn).abs() < 1e-12));
    assert_eq!(
        rig.instrument_readings(),
        &protocol::InstrumentReadings::NONE
    );
    drop(rig);
    fake.join().unwrap();
}

#[test]
fn a_version_2_rigs_instruments_and_their_latest_readings_are_kept() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let instruments = protocol::Instruments {
        stage: Some(protocol::StageDescriptor {
            travel_min_um: -5_000,
            travel_max_um: 45_000,
            speed_limit_um_s: 4_000,
        }),
        gauge: Some(protocol::GaugeDescriptor {
            resolution_un: 1_000,
            range_un: 50_000_000,
            sample_period_us: 1_000,
        }),
        load_cell: Some(protocol::LoadCellDescriptor {
            resolution_un: 10_000,
            range_un: 100_000_000,
        }),
    };
    let names = ["L1", "L2", "R1", "R2"].map(|n| protocol::JointName::new(n).unwrap());
    let mut out = [0u8; protocol::MAX_WIRE];
    let hello = Message::HelloReply {
        version: 2,
        counts_per_rev: 204_800,
        period_us: 1_000,
        capabilities: protocol::capability::INSTRUMENTS,
        joints: protocol::PerJoint::from_slice(&names).unwrap(),
        instruments,
    };
    let n = protocol::encode(1, &hello, &mut out).unwrap();
    let readings = protocol::InstrumentReadings {
        stage: Some(protocol::StageReading {
            position_um: 12_500,
            at_min_stop: false,
            at_max_stop: false,
            moving: true,
        }),
        gauge: Some(protocol::ForceSample {
            force_un: 830_000,
            sampled_at_us: 4_500,
        }),
        load_cell_un: Some(-20_000),
    };
    let (address, fake) = scripted_rig(out[..n].to_vec(), move |answers| {
        let state = Message::State {
            answers,
            rig_time_us: 5_000,
            mode: protocol::Mode::Disabled,
            joints: protocol::PerJoint::from_slice(&[protocol::WireJoint::default(); 4]).unwrap(),
            tracked: protocol::PerRobot::new(),
            instruments: readings,
        };
        let mut out = [0u8; protocol::MAX_WIRE];
        let n = protocol::encode(2, &state, &mut out).unwrap();
        out[..n].to_vec()
    });
    let mut rig = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        tolerant(&scene),
    )
    .unwrap();
    assert_eq!(rig.rig_version(), None);
    rig.configure().unwrap();
    assert_eq!(rig.rig_version(), Some(2));
    assert_eq!(rig.instruments(), &instruments);
    assert_eq!(
        rig.instrument_readings(),
        &protocol::InstrumentReadings::NONE,
        "no STATE yet"
    );
    rig.read().unwrap();
    assert_eq!(rig.instrument_readings(), &readings);
    drop(rig);
    fake.join().unwrap();
}

#[test]
fn an_emergency_stop_latches_until_rearmed() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = real_time(&scene, FaultPlan::default());
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    hold(&mut rig, 100).unwrap();
    // What Ctrl-C does: the flag, then the next tick or command stops the rig.
    rig.stop_flag().store(true, Ordering::SeqCst);
    assert_eq!(hold(&mut rig, 10), Err(RigError::EmergencyStopped));
    assert_eq!(rig.lifecycle(), flexloop_rig::Lifecycle::EmergencyStopped);
    // Latched: no command, no activation until re-armed.
    assert!(matches!(rig.activate(), Err(RigError::EmergencyStopped)));
    assert_eq!(hold(&mut rig, 1), Err(RigError::EmergencyStopped));
    rig.rearm().unwrap();
    rig.activate().unwrap();
    hold(&mut rig, 50).unwrap();
    rig.emergency_stop();
    std::thread::sleep(Duration::from_millis(20));
    rig.rearm().unwrap();
    rig.shutdown().unwrap();
    let report = emulator.report();
    println!("e-stop to zero output: {:?} s", report.estop_delays);
    assert_eq!(report.estop_delays.len(), 2);
    // Zero output at the next step, within 2 ms (2 ms more if the emulator overran a period).
    let bound = if report.overruns == 0 { 0.002 } else { 0.004 };
    assert!(
        report.estop_delays.iter().all(|&d| d <= bound),
        "{:?}",
        report.estop_delays
    );
}

#[test]
fn a_disconnected_rig_ends_the_run_with_a_lost_link() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let emulator = real_time(
        &scene,
        FaultPlan {
            disconnect_at: Some(0.2),
            ..FaultPlan::default()
        },
    );
    let mut rig = active(&scene, &emulator, tolerant(&scene));
    let e = hold(&mut rig, 5_000).unwrap_err();
    assert!(
        matches!(e, RigError::LinkLost | RigError::Timeout { .. }),
        "{e}"
    );
    emulator.report();
}

#[test]
fn the_serial_transport_works_through_a_pseudo_terminal_pair() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = scene("paper-10r");
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let path = serialport::SerialPort::name(&slave).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let rig_world = flexloop_run::emulated_world(&scene).unwrap();
    let settings = EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    let thread = std::thread::spawn(move || {
        let mut link = FdTransport::new(master);
        emulate(rig_world, settings, &mut link as &mut dyn Transport, &s).unwrap()
    });
    let address: RigAddress = format!("serial://{path}?baud=1000000").parse().unwrap();
    let mut rig = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        tolerant(&scene),
    )
    .unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let t0 = Instant::now();
    hold(&mut rig, 300).unwrap();
    let s = rig.read().unwrap();
    assert_eq!(s.joints.len(), 4);
    let q = scene.robots[0].q.clone();
    assert!(
        (s.joints[0].position - q[0]).abs() < 2e-3,
        "{:?}",
        s.joints[0]
    );
    assert!(t0.elapsed() >= Duration::from_millis(290));
    rig.shutdown().unwrap();
    stop.store(true, Ordering::SeqCst);
    let report = thread.join().unwrap();
    // 300 answered periods, and the command held once more for each period the state was
    // stale.
    assert_eq!(report.commands, 300 + rig.stats().stale_periods);
    drop(slave);
}

#[test]
fn learning_trials_run_on_the_emulated_rig() {
    // The same experiment code as on the model and the simulation: the tracker's main point
    // comes through the protocol; one trial of four points.
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use flexloop_control::{LearningGains, OnlineController, StiffnessStep};
    use flexloop_experiment::learning::{run_trial, TrialSettings};
    let scene = scene("paper-10r");
    // The trial needs no timing: in lockstep a loaded machine cannot end it.
    let emulator = lockstep(&scene, FaultPlan::default());
    let q0 = scene.robots[0].q.clone();
    let trajectory = common::trajectory_from(
        &scene.mechanism,
        &q0,
        2,
        flexloop_model::mechanism::Point::new(0.002, 0.001),
        3,
    );
    let mut ctl = OnlineController::new(
        &scene.mechanism,
        ControlPointId::new(3).unwrap(),
        Vec::new(),
        trajectory,
        &q0,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let mut rig = bridge(&scene, &emulator, &["robot0"], tolerant(&scene));
    let settings = TrialSettings {
        settle_time: 0.3,
        ..TrialSettings::default()
    };
    let t = run_trial(
        &scene,
        &mut ctl,
        &settings,
        &mut rig,
        &mut flexloop_experiment::NoRecorder,
    )
    .map_err(|e: ExperimentError| e.to_string())
    .unwrap();
    // The emulated rig is the scene's own robot: the model is right to the servos' precision.
    println!("trial errors on the emulated rig: {:?}", t.errors);
    assert!(t.max_error < 2e-4, "{}", t.max_error);
    rig.shutdown().unwrap();
    emulator.report();
}
