//! The bridge's instrument ports: the [`ForceGauge`] and the [`PullActuator`] served by a
//! version 2 rig's linear stage, force gauge and load cell.
//!
//! The stage's mount (which control point it pushes, or the object it pulls, and along which
//! axis) is the rig's: the protocol carries positions along the stage's axis, counted here from
//! where the stage stood when the port engaged. Each `COMMAND` after that carries the stage's
//! target:
//! - the probe ([`ForceGauge`]): `set_stage` sends the displacement as the target, at the speed
//!   that reaches it within one control period (the experiment ramps its targets itself); the
//!   gauge's latest sample is the reading, and the tip is where the tracked point was when the
//!   gauge engaged, moved by the stage less the gauge's deflection `F/k_g`;
//! - the pull ([`PullActuator`]): `set_pull` sets the load the stage holds on the load cell; each
//!   command moves the stage's target by `pull_gain × (set − read)` per second, within the
//!   stage's speed limit and travel (an integral force loop: the target stands once the cell
//!   reads the set load). The pulled point's travel is the stage's less the cell's stretch.

use super::RigBridge;
use crate::protocol::{StageDescriptor, StageTarget};
use crate::{ForceGauge, GaugeReading, PullActuator, RigError, SensorKind};
use flexloop_model::mechanism::{ControlPointId, Point};

/// What the stage serves once a port engaged it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum StageRole {
    /// The probe: the gauge's axis and where its tip touched, world frame.
    Probe { direction: Point, tip0: Point },
    /// The pull: the load the stage holds, N.
    Pull { load: f64 },
}

/// The stage as the bridge drives it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct StageControl {
    /// What it serves; `None` until a port engages it.
    pub(super) role: Option<StageRole>,
    /// Its position when the port engaged, µm: the ports' zero.
    pub(super) zero_um: i32,
    /// The target every `COMMAND` carries, µm from the zero (the pull's, fractional).
    pub(super) target_um: f64,
    /// The speed sent with it, µm/s.
    pub(super) speed_um_s: f64,
}

/// The slowest speed the bridge sends with a stage target, µm/s: the protocol takes no 0, and a
/// stage asked to stand where it is moves no faster.
const STANDING_SPEED_UM_S: f64 = 1.0;

impl StageControl {
    /// The stage target the next `COMMAND` carries, if a port engaged the stage.
    pub(super) fn command(&self, stage: &StageDescriptor) -> Option<StageTarget> {
        self.role?;
        let target = (f64::from(self.zero_um) + self.target_um).round();
        let target = target.clamp(
            f64::from(stage.travel_min_um),
            f64::from(stage.travel_max_um),
        );
        let speed = self
            .speed_um_s
            .clamp(STANDING_SPEED_UM_S, f64::from(stage.speed_limit_um_s));
        Some(StageTarget {
            target_um: target as i32,
            speed_um_s: speed.round() as u32,
        })
    }
}

impl RigBridge {
    /// The stage's descriptor and its present position, µm, or that the rig lacks `sensor`.
    fn stage_present(&self, sensor: SensorKind) -> Result<(StageDescriptor, i32), RigError> {
        let stage = self.instruments.stage.ok_or(RigError::NoSensor(sensor))?;
        let at = self.instrument_readings.stage.map_or(0, |s| s.position_um);
        Ok((stage, at))
    }

    /// One period of the pull's force loop, before a `COMMAND` goes.
    pub(super) fn pull_step(&mut self) {
        let Some(StageRole::Pull { load }) = self.stage.role else {
            return;
        };
        let Some(stage) = self.instruments.stage else {
            return;
        };
        let read = self
            .instrument_readings
            .load_cell_un
            .map_or(0.0, |f| f64::from(f) * 1e-6);
        let limit = f64::from(stage.speed_limit_um_s);
        let speed = (self.settings.pull_gain * (load - read) * 1e6).clamp(-limit, limit);
        let zero = f64::from(self.stage.zero_um);
        let target = (self.stage.target_um + speed * self.period).clamp(
            f64::from(stage.travel_min_um) - zero,
            f64::from(stage.travel_max_um) - zero,
        );
        self.stage.target_um = target;
        self.stage.speed_um_s = speed.abs();
    }

