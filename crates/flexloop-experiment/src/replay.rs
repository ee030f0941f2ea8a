//! Playing a recorded run back through the rig port: every tick's command (and the pull or
//! twist on the object, where the run set one) written again at the recorded period, with the recorded phase.
//! On the simulated rig built as the recorded one was, a simulated run's replay is the run
//! again, to the bit (`tests/compare.rs`).

use super::{Driver, ExperimentError, Phase, Recorder, RunKind};
use flexloop_model::mechanism::Point;
use flexloop_rig::{JointCommand, RigPort};
use flexloop_scene::Scene;

/// One recorded tick.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTick {
    /// The command written before the tick.
    pub command: JointCommand,
    /// The pull on the object for the tick, if any.
    pub pull: Option<Point>,
    /// The twist on the object for the tick, N·m, if any.
    pub twist: Option<f64>,
    /// The phase the recorded run was in.
    pub phase: Phase,
}

/// What a replay ran.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayRun {
    /// Ticks played.
    pub ticks: u64,
    /// Time on the rig's clock at the end, s.
    pub time_s: f64,
}

/// Plays `ticks` back on `rig` (robots named `robots`), recording to `rec` every tick and a
/// sample every `sample_period` seconds.
pub fn replay(
    scene: &Scene,
    robots: &[String],
    ticks: &[RecordedTick],
    sample_period: f64,
    rig: &mut dyn RigPort,
    rec: &mut dyn Recorder,
) -> Result<ReplayRun, ExperimentError> {
    let Some(first) = ticks.first() else {
        return Err(ExperimentError::Invalid(
            "the log has no command to play back".into(),
        ));
    };
    let mut d = Driver::start(
        rig,
        rec,
        scene,
        RunKind::Replay,
        robots,
        None,
        first.command.targets.clone(),
    )?;
    let every = ((sample_period / d.rig.period()).round() as u64).max(1);
    let result = (|| {
        for t in ticks {
            if t.phase != d.phase {
                d.enter(t.phase);
            }
            let phase = d.phase;
            if t.pull.is_some() || d.pull.is_some() {
                if let Some(actuator) = d.rig.pull() {
                    actuator
                        .set_pull(t.pull.unwrap_or_else(Point::zeros))
                        .map_err(|source| ExperimentError::Rig { phase, source })?;
                }
            }
            if t.twist.is_some() || d.twist.is_some() {
                if let Some(actuator) = d.rig.pull() {
                    actuator
                        .set_twist(t.twist.unwrap_or(0.0))
                        .map_err(|source| ExperimentError::Rig { phase, source })?;
                }
            }
            d.pull = t.pull;
            d.twist = t.twist;
            d.command.clone_from(&t.command);
            d.tick()?;
            if d.ticks % every == 0 {
                d.sample(robots.len(), None, None)?;
            }
        }
        Ok(ReplayRun {
            ticks: d.ticks,
            time_s: d.rig.now(),
        })
    })();
    d.end(result)
}
