//! The rapier2d simulation against the analytic model: settled shapes, force-gauge probe
//! stiffness, bitwise determinism (the undamped spring part's energy: `sim_dynamics.rs`).

mod common;

use common::{deg, max_abs_diff, paper_scene};
use flexloop_experiment::probe::{ProbeMeasurement, ProbeSettings};
use flexloop_experiment::NoRecorder;
use flexloop_model::mechanism::ControlPointId;
use flexloop_model::mechanism::DriveModel;
use flexloop_model::mechanism::Point;
use flexloop_run::simulate_probe;
use flexloop_scene::Scene;
use flexloop_sim::{Placement, SimSettings, Simulation};

/// The force-gauge probe of the scene's robot driven by `drive`, through the rig port.
fn probe(
    scene: &Scene,
    drive: &DriveModel,
    q: &[f64],
    point: ControlPointId,
    dir: Point,
) -> ProbeMeasurement {
    simulate_probe(
        scene,
        drive,
        q,
        point,
        dir,
        &ProbeSettings::default(),
        &mut NoRecorder,
    )
    .unwrap()
}
use flexloop_model::statics::{actuator_torques, solve, PointLoad, SolveOptions, Start};

/// Configurations the prototype's motors can hold (every holding torque below the 0.389 N·m
/// limit): symmetric and asymmetric arches, and the paper's two planned distributions.
const HELD_DEG: [[f64; 4]; 7] = [
    [90.0, -30.0, 90.0, 30.0],
    [110.0, -60.0, 85.0, 45.0],
    [100.0, -60.0, 80.0, 40.0],
    [120.0, -80.0, 70.0, 50.0],
    [105.0, -35.0, 80.0, 60.0],
    [127.9945, -80.8203, 52.0053, 80.8207],
    [49.5274, 43.7273, 111.2062, 84.8487],
];

/// The second robot of a grasp scene: facing down from y = 0.40 m.
fn upside_down() -> Placement {
    Placement {
        origin: Point::new(0.0, 0.40),
        angle: std::f64::consts::PI,
    }
}

#[test]
fn settled_simulation_matches_the_analytic_equilibrium() {
    // 5e-4 rad is the contract; the encoder resolution (3.07e-5 rad) and the servo dead band
    // put the floor near 5e-5 rad. At the robot scenes' 0.25 ms step and the octagon grasp
    // scenes' 0.5 ms.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for timestep in [2.5e-4, 5e-4] {
        let mut worst: f64 = 0.0;
        for q_deg in HELD_DEG {
            let q = deg(&q_deg);
            let eq = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
            let torques = actuator_torques(mech, &eq).unwrap();
            assert!(
                torques
                    .iter()
                    .all(|t| t.abs() < scene.drive.joint_torque_limit()),
                "{q_deg:?}: {torques:?}"
            );
            let mut sim = Simulation::new(SimSettings {
                timestep,
                ..SimSettings::default()
            });
            let r = sim
                .add_robot(mech, &scene.drive, Placement::default(), &q)
                .unwrap();
            sim.run_for(1.5).unwrap();
            let saturated = sim.robots[r].saturated_steps;
            sim.run_for(0.5).unwrap();
            let theta = sim.robots[r].elastic_angles(&sim.world);
            let err = max_abs_diff(&theta, &eq.theta_e);
            assert!(
                err < 5e-4,
                "{q_deg:?}: sim {theta:?} vs analytic {:?} ({err:.2e} rad)",
                eq.theta_e
            );
            worst = worst.max(err);
            // Held without reaching the torque limit once settled.
            assert_eq!(sim.robots[r].saturated_steps, saturated, "{q_deg:?}");
        }
        println!(
            "largest elastic-angle difference at {:.2} ms, simulation vs analytic: {worst:.2e} rad",
            timestep * 1e3
        );
    }
}

#[test]
fn a_robot_placed_upside_down_settles_to_the_same_shape() {
    // The second robot of a grasp scene faces down from y = 0.40 m: the physics is the same.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&HELD_DEG[1]);
    let eq = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let mut sim = Simulation::new(SimSettings::default());
    let placement = upside_down();
    let r = sim.add_robot(mech, &scene.drive, placement, &q).unwrap();
    sim.run_for(2.0).unwrap();
    let theta = sim.robots[r].elastic_angles(&sim.world);
    let err = max_abs_diff(&theta, &eq.theta_e);
    assert!(err < 5e-4, "{err:e}");
    let p3 = sim.robots[r].control_point_world(&sim.world, 2);
    assert!(p3.y < 0.40 - 0.15, "the arch bulges toward −y: {p3:?}");
}

