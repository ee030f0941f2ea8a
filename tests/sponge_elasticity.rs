//! The sponge lattice against linear elasticity: squeezed between two frictionless plates by a
//! known force, the block gives back its material's Young's modulus from its compression and
//! its Poisson ratio from its lateral bulge.

mod common;

use common::crate_path;
use flexloop::scene::GraspObject;
use flexloop::sim::{SimSettings, Simulation, Sponge};
use rapier2d_f64::prelude::*;

/// Mean of the node centres' coordinate `axis` (0 = x, 1 = y) over the nodes `pick` selects.
fn mean(sim: &Simulation, s: &Sponge, axis: usize, pick: impl Fn(usize, usize) -> bool) -> f64 {
    let n = s.spec.nodes;
    let (mut sum, mut count) = (0.0, 0);
    for j in 0..n {
        for i in 0..n {
            if pick(i, j) {
                let t = sim.world.bodies[s.nodes[j * n + i]].translation();
                sum += if axis == 0 { t.x } else { t.y };
                count += 1;
            }
        }
    }
    sum / count as f64
}

/// (height between the top and bottom rows' centres, width between the outer columns'
/// centres) of the sponge, m.
fn spans(sim: &Simulation, s: &Sponge) -> (f64, f64) {
    let last = s.spec.nodes - 1;
    (
        mean(sim, s, 1, |_, j| j == last) - mean(sim, s, 1, |_, j| j == 0),
        mean(sim, s, 0, |i, _| i == last) - mean(sim, s, 0, |i, _| i == 0),
    )
}

/// The sponge scene's cube built with `nodes` per side, on a fixed plate, a free plate on top
/// (it only moves vertically) pressed down by `strain` × `E A`, both plates frictionless, so
/// the block is in uniaxial plane stress and free to bulge; after 1 s at `timestep`, the
/// measured (Young's modulus Pa, Poisson ratio) and the material's modulus. Strains are
/// measured between the node centres over the whole side (the nodes' radii are rigid), stress
/// from the applied force.
fn squeeze(nodes: usize, timestep: f64, strain: f64) -> (f64, f64, f64) {
    let scene = flexloop::scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    let side = spec.side;
    let area = side * spec.depth;
    let mut sim = Simulation::new(SimSettings {
        timestep,
        ..SimSettings::default()
    });
    let mut s = spec;
    s.center = flexloop::mechanism::Point::new(0.0, 0.0);
    s.nodes = nodes;
    let sponge = Sponge::build(&mut sim.world, s).unwrap();
    let plate = || {
        ColliderBuilder::cuboid(side, 0.005)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
    };
    sim.world.insert_collider(
        plate().translation(Vector::new(0.0, -0.5 * side - 0.005 - 1e-4)),
        None,
    );
    let top = sim
        .world
        .insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, 0.5 * side + 0.005 + 1e-4))
                .locked_axes(LockedAxes::ROTATION_LOCKED | LockedAxes::TRANSLATION_LOCKED_X)
                .additional_mass(0.01),
            plate().density(0.0),
        )
        .0;
    sim.sponges.push(sponge);
    // A free object of the world: its applied force is reset every step.
    sim.objects.push(("plate".into(), top));
    let (h0, w0) = spans(&sim, &sim.sponges[0]);
    let force = strain * spec.youngs_modulus * area;
    sim.external = vec![(top, flexloop::mechanism::Point::new(0.0, -force))];
    sim.run_for(1.0).unwrap();
    let (h, w) = spans(&sim, &sim.sponges[0]);
    let eps_y = (h0 - h) / side;
    let eps_x = (w - w0) / side;
    ((force / area) / eps_y, eps_x / eps_y, spec.youngs_modulus)
}

#[test]
fn a_squeezed_sponge_gives_back_its_youngs_modulus_and_poisson_ratio() {
    // The grasp scenes' 4 × 4 lattice at their 0.25 ms step, at 1 % and 2 % strain: E within
    // 10 % of the material's and ν within 0.1 of the material's 0.3 (the scene loader's bound on
    // a material for the lattice). Refined to 8 × 8 (at 0.05 ms: the lattice's highest
    // frequency doubles) the block gives back E within 5 % and ν within 10 % (0.03) of 0.3. The
    // 4 × 4 lattice's ν (0.27) is low because of its outline: its edge springs count fully,
    // though each belongs to one cell; with them halved (and k1 = 3 E d / 4) the 4 × 4 block
    // measured ν 0.339 (the bulk lattice's 1/3) and E −6 %, but that lattice lost the sponge
    // grasp (margin 2.72 → 0.28 N), so it was not kept.
    const MATERIAL_NU: f64 = 0.3;
    for (nodes, timestep, e_bound, nu_bound) in [(4, 2.5e-4, 0.10, 0.1), (8, 5e-5, 0.05, 0.03)] {
        for strain in [0.01, 0.02] {
            let (youngs, poisson, material) = squeeze(nodes, timestep, strain);
            println!(
                "{nodes} × {nodes} nodes, strain {strain}: E {youngs:.0} Pa ({:+.1} % of {material:.0} Pa), ν {poisson:.3}",
                100.0 * (youngs / material - 1.0)
            );
            assert!(
                (youngs / material - 1.0).abs() < e_bound,
                "{nodes} nodes: E {youngs} Pa against {material} Pa"
            );
            assert!(
                (poisson - MATERIAL_NU).abs() < nu_bound,
                "{nodes} nodes: ν {poisson}"
            );
        }
    }
}
