//! The rig emulator's instruments: the paper's linear stage as a driven body, with the force
//! gauge on it (the probe) or the load cell between it and the grasped object (the pull).
//!
//! The stage is position-controlled: each simulation step it moves toward its target at the
//! commanded speed (the core has checked the target against the travel and the speed against
//! the limit) and stops there; it stops where it is when the core stops it. It touches what it
//! acts on when the host first drives it, and counts its position from there: on a
//! [`StageMount::Probe`] the gauge's tip meets the control point (the simulated probe's gauge,
//! `probe.rs`: a kinematic stage, a stiff spring to a frictionless tip), on a
//! [`StageMount::Pull`] the load cell, a spring of rate `load_cell_stiffness` along the stage's
//! axis, is fixed to the object's centre. The gauge is sampled at its own period and both
//! readings are quantised to their resolution after their stated noise.

use super::probe::GaugeSpec;
use super::SimRig;
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_rig::{ForceGauge, PullActuator, RigError, SensorKind, WorldObserver};
use flexloop_rig_core::{
    ForceSample, GaugeDescriptor, Instruments, LoadCellDescriptor, StageDescriptor, StageReading,
    StageTarget,
};

/// What the emulated stage acts on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StageMount {
    /// The probe: the stage pushes control point `point` of robot `robot` (0-based) along the
    /// unit `direction` through the force gauge.
    Probe {
        /// The robot, 0-based.
        robot: usize,
        /// The control point.
        point: ControlPointId,
        /// The push direction (unit, world frame).
        direction: Point,
    },
    /// The pull: the stage pulls the grasped object along the unit `direction` through the
    /// load cell.
    Pull {
        /// The pull direction (unit, world frame).
        direction: Point,
    },
}

/// The emulated instruments' hardware.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstrumentSettings {
    /// What the stage acts on.
    pub mount: StageMount,
    /// The stage's travel either side of where it touches, m (±20 mm: the probe's search
    /// pushes at most 1.5 mm, the pull moves the object by its slip distance of a few mm plus
    /// the load cell's stretch).
    pub travel: f64,
    /// The stage's speed limit, m/s (20 mm/s, ten times the probe's 2 mm/s stage speed).
    pub speed_limit: f64,
    /// The gauge's spring and tip: the simulated probe's ([`GaugeSpec::default`]), so the
    /// emulated probe measures what the simulated one does.
    pub gauge: GaugeSpec,
    /// The gauge's resolution, N (0.1 mN, the finest bench gauge the protocol names; the
    /// probe's pushes read 3 mN to 1 N).
    pub gauge_resolution: f64,
    /// The gauge's range, ± N (10 N).
    pub gauge_range: f64,
    /// Standard deviation of the gauge's noise, N (0: the emulated probe is compared with the
    /// noiseless simulated one, and within 1 %, which noise would have to be averaged down to).
    pub gauge_noise: f64,
    /// The gauge's own sample period, s (1 ms).
    pub gauge_sample_period: f64,
    /// The load cell's spring rate along the stage's axis, N/m (20 000: stretched 0.3 mm by
    /// the grasp's 6 N largest pull).
    pub load_cell_stiffness: f64,
    /// The load cell's resolution, N (1 mN).
    pub load_cell_resolution: f64,
    /// The load cell's range, ± N (50 N).
    pub load_cell_range: f64,
    /// Standard deviation of the load cell's noise, N (0, as the gauge's).
    pub load_cell_noise: f64,
}

impl InstrumentSettings {
    /// The defaults, with the stage on `mount`.
    pub fn new(mount: StageMount) -> Self {
        InstrumentSettings {
            mount,
            travel: 20e-3,
            speed_limit: 20e-3,
            gauge: GaugeSpec::default(),
            gauge_resolution: 1e-4,
            gauge_range: 10.0,
            gauge_noise: 0.0,
            gauge_sample_period: 1e-3,
            load_cell_stiffness: flexloop_rig::DEFAULT_LOAD_CELL_STIFFNESS,
            load_cell_resolution: 1e-3,
            load_cell_range: 50.0,
            load_cell_noise: 0.0,
        }
    }

    /// The descriptors `HELLO_REPLY` carries: the stage, and the gauge (a probe) or the load
    /// cell (a pull).
    pub fn descriptors(&self) -> Instruments {
        let um = |m: f64| (m * 1e6).round() as i32;
        let un = |n: f64| (n * 1e6).round().clamp(1.0, i32::MAX as f64) as u32;
        let stage = Some(StageDescriptor {
            travel_min_um: -um(self.travel),
            travel_max_um: um(self.travel),
            speed_limit_um_s: (self.speed_limit * 1e6).round() as u32,
        });
        match self.mount {
            StageMount::Probe { .. } => Instruments {
                stage,
                gauge: Some(GaugeDescriptor {
                    resolution_un: un(self.gauge_resolution),
                    range_un: un(self.gauge_range),
                    sample_period_us: (self.gauge_sample_period * 1e6).round().max(1.0) as u32,
                }),
                load_cell: None,
            },
            StageMount::Pull { .. } => Instruments {
                stage,
                gauge: None,
                load_cell: Some(LoadCellDescriptor {
                    resolution_un: un(self.load_cell_resolution),
                    range_un: un(self.load_cell_range),
                }),
            },
        }
    }
}

