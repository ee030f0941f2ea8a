//! The sponge lattice against linear elasticity: squeezed between two frictionless plates by a
//! known force, the block gives back its material's Young's modulus from its compression and
//! its Poisson ratio from its lateral bulge.

mod common;

use common::crate_path;
use flexloop_scene::GraspObject;
use flexloop_sim::{SimSettings, Simulation, Sponge};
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
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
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
    s.center = flexloop_model::mechanism::Point::new(0.0, 0.0);
    s.nodes = nodes;
    let sponge = Sponge::build(&mut sim.world, s).unwrap();
    let top = common::squeezing_plates(&mut sim.world, side, side);
    sim.sponges.push(sponge);
    // A free object of the world: its applied force is reset every step.
    sim.objects.push(("plate".into(), top));
    let (h0, w0) = spans(&sim, &sim.sponges[0]);
    let force = strain * spec.youngs_modulus * area;
    sim.external = vec![(top, flexloop_model::mechanism::Point::new(0.0, -force))];
    sim.run_for(1.0).unwrap();
    let (h, w) = spans(&sim, &sim.sponges[0]);
    let eps_y = (h0 - h) / side;
    let eps_x = (w - w0) / side;
    ((force / area) / eps_y, eps_x / eps_y, spec.youngs_modulus)
}

#[test]
fn a_squeezed_sponge_gives_back_its_youngs_modulus_and_poisson_ratio() {
    // The grasp scenes' lattice (6 × 6 at their 0.125 ms step), at 1 % and 2 % strain: E and ν
    // within 10 % of the material's 30 kPa and 0.3 (measured −3.6 % and 0.290). Refined to
    // 8 × 8 (at 0.05 ms: the lattice's highest frequency goes as the node count) E is within
    // 5 % and ν within 10 %; the coarser 4 × 4 lattice the scenes used before keeps E within
    // 10 % but its ν, 0.266, only within the scene loader's 0.1 of the material's. The coarse
    // lattices' ν is low because of their outline: its edge springs count fully though each
    // belongs to one cell, which matters less the more cells there are. (Halving them, with
    // k1 = 3 E d / 4, gave the 4 × 4 block ν 0.339 and E −6 % but lost the sponge grasp,
    // margin 2.72 → 0.28 N; so did the 5 × 5 lattice, ν 0.281, margin 1.0 N; the 6 × 6 and
    // 8 × 8 ones hold 2.69 and 2.89 N.)
    const MATERIAL_NU: f64 = 0.3;
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    let scenes = (spec.nodes, scene.simulation.timestep);
    assert_eq!(scenes, (6, 1.25e-4), "the grasp scenes' lattice and step");
    for (nodes, timestep, e_bound, nu_bound) in [
        (scenes.0, scenes.1, 0.10, 0.03),
        (8, 5e-5, 0.05, 0.03),
        (4, 2.5e-4, 0.10, 0.1),
    ] {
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

/// The sponge scene's block as rapier's own soft body with `nodes` particles per side, between
/// the frictionless plates of [`squeeze`]: a fixed one below and one free to move vertically on
/// top, pressed by `strain` × `E A`, as a free body or (`on_multibody`) as the link of a
/// prismatic multibody joint. After 1 s at `timestep`: (E Pa, ν, the material's E, how far the
/// top plate moved down over the block's side).
fn squeeze_soft_body(
    nodes: usize,
    timestep: f64,
    strain: f64,
    on_multibody: bool,
) -> (f64, f64, f64, f64) {
    const MATERIAL_NU: f64 = 0.3;
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(mut spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    spec.center = flexloop_model::mechanism::Point::new(0.0, 0.0);
    spec.nodes = nodes;
    let (side, e) = (spec.side, spec.youngs_modulus);
    let area = side * spec.depth;
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = timestep;
    let soft = flexloop_sim::rapier_soft_block(&mut world, &spec, MATERIAL_NU);
    let plate = || {
        ColliderBuilder::cuboid(side, 0.005)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
    };
    let gap = 0.005 + 2e-4;
    world.insert_collider(
        plate().translation(Vector::new(0.0, -0.5 * side - gap)),
        None,
    );
    let y0 = 0.5 * side + gap;
    let top = if on_multibody {
        let root = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, y0)));
        let (h, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, y0))
                .additional_mass(0.01),
            plate().density(0.0),
        );
        world
            .insert_multibody_joint(root, h, PrismaticJointBuilder::new(Vector::Y))
            .expect("a tree");
        h
    } else {
        world
            .insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(0.0, y0))
                    .locked_axes(LockedAxes::ROTATION_LOCKED | LockedAxes::TRANSLATION_LOCKED_X)
                    .additional_mass(0.01),
                plate().density(0.0),
            )
            .0
    };
    let spans = |world: &PhysicsWorld| {
        // Particle (i, j) is i along x, j along y.
        let p: Vec<Vector> = world.soft_bodies[soft].particle_positions().collect();
        let row_mean = |f: &dyn Fn(usize) -> f64| (0..nodes).map(f).sum::<f64>() / nodes as f64;
        let last = nodes - 1;
        (
            row_mean(&|i| p[i * nodes + last].y) - row_mean(&|i| p[i * nodes].y),
            row_mean(&|j| p[last * nodes + j].x) - row_mean(&|j| p[j].x),
        )
    };
    let (h0, w0) = spans(&world);
    let force = strain * e * area;
    for _ in 0..(1.0 / timestep).round() as usize {
        world.bodies[top].reset_forces(false);
        world.bodies[top].add_force(Vector::new(0.0, -force), true);
        world.step();
    }
    let (h, w) = spans(&world);
    let (eps_y, eps_x) = ((h0 - h) / side, (w - w0) / side);
    let travel = (y0 - world.bodies[top].translation().y) / side;
    ((force / area) / eps_y, eps_x / eps_y, e, travel)
}

