//! Issue 23 (contacts at the scene's scale): rapier recycles a touching pair's contact points
//! while the pair moves less than its recycling window, so a contact feature that appears
//! within the window is not seen. rapier's window is 0.05 of its length unit, 5 mm at the
//! scenes' 0.1 m unit — the grasps' slip criterion itself — and the scenes keep it for now
//! (`[simulation] contact_recycle_distance` sets another). Here a link's rounded end (a ball
//! of the links' 4 mm radius) is carried over the octagon's top face, around the corner and down the next face at a constant 0.1 mm
//! penetration; at every step the contact normal rapier solves with is compared with a fresh
//! contact query of the same two shapes (parry's, run on its own).

use flexloop_model::mechanism::LINK_RADIUS;
use flexloop_sim::{ObjectShape, Simulation};
use rapier2d_f64::parry::query;
use rapier2d_f64::prelude::*;
use std::f64::consts::PI;

/// The octagon of the grasp scenes, m.
const CIRCUMRADIUS: f64 = 0.03;
/// How deep the ball stays in the octagon, m.
const PENETRATION: f64 = 1e-4;
/// Travel per step of the ball's centre, m.
const STEP_TRAVEL: f64 = 5e-5;

/// The ball's centre at arc length `s` along its path: 3 mm along the top face to its right
/// corner, around the corner on a circle of radius `r − δ`, then 6 mm down the next face.
fn centre(s: f64) -> (Vector, f64) {
    let half_face = CIRCUMRADIUS * (PI / 8.0).sin();
    let top = CIRCUMRADIUS * (PI / 8.0).cos();
    let r = LINK_RADIUS - PENETRATION;
    let corner = Vector::new(half_face, top);
    let run_in = 3e-3;
    let arc = r * PI / 4.0;
    if s < run_in {
        (corner + Vector::new(s - run_in, r), 0.0)
    } else if s < run_in + arc {
        let a = (s - run_in) / r;
        (corner + r * Vector::new(a.sin(), a.cos()), a)
    } else {
        let along = s - run_in - arc;
        let n = Vector::new((PI / 4.0).sin(), (PI / 4.0).cos());
        let t = Vector::new(n.y, -n.x);
        (corner + r * n + along * t, PI / 4.0)
    }
}

/// The largest angle between the solver's contact normal and a fresh query's over the path,
/// rad, with rapier's recycling window set to `window` m.
fn worst_normal_error(window: f64) -> f64 {
    let scene = flexloop_scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/grasp-octagon-ii.toml"
    ))
    .unwrap();
    let mut settings = scene.simulation;
    settings.contact_recycle_distance = Some(window);
    let mut sim = Simulation::new(settings);
    let shape = ObjectShape::RegularPolygon {
        sides: 8,
        circumradius: CIRCUMRADIUS,
    };
    // A face up: the hull's vertices start at 0°, so turn it by 22.5°.
    let octagon = flexloop_sim::object_collider(&shape).unwrap().build();
    let octagon_shape = octagon.shared_shape().clone();
    let (_, oc) = sim.world.insert(
        RigidBodyBuilder::fixed().rotation(PI / 8.0),
        ColliderBuilder::new(octagon_shape.clone()),
    );
    let (start, _) = centre(0.0);
    let (ball, bc) = sim.world.insert(
        RigidBodyBuilder::kinematic_position_based().translation(start),
        // A carried body and a fixed one touch only when asked to.
        ColliderBuilder::ball(LINK_RADIUS).active_collision_types(
            ActiveCollisionTypes::default() | ActiveCollisionTypes::KINEMATIC_FIXED,
        ),
    );
    let total = 3e-3 + LINK_RADIUS * PI / 4.0 + 6e-3;
    let mut worst = 0.0f64;
    let mut s = 0.0;
    while s < total {
        s += STEP_TRAVEL;
        let (c, _) = centre(s);
        sim.world.bodies[ball].set_next_kinematic_translation(c);
        sim.step().unwrap();
        let pair = sim
            .world
            .narrow_phase
            .contact_pair(oc, bc)
            .expect("in contact");
        let solver = pair
            .manifolds()
            .iter()
            .find(|m| !m.points.is_empty())
            .map(|m| m.data.normal)
            .expect("a contact point");
        let fresh = query::contact(
            sim.world.colliders[oc].position(),
            octagon_shape.as_ref(),
            sim.world.colliders[bc].position(),
            &Ball::new(LINK_RADIUS),
            0.0,
        )
        .unwrap()
        .expect("the shapes overlap")
        .normal1;
        worst = worst.max(solver.dot(fresh).abs().min(1.0).acos());
    }
    worst
}

/// The window at which a contact feature is seen within 2 % of the grasps' 5 mm slip: a 500th
/// of the prototype's 50 mm links, 0.1 mm.
const SMALL_WINDOW: f64 = 1e-4;

#[test]
fn a_contact_feature_within_the_recycling_window_is_seen_only_with_a_small_window() {
    let scene = flexloop_scene::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/grasp-octagon-ii.toml"
    ))
    .unwrap();
    assert_eq!(
        scene.simulation.contact_recycle_distance, None,
        "the scenes keep rapier's window"
    );
    let window = Simulation::new(scene.simulation)
        .world
        .integration_parameters
        .contact_recycle_distance();
    // The normal turns 45° over the corner's arc of r − δ = 3.9 mm; between two fresh
    // determinations the ball travels at most the window plus a step (0.15 mm), so the normal
    // the solver uses lags a fresh one by at most 0.15 / 3.9 rad = 2.2°: 3° allows for the
    // drift measure's rotation term.
    let small = worst_normal_error(SMALL_WINDOW);
    // rapier's window, the scenes' (5 mm), is longer than the whole corner.
    let scenes = worst_normal_error(window);
    println!(
        "largest normal error: {:.2}° at a {:.2} mm window, {:.1}° at the scenes' {:.1} mm",
        small.to_degrees(),
        SMALL_WINDOW * 1e3,
        scenes.to_degrees(),
        window * 1e3
    );
    assert!(small.to_degrees() <= 3.0, "{:.2}°", small.to_degrees());
    // The scenes' window holds the top face's normal through the corner: the defect that a
    // smaller window removes (not yet the scenes' default: docs/simulation.md says why).
    assert!(scenes.to_degrees() >= 20.0, "{:.2}°", scenes.to_degrees());
}

#[test]
fn a_scene_sets_its_recycling_window() {
    let dir = std::env::temp_dir().join(format!("flexloop-recycle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/scenes/grasp-octagon-ii.toml"))
        .unwrap()
        .replace(
            "mechanism = \"mechanisms/",
            &format!("mechanism = \"{root}/scenes/mechanisms/"),
        )
        .replace("../assets/", &format!("{root}/assets/"))
        .replace(
            "[simulation]\n",
            "[simulation]\ncontact_recycle_distance = 0.0001\n",
        );
    let path = dir.join("window.toml");
    std::fs::write(&path, text).unwrap();
    let scene = flexloop_scene::load(&path).unwrap();
    assert_eq!(
        scene.simulation.contact_recycle_distance,
        Some(SMALL_WINDOW)
    );
    let sim = Simulation::new(scene.simulation);
    let p = &sim.world.integration_parameters;
    assert!((p.normalized_contact_recycle_distance * p.length_unit - SMALL_WINDOW).abs() < 1e-15);
    std::fs::remove_dir_all(&dir).ok();
}
