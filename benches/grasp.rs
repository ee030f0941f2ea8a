//! Grasp benchmarks: the whole bundled regression suite (wall time, two jobs), one grasp run of
//! each object type (the steps of a run over its time give steps per second), and the sponge run
//! streamed to an in-memory Rerun recording (the cost of streaming, every 10 ms of the run).

use criterion::{criterion_group, criterion_main, Criterion};
use flexloop::regress::run_suite;
use flexloop::scene;
use flexloop::sim::grasp::run_grasp;
use flexloop::viz::stream::run_grasp_streamed;
use flexloop::viz::RerunStream;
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
        let steps = run_grasp(&s, &spec).unwrap().metrics.steps;
        group.bench_function(format!("run_{name}_{steps}_steps"), |b| {
            b.iter(|| run_grasp(&s, &spec).unwrap())
        });
        group.bench_function(format!("run_{name}_streamed_to_memory"), |b| {
            b.iter(|| {
                let (stream, storage) = RerunStream::memory().unwrap();
                let stream = stream.with_main_point(spec.main_point);
                let (_, failed) = run_grasp_streamed(&s, &spec, &stream).unwrap();
                assert!(failed.is_none());
                storage
            })
        });
    }
    group.finish();
}

criterion_group!(benches, grasp);
criterion_main!(benches);
