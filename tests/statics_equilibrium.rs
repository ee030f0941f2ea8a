//! Equilibrium: mirror symmetry, the two solvers agreeing, warm starts, stability detection
//! and the errors of geometry that cannot close.

mod common;

use common::{deg, paper_scene, ASYMMETRIC_DEG};
use flexloop_model::mechanism::{LoopGeometry, Point};
use flexloop_model::statics::{
    control_point_stiffness, solve, SolveOptions, Start, StaticsError, StiffnessMethod, Target,
};

/// x → −x.
fn mirror(p: Point) -> Point {
    Point::new(-p.x, p.y)
}

#[test]
fn mirrored_actuator_angles_give_mirrored_equilibrium_and_stiffness() {
    // Exact symmetry up to roundoff: the two solves take mirrored paths; 1e-10 rad and 1e-9
    // relative leave room for the 1e-12 convergence tolerance amplified by the Hessian inverse.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let q = deg(&q_deg);
        let qm = mech.mirror_q(&q).unwrap();
        let a = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
        let b = solve(mech, &qm, Start::Scratch, &[], &SolveOptions::default()).unwrap();
        // Mirroring flips every turn and so does walking the loop from the other end: the
        // mirrored loop has the same elastic angles in reverse order.
        let ne = a.theta_e.len();
        for i in 0..ne {
            let d = (b.theta_e[i] - a.theta_e[ne - 1 - i]).abs();
            assert!(d < 1e-10, "q={q_deg:?}: θE{} mirror mismatch {d:e}", i + 1);
        }
        assert!((a.energy - b.energy).abs() < 1e-12 * a.energy);
        // Internal force: λ' = −M λ (the ends swap roles).
        let lm = -mirror(a.internal_force);
        assert!((b.internal_force - lm).norm() < 1e-9 * a.internal_force.norm());
        let ka = control_point_stiffness(mech, &a, StiffnessMethod::Exact).unwrap();
        let kb = control_point_stiffness(mech, &b, StiffnessMethod::Exact).unwrap();
        let n = ka.len();
        let m = nalgebra::Matrix2::new(-1.0, 0.0, 0.0, 1.0);
        for k in 0..n {
            let (pa, pb) = (&ka[n - 1 - k], &kb[k]);
            assert!((pb.position - mirror(pa.position)).norm() < 1e-12);
            let cm = m * pa.compliance * m;
            let err = (pb.compliance - cm).abs().max() / cm.abs().max();
            assert!(
                err < 1e-9,
                "q={q_deg:?} P{}: compliance mirror error {err:e}",
                k + 1
            );
            assert_eq!(pa.stiffness.is_some(), pb.stiffness.is_some());
        }
    }
}

#[test]
fn gradient_projection_reaches_the_newton_equilibrium() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let q = deg(&q_deg);
        let newton = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
        let gp = solve(
            mech,
            &q,
            Start::Scratch,
            &[],
            &SolveOptions::gradient_projection(),
        )
        .unwrap();
        assert!(gp.reduced_gradient <= 1e-12 && newton.reduced_gradient <= 1e-12);
        assert!(gp.iterations > newton.iterations);
        // Both stop at a reduced gradient of 1e-12 rad; with the reduced Hessian's smallest
        // eigenvalue near 0.8 k that bounds the distance between them by about 1e-11 rad.
        for (a, b) in newton.theta_e.iter().zip(&gp.theta_e) {
            assert!((a - b).abs() < 1e-10, "q={q_deg:?}: {a} vs {b}");
        }
        assert!((newton.internal_force - gp.internal_force).norm() < 1e-9);
    }
}

#[test]
fn solutions_satisfy_closure_and_stationarity() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let eq = solve(
            mech,
            &deg(&q_deg),
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )
        .unwrap();
        let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
        assert!(geo.closure_residual().norm() < 1e-15);
        // ∇E + Gᵀλ = 0 with λ the reported internal force (N·m, relative to k·rad).
        let g = geo.energy_gradient();
        let gt = geo.closure_jacobian().transpose();
        let lam = nalgebra::DVector::from_column_slice(eq.internal_force.as_slice());
        let kkt = (g + gt * lam).norm() / mech.spring.max_rate();
        assert!(kkt < 1e-11, "q={q_deg:?}: KKT residual {kkt:e}");
        assert!(eq.stable);
        // The last elastic angle closes the loop's angle: θE sum = ρ + π − φ (mod 2π).
        let sum: f64 = eq.theta_e.iter().sum();
        let expected = eq.tips.rho + std::f64::consts::PI - eq.tips.phi;
        assert!(flexloop_model::mechanism::wrap_angle(sum - expected).abs() < 1e-12);
    }
}

