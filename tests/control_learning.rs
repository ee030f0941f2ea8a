//! The on-line flexibility controller with the error-history learning correction, against a
//! plant whose model differs from the controller's: perturbed link lengths and spring rates, and
//! encoder quantisation of 204 800 counts per joint turn.

mod common;

use common::as_built;
use common::paper_scene;
use flexloop_control::{
    ControlError, LearningGains, OnlineController, Planner, PlannerLimits, StiffnessStep,
    TrialRecord,
};
use flexloop_experiment::learning::{run_trial, TrialSettings};
use flexloop_experiment::{ExperimentError, NoRecorder};
use flexloop_model::mechanism::ControlPointId;
use flexloop_model::mechanism::Point;
use flexloop_rig::{
    Backend, Clock, ClockKind, ForceGauge, JointCommand, JointInfo, JointState, Lifecycle,
    ModelRig, PointTracker, PullActuator, RigError, RigPort, WorldObserver,
};
use flexloop_scene::Scene;

/// The quasi-static model rig settles at once: a short settle keeps the trials cheap.
const SETTLE: TrialSettings = TrialSettings {
    robot: 0,
    placement: flexloop_model::mechanism::Placement {
        origin: Point::new(0.0, 0.0),
        angle: 0.0,
    },
    settle_time: 0.01,
    sample_period: 0.01,
};

fn trial(
    scene: &Scene,
    ctl: &mut OnlineController<'_>,
    rig: &mut dyn RigPort,
) -> Result<TrialRecord, ExperimentError> {
    run_trial(scene, ctl, &SETTLE, rig, &mut NoRecorder)
}
use flexloop_model::statics::{solve, SolveOptions, Start};

/// A short trajectory of the main point: 6 points over 10 mm to the right and 5 mm up.
fn trajectory() -> Vec<Point> {
    (0..6)
        .map(|i| Point::new(0.0, 0.185) + Point::new(0.010, 0.005) * (i as f64 / 5.0))
        .collect()
}

/// Distribution (ii) planned with `torque_share` of the drive's limit, a controller along
/// [`trajectory`] from it, and the as-built model rig.
fn distribution_ii_on_the_as_built_plant(
    scene: &flexloop_scene::Scene,
    torque_share: f64,
) -> (OnlineController<'_>, ModelRig) {
    let mech = &scene.mechanism;
    let dist = scene.distributions.iter().find(|d| d.name == "ii").unwrap();
    let limits = PlannerLimits {
        actuator_torque: Some(torque_share * scene.drive.joint_torque_limit()),
        ..scene.planner_limits
    };
    let plan = Planner::new(mech, limits).plan(&dist.request).unwrap();
    let ctl = OnlineController::new(
        mech,
        dist.request.main_point,
        dist.request.targets.clone(),
        trajectory(),
        &plan.q,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let plant = ModelRig::new(
        as_built(mech),
        scene.drive,
        &ctl.nominal()[0],
        1.0 / scene.control_rate,
    )
    .unwrap();
    (ctl, plant)
}

#[test]
fn learning_cuts_the_main_point_error_tenfold_within_ten_trials() {
    // Planned with 10 % torque headroom: the as-built plant's springs are up to 10 % stiffer, and
    // (ii)'s plan at the full 0.389 N·m asks the plant's L1 for 0.394 N·m along the trajectory
    // (the next test).
    let scene = paper_scene();
    let (mut ctl, mut plant) = distribution_ii_on_the_as_built_plant(&scene, 0.9);
    let first = trial(&scene, &mut ctl, &mut plant).unwrap();
    assert!(
        first.max_error > 1e-3,
        "the plant should differ from the model: {}",
        first.max_error
    );
    let mut errors = vec![first.max_error];
    for _ in 1..10 {
        errors.push(trial(&scene, &mut ctl, &mut plant).unwrap().max_error);
    }
    println!("max main-point error per trial [m]: {errors:?}");
    let best = errors.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        best <= first.max_error / 10.0,
        "errors per trial: {errors:?}"
    );
    // The encoder resolution (3.07e-5 rad) bounds what learning can reach: ~0.2 m lever arms
    // give a few µm.
    assert!(
        errors[9] < first.max_error / 10.0,
        "errors per trial: {errors:?}"
    );
}

#[test]
fn a_shape_the_plants_motors_cannot_hold_ends_the_trial_with_a_clear_error() {
    // (ii)'s plan uses 0.383 of the 0.389 N·m on the drawing model; the as-built plant's stiffer
    // springs need more along the trajectory. The trial stops there instead of learning from the
    // motors' give.
    let scene = paper_scene();
    let (mut ctl, mut plant) = distribution_ii_on_the_as_built_plant(&scene, 1.0);
    let err = trial(&scene, &mut ctl, &mut plant).unwrap_err();
    assert!(
        matches!(
            err,
            ExperimentError::AtPoint { trial: 0, ref error, .. }
                if matches!(**error, ExperimentError::TorqueLimit { .. })
        ),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains("joint L1 was at its") && text.contains("0.389 N·m"),
        "{text}"
    );
}

