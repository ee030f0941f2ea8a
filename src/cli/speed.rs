//! `flexloop speed`: steps per second of a scene's simulation (like MuJoCo's `testspeed`).

use super::args;
use anyhow::{Context, Result};
use clap::Args;
use flexloop_sim::{measure_speed, Simulation};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SpeedArgs {
    /// Scene file (TOML): its [[robots]] world is stepped, or a [grasp] scene's whole protocol
    /// is run (its length sets the steps).
    scene: PathBuf,
    /// Timed steps ([[robots]] scenes).
    #[arg(long, default_value_t = 10_000)]
    steps: u64,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 500)]
    warmup: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: &SpeedArgs) -> Result<()> {
    if a.steps == 0 {
        anyhow::bail!("--steps must be at least 1");
    }
    let scene = args::load_scene(&a.scene)?;
    let report = match &scene.grasp {
        Some(grasp) => flexloop_run::grasp_speed(&scene, grasp)
            .with_context(|| format!("running the grasp of {}", a.scene.display()))?,
        None => {
            let mut sim = Simulation::from_scene(&scene)?;
            measure_speed(&mut sim, a.steps, a.warmup)
                .with_context(|| format!("simulating {}", a.scene.display()))?
        }
    };
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{}: {} steps of {:.3} ms: {:.0} steps/s, {:.2} µs/step, {:.1}x real time",
            scene.name,
            report.steps,
            report.timestep_s * 1e3,
            report.steps_per_second,
            report.time_per_step_us,
            report.realtime_factor
        );
        if let Some(p) = report.planning_s {
            println!("  (the whole grasp protocol, nothing recorded; planning took {p:.3} s more)");
        }
    }
    Ok(())
}
