//! Flexibility control (paper Sec. 3.2): plan actuator angles for a stiffness distribution
//! while holding a main control point, and the on-line control law with the error-history
//! learning correction.

pub mod constraints;
pub mod online;
pub mod planner;
pub mod report;
pub mod targets;

pub use constraints::{Obstacle, PlannerLimits};
pub use online::{ControlError, LearningGains, OnlineController, StiffnessStep, TrialRecord};
pub use planner::{Plan, PlanError, PlanRequest, Planner, TargetOutcome};
pub use report::PlanReport;
pub use targets::StiffnessTarget;
