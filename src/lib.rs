//! flexloop: a physics-simulation testbed for hyper-redundant elastic closed-loop robots and
//! the flexibility control that shapes their stiffness (Matsuura, Iwatsuki, Okada).
//!
//! The rooms depend one way, each only on those listed before it (`tests/rooms.rs` fails on an
//! upward import): mechanism → statics → control → rig → scene → sim → experiment → record →
//! viz → regress (→ the `flexloop` binary's `cli`). `experiment` and `record` do not use `sim`
//! either: they are written against the rig port, so a rig host builds with
//! `--no-default-features` and compiles neither rapier, wgpu nor the Rerun SDK.
#![warn(missing_docs)]

pub mod control; // flexibility controller: planner, on-line law, learning correction
pub mod experiment; // grasp, probe and learning protocols, written against the rig port only
pub mod mechanism; // geometry, kinematics, closure and Jacobians of the elastic closed loop
pub mod record; // run logs (MCAP), their reader and CSV export, run and suite summaries
#[cfg(all(feature = "sim", feature = "rerun"))]
pub mod regress; // headless grasp regression: expectations, parallel runs, studies, summary
pub mod rig; // the rig port: lifecycle, joint commands and states, sensors, observer; the model rig
pub mod scene; // scene files (TOML) and their validation, as plain data
#[cfg(feature = "sim")]
pub mod sim; // rapier2d world: robots, springs, servos, objects, gauge; the simulated rig
pub mod statics; // equilibrium, internal force, compliance and stiffness, sensitivities
#[cfg(feature = "viz")]
pub mod viz; // pictures with captions, the HTML report and Rerun streaming, from snapshots and logs
