//! The flexibility controller drives the rapier2d simulation through the actuator port, exactly
//! as it would drive the rig: the simulated robot is built "as built" (perturbed lengths and
//! rates), its servos read 204 800-count encoders, and the learning correction must still cut
//! the main-point error tenfold within ten trials.

mod common;

use common::{as_built, paper_scene};
use flexloop_control::{LearningGains, OnlineController, StiffnessStep};
use flexloop_experiment::learning::{run_trial, TrialSettings};
use flexloop_experiment::NoRecorder;
use flexloop_model::mechanism::ControlPointId;
use flexloop_model::mechanism::{Mechanism, Point};
use flexloop_rig::{Clock, JointCommand, RigError, RigPort};
use flexloop_scene::Scene;
use flexloop_sim::{Placement, SimRig, SimSettings, Simulation};

/// One simulated robot of `mech` at rest holding `q`, behind the rig port at the scene's rate.
fn simulated_rig(scene: &Scene, mech: &Mechanism, q: &[f64]) -> SimRig {
    let mut sim = Simulation::new(SimSettings::default());
    sim.add_robot(mech, &scene.drive, Placement::default(), q)
        .unwrap();
    SimRig::new(sim, &["robot0"], 1.0 / scene.control_rate).unwrap()
}

#[test]
fn learning_against_the_simulated_rig_cuts_the_error_tenfold() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let dist = scene.distributions.iter().find(|d| d.name == "ii").unwrap();
    // A low arch whose holding torques (0.13 N·m at most) leave the motors a wide margin on the
    // stiffer rig; (ii)'s own plan needs 0.383 of the 0.389 N·m and the rig's stiffer springs
    // would saturate it.
    let start = common::deg(&[120.0, -80.0, 70.0, 50.0]);
    let eq = flexloop_model::statics::solve(
        mech,
        &start,
        flexloop_model::statics::Start::Scratch,
        &[],
        &Default::default(),
    )
    .unwrap();
    let p3 = flexloop_model::mechanism::LoopGeometry::new(&mech.spring, eq.tips, &eq.theta)
        .point_position(mech.control_points[2]);
    let trajectory: Vec<Point> = (0..4)
        .map(|i| p3 + Point::new(0.006, 0.003) * (i as f64 / 3.0))
        .collect();
    let mut ctl = OnlineController::new(
        mech,
        ControlPointId::new(3).unwrap(),
        dist.request.targets.clone(),
        trajectory,
        &start,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let built = as_built(mech);
    let mut rig = simulated_rig(&scene, &built, &ctl.nominal()[0]);
    assert_eq!(rig.joints().len(), 4);
    let settings = TrialSettings {
        settle_time: 0.4,
        ..TrialSettings::default()
    };
    let mut errors = Vec::new();
    for _ in 0..10 {
        let t = run_trial(&scene, &mut ctl, &settings, &mut rig, &mut NoRecorder).unwrap();
        println!(
            "trial {} errors {:?}",
            t.trial,
            t.errors.iter().map(|e| e.norm()).collect::<Vec<_>>()
        );
        errors.push(t.max_error);
    }
    println!("max main-point error per trial [m]: {errors:?}");
    assert!(errors[0] > 1e-3, "the rig should differ from the model");
    let best_late = errors[5..].iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best_late < errors[0] / 10.0, "{errors:?}");
    assert!(rig.now() > 10.0 * 4.0 * 0.4 - 1e-6);
}

#[test]
fn the_simulated_rig_reports_a_shape_its_motors_cannot_hold() {
    // A stretched shape needs 3.2 N·m at a joint (see `sim_physics`): the servos give way, and
    // the port says so instead of reporting where the point sagged to.
    let scene = paper_scene();
    let q = common::deg(&[90.0, -0.5, 90.0, 0.5]);
    let torques = flexloop_model::statics::actuator_torques(
        &scene.mechanism,
        &flexloop_model::statics::solve(
            &scene.mechanism,
            &q,
            flexloop_model::statics::Start::Scratch,
            &[],
            &Default::default(),
        )
        .unwrap(),
    )
    .unwrap();
    assert!(
        torques
            .iter()
            .any(|t| t.abs() > scene.drive.joint_torque_limit()),
        "{torques:?}"
    );
    let start = common::deg(&[90.0, -30.0, 90.0, 30.0]);
    let mut rig = simulated_rig(&scene, &scene.mechanism, &start);
    rig.configure().unwrap();
    rig.activate().unwrap();
    // Settles `q` for 0.5 s; per joint, the share of the last fifth spent at the torque limit.
    let mut settle = |q: &[f64]| -> Vec<f64> {
        let cmd = JointCommand::positions(q.to_vec());
        let ticks = (0.5 * scene.control_rate) as usize;
        let mut at_limit = [0usize; 4];
        for i in 0..ticks {
            rig.write(&cmd).unwrap();
            rig.tick().unwrap();
            let s = rig.read().unwrap();
            if i >= ticks * 4 / 5 {
                for (c, j) in at_limit.iter_mut().zip(&s.joints) {
                    *c += usize::from(j.saturated);
                }
            }
        }
        at_limit
            .iter()
            .map(|&c| c as f64 / (ticks / 5) as f64)
            .collect()
    };
    // The held shape is fine.
    assert!(settle(&start).iter().all(|&s| s == 0.0));
    // The stretched one: the joint the model says needs the most torque (8× the limit) stays
    // at its limit; once it gives way the shape sags and the others' loads change.
    let shares = settle(&q);
    for ((name, share), t) in scene
        .mechanism
        .actuated_joint_names()
        .iter()
        .zip(&shares)
        .zip(&torques)
    {
        println!(
            "{name}: {:.3} N·m needed, at the limit {:.0} % of the rest",
            t.abs(),
            100.0 * share
        );
    }
    let neediest = (0..4)
        .max_by(|&a, &b| torques[a].abs().total_cmp(&torques[b].abs()))
        .unwrap();
    assert!(shares[neediest] > 0.5, "{shares:?}");
}

#[test]
fn a_command_beyond_the_joint_limits_is_refused() {
    let scene = paper_scene();
    let q = common::deg(&[90.0, -30.0, 90.0, 30.0]);
    let mut rig = simulated_rig(&scene, &scene.mechanism, &q);
    rig.configure().unwrap();
    // Refused unless active.
    let cmd = JointCommand::positions(q.clone());
    assert!(matches!(rig.write(&cmd), Err(RigError::WrongState { .. })));
    rig.activate().unwrap();
    let err = rig
        .write(&JointCommand::positions(common::deg(&[
            185.0, -30.0, 90.0, 30.0,
        ])))
        .unwrap_err();
    assert!(err.to_string().contains("L1"), "{err}");
    assert!(matches!(err, RigError::Limit { .. }), "{err}");
    // The servos keep the previous targets.
    for _ in 0..(0.2 * scene.control_rate) as usize {
        rig.tick().unwrap();
    }
    let s = rig.read().unwrap();
    assert!((s.joints[0].position - q[0]).abs() < 1e-4);
    assert!((s.joints[0].target - q[0]).abs() < 1e-12);
    // An emergency stop latches: commands are refused until re-armed and activated again.
    rig.emergency_stop();
    assert!(matches!(rig.write(&cmd), Err(RigError::EmergencyStopped)));
    assert!(matches!(rig.activate(), Err(RigError::WrongState { .. })));
    rig.rearm().unwrap();
    rig.activate().unwrap();
    rig.write(&cmd).unwrap();
}
