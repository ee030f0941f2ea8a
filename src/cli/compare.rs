//! `flexloop replay` and `flexloop compare`: a log's commands played back in simulation, and two
//! runs' signals side by side.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use flexloop::record::compare::{compare, read_bag, signals, Comparison};
use flexloop::record::{read_log, RunLog};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run log (.mcap) whose commands to play back.
    log: PathBuf,
    /// The scene to simulate (the one the log was run with).
    #[arg(long)]
    scene: PathBuf,
    /// Directory for the replay's run log (NAME-replay.mcap).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn replay(a: &ReplayArgs) -> Result<()> {
    let scene = args::load_scene(&a.scene)?;
    let log = read_log(&a.log)?;
    if let Some(reason) = &log.truncated {
        eprintln!(
            "warning: {} was cut off ({reason}); replaying its {} whole ticks",
            a.log.display(),
            log.commands.len().min(log.rig_state.len())
        );
    }
    let name = format!("{}-replay", scene.name);
    let run = flexloop::regress::replay_log(&log, &scene, a.out.as_deref(), &name)?;
    println!(
        "replayed {} ticks of {} in {} ({:.3} s simulated){}",
        run.ticks,
        a.log.display(),
        scene.name,
        run.time_s,
        a.out.as_ref().map_or(String::new(), |d| format!(
            "; log {}",
            d.join(format!("{name}.mcap")).display()
        ))
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The first run log, the reference.
    a: PathBuf,
    /// The second: a run log or a ROS 2 bag with sensor_msgs/msg/JointState.
    b: PathBuf,
    /// For a bag: the scene whose joints its names map to.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// For a bag: BAG_NAME=SCENE_NAME,.. (names that are already the scene's need none).
    #[arg(long, default_value = "")]
    map: String,
    /// The largest time offset looked for, s.
    #[arg(long, default_value_t = 2.0)]
    max_lag: f64,
    /// Fail (exit 1) when a signal's RMS difference exceeds VALUE: SIGNAL=VALUE, SIGNAL a name
    /// or a group (`position`, `effort`, `point`, ..); repeatable.
    #[arg(long = "max", value_name = "SIGNAL=VALUE")]
    max: Vec<String>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Reads a flexloop run log, or a ROS 2 bag when it is not one.
fn load(path: &Path, scene: Option<&PathBuf>, map: &BTreeMap<String, String>) -> Result<RunLog> {
    match read_log(path) {
        Ok(l) => Ok(l),
        Err(flexloop::record::LogReadError::NoMetadata { .. }) => {
            let scene = scene.with_context(|| {
                format!(
                    "{} is not a flexloop run log; to read it as a ROS 2 bag give --scene (and --map)",
                    path.display()
                )
            })?;
            let scene = args::load_scene(scene)?;
            let names: Vec<String> = match &scene.grasp {
                Some(_) => vec!["lower".into(), "upper".into()],
                None => scene.robots.iter().map(|r| r.name.clone()).collect(),
            };
            let joints: Vec<String> =
                flexloop::rig::joints_of(&scene.mechanism, &scene.drive, &names)
                    .into_iter()
                    .map(|j| j.name)
                    .collect();
            Ok(read_bag(path, map, &joints)?)
        }
        Err(e) => Err(e.into()),
    }
}

/// Whether a limit of `--max` names this signal.
fn limit_for<'a>(limits: &'a [(String, f64)], signal: &str) -> Option<&'a (String, f64)> {
    limits
        .iter()
        .find(|(name, _)| signal == name || signal.starts_with(&format!("{name}/")))
}

pub fn compare_logs(a: &CompareArgs) -> Result<bool> {
    let mut map = BTreeMap::new();
    for pair in a.map.split(',').filter(|s| !s.is_empty()) {
        let (from, to) = pair
            .split_once('=')
            .with_context(|| format!("--map {pair}: write BAG_NAME=SCENE_NAME"))?;
        map.insert(from.to_string(), to.to_string());
    }
    let mut limits = Vec::new();
    for m in &a.max {
        let (name, v) = m
            .split_once('=')
            .with_context(|| format!("--max {m}: write SIGNAL=VALUE"))?;
        let v: f64 = v
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .with_context(|| format!("--max {m}: `{v}` is not a non-negative number"))?;
        limits.push((name.to_string(), v));
    }
    if !(a.max_lag.is_finite() && a.max_lag >= 0.0) {
        bail!("--max-lag {} must be at least 0 s", a.max_lag);
    }
    let la = load(&a.a, a.scene.as_ref(), &map)?;
    let lb = load(&a.b, a.scene.as_ref(), &map)?;
    for l in [&la, &lb] {
        if let Some(reason) = &l.truncated {
            eprintln!(
                "warning: {} was cut off ({reason}); compared over the common span",
                l.path.display()
            );
        }
    }
    let cmp: Comparison = compare(
        &a.a.display().to_string(),
        &signals(&la),
        &a.b.display().to_string(),
        &signals(&lb),
        a.max_lag,
    )?;
    let exceeded: Vec<String> = cmp
        .signals
        .iter()
        .filter_map(|s| {
            limit_for(&limits, &s.signal)
                .filter(|(_, v)| s.rms > *v)
                .map(|(_, v)| format!("{} RMS {:.3e} > {v:.3e}", s.signal, s.rms))
        })
        .collect();
    if a.json {
        println!(
            "{}",
            serde_json::json!({"comparison": cmp, "exceeded": exceeded})
        );
    } else {
        println!(
            "lag {:.4} s (B later than A; aligned on {}), compared over {:.3}..{:.3} s of A",
            cmp.lag_s, cmp.aligned_on, cmp.span_s[0], cmp.span_s[1]
        );
        println!(
            "{:<28} {:>12} {:>12} {:>8}",
            "signal", "rms", "max", "samples"
        );
        for s in &cmp.signals {
            println!(
                "{:<28} {:>12.4e} {:>12.4e} {:>8}",
                s.signal, s.rms, s.max, s.samples
            );
        }
        for (which, only) in [("A", &cmp.only_in_a), ("B", &cmp.only_in_b)] {
            if !only.is_empty() {
                println!("only in {which}: {}", only.join(", "));
            }
        }
        for e in &exceeded {
            println!("exceeds --max: {e}");
        }
    }
    Ok(exceeded.is_empty())
}
