//! Grasp benchmarks: the whole bundled regression suite (wall time, two jobs), one grasp run of
//! each object type (the steps of a run over its time give steps per second), and the sponge run
//! streamed to an in-memory Rerun recording (the cost of streaming, every 10 ms of the run).

use criterion::{criterion_group, criterion_main, Criterion};
use flexloop_experiment::NoRecorder;
use flexloop_regress::run_suite;
use flexloop_run::simulate_grasp;
use flexloop_scene as scene;
use flexloop_viz::{RerunRecorder, RerunStream};
use std::path::PathBuf;

fn grasp(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let names = [
        "grasp-octagon-i",
        "grasp-octagon-ii",
        "grasp-sponge-i",
        "grasp-sponge-ii",
    ];
    let files: Vec<PathBuf> = names
        .iter()
        .map(|n| root.join(format!("scenes/{n}.toml")))
        .collect();
    let mut group = c.benchmark_group("grasp");
    group.sample_size(10);
    group.bench_function("suite_4_scenes_2_jobs", |b| {
        b.iter(|| run_suite(&files, None, 2, None, &|_| {}).unwrap())
    });
    for name in ["grasp-sponge-i", "grasp-octagon-i"] {
        let s = scene::load(root.join(format!("scenes/{name}.toml"))).unwrap();
        let spec = s.grasp.clone().unwrap();
        let steps = simulate_grasp(&s, &spec, &mut NoRecorder)
            .unwrap()
            .metrics
            .unwrap()
            .steps;
        group.bench_function(format!("run_{name}_{steps}_steps"), |b| {
            b.iter(|| simulate_grasp(&s, &spec, &mut NoRecorder).unwrap())
        });
        group.bench_function(format!("run_{name}_streamed_to_memory"), |b| {
            b.iter(|| {
                let (stream, storage) = RerunStream::memory().unwrap();
                let mut rec = RerunRecorder::new(stream, s.mechanism.clone());
                simulate_grasp(&s, &spec, &mut rec).unwrap();
                rec.close().unwrap();
                storage
            })
        });
    }
    group.finish();
}

criterion_group!(benches, grasp);
criterion_main!(benches);