/// Whether the stage's mount fits the emulated world: the probed point exists, the pulled
/// object is there.
pub(crate) fn check_mount(rig: &SimRig, mount: &StageMount) -> Result<(), RigError> {
    let sim = rig.simulation();
    match *mount {
        StageMount::Probe { robot, point, .. } => {
            let points = sim
                .robots
                .get(robot)
                .map(|r| r.mechanism.control_points.len());
            match points {
                Some(n) if point.index() < n => Ok(()),
                _ => Err(RigError::Mismatch {
                    what: "probe's control point",
                    rig: format!("{point} of robot {robot}"),
                    scene: format!(
                        "P1..P{} of robots 0..{}",
                        points.unwrap_or(0),
                        sim.robots.len()
                    ),
                }),
            }
        }
        StageMount::Pull { .. } if rig.object_center().is_none() => {
            Err(RigError::NoSensor(SensorKind::Pull))
        }
        StageMount::Pull { .. } => Ok(()),
    }
}

/// The instruments' state in the emulated world.
pub(crate) struct EmulatedInstruments {
    settings: InstrumentSettings,
    /// The stage's position from where it touched, m along its axis.
    position: f64,
    /// Where it moves to, m, and how fast, m/s; `None`: it stands.
    motion: Option<(f64, f64)>,
    /// Where the pulled point was when the stage touched it (a pull), world frame.
    origin: Option<Point>,
    /// Whether the stage has touched what it acts on.
    engaged: bool,
    /// The gauge's latest sample, and the simulated time of the next one.
    sample: Option<ForceSample>,
    next_sample: f64,
    /// The load cell's force now (a pull), N.
    load: f64,
}

impl EmulatedInstruments {
    pub(crate) fn new(settings: InstrumentSettings) -> Self {
        EmulatedInstruments {
            settings,
            position: 0.0,
            motion: None,
            origin: None,
            engaged: false,
            sample: None,
            next_sample: 0.0,
            load: 0.0,
        }
    }

    /// Takes the core's stage motion: toward `Some` target, or stop where it is.
    pub(crate) fn drive(&mut self, rig: &mut SimRig, motion: Option<StageTarget>) {
        self.motion = motion.map(|t| {
            (
                f64::from(t.target_um) * 1e-6,
                f64::from(t.speed_um_s) * 1e-6,
            )
        });
        if self.motion.is_some() && !self.engaged {
            self.engage(rig);
        }
    }

    /// The stage touches what it acts on, where that is now.
    fn engage(&mut self, rig: &mut SimRig) {
        match self.settings.mount {
            StageMount::Probe {
                robot,
                point,
                direction,
            } => {
                rig.set_gauge_spec(self.settings.gauge);
                // The mount was checked when the emulator was built (`check_mount`).
                self.engaged = ForceGauge::engage(rig, robot, point, direction).is_ok();
            }
            StageMount::Pull { .. } => {
                self.origin = rig.object_center();
                self.engaged = self.origin.is_some();
            }
        }
    }

    /// Before a simulation step of `dt`: the stage moves on toward its target, and acts.
    pub(crate) fn step(&mut self, rig: &mut SimRig, dt: f64) -> Result<(), RigError> {
        if let Some((target, speed)) = self.motion {
            let reach = speed * dt;
            self.position += (target - self.position).clamp(-reach, reach);
            let t = self.settings.travel;
            self.position = self.position.clamp(-t, t);
        }
        if !self.engaged {
            return Ok(());
        }
        match self.settings.mount {
            StageMount::Probe { .. } => ForceGauge::set_stage(rig, self.position),
            StageMount::Pull { direction } => {
                let (Some(origin), Some(centre)) = (self.origin, rig.object_center()) else {
                    return Ok(());
                };
                let stretch = (origin + direction * self.position - centre).dot(&direction);
                self.load = self.settings.load_cell_stiffness * stretch;
                PullActuator::set_pull(rig, direction * self.load)
            }
        }
    }

    /// After a simulation step: the gauge samples if its period has come (`noise`: a standard
    /// normal draw), at rig time `now_us`.
    pub(crate) fn sample(&mut self, rig: &mut SimRig, now_us: u64, noise: f64) {
        let time = rig.simulation().time;
        if !self.engaged || time + 1e-9 < self.next_sample {
            return;
        }
        if let StageMount::Probe { .. } = self.settings.mount {
            let Ok(reading) = ForceGauge::read(rig) else {
                return;
            };
            let s = &self.settings;
            let force = quantise(
                reading.force_n + s.gauge_noise * noise,
                s.gauge_resolution,
                s.gauge_range,
            );
            self.sample = Some(ForceSample {
                force_un: micro(force),
                sampled_at_us: now_us,
            });
        }
        self.next_sample = time + self.settings.gauge_sample_period;
    }

    /// The stage as `STATE` reads it.
    pub(crate) fn stage(&self) -> StageReading {
        let t = self.settings.travel;
        StageReading {
            position_um: micro(self.position),
            at_min_stop: self.position <= -t,
            at_max_stop: self.position >= t,
            moving: self
                .motion
                .is_some_and(|(target, _)| (target - self.position).abs() > 0.5e-6),
        }
    }

    /// The gauge's latest sample (a probe).
    pub(crate) fn gauge(&self) -> Option<ForceSample> {
        self.sample
    }

    /// The load cell's force, µN (a pull), after its noise (`noise`: a standard normal draw).
    pub(crate) fn load_cell(&self, noise: f64) -> Option<i32> {
        let s = &self.settings;
        matches!(s.mount, StageMount::Pull { .. }).then(|| {
            micro(quantise(
                self.load + s.load_cell_noise * noise,
                s.load_cell_resolution,
                s.load_cell_range,
            ))
        })
    }
}

/// `value` to the nearest step of `resolution`, within ±`range`.
fn quantise(value: f64, resolution: f64, range: f64) -> f64 {
    ((value / resolution).round() * resolution).clamp(-range, range)
}

/// Metres or newtons in µm or µN.
fn micro(value: f64) -> i32 {
    (value * 1e6)
        .round()
        .clamp(i32::MIN as f64, i32::MAX as f64) as i32
}
