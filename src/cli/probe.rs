//! `flexloop probe`: the paper's force-gauge measurement in the simulation, on the model rig or
//! through a rig's linear stage and force gauge, against the analytic probe stiffness.

use super::args;
use anyhow::{bail, Result};
use clap::Args;
use flexloop_experiment::probe::{run_probe, ProbeMeasurement, ProbeRequest, ProbeSettings};

use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_rig::{ModelRig, RigPort};
use flexloop_run::{simulate_probe, with_recorders};
use serde::Serialize;

#[derive(Debug, Args)]
pub struct ProbeArgs {
    #[command(flatten)]
    config: args::Configuration,
    /// Control point, counted from 1 (3 or P3).
    #[arg(long)]
    point: ControlPointId,
    /// Push direction NX,NY (normalised); default +y.
    #[arg(long, allow_hyphen_values = true, default_value = "0,1")]
    dir: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    rerun: args::Rerun,
    #[command(flatten)]
    backend: args::BackendArg,
    /// Directory for the run log (SCENE-probe-PK.mcap).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

#[derive(Serialize)]
struct ProbeJson {
    point: ControlPointId,
    direction: [f64; 2],
    measured_stiffness: f64,
    analytic_stiffness: Option<f64>,
    relative_error: Option<f64>,
    beyond_resolution: bool,
    torque_saturated: bool,
    samples: Vec<[f64; 2]>,
}

pub fn run(a: &ProbeArgs) -> Result<()> {
    let (scene, q) = a.config.load()?;
    let count = scene.mechanism.control_points.len();
    if scene.mechanism.control_point(a.point).is_none() {
        bail!(
            "--point {} does not exist: the control points are 1..={count}",
            a.point.number()
        );
    }
    let d = args::number_list("--dir", &a.dir)?;
    if d.len() != 2 || (d[0] == 0.0 && d[1] == 0.0) {
        bail!("--dir takes a non-zero direction NX,NY");
    }
    let sinks = a.rerun.open()?;
    let direction = Point::new(d[0], d[1]);
    let mut rig: Option<Box<dyn RigPort>> = match &a.backend.backend {
        args::Backend::Sim => None,
        args::Backend::Model => Some(Box::new(ModelRig::new(
            scene.mechanism.clone(),
            scene.drive,
            &q,
            1.0 / scene.control_rate,
        )?)),
        args::Backend::Rig(address) => Some(Box::new(args::connect_rig(
            &scene,
            address,
            &["robot0"],
            a.backend.missed_reply_budget,
        )?)),
    };
    let name = format!("{}-probe-{}", scene.name, a.point);
    let settings = ProbeSettings::default();
    let ran = with_recorders(
        &name,
        &scene.mechanism,
        a.out.as_deref(),
        sinks.as_ref(),
        |rec| match rig.as_mut() {
            None => simulate_probe(&scene, &scene.drive, &q, a.point, direction, &settings, rec),
            // The same probe on another rig: it needs the rig's force gauge.
            Some(r) => {
                let req = ProbeRequest {
                    mechanism: &scene.mechanism,
                    q: &q,
                    robot: 0,
                    point: a.point,
                    direction,
                };
                Ok(run_probe(&scene, &req, &settings, r.as_mut(), rec)?)
            }
        },
    );
    if let Some(r) = rig.as_mut() {
        let _ = r.shutdown();
    }
    let (m, stream_error) = ran?;
    let out = ProbeJson {
        point: a.point,
        direction: [m.direction.x, m.direction.y],
        measured_stiffness: m.measured_stiffness,
        analytic_stiffness: m.analytic_stiffness,
        relative_error: m.relative_error(),
        beyond_resolution: m.beyond_resolution,
        torque_saturated: m.torque_saturated,
        samples: m.samples.iter().map(|&(d, f)| [d, f]).collect(),
    };
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        print_text(a, &m);
    }
    match stream_error {
        // The measurement is printed first: a failed stream loses none of it.
        Some(e) => Err(anyhow::Error::new(e).context("streaming to --rerun")),
        None => Ok(()),
    }
}

fn print_text(a: &ProbeArgs, m: &ProbeMeasurement) {
    let measured = if m.beyond_resolution {
        format!(
            "at least {:.0} N/m (stiffer than the gauge resolves)",
            m.measured_stiffness
        )
    } else {
        format!("{:.2} N/m", m.measured_stiffness)
    };
    println!(
        "{} along ({:.3}, {:.3}): measured {measured}",
        a.point, m.direction.x, m.direction.y
    );
    match m.analytic_stiffness {
        Some(s) => println!("analytic probe stiffness: {s:.2} N/m"),
        None => println!("analytic probe stiffness: rigid along this direction"),
    }
    if let Some(e) = m.relative_error() {
        println!("relative error: {:.3} %", 100.0 * e);
    }
    if m.torque_saturated {
        println!("warning: a servo reached its torque limit while the gauge pushed; the actuators gave way and the reading is not that of the locked mechanism");
    }
    println!("{:>16} {:>12}", "stage [mm]", "force [N]");
    for (d, f) in &m.samples {
        println!("{:>16.5} {:>12.5}", d * 1e3, f);
    }
}
