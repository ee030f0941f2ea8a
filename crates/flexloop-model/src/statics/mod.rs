//! Statics of the elastic closed loop: equilibrium of the spring part, the internal force it
//! carries, and the compliance and stiffness felt at the control points.

mod equilibrium;
mod gradient_projection;
mod linalg;
mod modes;
mod report;
mod sensitivity;
mod stiffness;

pub use equilibrium::{
    actuator_torques, arch_guess, restore_closure, solve, Equilibrium, SolveOptions, SolverKind,
    Start, Target,
};
pub use linalg::{null_space_basis, sym2_eigenvalues};
pub use modes::{spring_part_mass_matrix, spring_part_modes, SpringPartMode};
pub use report::{ControlPointReport, StiffnessReport};
pub use sensitivity::{sensitivity, sensitivity_for, Sensitivity};
pub use stiffness::{control_point_stiffness, probe_stiffness, PointStiffness, StiffnessMethod};

use crate::mechanism::{ControlPointId, MechanismError, Point};
use thiserror::Error;

impl StaticsError {
    /// The loop is singular (stretched) between `tips`.
    pub fn singular(mech: &crate::mechanism::Mechanism, tips: &crate::mechanism::Tips) -> Self {
        StaticsError::Singular {
            distance: (tips.b - tips.a).norm(),
            reach: mech.spring_reach(),
        }
    }
}

/// An external force applied at a control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLoad {
    /// The control point loaded.
    pub point: ControlPointId,
    /// Force, N.
    pub force: Point,
}

/// Why an equilibrium or stiffness could not be computed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StaticsError {
    /// Bad actuator angles.
    #[error(transparent)]
    Mechanism(#[from] MechanismError),
    /// The chain tips are as far apart as, or farther than, the spring part can reach.
    #[error(
        "the loop cannot close: the chain tips are {distance:.6} m apart but the spring part reaches only {reach:.6} m; bring the tips closer"
    )]
    CannotClose {
        /// Tip distance `|B − A|`, m.
        distance: f64,
        /// Spring part length, m.
        reach: f64,
    },
    /// No closed shape could be found from the start state.
    #[error(
        "no closed shape of the spring part was found between tips {distance:.6} m apart (reach {reach:.6} m); try a less extreme configuration"
    )]
    ClosureFailed {
        /// Tip distance, m.
        distance: f64,
        /// Spring part length, m.
        reach: f64,
    },
    /// The loop passed through a singular (stretched) shape where closure has no null space.
    #[error(
        "the spring part is singular (stretched straight) with tips {distance:.6} m apart and reach {reach:.6} m; bring the tips closer"
    )]
    Singular {
        /// Tip distance, m.
        distance: f64,
        /// Spring part length, m.
        reach: f64,
    },
    /// The solver did not reach its tolerance.
    #[error(
        "equilibrium not converged after {iterations} iterations: reduced gradient {reduced_gradient:.3e} rad > tolerance {tolerance:.1e}"
    )]
    NotConverged {
        /// Iterations taken.
        iterations: usize,
        /// Last reduced-gradient norm, rad.
        reduced_gradient: f64,
        /// Requested tolerance, rad.
        tolerance: f64,
    },
    /// A warm-start state of the wrong length.
    #[error("warm start has {got} elastic angles, the spring part has {expected} free ones")]
    WrongStateLength {
        /// Free elastic angles of the mechanism.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// A load or query names a control point that does not exist.
    #[error("control point {index} does not exist (the mechanism has {count}, counted from 1)")]
    NoSuchControlPoint {
        /// The 1-based index asked for.
        index: usize,
        /// How many there are.
        count: usize,
    },
    /// Stiffness asked of an unstable equilibrium.
    #[error(
        "the equilibrium is unstable (smallest reduced-Hessian eigenvalue {min_eigenvalue:.3e} N·m/rad): it has no valid stiffness"
    )]
    Unstable {
        /// Smallest eigenvalue of `Zᵀ H_L Z`, N·m/rad.
        min_eigenvalue: f64,
    },
}
