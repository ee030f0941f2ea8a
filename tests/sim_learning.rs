//! The flexibility controller drives the rapier2d simulation through the actuator port, exactly
//! as it would drive the rig: the simulated robot is built "as built" (perturbed lengths and
//! rates), its servos read 204 800-count encoders, and the learning correction must still cut
//! the main-point error tenfold within ten trials.

mod common;

use common::{as_built, paper_scene};
use flexloop::actuators::{Actuators, SimulatedMotors};
use flexloop::control::{LearningGains, OnlineController, StiffnessStep};
use flexloop::mechanism::Point;
use flexloop::sim::{Placement, SimSettings, Simulation};

#[test]
fn learning_against_the_simulated_rig_cuts_the_error_tenfold() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let dist = scene.distributions.iter().find(|d| d.name == "ii").unwrap();
    // A low arch whose holding torques (0.13 N·m at most) leave the motors a wide margin on the
    // stiffer rig; (ii)'s own plan needs 0.383 of the 0.389 N·m and the rig's stiffer springs
    // would saturate it.
    let start = common::deg(&[120.0, -80.0, 70.0, 50.0]);
    let eq = flexloop::statics::solve(
        mech,
        &start,
        flexloop::statics::Start::Scratch,
        &[],
        &Default::default(),
    )
    .unwrap();
    let p3 = flexloop::mechanism::LoopGeometry::new(&mech.spring, eq.tips, &eq.theta)
        .point_position(mech.control_points[2]);
    let trajectory: Vec<Point> = (0..4)
        .map(|i| p3 + Point::new(0.006, 0.003) * (i as f64 / 3.0))
        .collect();
    let mut ctl = OnlineController::new(
        mech,
        2,
        dist.request.targets.clone(),
        trajectory,
        &start,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let rig = as_built(mech);
    let mut sim = Simulation::new(SimSettings::default());
    let robot = sim
        .add_robot(&rig, &scene.drive, Placement::default(), &ctl.nominal()[0])
        .unwrap();
    let mut plant = SimulatedMotors {
        sim,
        robot,
        main_point: 2,
        settle_time: 0.4,
    };
    assert_eq!(plant.joint_count(), 4);
    let mut errors = Vec::new();
    for _ in 0..10 {
        let t = ctl.run_trial(&mut plant).unwrap();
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
    let state = plant.read().unwrap();
    assert!(state.time > 10.0 * 4.0 * 0.4 - 1e-6);
}

#[test]
fn the_simulated_rig_reports_a_shape_its_motors_cannot_hold() {
    // A stretched shape needs 3.2 N·m at a joint (see `sim_physics`): the servos give way, and
    // the port says so instead of reporting where the point sagged to.
    let scene = paper_scene();
    let q = common::deg(&[90.0, -0.5, 90.0, 0.5]);
    let torques = flexloop::statics::actuator_torques(
        &scene.mechanism,
        &flexloop::statics::solve(
            &scene.mechanism,
            &q,
            flexloop::statics::Start::Scratch,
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
    let mut sim = Simulation::new(SimSettings::default());
    let robot = sim
        .add_robot(&scene.mechanism, &scene.drive, Placement::default(), &start)
        .unwrap();
    let mut motors = SimulatedMotors {
        sim,
        robot,
        main_point: 2,
        settle_time: 0.5,
    };
    // The held shape is fine.
    flexloop::control::Plant::apply(&mut motors, &start).unwrap();
    let err = flexloop::control::Plant::apply(&mut motors, &q).unwrap_err();
    assert!(
        matches!(err, flexloop::control::PlantError::TorqueLimit(_)),
        "{err}"
    );
    assert!(err.to_string().contains("0.389 N·m"), "{err}");
}

#[test]
fn a_command_beyond_the_joint_limits_is_refused() {
    let scene = paper_scene();
    let mut sim = Simulation::new(SimSettings::default());
    let q = common::deg(&[90.0, -30.0, 90.0, 30.0]);
    let robot = sim
        .add_robot(&scene.mechanism, &scene.drive, Placement::default(), &q)
        .unwrap();
    let mut motors = SimulatedMotors {
        sim,
        robot,
        main_point: 2,
        settle_time: 0.1,
    };
    let err = motors
        .command(&common::deg(&[185.0, -30.0, 90.0, 30.0]))
        .unwrap_err();
    assert!(err.to_string().contains("L1"), "{err}");
    // The servos keep the previous targets.
    motors.wait(0.2).unwrap();
    let s = motors.read().unwrap();
    assert!((s.positions[0] - q[0]).abs() < 1e-4);
}
