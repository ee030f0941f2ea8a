//! Exact sensitivities of the equilibrium, the control points, the compliance, the stability
//! margin and the actuators' holding torques with respect to the actuator angles, against central
//! finite differences.
//!
//! Tolerance 1e-5 relative, measured against the largest entry of each
//! derivative. A step of 1e-5 rad gives a truncation error of order (1e-5)² relative to the
//! second derivatives (≈ 1e-9 here) and a roundoff of 1e-15 / 1e-5 = 1e-10 with equilibria solved
//! to 1e-14 rad.

mod common;

use common::{deg, max_abs_diff, paper_scene, ASYMMETRIC_DEG};
use flexloop_control::constraints::holding_torques;
use flexloop_model::mechanism::LoopGeometry;
use flexloop_model::mechanism::Mechanism;
use flexloop_model::statics::{
    actuator_torques, sensitivity, solve, Equilibrium, SolveOptions, Start,
};

const STEP: f64 = 1e-5;
const REL_TOL: f64 = 1e-5;

fn tight() -> SolveOptions {
    SolveOptions {
        tolerance: 1e-14,
        ..SolveOptions::default()
    }
}

fn compliance_of(mech: &Mechanism, eq: &Equilibrium) -> Vec<nalgebra::Matrix2<f64>> {
    sensitivity(mech, eq).unwrap().compliance
}

fn check(name: &str, exact: &[f64], fd: &[f64]) {
    let scale = exact.iter().chain(fd).fold(0.0f64, |m, v| m.max(v.abs()));
    let err = exact
        .iter()
        .zip(fd)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
        / scale;
    assert!(
        err < REL_TOL,
        "{name}: exact {exact:?} vs fd {fd:?}: relative error {err:.2e}"
    );
}

#[test]
fn sensitivities_match_finite_differences() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let q = deg(&q_deg);
        let eq = solve(mech, &q, Start::Scratch, &[], &tight()).unwrap();
        let s = sensitivity(mech, &eq).unwrap();
        for j in 0..q.len() {
            let mut side = Vec::new();
            for sign in [1.0, -1.0] {
                let mut qs = q.clone();
                qs[j] += sign * STEP;
                side.push(solve(mech, &qs, Start::Warm(&eq.theta), &[], &tight()).unwrap());
            }
            let d = |f: &dyn Fn(&Equilibrium) -> f64| (f(&side[0]) - f(&side[1])) / (2.0 * STEP);
            let tag = format!("q={q_deg:?} dq{}", j + 1);
            let fd_theta: Vec<f64> = (0..eq.theta_e.len())
                .map(|i| d(&|e| e.theta_e[i]))
                .collect();
            let mut ex_theta: Vec<f64> = s.theta.column(j).iter().copied().collect();
            ex_theta.push(s.theta_last[j]);
            check(&format!("{tag} θE"), &ex_theta, &fd_theta);
            check(
                &format!("{tag} λ"),
                &[s.internal_force[(0, j)], s.internal_force[(1, j)]],
                &[d(&|e| e.internal_force.x), d(&|e| e.internal_force.y)],
            );
            // The torques the actuators hold (the planner's torque rule) and their gradient.
            let (torques, grads) = holding_torques(mech, &eq, &s).unwrap();
            assert!(max_abs_diff(&torques, &actuator_torques(mech, &eq).unwrap()) < 1e-12);
            let fd_tau: Vec<f64> = (0..q.len())
                .map(|i| d(&|e| actuator_torques(mech, e).unwrap()[i]))
                .collect();
            let ex_tau: Vec<f64> = grads.iter().map(|g| g[j]).collect();
            check(&format!("{tag} dτ"), &ex_tau, &fd_tau);
            check(
                &format!("{tag} λ_min"),
                &[s.min_eigenvalue[j]],
                &[d(&|e| e.min_reduced_eigenvalue)],
            );
            let c_plus = compliance_of(mech, &side[0]);
            let c_minus = compliance_of(mech, &side[1]);
            for (k, &cp) in mech.control_points.iter().enumerate() {
                let pos = |e: &Equilibrium| {
                    LoopGeometry::new(&mech.spring, e.tips, &e.theta).point_position(cp)
                };
                let fd_p = (pos(&side[0]) - pos(&side[1])) / (2.0 * STEP);
                check(
                    &format!("{tag} P{} position", k + 1),
                    &[s.positions[k][(0, j)], s.positions[k][(1, j)]],
                    &[fd_p.x, fd_p.y],
                );
                let fd_c = (c_plus[k] - c_minus[k]) / (2.0 * STEP);
                check(
                    &format!("{tag} P{} compliance", k + 1),
                    s.compliances[k][j].as_slice(),
                    fd_c.as_slice(),
                );
            }
        }
    }
}
