//! `flexloop stiffness`: equilibrium and control-point stiffness for given actuator angles.

use super::args;
use anyhow::Result;
use clap::{Args, ValueEnum};
use flexloop::statics::StiffnessReport;
use flexloop::statics::{self, SolveOptions, Start, StiffnessMethod};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct StiffnessArgs {
    /// Scene file (TOML).
    #[arg(long)]
    scene: PathBuf,
    /// Actuator angles, left chain first: QL1,QL2,..,QR1,QR2,.. (rad; degrees with --deg).
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Read --q in degrees.
    #[arg(long)]
    deg: bool,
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
    let scene = args::load_scene(&a.scene)?;
    let q = args::actuator_angles(&scene, &a.q, a.deg)?;
    let mech = &scene.mechanism;
    mech.check_joint_limits(&q)
        .map_err(statics::StaticsError::from)?;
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
