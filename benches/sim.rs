//! Simulation benchmarks: one step of one prototype (`scenes/paper-10r.toml`, 0.25 ms, one
//! substep) and one step of two prototypes with a free box (`scenes/bench-two-robots-box.toml`,
//! 1 ms, one substep, contacts on).

use criterion::{criterion_group, criterion_main, Criterion};
use flexloop::scene;
use flexloop::sim::Simulation;

fn sim(c: &mut Criterion) {
    for name in ["paper-10r", "bench-two-robots-box"] {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = scene::load(&path).unwrap();
        let mut world = Simulation::from_scene(&scene).unwrap();
        world.run_for(0.1).unwrap();
        c.bench_function(&format!("step_{name}"), |b| {
            b.iter(|| world.step().unwrap())
        });
    }
}

criterion_group!(benches, sim);
criterion_main!(benches);
