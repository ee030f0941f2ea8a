//! `flexloop study STUDY.toml`: a study (atlas, design, robustness), whole or one shard of it;
//! `flexloop study merge DIR…`: the shards' report.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use flexloop_study::{self as study, Shard, ShardFromEnv, StudyFile};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    merge: Option<StudyCommand>,
    /// Study file (TOML; scenes/studies/ has one of each kind).
    study: Option<PathBuf>,
    /// Where the shard file and the report go (default: out/NAME, NAME the study's).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run shard K of N only (K from 0), the runs whose index is K modulo N; without it the
    /// shard is read from a Slurm array (SLURM_ARRAY_TASK_ID less SLURM_ARRAY_TASK_MIN, of
    /// SLURM_ARRAY_TASK_COUNT) or a Kubernetes Indexed Job (JOB_COMPLETION_INDEX, with --shards).
    #[arg(long, conflicts_with = "shards")]
    shard: Option<Shard>,
    /// The shard count, where the environment gives only the index (a Kubernetes Indexed Job's
    /// completions).
    #[arg(long)]
    shards: Option<usize>,
    /// Runs at once within the shard (default: SLURM_CPUS_PER_TASK, else the machine's CPUs).
    #[arg(long)]
    jobs: Option<usize>,
}

#[derive(Debug, Subcommand)]
enum StudyCommand {
    /// Merge the shard files in DIR… into the study's report (every shard once, one study).
    Merge(MergeArgs),
}

#[derive(Debug, Args)]
struct MergeArgs {
    /// Folders holding the shard files (NAME-shard-K-of-N.jsonl).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// The study file (default: the one the shards name in their header).
    #[arg(long)]
    study: Option<PathBuf>,
    /// Where the report goes (default: the first folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: &StudyArgs) -> Result<()> {
    if let Some(StudyCommand::Merge(m)) = &a.merge {
        return merge(m);
    }
    let Some(path) = &a.study else {
        bail!("give a study file (flexloop study STUDY.toml) or `flexloop study merge DIR…`");
    };
    let started = Instant::now();
    let (file, kind) = study::load(path)?;
    let shard = match a.shard {
        Some(s) => s,
        None => ShardFromEnv::read(|v| std::env::var(v).ok(), a.shards)?.shard(),
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("out").join(&file.name));
    let jobs = jobs(a.jobs)?;
    let bar = progress_bar();
    let outcome = study::run_shard(&file, kind.as_ref(), shard, &out, jobs, &|done, all| {
        bar.set_length(all as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    println!(
        "{} study `{}`: shard {}/{} ({} runs, {} kept from an earlier attempt) in {:.1} s on {jobs} threads: {}",
        file.kind.name(),
        file.name,
        shard.index,
        shard.count,
        outcome.runs,
        outcome.resumed,
        started.elapsed().as_secs_f64(),
        outcome.path.display()
    );
    if shard.count == 1 {
        let rows = study::read_shard(&outcome.path)?
            .rows
            .into_values()
            .collect::<Vec<_>>();
        report(&file, kind.as_ref(), &rows, 1, &out)?;
    } else {
        println!(
            "merge the {} shards with: flexloop study merge {}",
            shard.count,
            out.display()
        );
    }
    Ok(())
}

fn merge(m: &MergeArgs) -> Result<()> {
    let (header, rows) = study::merge(&m.dirs)?;
    let path = m.study.clone().unwrap_or(header.study_file.clone());
    let (file, kind) = study::load(&path).with_context(|| {
        format!(
            "the shards' study file {} (give --study FILE)",
            path.display()
        )
    })?;
    if file.hash() != header.study_hash {
        bail!(
            "{} is not the study the shards ran (its hash differs: the study or its scene changed since): give the study file they ran with --study, or run the shards again",
            path.display()
        );
    }
    let out = m.out.clone().unwrap_or_else(|| m.dirs[0].clone());
    report(&file, kind.as_ref(), &rows, header.shards, &out)
}

/// Writes the report of `rows` (every run's, in index order, from `shards` shards) into `out`.
fn report(
    file: &StudyFile,
    kind: &dyn study::Study,
    rows: &[study::Row],
    shards: usize,
    out: &Path,
) -> Result<()> {
    if rows.len() != kind.runs() {
        bail!(
            "the shards hold {} runs, the study {}",
            rows.len(),
            kind.runs()
        );
    }
    let r = kind.report(rows)?;
    let files = study::write_report(out, file, &r)?;
    println!("{}: {} runs from {shards} shard(s)", r.title, rows.len());
    for f in files.files {
        println!("  {}", f.display());
    }
    Ok(())
}

fn jobs(given: Option<usize>) -> Result<usize> {
    if let Some(j) = given {
        return Ok(j.max(1));
    }
    if let Ok(v) = std::env::var("SLURM_CPUS_PER_TASK") {
        return v
            .trim()
            .parse::<usize>()
            .map(|j| j.max(1))
            .with_context(|| format!("SLURM_CPUS_PER_TASK={v} is not a whole number"));
    }
    Ok(std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    if std::io::stderr().is_terminal() {
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} runs, {eta} left")
                .expect("a valid template"),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}
