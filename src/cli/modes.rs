//! `flexloop modes`: the spring part's small-oscillation modes with the actuators held, from
//! the model and from the scene's simulation, side by side.

use super::args;
use anyhow::Result;
use clap::Args;
use flexloop_run::modes::{compare_modes, ModesReport, START_AMPLITUDE_RAD};

#[derive(Debug, Args)]
pub struct ModesArgs {
    #[command(flatten)]
    config: args::Configuration,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: &ModesArgs) -> Result<()> {
    let (scene, q) = a.config.load()?;
    let report = compare_modes(&scene, &q)?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report);
    }
    Ok(())
}

fn print_table(r: &ModesReport) {
    println!(
        "{:>4} {:>13} {:>14} {:>8} {:>6}  shapes (free elastic angles, 1 at the largest)",
        "mode", "analytic [Hz]", "simulated [Hz]", "error", "MAC"
    );
    for m in &r.modes {
        let (simulated, error) = m.simulated_hz.map_or(("-".into(), "-".into()), |f| {
            (
                format!("{f:.3}"),
                format!("{:+.2} %", 100.0 * (f / m.analytic_hz - 1.0)),
            )
        });
        let shape = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:+.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "{:>4} {:>13.3} {:>14} {:>8} {:>6.4}  model {}",
            m.mode,
            m.analytic_hz,
            simulated,
            error,
            m.mac,
            shape(&m.analytic_shape)
        );
        println!("{:>50}  sim   {}", "", shape(&m.simulated_shape));
    }
    println!(
        "simulated at a {:.3} ms step, each mode released from {} mrad along its model shape",
        1e3 * r.timestep_s,
        1e3 * START_AMPLITUDE_RAD
    );
}
