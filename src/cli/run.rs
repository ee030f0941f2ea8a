//! `flexloop run`: one grasp scene, headless.

use super::args;
use anyhow::{Context, Result};
use clap::Args;
use flexloop_experiment::grasp::{run_grasp, GraspPlan};
use flexloop_log as record;
use flexloop_rig::RigPort;
use flexloop_run::{run_recorded, with_recorders};
use flexloop_sim::GRASP_ROBOTS;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scene file (TOML) with a [grasp] section.
    scene: PathBuf,
    /// Directory for SCENE.mcap (the run log, written as the run goes), SCENE.json (metrics)
    /// and SCENE.csv (time series).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the metrics as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    rerun: args::Rerun,
    #[command(flatten)]
    backend: args::BackendArg,
}

pub fn run(a: &RunArgs) -> Result<()> {
    let scene = args::load_scene(&a.scene)?;
    let grasp = scene.grasp.as_ref().with_context(|| {
        format!(
            "{}: the scene has no [grasp] section to run",
            a.scene.display()
        )
    })?;
    let sinks = a.rerun.open()?;
    let running = || format!("running {}", a.scene.display());
    let (run, stream_failure) = match &a.backend.backend {
        args::Backend::Sim => run_recorded(&scene, grasp, a.out.as_deref(), sinks.as_ref())
            .with_context(running)?,
        args::Backend::Model => anyhow::bail!(
            "--backend model has no object to grasp (the model rig is one robot's statics); use sim or rig=..."
        ),
        args::Backend::Rig(address) => {
            let plan = GraspPlan::new(&scene, grasp).with_context(running)?;
            let mut rig = args::connect_rig(
                &scene,
                address,
                &GRASP_ROBOTS,
                a.backend.missed_reply_budget,
            )?;
            let ran = with_recorders(
                &scene.name,
                &scene.mechanism,
                a.out.as_deref(),
                sinks.as_ref(),
                |rec| Ok(run_grasp(&scene, grasp, &plan, &mut rig, rec)?),
            );
            let _ = rig.shutdown();
            args::report_link(&rig);
            ran.with_context(running)?
        }
    };
    if run.metrics.is_none() && run.pull.is_none() {
        eprintln!(
            "warning: the pull was skipped: this rig measures neither the object's slip nor a pull (no observer, no load cell)"
        );
    }
    // A failed stream loses nothing of the run: its logs are written and its metrics printed,
    // then the failure is reported.
    report(a, &scene.name, &run)?;
    match stream_failure {
        Some(e) => Err(anyhow::Error::new(e).context("streaming to --rerun")),
        None => Ok(()),
    }
}

fn report(a: &RunArgs, name: &str, run: &flexloop_experiment::grasp::GraspRun) -> Result<()> {
    if let Some(dir) = &a.out {
        record::write_run(dir, name, run)?;
    }
    let Some(m) = &run.metrics else {
        // A rig without an observer measures no contacts: say what ran, and what its pull
        // measured through the load cell, where it has one.
        if a.json {
            println!(
                "{}",
                serde_json::json!({"scene": name, "ticks": run.ticks, "time_s": run.time_s, "metrics": null, "pull": run.pull})
            );
        } else {
            println!(
                "{name}: {} control ticks, {:.2} s on the rig; it observes no contacts, so no contact metrics",
                run.ticks, run.time_s
            );
            if let Some(p) = &run.pull {
                println!(
                    "pull through the load cell: grasp margin {:.3} N{}, slip {:.2} mm (the pulled point's travel against the tracked pads)",
                    p.grasp_margin_n,
                    if p.margin_capped { " (the pull's maximum)" } else { "" },
                    p.slip_m * 1e3
                );
            }
        }
        return Ok(());
    };
    if a.json {
        println!("{}", serde_json::to_string(m)?);
        return Ok(());
    }
    println!(
        "{}: held {}, grasp margin {:.3} N{}, slip {:.2} mm",
        name,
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