#[test]
fn scratch_solution_is_the_arch_bulging_away_from_the_ground() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    for q_deg in ASYMMETRIC_DEG {
        let eq = solve(
            mech,
            &deg(&q_deg),
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )
        .unwrap();
        let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
        let chord = eq.tips.b - eq.tips.a;
        let normal = Point::new(-chord.y, chord.x).normalize();
        let bulge = (geo.point_position(mech.control_points[2]) - eq.tips.a).dot(&normal);
        assert!(
            bulge > 0.0,
            "q={q_deg:?}: the centre lies below the chord ({bulge})"
        );
    }
}

#[test]
fn warm_start_from_a_nearby_state_converges_in_few_iterations() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&ASYMMETRIC_DEG[0]);
    let eq = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let mut q2 = q.clone();
    q2[0] += 0.5f64.to_radians();
    let warm = solve(
        mech,
        &q2,
        Start::Warm(&eq.theta),
        &[],
        &SolveOptions::default(),
    )
    .unwrap();
    let cold = solve(mech, &q2, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    assert!(warm.iterations <= cold.iterations);
    for (a, b) in warm.theta_e.iter().zip(&cold.theta_e) {
        assert!((a - b).abs() < 1e-10);
    }
    // Re-solving at the same q from its own solution takes no iteration at all.
    let again = solve(
        mech,
        &q,
        Start::Warm(&eq.theta),
        &[],
        &SolveOptions::default(),
    )
    .unwrap();
    assert_eq!(again.iterations, 0);
}

/// Tips level and 0.15 m apart with both tip links horizontal: the spring part is a clamped,
/// compressed strip. Up and down bulges are stable; the point-symmetric S shape is a saddle.
const CLAMPED_DEG: [f64; 4] = [120.0, -120.0, 60.0, 120.0];

#[test]
fn s_shaped_equilibrium_of_a_clamped_strip_is_detected_as_unstable() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&CLAMPED_DEG);
    // A point-symmetric start θ = (a, b, c, −c, −b): Newton on the KKT conditions keeps the
    // symmetry and lands on the S-shaped stationary point.
    let start = [0.6, -0.3, -0.5, 0.5, 0.3];
    let options = SolveOptions {
        target: Target::Stationary,
        ..SolveOptions::default()
    };
    let s = solve(mech, &q, Start::Warm(&start), &[], &options).unwrap();
    assert!(s.reduced_gradient <= 1e-12);
    let ne = s.theta_e.len();
    for i in 0..ne {
        assert!(
            (s.theta_e[i] + s.theta_e[ne - 1 - i]).abs() < 1e-9,
            "not point-symmetric"
        );
    }
    assert!(s.theta_e[0].abs() > 0.1, "trivial solution");
    assert!(!s.stable);
    assert!(s.min_reduced_eigenvalue < 0.0);
    let err = control_point_stiffness(mech, &s, StiffnessMethod::Exact).unwrap_err();
    assert!(matches!(err, StaticsError::Unstable { .. }));
    // Minimising from the same start leaves the saddle for a stable shape of lower energy.
    let m = solve(mech, &q, Start::Warm(&start), &[], &SolveOptions::default()).unwrap();
    assert!(m.stable);
    assert!(m.energy < s.energy);
}

#[test]
fn tips_beyond_reach_are_a_cannot_close_error() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    // Both chains stretched outward: tips 0.65 m apart, the spring part reaches 0.25 m.
    let q = deg(&[180.0, 0.0, 0.0, 0.0]);
    let err = solve(mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap_err();
    match err {
        StaticsError::CannotClose { distance, reach } => {
            assert!((distance - 0.65).abs() < 1e-12);
            assert!((reach - 0.25).abs() < 1e-12);
        }
        other => panic!("expected CannotClose, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("cannot close") && text.contains("0.650000"),
        "{text}"
    );
}

#[test]
fn joint_limits_and_counts_are_checked() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let err = mech
        .check_joint_limits(&deg(&[190.0, 0.0, 90.0, 0.0]))
        .unwrap_err();
    assert!(err.to_string().contains("L1"), "{err}");
    let err = solve(
        mech,
        &[1.0, 2.0],
        Start::Scratch,
        &[],
        &SolveOptions::default(),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("expected 4 actuator angles"),
        "{err}"
    );
}
