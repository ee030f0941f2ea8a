//! `flexloop render`: a picture of a scene's simulation state, drawn offscreen with wgpu.

use super::args;
use anyhow::{Context, Result};
use clap::Args;
use flexloop_experiment::NoRecorder;
use flexloop_rig::WorldObserver;
use flexloop_sim::{SimRig, Simulation};
use flexloop_viz::{Caption, Frame};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scene file (TOML): with [[robots]], or a grasp scene (drawn at the end of the hold).
    scene: PathBuf,
    /// Simulated time to draw at, s (scenes with [[robots]]).
    #[arg(long, default_value_t = 0.0)]
    at: f64,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Picture width, pixels.
    #[arg(long, default_value_t = 800)]
    width: u32,
    /// Picture height, pixels.
    #[arg(long, default_value_t = 600)]
    height: u32,
}

/// One simulation step: the period of a rig that only draws.
fn sim_period(scene: &flexloop_scene::Scene) -> f64 {
    scene.simulation.timestep
}

pub fn run(a: &RenderArgs) -> Result<()> {
    if !cfg!(feature = "render") {
        anyhow::bail!("{}", args::missing_feature("render", "the wgpu renderer"));
    }
    if !(a.at.is_finite() && a.at >= 0.0) {
        anyhow::bail!("--at {} must be a time of at least 0 s", a.at);
    }
    if a.width == 0 || a.height == 0 || a.width > 8192 || a.height > 8192 {
        anyhow::bail!("--width and --height must be 1..=8192 pixels");
    }
    let scene = args::load_scene(&a.scene)?;
    let frame = match &scene.grasp {
        Some(g) => {
            let run = flexloop_run::simulate_grasp(&scene, g, &mut NoRecorder)
                .with_context(|| format!("running {}", a.scene.display()))?;
            let (Some(snapshot), Some(m)) = (&run.hold_snapshot, &run.metrics) else {
                anyhow::bail!("{}: the run has no picture of its hold", a.scene.display());
            };
            let mut frame = Frame::at_hold(
                snapshot,
                &scene.mechanism,
                &m.contacts,
                g.protocol.contact_threshold,
            );
            frame.caption = Some(Caption {
                title: scene.name.clone(),
                time_s: Some(snapshot.time),
            });
            frame
        }
        None => {
            let mut sim = Simulation::from_scene(&scene)?;
            sim.run_for(a.at)?;
            let names: Vec<&str> = scene.robots.iter().map(|r| r.name.as_str()).collect();
            let rig = SimRig::new(sim, &names, sim_period(&scene))?;
            let snapshot = rig.snapshot();
            let mut frame = Frame::from_snapshot(&snapshot);
            frame.caption = Some(Caption {
                title: scene.name.clone(),
                time_s: Some(snapshot.time),
            });
            frame
        }
    };
    let adapter = draw(&frame, a)?;
    println!(
        "{}: {}x{} picture on {adapter} written to {}",
        scene.name,
        a.width,
        a.height,
        a.out.display()
    );
    Ok(())
}

/// Draws the frame offscreen and writes the PNG; the graphics adapter's name.
#[cfg(feature = "render")]
fn draw(frame: &Frame, a: &RenderArgs) -> Result<String> {
    let renderer = flexloop_viz::Renderer::new()?;
    let img = renderer.render(frame, a.width, a.height)?;
    img.save_png(&a.out)?;
    Ok(renderer.adapter_name.clone())
}

/// Without the `render` feature there is no renderer.
#[cfg(not(feature = "render"))]
fn draw(_: &Frame, _: &RenderArgs) -> Result<String> {
    anyhow::bail!("{}", args::missing_feature("render", "the wgpu renderer"))
}
