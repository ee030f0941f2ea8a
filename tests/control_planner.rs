//! The flexibility planner: hard main-point constraint, planted solutions recovered, rules and
//! stability margin respected, the paper's two distributions, bad requests.

mod common;

use common::{deg, paper_scene};
use flexloop_control::constraints::crossing_links;
use flexloop_control::{PlanError, PlanRequest, Planner, PlannerLimits, StiffnessTarget};
use flexloop_model::mechanism::{ControlPointId, LoopGeometry, Point};
use flexloop_model::statics::{
    actuator_torques, control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
};
use nalgebra::Vector2;

/// A probe-stiffness target along +y at the paper's P`number`.
/// The paper's main point, P3.
const P3: ControlPointId = ControlPointId::new(3).unwrap();

fn probe(number: usize, stiffness: f64, weight: f64) -> StiffnessTarget {
    StiffnessTarget::Probe {
        point: ControlPointId::new(number).unwrap(),
        direction: Vector2::y(),
        stiffness,
        weight,
    }
}

/// Re-solves the plan's q from scratch, as `flexloop stiffness` would, and checks every rule.
fn check_plan_is_valid(plan: &flexloop_control::Plan, req: &PlanRequest, limits: &PlannerLimits) {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    mech.check_joint_limits(&plan.q)
        .expect("inside the joint limits");
    let eq = solve(mech, &plan.q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    assert!(eq.stable && eq.min_reduced_eigenvalue >= limits.stability_margin);
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let main = geo.point_position(mech.control_points[req.main_point.index()]);
    assert!(
        (main - req.main_target).norm() < 1e-6,
        "main point off by {}",
        (main - req.main_target).norm()
    );
    assert!(geo.joint_positions().iter().all(|p| p.y >= 0.0));
    let (lp, rp) = mech.chain_poses(&plan.q).unwrap();
    assert!(lp.joints.iter().chain(&rp.joints).all(|p| p.y >= 0.0));
    assert!(eq.tips.a.x < eq.tips.b.x);
    assert!(crossing_links(mech, &eq).is_none());
    if let Some(limit) = limits.actuator_torque {
        let torques = actuator_torques(mech, &eq).unwrap();
        assert!(
            torques.iter().all(|t| t.abs() <= limit),
            "{torques:?} beyond {limit} N·m"
        );
    }
    // The reported achieved values are those of the scratch equilibrium.
    let points = control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap();
    for o in &plan.outcomes {
        if let StiffnessTarget::Probe {
            point, direction, ..
        } = o.target
        {
            let s = points[point.index()].probe(direction).unwrap();
            assert!((s - o.achieved_probe.unwrap()).abs() < 1e-9 * s);
        }
    }
}

#[test]
fn planted_reachable_distribution_is_recovered() {
    // Stiffness at P2 and P4 and the position of P3 of a known configuration: two targets on a
    // two-dimensional manifold, so an exact solution exists and the planner must find one.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q_star = deg(&[100.0, -50.0, 95.0, 35.0]);
    let eq = solve(mech, &q_star, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let pts = control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap();
    let req = PlanRequest {
        main_point: P3,
        main_target: pts[2].position,
        targets: vec![
            probe(2, pts[1].probe(Vector2::y()).unwrap(), 1.0),
            probe(4, pts[3].probe(Vector2::y()).unwrap(), 1.0),
        ],
        tolerance: 0.01,
    };
    let plan = Planner::new(mech, scene.planner_limits).plan(&req).unwrap();
    assert!(plan.all_met, "{:?}", plan.outcomes);
    for o in &plan.outcomes {
        assert!(o.relative_error < 1e-3, "{o:?}");
    }
    check_plan_is_valid(&plan, &req, &scene.planner_limits);
}

#[test]
fn planted_matrix_target_is_recovered() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q_star = deg(&[95.0, -40.0, 100.0, 30.0]);
    let eq = solve(mech, &q_star, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let pts = control_point_stiffness(mech, &eq, StiffnessMethod::Exact).unwrap();
    let k = pts[1].stiffness.unwrap();
    let req = PlanRequest {
        main_point: P3,
        main_target: pts[2].position,
        targets: vec![StiffnessTarget::Matrix {
            point: ControlPointId::new(2).unwrap(),
            stiffness: k,
            weight: 1.0,
        }],
        tolerance: 0.01,
    };
    let plan = Planner::new(mech, scene.planner_limits).plan(&req).unwrap();
    assert!(plan.all_met, "{:?}", plan.outcomes);
    check_plan_is_valid(&plan, &req, &scene.planner_limits);
}

#[test]
fn paper_distribution_ii_comes_close_and_i_matches_only_the_centre() {
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let planner = Planner::new(mech, scene.planner_limits);
    let get = |name: &str| {
        scene
            .distributions
            .iter()
            .find(|d| d.name == name)
            .unwrap()
            .request
            .clone()
    };
    // (ii): every target within 15 % (the paper: "close to the targets").
    let req = get("ii");
    let plan = planner.plan(&req).unwrap();
    check_plan_is_valid(&plan, &req, &scene.planner_limits);
    for o in &plan.outcomes {
        assert!(o.relative_error < 0.15, "(ii) {o:?}");
    }
    // (i): the centre is matched, the outer points are far from 10 N/m (not reachable together).
    let req = get("i");
    let plan = planner.plan(&req).unwrap();
    check_plan_is_valid(&plan, &req, &scene.planner_limits);
    assert!(plan.outcomes[1].met, "(i) centre {:?}", plan.outcomes[1]);
    assert!(!plan.outcomes[0].met && !plan.outcomes[2].met);
    assert!(!plan.all_met);
}

#[test]
fn soft_outer_points_are_limited_by_the_stability_margin_and_the_motors() {
    // Outer 10 N/m with P3 held low: reachable only next to a snap-through, so the margin binds.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let req = PlanRequest {
        main_point: P3,
        main_target: Point::new(0.0, 0.12),
        targets: vec![probe(2, 10.0, 1.0), probe(4, 10.0, 1.0)],
        tolerance: 0.1,
    };
    // With the prototype's motors the torque binds first: the softest shapes need more than
    // 0.389 N·m at one joint. Without a torque limit the stability margin binds.
    let motors = Planner::new(mech, scene.planner_limits).plan(&req).unwrap();
    check_plan_is_valid(&motors, &req, &scene.planner_limits);
    assert!(
        motors.binding.iter().any(|b| b.contains("torque")),
        "{:?}",
        motors.binding
    );
    let limits = PlannerLimits {
        actuator_torque: None,
        ..scene.planner_limits
    };
    let plan = Planner::new(mech, limits).plan(&req).unwrap();
    check_plan_is_valid(&plan, &req, &limits);
    assert!(
        plan.binding.iter().any(|b| b == "stability margin"),
        "{:?}",
        plan.binding
    );
    let margin = plan.equilibrium.min_reduced_eigenvalue;
    assert!(margin >= limits.stability_margin && margin < 1.01 * limits.stability_margin);
    // A wider margin leaves the outer points stiffer.
    let wide = PlannerLimits {
        stability_margin: 0.03,
        ..limits
    };
    let stiffer = Planner::new(mech, wide).plan(&req).unwrap();
    check_plan_is_valid(&stiffer, &req, &wide);
    assert!(stiffer.objective > plan.objective);
}

#[test]
fn plans_stay_within_the_motors_torque() {
    // Distribution (ii) needs 0.383 of the prototype's 0.389 N·m at L1. With motors of 0.30 N·m
    // the planner must find another shape the motors can hold, with the torque rule binding.
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let req = scene.distributions[1].request.clone();
    let free = Planner::new(mech, scene.planner_limits).plan(&req).unwrap();
    let needed = actuator_torques(mech, &free.equilibrium)
        .unwrap()
        .iter()
        .fold(0.0f64, |m, t| m.max(t.abs()));
    assert!(
        needed > 0.30 && needed <= scene.drive.joint_torque_limit(),
        "{needed}"
    );
    let weak = PlannerLimits {
        actuator_torque: Some(0.30),
        ..scene.planner_limits
    };
    let plan = Planner::new(mech, weak).plan(&req).unwrap();
    check_plan_is_valid(&plan, &req, &weak);
    assert!(
        plan.binding.iter().any(|b| b.contains("torque")),
        "{:?}",
        plan.binding
    );
    // Giving up torque costs stiffness accuracy.
    assert!(plan.objective >= free.objective);
}

#[test]
fn planning_is_deterministic() {
    let scene = paper_scene();
    let req = scene.distributions[1].request.clone();
    let planner = Planner::new(&scene.mechanism, scene.planner_limits);
    let a = planner.plan(&req).unwrap();
    let b = planner.plan(&req).unwrap();
    let bits = |q: &[f64]| q.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.q), bits(&b.q));
    assert_eq!(a.iterations, b.iterations);
}