#[test]
fn rapiers_soft_body_is_the_better_block_but_cannot_be_grasped() {
    // rapier 0.36's soft body of the same cube, squeezed the same way at 1 % strain: E within
    // 5 % and ν within 10 % of 0.3 at 4 × 4 particles and at 8 × 8 (measured −3.3 % / 0.305
    // and −1.2 % / 0.306; the lattice: −5.4 % / 0.266 and −2.7 % / 0.30). At 2 % strain the
    // 8 × 8 body collapsed (E −99 %), which is one reason against it; the decisive one is the
    // second half: the same top plate on a prismatic multibody joint, the way every robot link
    // is jointed, passes straight through the block (it travels more than the block's side),
    // where as a free body it stops within 7 % of the side (2 % strain, the 0.2 mm gaps to
    // either plate and the contact skins).
    for nodes in [4, 8] {
        let (youngs, poisson, material, _) = squeeze_soft_body(nodes, 2.5e-4, 0.01, false);
        println!(
            "rapier soft body {nodes} × {nodes}, strain 0.01: E {youngs:.0} Pa ({:+.1} % of {material:.0} Pa), ν {poisson:.3}",
            100.0 * (youngs / material - 1.0)
        );
        assert!((youngs / material - 1.0).abs() < 0.05, "E {youngs} Pa");
        assert!((poisson - 0.3).abs() < 0.03, "ν {poisson}");
    }
    let (_, _, _, free) = squeeze_soft_body(4, 2.5e-4, 0.02, false);
    let (_, _, _, jointed) = squeeze_soft_body(4, 2.5e-4, 0.02, true);
    println!("top plate travel over the side: free body {free:.3}, multibody link {jointed:.3}");
    assert!(free < 0.1, "the free plate travelled {free} of the side");
    assert!(
        jointed > 1.0,
        "the jointed plate travelled {jointed} of the side"
    );
}

#[test]
fn a_twist_on_the_sponge_is_a_pure_torque_and_its_rotation_is_read_back() {
    // The lattice's nodes cannot turn, so a twist reaches the sponge as forces about its
    // centroid: they sum to no force and to exactly the torque asked. Turned rigidly by 0.1 rad,
    // the block's best-fit rotation reads 0.1 rad.
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(mut spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    spec.center = flexloop_model::mechanism::Point::new(0.02, -0.01);
    let mut sim = Simulation::new(SimSettings::default());
    let sponge = Sponge::build(&mut sim.world, spec).unwrap();
    let c = sponge.centroid(&sim.world);
    let turn = 0.1f64;
    for &h in &sponge.nodes {
        let t = sim.world.bodies[h].translation();
        let (x, y) = (t.x - c.x, t.y - c.y);
        let p = Vector::new(
            c.x + x * turn.cos() - y * turn.sin(),
            c.y + x * turn.sin() + y * turn.cos(),
        );
        sim.world.bodies[h].set_translation(p, false);
    }
    assert!((sponge.rotation(&sim.world) - turn).abs() < 1e-12);
    let torque = 0.05;
    let forces = sponge.twist_forces(&sim.world, torque);
    assert_eq!(forces.len(), sponge.nodes.len());
    let (mut net, mut moment) = (flexloop_model::mechanism::Point::zeros(), 0.0);
    for (h, f) in forces {
        let t = sim.world.bodies[h].translation();
        let r = flexloop_model::mechanism::Point::new(t.x - c.x, t.y - c.y);
        net += f;
        moment += r.x * f.y - r.y * f.x;
    }
    assert!(net.norm() < 1e-15, "net force {net:?}");
    assert!((moment - torque).abs() < 1e-15, "torque {moment}");
}