    /// The stage's position from the ports' zero, m.
    fn stage_travel(&self) -> f64 {
        let at = self
            .instrument_readings
            .stage
            .map_or(self.stage.zero_um, |s| s.position_um);
        f64::from(at - self.stage.zero_um) * 1e-6
    }
}

impl ForceGauge for RigBridge {
    fn engage(
        &mut self,
        robot: usize,
        point: ControlPointId,
        direction: Point,
    ) -> Result<f64, RigError> {
        let (_, at) = self.stage_present(SensorKind::ForceGauge)?;
        if self.instruments.gauge.is_none() {
            return Err(RigError::NoSensor(SensorKind::ForceGauge));
        }
        let tip0 = if self.tracker {
            crate::PointTracker::control_points(self, robot)?
                .get(point.index())
                .copied()
                .unwrap_or_else(Point::zeros)
        } else {
            Point::zeros()
        };
        self.stage = StageControl {
            role: Some(StageRole::Probe { direction, tip0 }),
            zero_um: at,
            target_um: 0.0,
            speed_um_s: STANDING_SPEED_UM_S,
        };
        Ok(self.settings.gauge_stiffness)
    }

    fn set_stage(&mut self, displacement: f64) -> Result<(), RigError> {
        let (stage, _) = self.stage_present(SensorKind::ForceGauge)?;
        let Some(StageRole::Probe { .. }) = self.stage.role else {
            return Err(RigError::NotEngaged(SensorKind::ForceGauge));
        };
        let target_um = displacement * 1e6;
        let absolute = f64::from(self.stage.zero_um) + target_um;
        let (min, max) = (stage.travel_min_um, stage.travel_max_um);
        if !(f64::from(min)..=f64::from(max)).contains(&absolute) {
            return Err(RigError::StageTravel {
                target_mm: absolute * 1e-3,
                min_mm: f64::from(min) * 1e-3,
                max_mm: f64::from(max) * 1e-3,
            });
        }
        self.stage.speed_um_s = (target_um - self.stage.target_um).abs() / self.period;
        self.stage.target_um = target_um;
        Ok(())
    }

    fn read(&mut self) -> Result<GaugeReading, RigError> {
        let Some(StageRole::Probe { direction, tip0 }) = self.stage.role else {
            return Err(RigError::NotEngaged(SensorKind::ForceGauge));
        };
        let sample = self
            .instrument_readings
            .gauge
            .ok_or(RigError::NoReading(SensorKind::ForceGauge))?;
        let force_n = f64::from(sample.force_un) * 1e-6;
        let deflection = force_n / self.settings.gauge_stiffness;
        Ok(GaugeReading {
            force_n,
            tip: tip0 + direction * (self.stage_travel() - deflection),
        })
    }
}

impl PullActuator for RigBridge {
    fn set_pull(&mut self, force: Point) -> Result<(), RigError> {
        let (_, at) = self.stage_present(SensorKind::Pull)?;
        if self.instruments.load_cell.is_none() {
            return Err(RigError::NoSensor(SensorKind::Pull));
        }
        let load = force.norm();
        match &mut self.stage.role {
            Some(StageRole::Pull { load: set }) => *set = load,
            _ => {
                self.stage = StageControl {
                    role: Some(StageRole::Pull { load }),
                    zero_um: at,
                    target_um: 0.0,
                    speed_um_s: STANDING_SPEED_UM_S,
                }
            }
        }
        Ok(())
    }

    fn set_twist(&mut self, torque: f64) -> Result<(), RigError> {
        if torque == 0.0 {
            Ok(())
        } else {
            Err(RigError::Unsupported(
                "twist the object: its stage pulls along one axis",
            ))
        }
    }

    fn load(&mut self) -> Result<f64, RigError> {
        self.instrument_readings
            .load_cell_un
            .map(|f| f64::from(f) * 1e-6)
            .ok_or(RigError::NoReading(SensorKind::Pull))
    }

    fn travel(&mut self) -> Result<Option<f64>, RigError> {
        let Some(StageRole::Pull { .. }) = self.stage.role else {
            // The stage stands where the pull will begin.
            return Ok(Some(0.0));
        };
        let stretch = self.load()? / self.settings.load_cell_stiffness;
        Ok(Some(self.stage_travel() - stretch))
    }
}
