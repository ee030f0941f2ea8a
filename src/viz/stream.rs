//! Streaming runs to the Rerun viewer, live or to an `.rrd` recording (rerun SDK 0.36.3).
//!
//! Entity tree (timelines `step`, the simulation step, and `sim_time`, seconds):
//!
//! ```text
//! robots/{lower,upper,robot0,..}/actuator_chains   LineStrips2D: the two chains
//! robots/NAME/spring_part                          LineStrips2D: the spring links
//! robots/NAME/control_points                       Points2D, labelled P1..
//! robots/NAME/stiffness                            LineStrips2D: stiffness ellipses, labelled in N/m
//! robots/NAME/actuator_angles/{L1,..}              Scalars, rad
//! robots/NAME/spring_torques/{J1,..}               Scalars, N·m
//! objects/NAME                                     LineStrips2D: outlines (sponge: every cell)
//! grasp/pull_force                                 Scalars, N
//! grasp/slip                                       Scalars, m
//! grasp/contact_force/{lower,upper}                Scalars, N
//! ```

use super::frame::{
    Frame, CHAIN_COLOUR, ELLIPSE_COLOUR, OBJECT_COLOUR, POINT_COLOUR, SPRING_COLOUR,
};
use super::VizError;
use crate::mechanism::Point;
use crate::sim::grasp::SeriesRow;
use crate::sim::Simulation;
use re_sdk::{RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{LineStrips2D, Points2D, Scalars};
use re_sdk_types::components::Color;
use std::path::PathBuf;
use std::str::FromStr;

/// Where a run is streamed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// Spawn a viewer (the `rerun` binary on PATH) and stream to it.
    Spawn,
    /// Stream to a running viewer or server over gRPC (default URL if `None`).
    Connect(Option<String>),
    /// Save to an `.rrd` file.
    Save(PathBuf),
}

impl FromStr for RerunTarget {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spawn" => Ok(RerunTarget::Spawn),
            "connect" => Ok(RerunTarget::Connect(None)),
            _ => {
                if let Some(url) = s.strip_prefix("connect=") {
                    Ok(RerunTarget::Connect(Some(url.to_string())))
                } else if let Some(path) = s.strip_prefix("save=") {
                    if path.is_empty() {
                        return Err("save= needs a file name, e.g. save=run.rrd".into());
                    }
                    Ok(RerunTarget::Save(PathBuf::from(path)))
                } else {
                    Err(format!(
                        "`{s}`: use spawn, connect, connect=URL or save=FILE.rrd"
                    ))
                }
            }
        }
    }
}

/// A Rerun recording of flexloop runs.
pub struct RerunStream {
    rec: RecordingStream,
}

fn colour(c: [u8; 4]) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

fn strip(points: &[Point]) -> Vec<[f32; 2]> {
    points.iter().map(|p| [p.x as f32, p.y as f32]).collect()
}

impl RerunStream {
    /// Opens a recording to the target.
    pub fn open(target: &RerunTarget) -> Result<Self, VizError> {
        let b = RecordingStreamBuilder::new("flexloop");
        let rec = match target {
            RerunTarget::Spawn => b.spawn(),
            RerunTarget::Connect(None) => b.connect_grpc(),
            RerunTarget::Connect(Some(url)) => b.connect_grpc_opts(url.clone()),
            RerunTarget::Save(path) => b.save(path.clone()),
        }
        .map_err(|e| VizError::Stream(e.to_string()))?;
        Ok(RerunStream { rec })
    }

    /// A recording kept in memory (for tests).
    pub fn memory() -> Result<(Self, re_sdk::sink::MemorySinkStorage), VizError> {
        let (rec, storage) = RecordingStreamBuilder::new("flexloop")
            .memory()
            .map_err(|e| VizError::Stream(e.to_string()))?;
        Ok((RerunStream { rec }, storage))
    }

    fn log(&self, path: &str, what: &impl re_sdk::AsComponents) -> Result<(), VizError> {
        self.rec
            .log(path, what)
            .map_err(|e| VizError::Stream(e.to_string()))
    }

    fn scalar(&self, path: &str, v: f64) -> Result<(), VizError> {
        self.log(path, &Scalars::new([v]))
    }