#[test]
fn unreachable_main_target_is_an_error() {
    let scene = paper_scene();
    let req = PlanRequest {
        main_point: P3,
        main_target: Point::new(0.0, 0.6),
        targets: vec![probe(2, 100.0, 1.0)],
        tolerance: 0.1,
    };
    let err = Planner::new(&scene.mechanism, scene.planner_limits)
        .plan(&req)
        .unwrap_err();
    assert!(
        matches!(err, PlanError::Unreachable { point, .. } if point == P3),
        "{err}"
    );
    assert!(err
        .to_string()
        .contains("P3 cannot be held at (0.0000, 0.6000)"));
}

#[test]
fn impossible_requests_are_refused() {
    let scene = paper_scene();
    let planner = Planner::new(&scene.mechanism, scene.planner_limits);
    let base = PlanRequest {
        main_point: P3,
        main_target: Point::new(0.0, 0.185),
        targets: vec![probe(2, 100.0, 1.0)],
        tolerance: 0.1,
    };
    let cases: Vec<(PlanRequest, &str)> = vec![
        (
            PlanRequest {
                main_point: ControlPointId::new(8).unwrap(),
                ..base.clone()
            },
            "main point P8",
        ),
        (
            PlanRequest {
                targets: vec![probe(10, 100.0, 1.0)],
                ..base.clone()
            },
            "P10",
        ),
        (
            PlanRequest {
                targets: vec![probe(2, -5.0, 1.0)],
                ..base.clone()
            },
            "must be positive",
        ),
        (
            PlanRequest {
                targets: vec![probe(2, 5.0, 0.0)],
                ..base.clone()
            },
            "weight",
        ),
        (
            PlanRequest {
                targets: vec![],
                ..base.clone()
            },
            "no stiffness target",
        ),
        (
            PlanRequest {
                tolerance: 0.0,
                ..base.clone()
            },
            "tolerance",
        ),
    ];
    for (req, needle) in cases {
        let err = planner.plan(&req).unwrap_err();
        assert!(
            matches!(err, PlanError::InvalidRequest(_)) && err.to_string().contains(needle),
            "{err}"
        );
    }
}

