//! Simulation speed, like MuJoCo's `testspeed`: steps per second of a scene's world.

use super::{SimError, Simulation};
use serde::Serialize;
use std::time::Instant;

/// How fast a world steps (JSON of `flexloop speed --json`).
#[derive(Debug, Clone, Serialize)]
pub struct SpeedReport {
    /// Steps timed.
    pub steps: u64,
    /// Steps per wall-clock second.
    pub steps_per_second: f64,
    /// Wall time per step, µs.
    pub time_per_step_us: f64,
    /// Simulated time per wall-clock time.
    pub realtime_factor: f64,
    /// The world's time step, s.
    pub timestep_s: f64,
    /// Wall time spent planning before the timed steps (grasp scenes), s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub planning_s: Option<f64>,
}

impl SpeedReport {
    /// The report for `steps` steps of `timestep` seconds that took `wall` seconds.
    pub fn from_wall_time(steps: u64, timestep: f64, wall: f64) -> SpeedReport {
        let wall = wall.max(1e-12);
        SpeedReport {
            steps,
            steps_per_second: steps as f64 / wall,
            time_per_step_us: 1e6 * wall / steps.max(1) as f64,
            realtime_factor: steps as f64 * timestep / wall,
            timestep_s: timestep,
            planning_s: None,
        }
    }
}

/// Steps `warmup` steps untimed, then `steps` timed steps.
pub fn measure_speed(
    sim: &mut Simulation,
    steps: u64,
    warmup: u64,
) -> Result<SpeedReport, SimError> {
    for _ in 0..warmup {
        sim.step()?;
    }
    let start = Instant::now();
    for _ in 0..steps {
        sim.step()?;
    }
    Ok(SpeedReport::from_wall_time(
        steps,
        sim.settings().timestep,
        start.elapsed().as_secs_f64(),
    ))
}