/// Pushes every control point of a configuration along +y and compares with the analytic probe
/// stiffness (1 % is the contract).
fn check_probe(q_deg: [f64; 4]) {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&q_deg);
    let mut worst: f64 = 0.0;
    for k in mech.control_point_ids() {
        let m = probe(&scene, &scene.drive, &q, k, Point::y());
        assert!(!m.torque_saturated && !m.beyond_resolution, "{q_deg:?} {k}");
        let err = m.relative_error().unwrap();
        assert!(
            err < 0.01,
            "{q_deg:?} {k}: measured {:.2} vs analytic {:.2} N/m ({:.2} %)",
            m.measured_stiffness,
            m.analytic_stiffness.unwrap(),
            100.0 * err
        );
        worst = worst.max(err);
    }
    println!(
        "{q_deg:?}: largest probe error against the analytic probe stiffness {:.3} %",
        100.0 * worst
    );
}

#[test]
fn probe_agrees_with_analytic_stiffness_on_the_symmetric_arch() {
    check_probe(HELD_DEG[0]);
}

#[test]
fn probe_agrees_with_analytic_stiffness_on_a_low_arch() {
    check_probe(HELD_DEG[3]);
}

#[test]
fn probe_agrees_with_analytic_stiffness_on_the_plan_for_distribution_i() {
    check_probe(HELD_DEG[5]);
}

#[test]
fn near_stretched_loop_reads_as_very_stiff_or_as_motors_giving_way() {
    // Tips 0.2465 m apart, reach 0.25 m: along the stretch the loop is about 44 000 N/m.
    let scene = paper_scene();
    let q = deg(&[90.0, -0.5, 90.0, 0.5]);
    // With motors strong enough to hold it, the gauge reports "at least" its resolution.
    let mut strong = scene.drive;
    strong.motor_rated_power *= 40.0;
    let m = probe(
        &scene,
        &strong,
        &q,
        ControlPointId::new(3).unwrap(),
        Point::x(),
    );
    assert!(m.beyond_resolution, "{m:?}");
    assert!(m.measured_stiffness >= 1e4 && m.measured_stiffness.is_finite());
    assert!(m.analytic_stiffness.unwrap() > m.measured_stiffness);
    assert!(m.relative_error().is_none());
    // The prototype's own motors (0.389 N·m) cannot hold 3.2 N·m: the run says so.
    let weak = probe(
        &scene,
        &scene.drive,
        &q,
        ControlPointId::new(3).unwrap(),
        Point::x(),
    );
    assert!(weak.torque_saturated);
    assert!(weak.relative_error().is_none());
}

#[test]
fn damped_spring_part_released_from_a_load_settles_at_the_equilibrium() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&HELD_DEG[0]);
    let load = PointLoad {
        point: ControlPointId::new(3).unwrap(),
        force: Point::new(0.3, -0.5),
    };
    let shape = solve(mech, &q, Start::Scratch, &[load], &SolveOptions::default()).unwrap();
    let rest = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let mut sim = Simulation::new(SimSettings::default());
    let r = sim
        .add_robot_at(mech, &scene.drive, Placement::default(), &shape)
        .unwrap();
    sim.run_for(3.0).unwrap();
    let theta = sim.robots[r].elastic_angles(&sim.world);
    let err = max_abs_diff(&theta, &rest.theta_e);
    assert!(err < 5e-4, "{err:e}");
}

#[test]
fn two_runs_are_bitwise_identical() {
    let scene = paper_scene();
    let run = || {
        let mut sim = Simulation::new(SimSettings::default());
        let r = sim
            .add_robot(
                &scene.mechanism,
                &scene.drive,
                Placement::default(),
                &deg(&HELD_DEG[2]),
            )
            .unwrap();
        sim.run_for(0.5).unwrap();
        sim.robots[r]
            .elastic_angles(&sim.world)
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn the_closing_joint_carries_the_analytic_internal_force() {
    // The internal force λ read off the closing joint's impulse against the analytic λ of the
    // equilibrium at the simulated actuator angles (so the servos' dead band drops out), upright
    // and upside down. One step's reading dithers by up to 0.7 % with the servos' limit cycle
    // between encoder counts; over 50 ms (200 steps) its mean was measured within 2.5e-5 of |λ|.
    // The bound, 1e-4 of |λ|, leaves room for the settled shape's own residual.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let mut worst: f64 = 0.0;
    for q_deg in HELD_DEG {
        for placement in [Placement::default(), upside_down()] {
            let mut sim = Simulation::new(SimSettings::default());
            let r = sim
                .add_robot(mech, &scene.drive, placement, &deg(&q_deg))
                .unwrap();
            sim.run_for(2.0).unwrap();
            let steps = 200;
            let mut force = Point::zeros();
            let mut q = vec![0.0; 4];
            for _ in 0..steps {
                sim.step().unwrap();
                force += sim.internal_force(r) / steps as f64;
                for (m, a) in q.iter_mut().zip(sim.robots[r].actuator_angles(&sim.world)) {
                    *m += a / steps as f64;
                }
            }
            let eq = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
            let err = (force - eq.internal_force).norm() / eq.internal_force.norm();
            assert!(
                err < 1e-4,
                "{q_deg:?}: sim {force:?} vs analytic {:?} ({err:.2e})",
                eq.internal_force
            );
            worst = worst.max(err);
        }
    }
    println!("internal force, closing joint (50 ms mean) vs analytic λ: {worst:.2e} of |λ|");
}
