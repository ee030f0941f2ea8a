//! Controller benchmarks: one planner solve from scratch for the paper's distributions, and one
//! on-line control update (stiffness gradient step with its equilibrium and sensitivities).

use criterion::{criterion_group, criterion_main, Criterion};
use flexloop_control::{LearningGains, OnlineController, Planner, StiffnessStep};
use flexloop_model::statics::{solve, SolveOptions, Start};
use flexloop_scene as scene;
use std::hint::black_box;

fn control(c: &mut Criterion) {
    let scene = scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/paper-10r.toml"
    ))
    .unwrap();
    let mech = &scene.mechanism;
    let planner = Planner::new(mech, scene.planner_limits);
    let mut group = c.benchmark_group("plan_from_scratch");
    group.sample_size(20);
    for d in &scene.distributions {
        group.bench_function(format!("distribution_{}", d.name), |b| {
            b.iter(|| planner.plan(black_box(&d.request)).unwrap())
        });
    }
    group.finish();

    let d = &scene.distributions[1];
    let plan = planner.plan(&d.request).unwrap();
    let ctl = OnlineController::new(
        mech,
        d.request.main_point,
        d.request.targets.clone(),
        vec![d.request.main_target],
        &plan.q,
        LearningGains::default(),
        StiffnessStep::default(),
    )
    .unwrap();
    let eq0 = solve(mech, &plan.q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let q1: Vec<f64> = plan.q.iter().map(|v| v + 1e-3).collect();
    c.bench_function("online_update", |b| {
        b.iter(|| {
            // The model follows the new command from its previous state, then one step.
            let eq = solve(
                mech,
                black_box(&q1),
                Start::Warm(&eq0.theta),
                &[],
                &SolveOptions::default(),
            )
            .unwrap();
            ctl.stiffness_update(&eq).unwrap()
        })
    });
}

criterion_group!(benches, control);
criterion_main!(benches);
