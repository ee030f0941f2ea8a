//! `flexloop run`: one grasp scene, headless.

use super::args;
use anyhow::{Context, Result};
use clap::Args;
use flexloop::record;
use flexloop::sim::grasp::run_grasp_observed;
use flexloop::viz::{RerunStream, RerunTarget};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scene file (TOML) with a [grasp] section.
    scene: PathBuf,
    /// Directory for SCENE.json (metrics) and SCENE.csv (time series).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the metrics as JSON.
    #[arg(long)]
    json: bool,
    /// Stream the run to Rerun: `spawn`, `connect`, `connect=URL` or `save=FILE.rrd`.
    #[arg(long)]
    rerun: Option<RerunTarget>,
}

pub fn run(a: &RunArgs) -> Result<()> {
    let scene = args::load_scene(&a.scene)?;
    let grasp = scene.grasp.as_ref().with_context(|| {
        format!(
            "{}: the scene has no [grasp] section to run",
            a.scene.display()
        )
    })?;
    let stream = match &a.rerun {
        Some(t) => Some(RerunStream::open(t)?),
        None => None,
    };
    let mut stream_error = None;
    let run = run_grasp_observed(&scene, grasp, &mut |sim, row| {
        if let (Some(s), None) = (&stream, &stream_error) {
            stream_error = s.log_grasp_row(sim, row).err();
        }
    })
    .with_context(|| format!("running {}", a.scene.display()))?;
    if let Some(s) = &stream {
        s.flush()?;
    }
    if let Some(e) = stream_error {
        return Err(e.into());
    }
    if let Some(dir) = &a.out {
        record::write_run(dir, &scene.name, &run)?;
    }
    let m = &run.metrics;
    if a.json {
        println!("{}", serde_json::to_string(m)?);
        return Ok(());
    }
    println!(
        "{}: held {}, grasp margin {:.3} N{}, slip {:.2} mm",
        scene.name,
        m.held,
        m.grasp_margin_n,
        if m.margin_capped {
            " (the pull's maximum)"
        } else {
            ""
        },
        m.slip_m * 1e3
    );
    println!(
        "squeeze {:.3} N, penetration {:.3} mm, compression {:.3} mm, {} control points in contact, {:.2} s simulated in {} steps",
        m.squeeze_force_n,
        m.penetration_m * 1e3,
        m.compression_m * 1e3,
        m.contact_points,
        m.sim_time_s,
        m.steps
    );
    for c in m.contacts.iter().filter(|c| c.force_n > 1e-3) {
        println!(
            "  robot {} P{}: {:.3} N",
            ["lower", "upper"][c.robot.min(1)],
            c.point,
            c.force_n
        );
    }
    Ok(())
}