#[test]
fn the_obstacle_rule_matches_finite_differences_and_keeps_links_outside() {
    // The clearance of every spring link from an object's outline, d − r, and its gradient in
    // q against central differences (h = 1e-6 rad: the clearance is smooth while the closest
    // points stay on one feature of each; agreement within 1e-6 of the largest gradient entry,
    // the differences' own truncation and round-off). The octagon of the grasp scenes, placed
    // 10 mm above the arch's centre point and turned 0.3 rad, so that no face lies parallel to
    // a link (where the closest point jumps between the link's ends and the clearance has a
    // kink).
    use flexloop_control::constraints::slacks;
    use flexloop_control::Obstacle;
    let scene = paper_scene();
    let mech = &scene.mechanism;
    let q = deg(&[90.0, -30.0, 90.0, 30.0]);
    let at = |q: &[f64]| solve(mech, q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let eq = at(&q);
    let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
    let p3 = geo.point_position(mech.control_points[2]);
    let r = 0.03;
    let apothem = r * (std::f64::consts::PI / 8.0).cos();
    let limits = PlannerLimits {
        obstacle: Some(Obstacle {
            center: p3 + Point::new(0.0, 0.004 + 0.010 + apothem),
            circumradius: r,
            sides: 8,
            angle: std::f64::consts::PI / 8.0 + 0.3,
            exempt_link: None,
        }),
        ..scene.planner_limits
    };
    let rules = |q: &[f64]| {
        let eq = at(q);
        let sens = flexloop_model::statics::sensitivity_for(mech, &eq, &[]).unwrap();
        slacks(mech, &limits, &eq, &sens)
            .into_iter()
            .filter(|s| s.name.contains("outside the object"))
            .collect::<Vec<_>>()
    };
    let here = rules(&q);
    assert_eq!(here.len(), mech.spring.link_lengths.len());
    // The centre link is 10 mm below where a flat face would be; the turned octagon's nearest
    // corner comes no closer than 10 mm less the corner's rise above the apothem.
    let rise = r - apothem;
    assert!(
        here[2].value > 0.010 - rise && here[2].value < 0.010 + 1e-4,
        "{}",
        here[2].value
    );
    for rule in &here {
        assert!(rule.value > 0.0, "{} is {}", rule.name, rule.value);
        let big = rule.gradient.amax();
        for j in 0..q.len() {
            let h = 1e-6;
            let (mut up, mut down) = (q.clone(), q.clone());
            up[j] += h;
            down[j] -= h;
            let find = |v: &[flexloop_control::constraints::Slack]| {
                v.iter().find(|s| s.name == rule.name).unwrap().value
            };
            let fd = (find(&rules(&up)) - find(&rules(&down))) / (2.0 * h);
            assert!(
                (fd - rule.gradient[j]).abs() < 1e-6 * big.max(1e-3),
                "{} d/dq{j}: {} against {fd}",
                rule.name,
                rule.gradient[j]
            );
        }
    }
}
