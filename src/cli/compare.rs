//! `flexloop replay` and `flexloop compare`: a log's commands played back in simulation, and two
//! runs' signals side by side.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use flexloop_log::compare::{compare, probe_stiffness, read_bag, signals, Comparison};
use flexloop_log::{read_log, RunLog};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The scene to simulate (the one the log was run with).
    scene: PathBuf,
    /// The run log (.mcap) whose commands to play back.
    log: PathBuf,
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
    let run = flexloop_run::replay_log(&log, &scene, a.out.as_deref(), &name)?;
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
    /// Directory for plots of both runs and their difference (SVG, per joint signal) and an
    /// HTML page of them.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Show both runs in one Rerun recording, B overlaid on A.
    #[command(flatten)]
    rerun: args::Rerun,
}

/// Reads a flexloop run log, or a ROS 2 bag when it is not one.
fn load(path: &Path, scene: Option<&PathBuf>, map: &BTreeMap<String, String>) -> Result<RunLog> {
    match read_log(path) {
        Ok(l) => Ok(l),
        Err(flexloop_log::LogReadError::NoMetadata { .. }) => {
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
                flexloop_rig::joints_of(&scene.mechanism, &scene.drive, &names)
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
    let (sa, sb) = (signals(&la), signals(&lb));
    let cmp: Comparison = compare(
        &a.a.display().to_string(),
        &sa,
        &a.b.display().to_string(),
        &sb,
        a.max_lag,
    )?;
    if let Some(dir) = &a.out {
        write_plots(dir, &a.a, &a.b, &sa, &sb, &cmp)?;
    }
    if let Some(sinks) = a.rerun.open()? {
        stream_comparison(&sinks, &sa, &sb, cmp.lag_s)?;
    }
    let exceeded: Vec<String> = cmp
        .signals
        .iter()
        .filter_map(|s| {
            limit_for(&limits, &s.signal)
                .filter(|(_, v)| s.rms > *v)
                .map(|(_, v)| format!("{} RMS {:.3e} > {v:.3e}", s.signal, s.rms))
        })
        .collect();
    let probe = probe_stiffness(&la, &lb);
    if a.json {
        println!(
            "{}",
            serde_json::json!({"comparison": cmp, "exceeded": exceeded, "probe_stiffness": probe})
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
        // Probe runs: the stiffness each log measured at its point.
        if let Some(p) = &probe {
            println!("{p}");
        }
        for e in &exceeded {
            println!("exceeds --max: {e}");
        }
    }
    Ok(exceeded.is_empty())
}

/// Both runs' signals, aligned by the measured lag, as one Rerun recording `comparison`.
#[cfg(feature = "rerun")]
fn stream_comparison(
    sinks: &flexloop_run::RerunSinks,
    a: &BTreeMap<String, flexloop_log::compare::Trace>,
    b: &BTreeMap<String, flexloop_log::compare::Trace>,
    lag_s: f64,
) -> Result<()> {
    sinks
        .recording("comparison")?
        .log_comparison(a, b, lag_s)
        .context("streaming to --rerun")
}

/// Without the `rerun` feature no sink can be opened, so this is never called.
#[cfg(not(feature = "rerun"))]
fn stream_comparison(
    sinks: &flexloop_run::RerunSinks,
    _: &BTreeMap<String, flexloop_log::compare::Trace>,
    _: &BTreeMap<String, flexloop_log::compare::Trace>,
    _: f64,
) -> Result<()> {
    match *sinks {}
}

/// Plots of both runs and their difference for every joint signal (SVG), with an HTML page.
fn write_plots(
    dir: &Path,
    a_path: &Path,
    b_path: &Path,
    a: &BTreeMap<String, flexloop_log::compare::Trace>,
    b: &BTreeMap<String, flexloop_log::compare::Trace>,
    cmp: &Comparison,
) -> Result<()> {
    use flexloop_log::compare::value_at;
    use flexloop_viz::plot::line_plot_svg;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut html = format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>flexloop compare</title></head><body><h1>{} vs {}</h1><p>lag {:.4} s (B later than A, aligned on {}); common span {:.3}..{:.3} s of A</p><table><tr><th>signal</th><th>RMS</th><th>max</th></tr>",
        a_path.display(),
        b_path.display(),
        cmp.lag_s,
        cmp.aligned_on,
        cmp.span_s[0],
        cmp.span_s[1]
    );
    for s in &cmp.signals {
        html.push_str(&format!(
            "<tr><td>{}</td><td>{:.4e}</td><td>{:.4e}</td></tr>",
            s.signal, s.rms, s.max
        ));
    }
    html.push_str("</table>");
    for s in cmp
        .signals
        .iter()
        .filter(|s| s.signal.starts_with("position/") || s.signal.starts_with("effort/"))
    {
        let (x, y) = (&a[&s.signal], &b[&s.signal]);
        let in_span = |t: f64| t >= cmp.span_s[0] && t <= cmp.span_s[1];
        let pa: Vec<(f64, f64)> = x
            .times
            .iter()
            .zip(&x.values)
            .filter(|(t, _)| in_span(**t))
            .map(|(&t, &v)| (t, v))
            .collect();
        let pb: Vec<(f64, f64)> = pa
            .iter()
            .filter_map(|&(t, _)| value_at(y, t + cmp.lag_s).map(|w| (t, w)))
            .collect();
        let diff: Vec<(f64, f64)> = pa
            .iter()
            .zip(&pb)
            .map(|(&(t, v), &(_, w))| (t, v - w))
            .collect();
        let unit = if s.signal.starts_with("effort/") {
            "N·m"
        } else {
            "rad"
        };
        let file = format!("{}.svg", s.signal.replace('/', "_"));
        let svg = line_plot_svg(
            &s.signal,
            "time of A [s]",
            unit,
            &[
                ("A", "#2850a0", pa),
                ("B", "#c83c28", pb),
                ("A − B", "#3c963c", diff),
            ],
        );
        std::fs::write(dir.join(&file), svg).with_context(|| format!("writing {file}"))?;
        html.push_str(&format!("<section><img src=\"{file}\"></section>"));
    }
    html.push_str("</body></html>\n");
    std::fs::write(dir.join("compare.html"), html).context("writing compare.html")?;
    Ok(())
}
