//! `flexloop regress`: every scene with an [expect] section, in parallel, against its
//! expectations.

use anyhow::Result;
use clap::Args;
use flexloop_regress::{discover, run_suite, study, SceneOutcome};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RegressArgs {
    /// Directory of scene files.
    #[arg(default_value = "scenes")]
    dir: PathBuf,
    /// Directory for summary.json and each run's JSON and CSV.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Scenes run at once (default: the machine's cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Each scene is one recording.
    #[command(flatten)]
    rerun: super::args::Rerun,
    /// Also run the disturbance study (every scene under tangential, normal and oblique pulls
    /// and off-centre) and the size study (every scene's object at 0.5-2 spring-link lengths):
    /// their tables are printed and, with --out, head report.html (study.json, sizes.json).
    #[arg(long)]
    study: bool,
}

/// Returns whether every scene passed.
pub fn run(a: &RegressArgs) -> Result<bool> {
    let files = discover(&a.dir)?;
    let sinks = a.rerun.open()?;
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let terminal = std::io::stderr().is_terminal();
    let bar = ProgressBar::new(files.len() as u64);
    if terminal {
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}").expect("a valid template"),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let progress = |o: &SceneOutcome| {
        if terminal {
            bar.set_message(o.scene.clone());
            bar.inc(1);
        } else {
            eprintln!("{}: {}", o.scene, if o.pass { "pass" } else { "FAIL" });
        }
    };
    let summary = run_suite(&files, a.out.as_deref(), jobs, sinks.as_ref(), &progress)?;
    bar.finish_and_clear();
    println!(
        "{:<22} {:<16} {:>16} {:>12} {:>5}",
        "scene", "metric", "expected", "got", "pass"
    );
    for s in &summary.scenes {
        if let Some(e) = &s.error {
            println!(
                "{:<22} {:<16} {:>16} {:>12} {:>5}",
                s.scene, "error", "-", "-", "no"
            );
            println!("  {e}");
            continue;
        }
        if let Some(e) = &s.stream_error {
            println!("  {}: streaming to --rerun failed: {e}", s.scene);
        }
        for c in &s.checks {
            println!(
                "{:<22} {:<16} {:>16} {:>12} {:>5}",
                s.scene,
                c.metric,
                c.expected,
                c.got,
                if c.pass { "yes" } else { "no" }
            );
        }
    }
    let passed = summary.scenes.iter().filter(|s| s.pass).count();
    println!("{passed} of {} scenes pass", summary.scenes.len());
    if a.study {
        let studies = study::Studies::run(&files, jobs);
        for (rows, orderings) in [
            (&studies.disturbances, &studies.disturbance_orderings),
            (&studies.sizes, &studies.size_orderings),
        ] {
            println!();
            println!(
                "{:<9} {:<44} {:<28} {:>7} {:>6} {:>7}",
                "object", "disturbance", "margins (N)", "better", "paper", "agrees"
            );
            for o in orderings.iter() {
                let margins: Vec<String> = o
                    .margins
                    .iter()
                    .map(|(d, m)| format!("({d}) {m:.3}"))
                    .collect();
                println!(
                    "{:<9} {:<44} {:<28} {:>7} {:>6} {:>7}",
                    o.object,
                    o.disturbance,
                    margins.join(" "),
                    format!("({})", o.better.map_or("tie", |d| d.name())),
                    format!("({})", o.paper),
                    if o.agrees() { "yes" } else { "no" }
                );
            }
            for r in rows.iter().filter(|r| r.error.is_some()) {
                println!(
                    "  {} / {}: {}",
                    r.scene,
                    r.disturbance,
                    r.error.as_deref().unwrap_or("")
                );
            }
        }
        if let Some(dir) = &a.out {
            studies.write(dir, &summary)?;
        }
    }
    // The suite's results stand (printed and written); a recording asked for and not made is
    // still an error.
    let unstreamed: Vec<&str> = summary
        .scenes
        .iter()
        .filter(|s| s.stream_error.is_some())
        .map(|s| s.scene.as_str())
        .collect();
    if !unstreamed.is_empty() {
        anyhow::bail!(
            "streaming to --rerun failed for {} (see above)",
            unstreamed.join(", ")
        );
    }
    Ok(summary.all_pass())
}
