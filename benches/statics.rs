//! Statics benchmarks on the paper's prototype: warm-started equilibrium plus the stiffness at
//! all five control points, the same from scratch, and Newton against the paper's gradient
//! projection to the same tolerance (1e-12 rad reduced gradient).

use criterion::{criterion_group, criterion_main, Criterion};
use flexloop_model::statics::{
    control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
};
use flexloop_scene as scene;
use std::hint::black_box;

fn deg(q: &[f64]) -> Vec<f64> {
    q.iter().map(|v| v.to_radians()).collect()
}

fn statics(c: &mut Criterion) {
    let scene = scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/paper-10r.toml"
    ))
    .unwrap();
    let mech = &scene.mechanism;
    let q0 = deg(&[80.0, -20.0, 95.0, 40.0]);
    // The next control step: every actuator moved by 0.2°.
    let q1: Vec<f64> = q0.iter().map(|v| v + 0.2f64.to_radians()).collect();
    let newton = SolveOptions::default();
    let gp = SolveOptions::gradient_projection();
    let prev = solve(mech, &q0, Start::Scratch, &[], &newton).unwrap();

    c.bench_function("warm_solve_plus_5_stiffness", |b| {
        b.iter(|| {
            let eq = solve(mech, black_box(&q1), Start::Warm(&prev.theta), &[], &newton).unwrap();
            control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap()
        })
    });
    c.bench_function("scratch_solve_plus_5_stiffness", |b| {
        b.iter(|| {
            let eq = solve(mech, black_box(&q1), Start::Scratch, &[], &newton).unwrap();
            control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap()
        })
    });
    let mut group = c.benchmark_group("scratch_solve_to_1e-12");
    group.bench_function("newton", |b| {
        b.iter(|| solve(mech, black_box(&q1), Start::Scratch, &[], &newton).unwrap())
    });
    group.bench_function("gradient_projection", |b| {
        b.iter(|| solve(mech, black_box(&q1), Start::Scratch, &[], &gp).unwrap())
    });
    // A softer configuration: the reduced Hessian's condition number is about 25 instead of 7.
    let q_soft = deg(&[60.0, -90.0, 80.0, 60.0]);
    group.bench_function("newton_soft", |b| {
        b.iter(|| solve(mech, black_box(&q_soft), Start::Scratch, &[], &newton).unwrap())
    });
    group.bench_function("gradient_projection_soft", |b| {
        b.iter(|| solve(mech, black_box(&q_soft), Start::Scratch, &[], &gp).unwrap())
    });
    group.finish();
}

criterion_group!(benches, statics);
criterion_main!(benches);
