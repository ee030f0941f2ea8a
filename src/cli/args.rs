//! Argument parsing shared by the subcommands.

use super::{EXIT_FAILURE, EXIT_INVALID_INPUT};
use anyhow::{bail, Context, Result};
use flexloop_control::PlanError;
use flexloop_model::statics::StaticsError;
use flexloop_scene::{self as scene, Scene};
use std::path::{Path, PathBuf};

/// A scene and the actuator angles to hold, as `stiffness` and `probe` take them.
#[derive(Debug, clap::Args)]
pub struct Configuration {
    /// Scene file (TOML).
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
    #[cfg(feature = "rerun")]
    pub targets: Vec<flexloop_viz::RerunTarget>,
    /// Stream to the Rerun viewer (needs the `rerun` feature, which this build lacks).
    #[arg(long = "rerun", value_name = "TARGET")]
    #[cfg(not(feature = "rerun"))]
    pub targets: Vec<String>,
}

impl Rerun {
    /// Opens the targets, if any were given.
    #[cfg(feature = "rerun")]
    pub fn open(&self) -> Result<Option<flexloop_run::RerunSinks>> {
        if self.targets.is_empty() {
            return Ok(None);
        }
        Ok(Some(
            flexloop_viz::RerunSinks::open(&self.targets).context("opening --rerun")?,
        ))
    }

    /// Refuses any target: this build has no Rerun SDK.
    #[cfg(not(feature = "rerun"))]
    pub fn open(&self) -> Result<Option<flexloop_run::RerunSinks>> {
        match self.targets.first() {
            None => Ok(None),
            Some(t) => bail!("--rerun {t}: {}", missing_feature("rerun", "the Rerun SDK")),
        }
    }
}

/// What to say when a command needs a cargo feature the binary was built without.
#[cfg_attr(all(feature = "rerun", feature = "render"), allow(dead_code))]
pub fn missing_feature(feature: &str, what: &str) -> String {
    format!(
        "this flexloop was built without the `{feature}` feature ({what}); rebuild with `cargo build --release --features {feature}` (it is on by default)"
    )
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

/// What drives an experiment, as `run`, `probe` and `learn` take it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    /// The rapier simulation.
    Sim,
    /// The quasi-static model.
    Model,
    /// A real rig (or `flexloop rig emulate`) through the bridge.
    Rig(flexloop_rig::RigAddress),
}

impl std::str::FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "sim" => Ok(Backend::Sim),
            "model" => Ok(Backend::Model),
            _ => match s.strip_prefix("rig=") {
                Some(a) => Ok(Backend::Rig(a.parse()?)),
                None => Err(format!(
                    "`{s}`: use sim, model, rig=tcp://HOST:PORT or rig=serial:///dev/ttyX?baud=N"
                )),
            },
        }
    }
}

/// What the bridge says after a run on a rig: what the operating system granted its exchange
/// thread, the frames, and the missed replies with the lengths of their gaps.
pub fn report_link(rig: &flexloop_rig::RigBridge) {
    if let Some(grant) = rig.realtime() {
        eprintln!("exchange thread: {grant}");
    }
    let s = rig.stats();
    let gaps = if s.gaps.is_empty() {
        "none".to_string()
    } else {
        s.gaps
            .iter()
            .map(|(len, n)| format!("{n}x{len}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    eprintln!(
        "rig {}{}: {} frames sent, {} received, {} corrupt dropped, {} commands unanswered in their period, {} periods waited on a stale state; runs of missed replies (count x length): {gaps}",
        rig.address(),
        if rig.lockstep() { " (lockstep)" } else { "" },
        s.sent,
        s.received,
        s.corrupt,
        s.missed,
        s.stale_periods
    );
}

/// The backend flag.
#[derive(Debug, clap::Args)]
pub struct BackendArg {
    /// What drives the experiment: `sim`, `model`, `rig=tcp://HOST:PORT` or
    /// `rig=serial:///dev/ttyX?baud=N` (a real rig, or `flexloop rig emulate`).
    #[arg(long, default_value = "sim", value_name = "BACKEND")]
    pub backend: Backend,
    /// On a rig: commands the run may leave unanswered within their period before it ends
    /// (default: the scene's `[control] missed_reply_budget`, else 50).
    #[arg(long, value_name = "N")]
    pub missed_reply_budget: Option<u64>,
}

/// Connects the bridge to the rig at `address` for `robots` robots of the scene's mechanism;
/// Ctrl-C then emergency-stops the rig (it latches until re-armed).
pub fn connect_rig(
    scene: &Scene,
    address: &flexloop_rig::RigAddress,
    robots: &[&str],
    missed_reply_budget: Option<u64>,
) -> Result<flexloop_rig::RigBridge> {
    let names: Vec<String> = robots.iter().map(|s| s.to_string()).collect();
    let joints = flexloop_rig::joints_of(&scene.mechanism, &scene.drive, &names);
    let mut settings = flexloop_rig::BridgeSettings::for_drive(&scene.drive);
    if let Some(budget) = missed_reply_budget.or(scene.missed_reply_budget) {
        settings.missed_reply_budget = budget;
    }
    let bridge = flexloop_rig::RigBridge::connect(address, joints, &scene.drive, settings)?;
    let stop = bridge.stop_flag();
    // One handler per process; a second connection keeps the first's.
    let _ = ctrlc::set_handler(move || {
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        eprintln!("Ctrl-C: emergency stop sent; the rig stays stopped until re-armed");
    });
    Ok(bridge)
}
