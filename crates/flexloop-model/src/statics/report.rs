//! The statics of one configuration as a serialisable report: what `flexloop stiffness` prints.

use super::{control_point_stiffness, Equilibrium, StaticsError, StiffnessMethod};
use crate::mechanism::{ControlPointId, Mechanism};
use nalgebra::{Matrix2, Vector2};
use serde::Serialize;
use std::fmt;

/// Equilibrium and stiffness at every control point, in SI units (JSON schema of
/// `flexloop stiffness --json`).
#[derive(Debug, Clone, Serialize)]
pub struct StiffnessReport {
    /// Actuator angles, rad.
    pub q: Vec<f64>,
    /// All elastic angles `θE1..θENe`, rad.
    pub theta_e: Vec<f64>,
    /// Spring energy, J.
    pub energy: f64,
    /// Closure multipliers `λ` (internal force), N.
    pub internal_force: [f64; 2],
    /// Torques the actuated joints hold, N·m (left chain first).
    pub actuator_torques: Vec<f64>,
    /// Whether the equilibrium is stable.
    pub stable: bool,
    /// Solver iterations.
    pub iterations: usize,
    /// Smallest reduced-Hessian eigenvalue, N·m/rad.
    pub min_reduced_eigenvalue: f64,
    /// `exact` or `paper-eq12`.
    pub method: &'static str,
    /// Per control point.
    pub control_points: Vec<ControlPointReport>,
    /// The spring part's small-oscillation frequencies with the actuators held, lowest first,
    /// Hz (`docs/model.md` §8); empty when the equilibrium is unstable.
    pub modes_hz: Vec<f64>,
}

/// One control point's entry.
#[derive(Debug, Clone, Serialize)]
pub struct ControlPointReport {
    /// The control point (its number in JSON, from 1).
    pub index: ControlPointId,
    /// Position, m.
    pub position: [f64; 2],
    /// Compliance, m/N; `null` at an unstable equilibrium.
    pub compliance: Option<[[f64; 2]; 2]>,
    /// Stiffness, N/m; `null` where it does not exist.
    pub stiffness: Option<[[f64; 2]; 2]>,
    /// Probe stiffness along +y, N/m; `null` where the point does not yield along y or the
    /// equilibrium is unstable.
    pub probe_stiffness_y: Option<f64>,
}

fn rows(m: &Matrix2<f64>) -> [[f64; 2]; 2] {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

impl StiffnessReport {
    /// Builds the report; stiffness entries are `null` if the equilibrium is unstable.
    pub fn new(
        mech: &Mechanism,
        eq: &Equilibrium,
        method: StiffnessMethod,
    ) -> Result<Self, StaticsError> {
        let control_points = if eq.stable {
            control_point_stiffness(mech, eq, method)?
                .into_iter()
                .map(|p| ControlPointReport {
                    index: p.point,
                    position: [p.position.x, p.position.y],
                    compliance: Some(rows(&p.compliance)),
                    stiffness: p.stiffness.as_ref().map(rows),
                    probe_stiffness_y: p.probe(Vector2::y()),
                })
                .collect()
        } else {
            let geo = crate::mechanism::LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
            mech.control_points
                .iter()
                .enumerate()
                .map(|(i, &cp)| {
                    let p = geo.point_position(cp);
                    ControlPointReport {
                        index: ControlPointId::at_index(i),
                        position: [p.x, p.y],
                        compliance: None,
                        stiffness: None,
                        probe_stiffness_y: None,
                    }
                })
                .collect()
        };
        let modes_hz = if eq.stable {
            super::spring_part_modes(mech, eq)?
                .iter()
                .map(|m| m.frequency_hz)
                .collect()
        } else {
            Vec::new()
        };
        Ok(StiffnessReport {
            q: eq.q.clone(),
            theta_e: eq.theta_e.clone(),
            energy: eq.energy,
            internal_force: [eq.internal_force.x, eq.internal_force.y],
            actuator_torques: super::actuator_torques(mech, eq)?,
            stable: eq.stable,
            iterations: eq.iterations,
            min_reduced_eigenvalue: eq.min_reduced_eigenvalue,
            method: match method {
                StiffnessMethod::Exact => "exact",
                StiffnessMethod::PaperEq12 => "paper-eq12",
            },
            control_points,
            modes_hz,
        })
    }
}

fn opt(v: Option<f64>, width: usize) -> String {
    match v {
        Some(v) => format!("{v:>width$.4}"),
        None => format!("{:>width$}", "-"),
    }
}

impl fmt::Display for StiffnessReport {
    /// A readable table: degrees for angles, mm for positions, N/m for stiffness.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let deg = |v: &[f64]| {
            v.iter()
                .map(|a| format!("{:.4}", a.to_degrees()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        writeln!(f, "actuator angles q  [deg]: {}", deg(&self.q))?;
        writeln!(f, "elastic angles θE  [deg]: {}", deg(&self.theta_e))?;
        writeln!(f, "spring energy E      [J]: {:.6e}", self.energy)?;
        writeln!(
            f,
            "internal force λ     [N]: ({:.6}, {:.6})",
            self.internal_force[0], self.internal_force[1]
        )?;
        writeln!(
            f,
            "actuator torques   [N·m]: {}",
            self.actuator_torques
                .iter()
                .map(|t| format!("{t:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        )?;
        writeln!(
            f,
            "equilibrium             : {} (min reduced-Hessian eigenvalue {:.4e} N·m/rad, {} iterations)",
            if self.stable { "stable" } else { "UNSTABLE: no valid stiffness" },
            self.min_reduced_eigenvalue,
            self.iterations
        )?;
        if !self.modes_hz.is_empty() {
            writeln!(
                f,
                "modes, actuators held [Hz]: {}",
                self.modes_hz
                    .iter()
                    .map(|h| format!("{h:.2}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )?;
        }
        writeln!(f, "stiffness method        : {}", self.method)?;
        writeln!(
            f,
            "{:>5} {:>10} {:>10} {:>12} {:>12} {:>12} {:>12}",
            "point", "x [mm]", "y [mm]", "Kxx [N/m]", "Kxy [N/m]", "Kyy [N/m]", "s_y [N/m]"
        )?;
        for p in &self.control_points {
            let k = p.stiffness;
            writeln!(
                f,
                "{:>5} {:>10.3} {:>10.3} {} {} {} {}",
                p.index.to_string(),
                p.position[0] * 1e3,
                p.position[1] * 1e3,
                opt(k.map(|k| k[0][0]), 12),
                opt(k.map(|k| k[0][1]), 12),
                opt(k.map(|k| k[1][1]), 12),
                opt(p.probe_stiffness_y, 12),
            )?;
        }
        writeln!(
            f,
            "(- : no stiffness matrix; a point on the first or last spring link swings about a chain tip)"
        )
    }
}
