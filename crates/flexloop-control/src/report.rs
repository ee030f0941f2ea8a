//! A plan as a serialisable report: what `flexloop plan` prints.

use super::{Plan, PlanRequest, StiffnessTarget};
use flexloop_model::mechanism::ControlPointId;
use serde::Serialize;
use std::fmt;

/// JSON schema of `flexloop plan --json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    /// Actuator angles, rad.
    pub q: Vec<f64>,
    /// The held main point.
    pub main_point: MainPointReport,
    /// Per target.
    pub targets: Vec<TargetReport>,
    /// Whether every target is met within the tolerance.
    pub all_met: bool,
    /// Planner iterations.
    pub iterations: usize,
    /// Rules active at the plan (e.g. `stability margin`).
    pub binding: Vec<String>,
    /// Smallest reduced-Hessian eigenvalue at the plan, N·m/rad.
    pub min_reduced_eigenvalue: f64,
    /// Relative tolerance used for `met`.
    pub tolerance: f64,
}

/// The main point's entry.
#[derive(Debug, Clone, Serialize)]
pub struct MainPointReport {
    /// The control point (its number in JSON, from 1).
    pub index: ControlPointId,
    /// Target, m.
    pub target: [f64; 2],
    /// Achieved, m.
    pub position: [f64; 2],
    /// Distance, m.
    pub error: f64,
}

/// A value that is a probe stiffness (N/m) or a matrix `[[kxx, kxy], [kyx, kyy]]`.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum StiffnessValue {
    /// Probe stiffness, N/m.
    Probe(f64),
    /// Matrix, N/m.
    Matrix([[f64; 2]; 2]),
}

/// One target's entry.
#[derive(Debug, Clone, Serialize)]
pub struct TargetReport {
    /// The control point (its number in JSON, from 1).
    pub index: ControlPointId,
    /// Probe direction; `null` for a matrix target.
    pub direction: Option<[f64; 2]>,
    /// Desired value.
    pub target: StiffnessValue,
    /// Achieved value; `null` where it does not exist.
    pub achieved: Option<StiffnessValue>,
    /// Relative error.
    pub relative_error: Option<f64>,
    /// Within tolerance.
    pub met: bool,
    /// Weight.
    pub weight: f64,
}

fn rows(m: &nalgebra::Matrix2<f64>) -> [[f64; 2]; 2] {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

impl PlanReport {
    /// Builds the report of a plan.
    pub fn new(req: &PlanRequest, plan: &Plan) -> Self {
        let targets = plan
            .outcomes
            .iter()
            .map(|o| {
                let (direction, target, achieved) = match o.target {
                    StiffnessTarget::Probe {
                        direction,
                        stiffness,
                        ..
                    } => (
                        Some([direction.x, direction.y]),
                        StiffnessValue::Probe(stiffness),
                        o.achieved_probe.map(StiffnessValue::Probe),
                    ),
                    StiffnessTarget::Matrix { stiffness, .. } => (
                        None,
                        StiffnessValue::Matrix(rows(&stiffness)),
                        o.achieved_matrix
                            .as_ref()
                            .map(|m| StiffnessValue::Matrix(rows(m))),
                    ),
                };
                TargetReport {
                    index: o.target.point(),
                    direction,
                    target,
                    achieved,
                    relative_error: o.relative_error.is_finite().then_some(o.relative_error),
                    met: o.met,
                    weight: o.target.weight(),
                }
            })
            .collect();
        PlanReport {
            q: plan.q.clone(),
            main_point: MainPointReport {
                index: req.main_point,
                target: [req.main_target.x, req.main_target.y],
                position: [plan.main_position.x, plan.main_position.y],
                error: plan.main_error,
            },
            targets,
            all_met: plan.all_met,
            iterations: plan.iterations,
            binding: plan.binding.clone(),
            min_reduced_eigenvalue: plan.equilibrium.min_reduced_eigenvalue,
            tolerance: req.tolerance,
        }
    }
}

fn value(v: &StiffnessValue) -> String {
    match v {
        StiffnessValue::Probe(s) => format!("{s:.1}"),
        StiffnessValue::Matrix(m) => format!("[{:.1}, {:.1}; {:.1}]", m[0][0], m[0][1], m[1][1]),
    }
}

impl fmt::Display for PlanReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q: Vec<String> = self
            .q
            .iter()
            .map(|v| format!("{:.4}", v.to_degrees()))
            .collect();
        writeln!(f, "actuator angles q [deg]: {}", q.join(", "))?;
        let m = &self.main_point;
        writeln!(
            f,
            "main point {}: target ({:.4}, {:.4}) m, reached ({:.6}, {:.6}) m, error {:.2e} m",
            m.index, m.target[0], m.target[1], m.position[0], m.position[1], m.error
        )?;
        writeln!(
            f,
            "{:>5} {:>14} {:>22} {:>22} {:>9} {:>5}",
            "point", "direction", "target [N/m]", "achieved [N/m]", "error", "met"
        )?;
        for t in &self.targets {
            let dir = t.direction.map_or("matrix".to_string(), |d| {
                format!("({:.3}, {:.3})", d[0], d[1])
            });
            writeln!(
                f,
                "{:>5} {:>14} {:>22} {:>22} {:>9} {:>5}",
                t.index.to_string(),
                dir,
                value(&t.target),
                t.achieved.as_ref().map_or("-".into(), value),
                t.relative_error
                    .map_or("-".into(), |e| format!("{:.1}%", 100.0 * e)),
                if t.met { "yes" } else { "no" }
            )?;
        }
        writeln!(
            f,
            "all targets met within {:.0}%: {}; {} iterations; smallest reduced-Hessian eigenvalue {:.4} N·m/rad",
            100.0 * self.tolerance,
            if self.all_met { "yes" } else { "no" },
            self.iterations,
            self.min_reduced_eigenvalue
        )?;
        if self.binding.is_empty() {
            writeln!(f, "binding limits: none")
        } else {
            writeln!(f, "binding limits: {}", self.binding.join(", "))
        }
    }
}
