//! How cost grows with the robot: the statics (equilibrium from scratch plus the stiffness at
//! every spring link's midpoint), a planner solve for the paper's distribution (ii) against
//! the number of elastic joints (6, 12, 24, 48, the same spring part cut finer:
//! `Mechanism::with_elastic_joints`), one simulation step of one such robot (0.25 ms), and one
//! simulation step against the number of prototypes in a world (1, 2, 4, 8, side by side, not
//! touching).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use flexloop::control::Planner;
use flexloop::mechanism::{ControlPoint, Mechanism, Placement, Point};
use flexloop::scene::{self, Scene};
use flexloop::sim::{SimSettings, Simulation};
use flexloop::statics::{control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod};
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
    [90.0f64, -30.0, 90.0, 30.0]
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

    let mut group = c.benchmark_group("sim_step_elastic_joints");
    for ne in ELASTIC_JOINTS {
        let mech = scene.mechanism.with_elastic_joints(ne).unwrap();
        let mut sim = Simulation::new(SimSettings::default());
        sim.add_robot(&mech, &scene.drive, Placement::default(), &q)
            .unwrap();
        sim.run_for(0.05).unwrap();
        group.bench_function(BenchmarkId::from_parameter(ne), |b| {
            b.iter(|| sim.step().unwrap())
        });
    }
    group.finish();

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
