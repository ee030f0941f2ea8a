//! `flexloop regress`: every scene with an [expect] section, in parallel, against its
//! expectations.

use anyhow::{Context, Result};
use clap::Args;
use flexloop_log::results::{load_average, write_results};
use flexloop_regress::{discover, run_suite, study, tables, SceneOutcome};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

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
    /// Write the suite's tables (and, with --study, the studies') as results documents into
    /// DIR: DIR/regress.md and DIR/studies.md, headed by the machine and the date
    /// (`--results docs/results` renews the project's).
    #[arg(long, value_name = "DIR")]
    results: Option<PathBuf>,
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
    let started = Instant::now();
    let summary = run_suite(&files, a.out.as_deref(), jobs, sinks.as_ref(), &progress)?;
    let elapsed = started.elapsed();
    bar.finish_and_clear();
    print!("{}", tables::suite_text(&summary));
    if let Some(dir) = &a.results {
        let body = tables::suite_markdown(&summary, elapsed, jobs, load_average());
        write_results(dir, "regress", "The grasp suite", "flexloop regress", &body)
            .context("writing the suite's results document")?;
    }
    if a.study {
        let study_started = Instant::now();
        let studies = study::Studies::run(&files, jobs);
        let study_elapsed = study_started.elapsed();
        let parts = [
            (
                "The disturbance study",
                &studies.disturbances,
                &studies.disturbance_orderings,
            ),
            ("The size study", &studies.sizes, &studies.size_orderings),
        ];
        for (_, rows, orderings) in parts {
            println!();
            print!("{}", tables::study_text(rows, orderings));
        }
        if let Some(dir) = &a.out {
            studies.write(dir, &summary)?;
        }
        if let Some(dir) = &a.results {
            let mut body: String = parts
                .iter()
                .map(|(title, rows, orderings)| tables::study_markdown(title, rows, orderings))
                .collect();
            body.push_str(&tables::run_time_markdown(
                study_elapsed,
                jobs,
                load_average(),
            ));
            write_results(
                dir,
                "studies",
                "The studies",
                "flexloop regress --study",
                &body,
            )
            .context("writing the studies' results document")?;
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
