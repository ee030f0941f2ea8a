//! Contact materials: every grasp scene's link-object contacts simulate the friction its
//! material states against links (`assets/materials.toml`), read back from the built world by
//! rapier's own combine rule.

mod common;

use common::crate_path;
use flexloop_experiment::grasp::GraspPlan;
use flexloop_scene as scene;
use flexloop_sim::build_grasp_world;
use rapier2d_f64::prelude::*;

/// `friction_on_links` of a material, read from the materials file itself.
fn stated_friction(material: &str) -> f64 {
    let text = std::fs::read_to_string(crate_path("assets/materials.toml")).unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    file["materials"][material]["friction_on_links"]
        .as_float()
        .unwrap()
}

#[test]
fn every_link_object_pair_has_the_materials_friction() {
    for (name, material) in [
        ("grasp-sponge-i", "polyurethane-sponge"),
        ("grasp-sponge-ii", "polyurethane-sponge"),
        ("grasp-octagon-i", "expanded-polystyrene"),
        ("grasp-octagon-ii", "expanded-polystyrene"),
    ] {
        let text = std::fs::read_to_string(crate_path(&format!("scenes/{name}.toml"))).unwrap();
        assert!(text.contains(&format!("material = \"{material}\"")));
        let scene = scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap();
        let grasp = scene.grasp.as_ref().unwrap();
        let plan = GraspPlan::new(&scene, grasp).unwrap();
        let sim = build_grasp_world(&scene, grasp, &plan.q_start).unwrap();
        let links: Vec<&Collider> = sim
            .robots
            .iter()
            .flat_map(|r| r.all_links())
            .flat_map(|h| sim.world.bodies[h].colliders().to_vec())
            .map(|c| &sim.world.colliders[c])
            .collect();
        let objects: Vec<RigidBodyHandle> = sim
            .objects
            .iter()
            .map(|(_, h)| *h)
            .chain(sim.sponges.iter().flat_map(|s| s.nodes.clone()))
            .collect();
        let objects: Vec<&Collider> = objects
            .iter()
            .flat_map(|&h| sim.world.bodies[h].colliders().to_vec())
            .map(|c| &sim.world.colliders[c])
            .collect();
        assert!(!links.is_empty() && !objects.is_empty());
        let want = stated_friction(material);
        let mut pairs = 0;
        for l in &links {
            for o in &objects {
                let mu = CoefficientCombineRule::combine(
                    l.friction(),
                    o.friction(),
                    l.friction_combine_rule(),
                    o.friction_combine_rule(),
                );
                assert_eq!(mu, want, "{name}: a link-{material} contact has μ = {mu}");
                pairs += 1;
            }
        }
        println!("{name}: {pairs} link-object collider pairs, all μ = {want} ({material})");
    }
}

#[test]
fn links_slipperier_than_the_object_are_refused() {
    let mut scene = scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    scene.simulation.link_friction = 0.1;
    let grasp = scene.grasp.clone().unwrap();
    let plan = GraspPlan::new(&scene, &grasp).unwrap();
    let err = build_grasp_world(&scene, &grasp, &plan.q_start)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("link_friction = 0.1") && err.contains("at least 0.3"),
        "{err}"
    );
}
