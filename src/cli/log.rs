//! `flexloop log`: reading run logs (MCAP): a summary, or the channels as CSV.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use flexloop_log::meta::name_of;
use flexloop_log::{export_csv, read_log, RunLog};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct LogArgs {
    #[command(subcommand)]
    command: LogCommand,
}

#[derive(Debug, Subcommand)]
enum LogCommand {
    /// What a run log holds: its metadata, the messages per channel, whether it was cut off.
    Info {
        /// The run log (.mcap).
        log: PathBuf,
    },
    /// Writes the channels as CSV tables (joints.csv, control_points.csv, grasp.csv, probe.csv,
    /// events.csv) for pandas and spreadsheets.
    Export {
        /// The run log (.mcap).
        log: PathBuf,
        /// Directory for the CSV files.
        #[arg(long)]
        csv: PathBuf,
    },
}

fn warn_truncated(log: &RunLog) {
    if let Some(reason) = &log.truncated {
        eprintln!(
            "warning: {} ends early ({reason}): the run was cut off; read up to {:.3} s",
            log.path.display(),
            log.states.last().map_or(0.0, |s| s.log_time)
        );
    }
}

pub fn run(a: &LogArgs) -> Result<()> {
    match &a.command {
        LogCommand::Info { log } => {
            let l = read_log(log)?;
            warn_truncated(&l);
            if let Some(m) = &l.metadata {
                for (key, value) in [
                    ("scene_name", m.scene.name.clone()),
                    ("kind", name_of(&m.kind)),
                    ("backend", m.backend.to_string()),
                    ("clock", name_of(&m.clock)),
                    ("schema_version", m.schema_version.to_string()),
                    ("flexloop_version", m.flexloop_version.clone()),
                    ("control_period_s", m.control_period_s.to_string()),
                    ("scene_sha256", m.scene.sha256.clone()),
                ] {
                    println!("{key:<18} {value}");
                }
            }
            println!("{:<18} {}", "joints", l.joints.join(", "));
            let counts = [
                ("/joint_states", l.states.len()),
                ("/joint_commands", l.commands.len()),
                ("/rig_state", l.rig_state.len()),
                ("/control_points", l.control_points.len()),
                ("/snapshot", l.snapshots.len()),
                ("/grasp", l.grasp.len()),
                ("/probe", l.probe.len()),
                ("/events", l.events.len()),
                ("/outcome", usize::from(l.outcome.is_some())),
            ];
            for (topic, n) in counts {
                println!("{topic:<18} {n} messages");
            }
            Ok(())
        }
        LogCommand::Export { log, csv } => {
            let l = read_log(log)?;
            warn_truncated(&l);
            let files = export_csv(&l, csv)
                .with_context(|| format!("exporting {} as CSV", log.display()))?;
            for f in files {
                println!("{}", f.display());
            }
            Ok(())
        }
    }
}
