//! `flexloop learn`: the paper's on-line flexibility control with the learning correction, trial
//! after trial, on the model, the simulation or the rig.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use flexloop_control::{LearningGains, OnlineController, Planner, StiffnessStep};
use flexloop_experiment::learning::{run_trial, TrialSettings};
use flexloop_model::mechanism::{Placement, Point};
use flexloop_rig::{ModelRig, RigPort};
use flexloop_run::with_recorders;
use flexloop_sim::{SimRig, Simulation};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// The [[control.distributions]] entry: the targets and where the trajectory starts.
    #[arg(long)]
    distribution: String,
    /// Trials.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Trajectory points.
    #[arg(long, default_value_t = 6)]
    points: usize,
    /// The trajectory's span from the held point: DX,DY in m.
    #[arg(long, allow_hyphen_values = true, default_value = "0.010,0.005")]
    span: String,
    /// Time each command settles before the main point is read, s.
    #[arg(long, default_value_t = 0.4)]
    settle: f64,
    /// Directory for one run log per trial (SCENE-trial-N.mcap).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    backend: args::BackendArg,
}

#[derive(Serialize)]
struct TrialJson {
    trial: usize,
    max_error_m: f64,
    errors_m: Vec<f64>,
}

pub fn run(a: &LearnArgs) -> Result<()> {
    let scene = args::load_scene(&a.scene)?;
    let dist = scene
        .distributions
        .iter()
        .find(|d| d.name == a.distribution)
        .with_context(|| {
            let known: Vec<&str> = scene
                .distributions
                .iter()
                .map(|d| d.name.as_str())
                .collect();
            format!(
                "--distribution {}: the scene has {}",
                a.distribution,
                known.join(", ")
            )
        })?;
    let span = args::number_list("--span", &a.span)?;
    if span.len() != 2 {
        bail!("--span takes DX,DY in m");
    }
    if a.points == 0 || a.trials == 0 {
        bail!("--points and --trials must be at least 1");
    }
    if !(a.settle.is_finite() && a.settle > 0.0) {
        bail!("--settle {} must be a time above 0 s", a.settle);
    }
    let plan = Planner::new(&scene.mechanism, scene.planner_limits)
        .plan(&dist.request)
        .context("planning the start of the trajectory")?;
    let start = dist.request.main_target;
    let span = Point::new(span[0], span[1]);
    let trajectory = (0..a.points)
        .map(|i| start + span * (i as f64 / (a.points.max(2) - 1) as f64))
        .collect();
    let mut ctl = OnlineController::new(
        &scene.mechanism,
        dist.request.main_point,
        dist.request.targets.clone(),
        trajectory,
        &plan.q,
        LearningGains::default(),
        StiffnessStep::default(),
    )?;
    let q0 = ctl.nominal()[0].clone();
    let mut rig: Box<dyn RigPort> = match &a.backend.backend {
        args::Backend::Model => Box::new(ModelRig::new(
            scene.mechanism.clone(),
            scene.drive,
            &q0,
            1.0 / scene.control_rate,
        )?),
        args::Backend::Sim => {
            let mut sim = Simulation::new(scene.simulation);
            sim.add_robot(&scene.mechanism, &scene.drive, Placement::default(), &q0)?;
            Box::new(SimRig::new(sim, &["robot0"], 1.0 / scene.control_rate)?)
        }
        args::Backend::Rig(address) => Box::new(args::connect_rig(
            &scene,
            address,
            &["robot0"],
            a.backend.missed_reply_budget,
        )?),
    };
    let settings = TrialSettings {
        settle_time: a.settle,
        ..TrialSettings::default()
    };
    let mut out = Vec::new();
    for n in 0..a.trials {
        let name = format!("{}-trial-{n}", scene.name);
        let (t, _) = with_recorders(&name, &scene.mechanism, a.out.as_deref(), None, |rec| {
            Ok(run_trial(&scene, &mut ctl, &settings, rig.as_mut(), rec)?)
        })
        .with_context(|| format!("trial {n}"))?;
        if !a.json {
            println!(
                "trial {n}: largest main-point error {:.3} mm",
                t.max_error * 1e3
            );
        }
        out.push(TrialJson {
            trial: n,
            max_error_m: t.max_error,
            errors_m: t.errors.iter().map(|e| e.norm()).collect(),
        });
    }
    let _ = rig.shutdown();
    if a.json {
        println!("{}", serde_json::json!({ "trials": out }));
    }
    Ok(())
}
