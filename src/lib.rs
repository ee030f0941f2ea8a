//! flexloop: a physics-simulation testbed for hyper-redundant elastic closed-loop robots and
//! the flexibility control that shapes their stiffness (Matsuura, Iwatsuki, Okada).
//!
//! Data flows one way: scene → mechanism → statics → control → actuators → record/viz.
#![warn(missing_docs)]

pub mod actuators; // the actuator port: simulated motors (the rig bridge implements it too)
pub mod control; // flexibility controller: planner, on-line law, learning correction
pub mod mechanism;
pub mod record; // run logs: JSON summaries and CSV time series
pub mod regress; // headless grasp regression: expectations, parallel runs, summary // geometry, kinematics, closure and Jacobians of the elastic closed loop
pub mod scene; // scene files (TOML) and their validation
pub mod sim; // rapier2d world: robots, springs, servos, probe
pub mod statics; // equilibrium, internal force, compliance and stiffness
pub mod viz; // pictures: frames of geometry and the offscreen wgpu renderer
