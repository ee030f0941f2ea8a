//! Argument parsing shared by the subcommands.

use super::{EXIT_FAILURE, EXIT_INVALID_INPUT};
use anyhow::{bail, Context, Result};
use flexloop::control::PlanError;
use flexloop::scene::{self, Scene};
use flexloop::statics::StaticsError;
use std::path::{Path, PathBuf};

/// A scene and the actuator angles to hold, as `stiffness` and `probe` take them.
#[derive(Debug, clap::Args)]
pub struct Configuration {
    /// Scene file (TOML).
    #[arg(long)]
    pub scene: PathBuf,
    /// Actuator angles, left chain first: QL1,QL2,..,QR1,QR2,.. (rad; degrees with --deg).
    #[arg(long, allow_hyphen_values = true)]
    pub q: String,
    /// Read --q in degrees.
    #[arg(long)]
    pub deg: bool,
}

impl Configuration {
    /// Loads the scene and the angles, refusing angles outside the joint limits.
    pub fn load(&self) -> Result<(Scene, Vec<f64>)> {
        let scene = load_scene(&self.scene)?;
        let q = actuator_angles(&scene, &self.q, self.deg)?;
        scene
            .mechanism
            .check_joint_limits(&q)
            .map_err(StaticsError::from)?;
        Ok((scene, q))
    }
}

/// Where to stream runs, as `run`, `regress` and `probe` take it.
#[derive(Debug, clap::Args)]
pub struct Rerun {
    /// Stream to the Rerun viewer: `spawn`, `connect`, `connect=URL` or `save=FILE.rrd`; repeat
    /// it to stream to several at once (e.g. watch live and save).
    #[arg(long = "rerun", value_name = "TARGET")]
    pub targets: Vec<flexloop::viz::RerunTarget>,
}

impl Rerun {
    /// Opens the targets, if any were given.
    pub fn open(&self) -> Result<Option<flexloop::viz::RerunSinks>> {
        if self.targets.is_empty() {
            return Ok(None);
        }
        Ok(Some(
            flexloop::viz::RerunSinks::open(&self.targets).context("opening --rerun")?,
        ))
    }
}

/// Parses a comma-separated list of numbers, naming the flag and the bad entry on error.
pub fn number_list(flag: &str, text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            let s = s.trim();
            let v: f64 = s.parse().with_context(|| {
                format!(
                    "{flag}: entry {} `{s}` is not a number; give comma-separated numbers",
                    i + 1
                )
            })?;
            if !v.is_finite() {
                bail!("{flag}: entry {} `{s}` is not finite", i + 1);
            }
            Ok(v)
        })
        .collect()
}

/// Reads the actuator angles from `--q`, converting degrees when asked.
pub fn actuator_angles(scene: &Scene, text: &str, degrees: bool) -> Result<Vec<f64>> {
    let mut q = number_list("--q", text)?;
    let expected = scene.mechanism.actuated_joint_count();
    if q.len() != expected {
        bail!(
            "--q has {} angles but scene `{}` has {expected} actuated joints ({}); list them left chain first",
            q.len(),
            scene.name,
            scene.mechanism.actuated_joint_names().join(", ")
        );
    }
    if degrees {
        q.iter_mut().for_each(|v| *v = v.to_radians());
    }
    Ok(q)
}

/// Loads a scene; its error already names file, line and column.
pub fn load_scene(path: &Path) -> Result<Scene> {
    Ok(scene::load(path)?)
}

/// Maps an error to the exit status: solver failures on valid input are 1, the rest 2.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    match e.downcast_ref::<StaticsError>() {
        Some(StaticsError::NotConverged { .. }) => EXIT_FAILURE,
        _ if matches!(
            e.downcast_ref::<PlanError>(),
            Some(PlanError::Statics(StaticsError::NotConverged { .. }))
        ) =>
        {
            EXIT_FAILURE
        }
        _ => EXIT_INVALID_INPUT,
    }
}
