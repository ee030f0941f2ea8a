//! How cost grows with the robot: the statics (equilibrium from scratch plus the stiffness at
//! every spring link's midpoint), a planner solve for the paper's distribution (ii) against
//! the number of elastic joints (6, 12, 24, 48, the same spring part cut finer:
//! `Mechanism::with_elastic_joints`), one simulation step of one such robot (at 0.25 ms and at
//! the octagon scenes' 0.5 ms, where the loops of 24 and more joints carry the stabilising
//! armature), and one simulation step against the number of prototypes in a world (1, 2, 4, 8,
//! side by side, not touching). The actuator angles are ones the prototype's motors hold at
//! every refinement (at (90, −30, 90, 30)° the 48-joint loop needs more than their limit).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use flexloop_control::Planner;
use flexloop_model::mechanism::{ControlPoint, Mechanism, Placement, Point};
use flexloop_model::statics::{
    control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
};
use flexloop_scene::{self as scene, Scene};
use flexloop_sim::{SimSettings, Simulation};
use std::hint::black_box;

const ELASTIC_JOINTS: [usize; 4] = [6, 12, 24, 48];
const ROBOTS: [usize; 4] = [1, 2, 4, 8];

fn paper() -> Scene {
    scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/paper-10r.toml"
    ))
    .unwrap()
}

fn q() -> Vec<f64> {
    [80.0f64, -20.0, 80.0, 20.0]
        .iter()
        .map(|v| v.to_radians())
        .collect()
}

/// The refined loop with a control point at every spring link's midpoint.
fn every_midpoint(mech: &Mechanism) -> Mechanism {
    let mut m = mech.clone();
    m.control_points = (0..m.spring.free_count())
        .map(|link| ControlPoint {
            link,
            fraction: 0.5,
        })
        .collect();
    m
}

fn scaling(c: &mut Criterion) {
    let scene = paper();
    let q = q();
    let options = SolveOptions::default();

    let mut group = c.benchmark_group("statics_scratch_solve_all_stiffness");
    for ne in ELASTIC_JOINTS {
        let mech = every_midpoint(&scene.mechanism.with_elastic_joints(ne).unwrap());
        group.bench_with_input(BenchmarkId::from_parameter(ne), &mech, |b, mech| {
            b.iter(|| {
                let eq = solve(mech, black_box(&q), Start::Scratch, &[], &options).unwrap();
                control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap()
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("plan_distribution_ii");
    group.sample_size(10);
    let request = &scene.distributions[1].request;
    for ne in ELASTIC_JOINTS {
        let mech = scene.mechanism.with_elastic_joints(ne).unwrap();
        let planner = Planner::new(&mech, scene.planner_limits);
        group.bench_with_input(BenchmarkId::from_parameter(ne), &planner, |b, planner| {
            b.iter(|| planner.plan(black_box(request)).unwrap())
        });
    }
    group.finish();

    for (name, timestep) in [
        ("sim_step_elastic_joints", 2.5e-4),
        ("sim_step_elastic_joints_0.5ms", 5e-4),
    ] {
        let mut group = c.benchmark_group(name);
        for ne in ELASTIC_JOINTS {
            let mech = scene.mechanism.with_elastic_joints(ne).unwrap();
            let mut sim = Simulation::new(SimSettings {
                timestep,
                ..SimSettings::default()
            });
            sim.add_robot(&mech, &scene.drive, Placement::default(), &q)
                .unwrap();
            sim.run_for(0.05).unwrap();
            group.bench_function(BenchmarkId::from_parameter(ne), |b| {
                b.iter(|| sim.step().unwrap())
            });
        }
        group.finish();
    }

    let mut group = c.benchmark_group("sim_step_robots");
    for robots in ROBOTS {
        let mut sim = Simulation::new(SimSettings::default());
        for i in 0..robots {
            let placement = Placement {
                origin: Point::new(0.6 * i as f64, 0.0),
                angle: 0.0,
            };
            sim.add_robot(&scene.mechanism, &scene.drive, placement, &q)
                .unwrap();
        }
        sim.run_for(0.05).unwrap();
        group.bench_function(BenchmarkId::from_parameter(robots), |b| {
            b.iter(|| sim.step().unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, scaling);
criterion_main!(benches);
