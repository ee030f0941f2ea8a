//! The exact compliance (`docs/model.md` §4) against finite differences of the equilibrium under
//! small applied forces.
//!
//! Tolerance: 1e-5 relative. Central differences with a probe force of
//! h = 2e-3 N move a point by about C·h ≤ 3e-5 m; the truncation error is O((C h / s)²) ≈ 1e-6
//! relative for 50 mm links at most, and the equilibria are solved to a reduced gradient of 1e-13
//! rad, so roundoff adds about 1e-9. The error is measured relative to the largest entry of C.

mod common;

use common::{deg, paper_scene, ASYMMETRIC_DEG};
use flexloop_model::mechanism::ControlPointId;
use flexloop_model::mechanism::{LoopGeometry, Point};
use flexloop_model::statics::{
    control_point_stiffness, solve, PointLoad, SolveOptions, Start, StiffnessMethod,
};

const PROBE_FORCE: f64 = 2e-3;
const REL_TOL: f64 = 1e-5;

fn tight() -> SolveOptions {
    SolveOptions {
        tolerance: 1e-13,
        ..SolveOptions::default()
    }
}

#[test]
fn exact_compliance_matches_finite_differences_at_asymmetric_configurations() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let q = deg(&q_deg);
        let eq = solve(mech, &q, Start::Scratch, &[], &tight()).unwrap();
        let exact = control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap();
        for (k, point) in exact.iter().enumerate() {
            let cp = mech.control_points[k];
            let mut fd = nalgebra::Matrix2::zeros();
            for axis in 0..2 {
                let mut pos = [Point::zeros(); 2];
                for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
                    let mut force = Point::zeros();
                    force[axis] = sign * PROBE_FORCE;
                    let load = PointLoad {
                        point: ControlPointId::at_index(k),
                        force,
                    };
                    let loaded = solve(mech, &q, Start::Warm(&eq.theta), &[load], &tight())
                        .unwrap_or_else(|e| panic!("q={q_deg:?} P{}: {e}", k + 1));
                    pos[side] = LoopGeometry::new(&mech.spring, loaded.tips, &loaded.theta)
                        .point_position(cp);
                }
                let column = (pos[0] - pos[1]) / (2.0 * PROBE_FORCE);
                fd.set_column(axis, &column);
            }
            let scale = point.compliance.abs().max();
            let err = (fd - point.compliance).abs().max() / scale;
            assert!(
                err < REL_TOL,
                "q={q_deg:?} P{}: exact {:?} vs finite differences {:?} (relative error {err:.2e})",
                k + 1,
                point.compliance,
                fd
            );
        }
    }
}

#[test]
fn stiffness_is_the_inverse_of_compliance_and_symmetric() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let eq = solve(mech, &deg(&q_deg), Start::Scratch, &[], &tight()).unwrap();
        for p in control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap() {
            let c = p.compliance;
            assert!((c[(0, 1)] - c[(1, 0)]).abs() <= 1e-14 * c.abs().max());
            assert!(c.trace() > 0.0 && c.determinant() >= -1e-12 * c.abs().max().powi(2));
            let interior = p.point.index() != 0 && p.point.index() != mech.control_points.len() - 1;
            match p.stiffness {
                Some(k) => {
                    assert!(interior, "{} has a stiffness matrix", p.point);
                    let id = k * c;
                    assert!((id - nalgebra::Matrix2::identity()).abs().max() < 1e-9);
                }
                None => assert!(!interior, "interior point {} lacks a stiffness", p.point),
            }
        }
    }
}

#[test]
fn end_points_swing_on_a_circle_about_their_chain_tip() {
    // P_1 hangs from A: its compliance has rank 1 with its range perpendicular to A→P_1.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let eq = solve(
        mech,
        &deg(&ASYMMETRIC_DEG[0]),
        Start::Scratch,
        &[],
        &tight(),
    )
    .unwrap();
    let points = control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap();
    let radial_a = (points[0].position - eq.tips.a).normalize();
    let radial_b = (points[4].position - eq.tips.b).normalize();
    for (p, radial) in [(&points[0], radial_a), (&points[4], radial_b)] {
        let along = (radial.transpose() * p.compliance * radial)[(0, 0)];
        assert!(
            along.abs() < 1e-12 * p.compliance.trace(),
            "radial compliance {along:e}"
        );
        let tangent = Point::new(-radial.y, radial.x);
        let s = p.probe(tangent).expect("finite along the circle");
        assert!((s * (tangent.transpose() * p.compliance * tangent)[(0, 0)] - 1.0).abs() < 1e-12);
    }
}
