//! `flexloop stiffness`: equilibrium and control-point stiffness for given actuator angles.

use super::args;
use anyhow::Result;
use clap::{Args, ValueEnum};
use flexloop_model::statics::StiffnessReport;
use flexloop_model::statics::{self, SolveOptions, Start, StiffnessMethod};

#[derive(Debug, Args)]
pub struct StiffnessArgs {
    #[command(flatten)]
    config: args::Configuration,
    /// Stiffness formula: the exact one, or the paper's Eq. 12 (drops the internal force).
    #[arg(long, value_enum, default_value_t = Method::Exact)]
    method: Method,
    /// Equilibrium solver.
    #[arg(long, value_enum, default_value_t = Solver::Newton)]
    solver: Solver,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Method {
    Exact,
    PaperEq12,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Solver {
    Newton,
    GradientProjection,
}

pub fn run(a: &StiffnessArgs) -> Result<()> {
    let (scene, q) = a.config.load()?;
    let mech = &scene.mechanism;
    let options = match a.solver {
        Solver::Newton => SolveOptions::default(),
        Solver::GradientProjection => SolveOptions::gradient_projection(),
    };
    let method = match a.method {
        Method::Exact => StiffnessMethod::Exact,
        Method::PaperEq12 => StiffnessMethod::PaperEq12,
    };
    let eq = statics::solve(mech, &q, Start::Scratch, &[], &options)?;
    let report = StiffnessReport::new(mech, &eq, method)?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