#[test]
fn stiffness_step_descends_the_objective_and_holds_the_main_point() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let dist = scene.distributions.iter().find(|d| d.name == "ii").unwrap();
    let q0 = common::deg(&[100.0, -70.0, 110.0, 80.0]);
    let ctl = OnlineController::new(
        mech,
        ControlPointId::new(3).unwrap(),
        dist.request.targets.clone(),
        vec![Point::new(0.0, 0.185)],
        &q0,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let eq = solve(mech, &q0, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let (dq, before) = ctl.stiffness_update(&eq).unwrap();
    assert!(dq.norm() > 0.0);
    let q1: Vec<f64> = q0.iter().zip(dq.iter()).map(|(a, d)| a + d).collect();
    let eq1 = solve(
        mech,
        &q1,
        Start::Warm(&eq.theta),
        &[],
        &SolveOptions::default(),
    )
    .unwrap();
    let (_, after) = ctl.stiffness_update(&eq1).unwrap();
    assert!(after < before, "objective {before} -> {after}");
    let p = |e: &flexloop_model::statics::Equilibrium| {
        flexloop_model::mechanism::LoopGeometry::new(&mech.spring, e.tips, &e.theta)
            .point_position(mech.control_points[2])
    };
    // First order only: the main point moves by O(step²).
    assert!((p(&eq1) - p(&eq)).norm() < 1e-4);
}

#[test]
fn gains_outside_their_ranges_are_refused() {
    let scene = paper_scene();
    let q0 = common::deg(&[100.0, -70.0, 110.0, 80.0]);
    for gains in [
        LearningGains {
            c0: 1.5,
            ..LearningGains::default()
        },
        LearningGains {
            c1: 0.2,
            ..LearningGains::default()
        },
        LearningGains {
            c2: -0.1,
            ..LearningGains::default()
        },
    ] {
        let err = OnlineController::new(
            &scene.mechanism,
            ControlPointId::new(3).unwrap(),
            vec![],
            vec![Point::new(0.0, 0.185)],
            &q0,
            gains,
            StiffnessStep::default(),
        )
        .unwrap_err();
        assert!(matches!(err, ControlError::Invalid(_)), "{err}");
    }
}

/// A rig that answers until its `n`-th reading, then times out.
struct DeadRig {
    rig: ModelRig,
    readings: usize,
}

impl Clock for DeadRig {
    fn now(&self) -> f64 {
        self.rig.now()
    }
    fn clock_kind(&self) -> ClockKind {
        ClockKind::Monotonic
    }
}

impl RigPort for DeadRig {
    fn joints(&self) -> &[JointInfo] {
        self.rig.joints()
    }
    fn backend(&self) -> Backend {
        Backend::Rig
    }
    fn lifecycle(&self) -> Lifecycle {
        self.rig.lifecycle()
    }
    fn configure(&mut self) -> Result<(), RigError> {
        self.rig.configure()
    }
    fn activate(&mut self) -> Result<(), RigError> {
        self.rig.activate()
    }
    fn deactivate(&mut self) -> Result<(), RigError> {
        self.rig.deactivate()
    }
    fn shutdown(&mut self) -> Result<(), RigError> {
        self.rig.shutdown()
    }
    fn emergency_stop(&mut self) {
        self.rig.emergency_stop()
    }
    fn rearm(&mut self) -> Result<(), RigError> {
        self.rig.rearm()
    }
    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError> {
        self.rig.write(cmd)
    }
    fn read(&mut self) -> Result<JointState, RigError> {
        if self.readings == 0 {
            return Err(RigError::Timeout { waited_s: 1.0 });
        }
        self.readings -= 1;
        self.rig.read()
    }
    fn tick(&mut self) -> Result<flexloop_rig::Tick, RigError> {
        self.rig.tick()
    }
    fn period(&self) -> f64 {
        self.rig.period()
    }
    fn tracker(&mut self) -> Option<&mut dyn PointTracker> {
        self.rig.tracker()
    }
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge> {
        None
    }
    fn pull(&mut self) -> Option<&mut dyn PullActuator> {
        None
    }
    fn observer(&self) -> Option<&dyn WorldObserver> {
        None
    }
}

#[test]
fn a_plant_that_stops_answering_ends_the_trial_with_a_clear_error() {
    let scene = paper_scene();
    let q0 = common::deg(&[100.0, -70.0, 110.0, 80.0]);
    let mut ctl = OnlineController::new(
        &scene.mechanism,
        ControlPointId::new(3).unwrap(),
        vec![],
        vec![Point::new(0.0, 0.18)],
        &q0,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let mut rig = DeadRig {
        rig: ModelRig::new(scene.mechanism.clone(), scene.drive, &q0, 1e-3).unwrap(),
        readings: 3,
    };
    let err = trial(&scene, &mut ctl, &mut rig).unwrap_err();
    assert!(
        err.to_string().contains("trial 0, trajectory point 0")
            && err.to_string().contains("did not answer within 1.000 s"),
        "{err}"
    );
    // The trial did not count: the controller starts it again.
    assert_eq!(ctl.trial(), 0);
}
