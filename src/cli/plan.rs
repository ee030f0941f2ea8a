//! `flexloop plan`: actuator angles for a stiffness distribution with a held main point.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use flexloop_control::{PlanReport, PlanRequest, Planner, StiffnessTarget};
use flexloop_model::mechanism::{ControlPointId, Point};
use nalgebra::{Matrix2, Vector2};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// Use a distribution of the scene's [control] section by name (instead of --main/--at/--target).
    #[arg(long, conflicts_with_all = ["main", "at", "target"])]
    distribution: Option<String>,
    /// Main control point, counted from 1.
    #[arg(long, requires = "at")]
    main: Option<ControlPointId>,
    /// Where the main point is held: X,Y in m.
    #[arg(long, allow_hyphen_values = true)]
    at: Option<String>,
    /// A stiffness target (repeatable): `K:y=S`, `K:x=S`, `K:n=NX,NY=S` (probe stiffness S N/m
    /// along +y, +x or a direction at control point K) or `K:K=KXX,KXY,KYY` (a full matrix);
    /// append `@W` for a weight (default 1).
    #[arg(long, allow_hyphen_values = true)]
    target: Vec<String>,
    /// Relative tolerance for a target to count as met (default: the scene's, 0.1).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: &PlanArgs) -> Result<()> {
    let scene = args::load_scene(&a.scene)?;
    let mut req = match &a.distribution {
        Some(name) => scene
            .distributions
            .iter()
            .find(|d| &d.name == name)
            .map(|d| d.request.clone())
            .with_context(|| {
                let names: Vec<&str> = scene
                    .distributions
                    .iter()
                    .map(|d| d.name.as_str())
                    .collect();
                format!(
                    "scene `{}` has no distribution `{name}` (it has: {})",
                    scene.name,
                    names.join(", ")
                )
            })?,
        None => {
            let Some(main) = a.main else {
                bail!("give --distribution NAME, or --main K --at X,Y and at least one --target");
            };
            let at = args::number_list("--at", a.at.as_deref().unwrap_or(""))?;
            if at.len() != 2 {
                bail!("--at takes X,Y in m, got {} numbers", at.len());
            }
            let targets = a
                .target
                .iter()
                .map(|t| parse_target(t))
                .collect::<Result<Vec<_>>>()?;
            PlanRequest {
                main_point: main,
                main_target: Point::new(at[0], at[1]),
                targets,
                tolerance: scene.tolerance,
            }
        }
    };
    if let Some(t) = a.tolerance {
        req.tolerance = t;
    }
    let plan = Planner::new(&scene.mechanism, scene.planner_limits).plan(&req)?;
    let report = PlanReport::new(&req, &plan);
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

/// Parses `K:y=S`, `K:x=S`, `K:n=NX,NY=S` or `K:K=KXX,KXY,KYY`, each with an optional `@W`.
fn parse_target(text: &str) -> Result<StiffnessTarget> {
    let usage =
        "write K:y=S, K:x=S, K:n=NX,NY=S or K:K=KXX,KXY,KYY, optionally followed by @WEIGHT";
    let (body, weight) = match text.split_once('@') {
        Some((b, w)) => (
            b,
            w.trim()
                .parse::<f64>()
                .with_context(|| format!("--target {text}: weight `{w}` is not a number"))?,
        ),
        None => (text, 1.0),
    };
    let (k, rest) = body
        .split_once(':')
        .with_context(|| format!("--target {text}: {usage}"))?;
    let point: ControlPointId = k.parse().with_context(|| format!("--target {text}"))?;
    let (kind, value) = rest
        .split_once('=')
        .with_context(|| format!("--target {text}: {usage}"))?;
    let probe = |direction: Vector2<f64>, s: &str| -> Result<StiffnessTarget> {
        let stiffness: f64 = s
            .trim()
            .parse()
            .with_context(|| format!("--target {text}: stiffness `{s}` is not a number"))?;
        if direction.norm() == 0.0 || !direction.norm().is_finite() {
            bail!("--target {text}: the direction must be non-zero");
        }
        Ok(StiffnessTarget::Probe {
            point,
            direction: direction.normalize(),
            stiffness,
            weight,
        })
    };
    match kind.trim() {
        "y" => probe(Vector2::y(), value),
        "x" => probe(Vector2::x(), value),
        "n" => {
            let (dir, s) = value
                .rsplit_once('=')
                .with_context(|| format!("--target {text}: {usage}"))?;
            let d = args::number_list("--target direction", dir)?;
            if d.len() != 2 {
                bail!("--target {text}: the direction takes NX,NY");
            }
            probe(Vector2::new(d[0], d[1]), s)
        }
        "K" => {
            let m = args::number_list("--target matrix", value)?;
            if m.len() != 3 {
                bail!("--target {text}: a matrix target takes KXX,KXY,KYY");
            }
            Ok(StiffnessTarget::Matrix {
                point,
                stiffness: Matrix2::new(m[0], m[1], m[1], m[2]),
                weight,
            })
        }
        other => bail!("--target {text}: unknown kind `{other}`; {usage}"),
    }
}