    /// Logs the state of a simulation at its current step.
    pub fn log_state(&self, sim: &Simulation) -> Result<(), VizError> {
        self.rec.set_time_sequence("step", sim.steps as i64);
        self.rec.set_duration_secs("sim_time", sim.time);
        let names = robot_names(sim.robots.len());
        let frame = {
            let mut f = Frame::from_simulation(sim);
            f.add_stiffness_ellipses(sim);
            f
        };
        for (i, r) in sim.robots.iter().enumerate() {
            let base = format!("robots/{}", names[i]);
            // The frame lists, per robot: left chain, right chain, spring part; then objects;
            // ellipses come after all of them.
            let chains = [&frame.lines[3 * i], &frame.lines[3 * i + 1]];
            self.log(
                &format!("{base}/actuator_chains"),
                &LineStrips2D::new(chains.iter().map(|l| strip(&l.points)))
                    .with_colors([colour(CHAIN_COLOUR)]),
            )?;
            self.log(
                &format!("{base}/spring_part"),
                &LineStrips2D::new([strip(&frame.lines[3 * i + 2].points)])
                    .with_colors([colour(SPRING_COLOUR)]),
            )?;
            let n = r.mechanism.control_points.len();
            let pts: Vec<[f32; 2]> = (0..n)
                .map(|k| {
                    let p = r.control_point_world(&sim.world, k);
                    [p.x as f32, p.y as f32]
                })
                .collect();
            self.log(
                &format!("{base}/control_points"),
                &Points2D::new(pts)
                    .with_colors([colour(POINT_COLOUR)])
                    .with_labels((1..=n).map(|k| format!("P{k}"))),
            )?;
            for (name, angle) in r
                .mechanism
                .actuated_joint_names()
                .iter()
                .zip(r.actuator_angles(&sim.world))
            {
                self.scalar(&format!("{base}/actuator_angles/{name}"), angle)?;
            }
            let s = &r.mechanism.spring;
            for (k, ((t, rate), rest)) in r
                .elastic_angles(&sim.world)
                .iter()
                .zip(&s.spring_rates)
                .zip(&s.rest_angles)
                .enumerate()
            {
                self.scalar(
                    &format!("{base}/spring_torques/J{}", k + 1),
                    -rate * (t - rest),
                )?;
            }
        }
        let ellipses: Vec<_> = frame
            .lines
            .iter()
            .filter(|l| l.colour == ELLIPSE_COLOUR)
            .collect();
        if !ellipses.is_empty() {
            self.log(
                "stiffness_ellipses",
                &LineStrips2D::new(ellipses.iter().map(|l| strip(&l.points)))
                    .with_colors([colour(ELLIPSE_COLOUR)]),
            )?;
        }
        let outlines: Vec<_> = frame
            .lines
            .iter()
            .filter(|l| l.colour == OBJECT_COLOUR)
            .collect();
        if !outlines.is_empty() {
            let closed = outlines.iter().map(|l| {
                let mut p = strip(&l.points);
                if let Some(&first) = p.first() {
                    p.push(first);
                }
                p
            });
            self.log(
                "objects/outline",
                &LineStrips2D::new(closed).with_colors([colour(OBJECT_COLOUR)]),
            )?;
        }
        Ok(())
    }

    /// Logs a grasp run's recorded row (time series) and the world state.
    pub fn log_grasp_row(&self, sim: &Simulation, row: &SeriesRow) -> Result<(), VizError> {
        self.log_state(sim)?;
        self.scalar("grasp/pull_force", row.pull_n)?;
        self.scalar("grasp/slip", row.slip_m)?;
        self.scalar("grasp/contact_force/lower", row.lower_contact_n)?;
        self.scalar("grasp/contact_force/upper", row.upper_contact_n)
    }

    /// Waits until everything logged has reached the sink.
    pub fn flush(&self) -> Result<(), VizError> {
        self.rec
            .flush_blocking()
            .map_err(|e| VizError::Stream(e.to_string()))
    }
}

fn robot_names(n: usize) -> Vec<String> {
    if n == 2 {
        vec!["lower".into(), "upper".into()]
    } else {
        (0..n).map(|i| format!("robot{i}")).collect()
    }
}
