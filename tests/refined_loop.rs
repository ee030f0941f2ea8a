//! Hyper-redundant loops from the prototype (`Mechanism::with_elastic_joints`): the same spring
//! part cut into more links keeps its length, mass and bending stiffness, so its shapes converge
//! to those of a bent beam as the joints multiply.

mod common;

use common::{deg, max_abs_diff, paper_scene};
use flexloop::mechanism::{LoopGeometry, MechanismError};
use flexloop::sim::{Placement, SimSettings, Simulation};
use flexloop::statics::{control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod};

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
    // Released at their analytic equilibrium with the scene's damping, 12- and 24-joint loops
    // hold it within the 5e-4 rad contract of the prototype's settle test. (Before the dampers
    // were made implicit a 12-joint loop shook itself apart within 5 ms: an explicit damper
    // needs c dt / I < 2, and its 23 mm links have I = 3.9e-7 kg·m² against c = 0.004.)
    let scene = paper_scene();
    let q = deg(&[90.0, -30.0, 90.0, 30.0]);
    for ne in [12, 24] {
        let mech = scene.mechanism.with_elastic_joints(ne).unwrap();
        let mut sim = Simulation::new(SimSettings::default());
        let r = sim
            .add_robot(&mech, &scene.drive, Placement::default(), &q)
            .unwrap();
        sim.run_for(1.0).unwrap();
        let (eq, _) = sim.robots[r].model_at_targets().unwrap();
        let theta = sim.robots[r].elastic_angles(&sim.world);
        let err = max_abs_diff(&theta, &eq.theta_e);
        println!("{ne} joints: largest elastic-angle difference after 1 s {err:.2e} rad");
        assert!(
            err < 5e-4,
            "{ne} joints: {err:.2e} rad from the analytic shape"
        );
    }
}
