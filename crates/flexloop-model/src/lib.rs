//! The analytic model of the elastic closed-loop robot: the mechanism (geometry, kinematics,
//! closure and Jacobians of the loop of two actuator chains and the spring part) and its statics
//! (equilibrium, internal force, compliance and stiffness at the control points, exact
//! sensitivities, small-oscillation modes). `docs/model.md` writes it down.

pub mod mechanism;
pub mod statics;
