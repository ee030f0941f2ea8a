//! Hyper-redundant loops from the prototype (`Mechanism::with_elastic_joints`): the same spring
//! part cut into more links keeps its length, mass and bending stiffness, so its shapes converge
//! to those of a bent beam as the joints multiply.

mod common;

use common::{deg, max_abs_diff, paper_scene};
use flexloop_model::mechanism::{LoopGeometry, MechanismError};
use flexloop_model::statics::{
    control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
};
use flexloop_sim::{Placement, SimSettings, Simulation};

#[test]
fn six_joints_give_back_the_prototype() {
    let m = paper_scene().mechanism;
    let same = m.with_elastic_joints(6).unwrap();
    assert_eq!(same.spring.link_lengths, m.spring.link_lengths);
    assert_eq!(same.control_points.len(), m.control_points.len());
    for (a, b) in same.control_points.iter().zip(&m.control_points) {
        assert_eq!(a.link, b.link);
        assert!((a.fraction - b.fraction).abs() < 1e-12);
    }
    for (a, b) in same.spring.spring_rates.iter().zip(&m.spring.spring_rates) {
        assert!((a - b).abs() < 1e-15 * b);
    }
}

#[test]
fn refined_loops_converge_to_one_shape() {
    // The main point P3 for 6..96 joints: each doubling moves it less (the chain of springs
    // approaches an elastica), to below 0.2 mm from 48 to 96; totals are kept. Its stiffness
    // stays finite and positive (it converges more slowly: the end joints, each standing for
    // half a segment of the beam, keep a 1/n error).
    let m = paper_scene().mechanism;
    let q = deg(&[90.0, -30.0, 90.0, 30.0]);
    let mut previous: Option<f64> = None;
    let mut last_change = f64::INFINITY;
    for ne in [6, 12, 24, 48, 96] {
        let r = m.with_elastic_joints(ne).unwrap();
        assert!((r.spring_reach() - m.spring_reach()).abs() < 1e-12);
        let mass: f64 = r.spring.link_masses.iter().sum();
        assert!((mass - m.spring.link_masses.iter().sum::<f64>()).abs() < 1e-12);
        let eq = solve(&r, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
        let geo = LoopGeometry::new(&r.spring, eq.tips, &eq.theta);
        let p3 = geo.point_position(r.control_points[2]);
        let k = control_point_stiffness(&r, &eq, StiffnessMethod::Exact).unwrap();
        let k3 = k[2]
            .probe(nalgebra::Vector2::new(0.0, 1.0))
            .expect("a finite probe stiffness");
        println!(
            "Ne {ne:3}: P3 = ({:.6}, {:.6}) m, K3 along y {k3:.1} N/m",
            p3.x, p3.y
        );
        assert!(k3.is_finite() && k3 > 0.0);
        if let Some(y) = previous {
            let change = (p3.y - y).abs();
            assert!(
                change < last_change,
                "refining to {ne} joints moved P3 by {change:.3e} m, more than the previous doubling ({last_change:.3e} m)"
            );
            last_change = change;
        }
        previous = Some(p3.y);
    }
    assert!(
        last_change < 2e-4,
        "P3 moved {last_change:.3e} m from 48 to 96 joints"
    );
}

#[test]
fn a_loop_that_cannot_move_is_refused() {
    let m = paper_scene().mechanism;
    assert_eq!(
        m.with_elastic_joints(3),
        Err(MechanismError::TooFewElasticJoints { requested: 3 })
    );
}

#[test]
fn refined_loops_settle_in_simulation_at_the_analytic_shape() {
    // Released at their analytic equilibrium with the scene's damping, 12-, 24- and 48-joint
    // loops hold it within the 5e-4 rad contract of the prototype's settle test. (Before the dampers
    // were made implicit a 12-joint loop shook itself apart within 5 ms: an explicit damper
    // needs c dt / I < 2, and its 23 mm links have I = 3.9e-7 kg·m² against c = 0.004.)
    // The actuator angles are ones the prototype's motors can hold at every refinement: at
    // (90, −30, 90, 30)° the finer loops' internal force grows towards the elastica's (1.39 N at
    // 6 joints, 1.88 N at 48) and the base joints need 0.40 N·m, over the 0.389 N·m limit, so a
    // 48-joint loop there sags 5.6 mrad at its saturated base servos.
    let scene = paper_scene();
    let q = deg(&[80.0, -20.0, 80.0, 20.0]);
    let limit = scene.drive.joint_torque_limit();
    for ne in [12, 24, 48] {
        let mech = scene.mechanism.with_elastic_joints(ne).unwrap();
        let mut sim = Simulation::new(SimSettings::default());
        let r = sim
            .add_robot(&mech, &scene.drive, Placement::default(), &q)
            .unwrap();
        sim.run_for(1.0).unwrap();
        let (eq, _) = sim.robots[r].model_at_targets().unwrap();
        let holding = flexloop_model::statics::actuator_torques(&mech, &eq).unwrap();
        assert!(
            holding.iter().all(|t| t.abs() < limit),
            "{ne} joints: holding torques {holding:?} N·m over the {limit} N·m limit"
        );
        let theta = sim.robots[r].elastic_angles(&sim.world);
        let err = max_abs_diff(&theta, &eq.theta_e);
        println!("{ne} joints: largest elastic-angle difference after 1 s {err:.2e} rad");
        assert_eq!(
            sim.robots[r].saturated_steps, 0,
            "{ne} joints: a servo saturated"
        );
        assert!(
            err < 5e-4,
            "{ne} joints: {err:.2e} rad from the analytic shape"
        );
    }
}

#[test]
fn links_closer_along_the_loop_than_a_u_turn_do_not_touch() {
    // A strip of half-thickness r folds onto itself over no less than π r of arc: links closer
    // than that along the loop are kept apart, all others may touch. The prototype's 50 mm links
    // have no such pair; the 48-joint loop's 5.3 mm links exclude their second and third
    // neighbours (5.3 and 10.6 mm of arc between them, against π · 4 mm = 12.6 mm): 45 + 44
    // pairs among its 47 spring links, and each chain's 100 mm tip link with the second and
    // third spring links from it.
    let scene = paper_scene();
    let q = deg(&[90.0, -30.0, 90.0, 30.0]);
    let mut sim = Simulation::new(SimSettings::default());
    sim.add_robot(&scene.mechanism, &scene.drive, Placement::default(), &q)
        .unwrap();
    assert!(sim.self_contact.is_empty());
    assert!(sim.robots[0]
        .close_link_pairs(flexloop_sim::SELF_CONTACT_ARC)
        .is_empty());

    let mech = scene.mechanism.with_elastic_joints(48).unwrap();
    let mut sim = Simulation::new(SimSettings::default());
    sim.add_robot(&mech, &scene.drive, Placement::default(), &q)
        .unwrap();
    let robot = &sim.robots[0];
    let pairs = robot.close_link_pairs(flexloop_sim::SELF_CONTACT_ARC);
    // Positions around the loop: the left tip link is −1, the right tip link 47.
    let (left_tip, right_tip) = (robot.left_links[1], robot.right_links[1]);
    let around = |h| -> i64 {
        if h == left_tip {
            -1
        } else if h == right_tip {
            47
        } else {
            robot
                .spring_links
                .iter()
                .position(|&s| s == h)
                .expect("a spring or tip link") as i64
        }
    };
    assert_eq!(pairs.len(), 45 + 44 + 2 * 2);
    for &(a, b) in &pairs {
        let gap = around(b).abs_diff(around(a));
        assert!(gap == 2 || gap == 3, "a pair {gap} links apart");
    }
    assert_eq!(sim.self_contact.len(), pairs.len());
}
