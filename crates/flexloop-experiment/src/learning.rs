//! The learning trials of the paper's on-line control (Sec. 3.2): along a trajectory of
//! main-point targets, each trial commands the controller's next configuration, lets the robot
//! settle, measures the main point with the tracker and hands it back; the controller learns its
//! correction for the next trial (`control::OnlineController`, Eqs. 23-25).
//!
//! A trial stops with [`ExperimentError::TorqueLimit`] when a joint stays at its torque limit
//! over at least half of the last fifth of a settle: the motors cannot hold that shape, and a
//! correction learned from where the point sagged would chase the motors' give, not the model's
//! error.

use super::{Driver, ExperimentError, Outcome, Phase, Recorder, RunKind};
use flexloop_control::{OnlineController, TrialRecord};
use flexloop_model::mechanism::Placement;
use flexloop_rig::{RigPort, SensorKind};
use flexloop_scene::Scene;

/// How a trial runs on the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSettings {
    /// The robot whose main point is controlled, 0-based.
    pub robot: usize,
    /// Where that robot's mechanism frame sits (the tracker reads the world frame).
    pub placement: Placement,
    /// Time each command is given to settle, s.
    pub settle_time: f64,
    /// Period of the recorded samples, s.
    pub sample_period: f64,
}

impl Default for TrialSettings {
    fn default() -> Self {
        TrialSettings {
            robot: 0,
            placement: Placement::default(),
            settle_time: 0.4,
            sample_period: 0.01,
        }
    }
}

/// Runs one trial of `ctl` on `rig`, recording to `rec`.
pub fn run_trial(
    scene: &Scene,
    ctl: &mut OnlineController<'_>,
    settings: &TrialSettings,
    rig: &mut dyn RigPort,
    rec: &mut dyn Recorder,
) -> Result<TrialRecord, ExperimentError> {
    let Some(first) = ctl.next_command()? else {
        return Err(ExperimentError::Invalid(
            "the trajectory has no point".into(),
        ));
    };
    let robots = rig.joints().len() / first.len().max(1);
    let names: Vec<String> = (0..robots).map(|i| format!("robot{i}")).collect();
    let main_point = ctl.main_point();
    let mut d = Driver::start(
        rig,
        rec,
        scene,
        RunKind::Learning,
        &names,
        Some(main_point),
        d_targets(&first, robots, settings.robot, None),
    )?;
    let mut point = 0;
    let result = protocol(&mut d, ctl, settings, robots, first, &mut point).map_err(|e| {
        ExperimentError::AtPoint {
            trial: ctl.trial(),
            point,
            error: Box::new(e),
        }
    });
    if result.is_err() {
        ctl.abort_trial();
    }
    let result = d.end(result);
    if let Ok(t) = &result {
        d.rec.finish(&Outcome::Trial(t));
    }
    result
}

/// The rig's command: `q` for the controlled robot, the others holding `hold` (or `q`).
fn d_targets(q: &[f64], robots: usize, robot: usize, hold: Option<&[f64]>) -> Vec<f64> {
    let n = q.len();
    (0..robots)
        .flat_map(|r| {
            if r == robot {
                q.to_vec()
            } else {
                hold.map_or_else(|| q.to_vec(), |h| h[r * n..(r + 1) * n].to_vec())
            }
        })
        .collect()
}

/// The share of a settle the robot may spend moving, its servos free to touch their limits.
const MOVING_SHARE: f64 = 0.8;

/// The rest of the settle (`1 − MOVING_SHARE`): the robot should be at rest there.
const RESTING_SHARE: f64 = 0.2;

/// The share of the rest with some joint at its torque limit that ends the trial.
const AT_LIMIT_SHARE: f64 = 0.5;

fn protocol(
    d: &mut Driver<'_>,
    ctl: &mut OnlineController<'_>,
    settings: &TrialSettings,
    robots: usize,
    first: Vec<f64>,
    point: &mut usize,
) -> Result<TrialRecord, ExperimentError> {
    let every = ((settings.sample_period / d.rig.period()).round() as u64).max(1);
    let main = ctl.main_point();
    let mut q = first;
    loop {
        d.enter(Phase::Move);
        let hold = d.command.targets.clone();
        d.command.targets = d_targets(&q, robots, settings.robot, Some(&hold));
        // Servos may touch their torque limit while they move; one still there over the last
        // fifth of the settle cannot hold the shape.
        let moving = d.ticks_for(MOVING_SHARE * settings.settle_time);
        let resting = d.ticks_for(RESTING_SHARE * settings.settle_time);
        let n = d.rig.joints().len();
        // Per joint, ticks of the rest at the limit; and ticks with any joint there.
        let mut at_limit = vec![0u64; n];
        let mut any = 0u64;
        for i in 0..moving + resting {
            d.tick()?;
            if i >= moving {
                for (count, j) in at_limit.iter_mut().zip(&d.state.joints) {
                    *count += u64::from(j.saturated);
                }
                any += u64::from(d.state.joints.iter().any(|j| j.saturated));
            }
            if d.ticks % every == 0 {
                d.sample(robots, None, None)?;
            }
        }
        if resting > 0 && any as f64 >= AT_LIMIT_SHARE * resting as f64 {
            // The joint most often at its limit.
            let (j, _) = at_limit
                .iter()
                .enumerate()
                .max_by_key(|(_, c)| **c)
                .unwrap_or((0, &0));
            let info = &d.rig.joints()[j];
            return Err(ExperimentError::TorqueLimit {
                joint: info.name.clone(),
                limit: info.torque_limit,
                ticks: any,
                of: resting,
            });
        }
        let phase = d.phase;
        let tracker = d.rig.tracker().ok_or(ExperimentError::NoSensor {
            sensor: SensorKind::Tracker,
            needed_for: "learning trial",
        })?;
        let world = tracker
            .control_points(settings.robot)
            .map_err(|source| ExperimentError::Rig { phase, source })?;
        let r = settings.placement.to_local(world[main.index()]);
        if let Some(record) = ctl.record_measurement(r) {
            return Ok(record);
        }
        *point += 1;
        q = ctl.next_command()?.ok_or_else(|| {
            ExperimentError::Invalid("the controller ended the trial early".into())
        })?;
    }
}
