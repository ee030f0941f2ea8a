//! Simulation benchmarks: one step of one prototype (`scenes/paper-10r.toml`, 0.25 ms, one
//! substep) and one step of two prototypes with a free box (`scenes/bench-two-robots-box.toml`,
//! 1 ms, one substep, contacts on); and one step of the sponge scene's block alone, as
//! flexloop's lattice and as rapier's own soft body, at 4 and 8 nodes per side (the cost side
//! of the comparison in `src/sim/sponge.rs`): 0.25 ms, but 0.125 ms for the 6 × 6 lattice of
//! the grasp scenes and 0.05 ms for the 8 × 8 one, whose explicit springs need them.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use flexloop_scene::{self as scene, GraspObject};
use flexloop_sim::{rapier_soft_block, SimSettings, Simulation, Sponge};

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

fn sponge_block(c: &mut Criterion) {
    let path = format!("{}/scenes/grasp-sponge-i.toml", env!("CARGO_MANIFEST_DIR"));
    let scene = scene::load(&path).unwrap();
    let Some(GraspObject::Sponge(spec)) = scene.grasp.map(|g| g.object) else {
        panic!("the sponge scene's object is a sponge");
    };
    let mut group = c.benchmark_group("sponge_block_step");
    for (nodes, lattice_step) in [(4, 2.5e-4), (6, 1.25e-4), (8, 5e-5)] {
        let spec = flexloop_sim::SpongeSpec { nodes, ..spec };
        let mut lattice = Simulation::new(SimSettings {
            timestep: lattice_step,
            ..SimSettings::default()
        });
        let sponge = Sponge::build(&mut lattice.world, spec).unwrap();
        lattice.sponges.push(sponge);
        group.bench_function(BenchmarkId::new("lattice", nodes), |b| {
            b.iter(|| lattice.step().unwrap())
        });
        let mut soft = Simulation::new(SimSettings::default());
        rapier_soft_block(&mut soft.world, &spec, 0.3);
        group.bench_function(BenchmarkId::new("rapier_soft_body", nodes), |b| {
            b.iter(|| soft.step().unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, sim, sponge_block);
criterion_main!(benches);
