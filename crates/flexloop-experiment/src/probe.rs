//! The force-gauge probe of the paper's experiment: with the actuators holding a configuration,
//! a gauge on a linear stage pushes a control point slowly along a direction; the reaction force
//! is recorded against the point's displacement and the stiffness is the slope at zero of a
//! polynomial fit.
//!
//! Protocol: settle ([`Phase::Settle`]: until every link turns slower than `settle_speed` for 50
//! ticks (`CALM_TICKS`) where the rig's observer can tell, else for `settle_max_time`), engage the
//! gauge ([`Phase::Engage`]), read it at rest ([`Phase::Baseline`]), a first slow push that finds
//! the travel reaching `max_force` or `max_displacement` ([`Phase::Search`]), back
//! ([`Phase::Return`]), a second baseline, then `samples` stage positions spread over that travel,
//! each held `hold` seconds and read over the second half ([`Phase::Sample`]). The point's
//! displacement is read from the tracker, or, without one, as the stage's less the gauge's
//! deflection `F/k_g` (a real gauge's compliance is known and subtracted the same way).

use super::{Driver, ExperimentError, Outcome, Phase, ProbeReading, Recorder, RunKind};
use flexloop_model::mechanism::{ControlPointId, Mechanism, Point};
use flexloop_model::statics::{self, probe_stiffness, SolveOptions, Start, StiffnessMethod};
use flexloop_rig::{ForceGauge, RigPort, SensorKind};
use flexloop_scene::Scene;

/// Settings of a probe measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeSettings {
    /// Largest push of the stage, m.
    pub max_travel: f64,
    /// Largest gauge force; the push stops there, N.
    pub max_force: f64,
    /// Largest displacement of the point; the push stops there, m.
    pub max_displacement: f64,
    /// Number of stage positions sampled (evenly up to the travel).
    pub samples: usize,
    /// Stage speed while moving between samples, m/s.
    pub stage_speed: f64,
    /// Hold at each sample before reading, s; the reading is averaged over the second half.
    pub hold: f64,
    /// Stiffness above this fraction of the gauge's own is reported as "at least" it.
    pub resolution_fraction: f64,
    /// Degree of the polynomial fitted to force against displacement (2 or 3); its linear
    /// coefficient is the stiffness.
    pub fit_degree: usize,
    /// The robot rests when every link turns slower than this, rad/s.
    pub settle_speed: f64,
    /// Longest wait for the robot to rest, s.
    pub settle_max_time: f64,
    /// Time after engaging the gauge before the first reading, s.
    pub engage_time: f64,
    /// Period of the recorded samples, s.
    pub sample_period: f64,
}

impl Default for ProbeSettings {
    fn default() -> Self {
        ProbeSettings {
            max_travel: 1.5e-3,
            max_force: 1.0,
            max_displacement: 3e-4,
            samples: 12,
            stage_speed: 2e-3,
            hold: 0.8,
            resolution_fraction: 0.5,
            fit_degree: 3,
            settle_speed: 2e-3,
            settle_max_time: 5.0,
            engage_time: 0.1,
            sample_period: 0.01,
        }
    }
}

/// What to probe: control point `point` of robot `robot`, pushed along `direction`
/// (world frame; normalised here) while the actuators hold `q`.
#[derive(Debug, Clone, Copy)]
pub struct ProbeRequest<'a> {
    /// The mechanism, for the analytic value alongside.
    pub mechanism: &'a Mechanism,
    /// Actuator angles held, rad (left chain first).
    pub q: &'a [f64],
    /// The robot, 0-based.
    pub robot: usize,
    /// The control point.
    pub point: ControlPointId,
    /// Push direction.
    pub direction: Point,
}

/// What a probe measurement found.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeMeasurement {
    /// The control point.
    pub point: ControlPointId,
    /// Push direction (unit).
    pub direction: Point,
    /// `(stage displacement m, gauge force N)` samples.
    pub samples: Vec<(f64, f64)>,
    /// The control point's displacement along `n` at each sample, m.
    pub point_displacements: Vec<f64>,
    /// Fitted stiffness (slope at zero force), N/m.
    pub measured_stiffness: f64,
    /// Whether the point is stiffer than the gauge can resolve (`measured_stiffness` is then a
    /// lower bound).
    pub beyond_resolution: bool,
    /// The analytic probe stiffness `1/(nᵀCn)`, N/m; `None` if rigid along `n`.
    pub analytic_stiffness: Option<f64>,
    /// Whether a servo reached its torque limit while the gauge pushed: the actuators then gave
    /// way and the measurement is not that of the locked mechanism.
    pub torque_saturated: bool,
}

impl ProbeMeasurement {
    /// `|measured − analytic| / analytic`, where both exist.
    pub fn relative_error(&self) -> Option<f64> {
        self.analytic_stiffness
            .filter(|_| !self.beyond_resolution && !self.torque_saturated)
            .map(|a| (self.measured_stiffness - a).abs() / a)
    }
}

/// Runs the probe on `rig` (holding `req.q`), recording to `rec`.
pub fn run_probe(
    scene: &Scene,
    req: &ProbeRequest<'_>,
    settings: &ProbeSettings,
    rig: &mut dyn RigPort,
    rec: &mut dyn Recorder,
) -> Result<ProbeMeasurement, ExperimentError> {
    let mechanism = req.mechanism;
    if mechanism.control_point(req.point).is_none() {
        return Err(ExperimentError::Invalid(format!(
            "control point {} does not exist (the mechanism has P1..P{})",
            req.point,
            mechanism.control_points.len()
        )));
    }
    let n = req
        .direction
        .try_normalize(1e-12)
        .ok_or_else(|| ExperimentError::Invalid("the probe direction is zero".into()))?;
    let eq = statics::solve(
        mechanism,
        req.q,
        Start::Scratch,
        &[],
        &SolveOptions::default(),
    )?;
    let analytic = if eq.stable {
        statics::control_point_stiffness(mechanism, &eq, StiffnessMethod::Exact)?
            .get(req.point.index())
            .and_then(|p| probe_stiffness(&p.compliance, n))
    } else {
        None
    };
    let robots = rig.joints().len() / req.q.len().max(1);
    let names: Vec<String> = if robots == 1 {
        vec!["robot0".into()]
    } else {
        (0..robots).map(|i| format!("robot{i}")).collect()
    };
    let targets: Vec<f64> = (0..robots).flat_map(|_| req.q.iter().copied()).collect();
    let mut d = Driver::start(rig, rec, scene, RunKind::Probe, &names, None, targets)?;
    let result = protocol(&mut d, req, settings, n, robots, analytic);
    let result = d.end(result);
    if let Ok(m) = &result {
        d.rec.finish(&Outcome::Probe(m));
    }
    result
}

/// Ticks in a row every link must turn slower than `settle_speed` for the robot to count as
/// at rest.
const CALM_TICKS: u32 = 50;

/// Steps of the search push over `max_travel`: the travel found is within a fiftieth of it.
const SEARCH_STEPS: f64 = 50.0;

/// The fewest ticks a held stage position is averaged over (the second half of its hold).
const MIN_HOLD_TICKS: f64 = 2.0;

fn protocol(
    d: &mut Driver<'_>,
    req: &ProbeRequest<'_>,
    settings: &ProbeSettings,
    n: Point,
    robots: usize,
    analytic: Option<f64>,
) -> Result<ProbeMeasurement, ExperimentError> {
    settle(d, settings)?;
    let mut run = ProbeRunState::engage(d, req, settings, n, robots)?;
    run.d.enter(Phase::Baseline);
    let first_baseline = run.average(0.0)?;
    let travel = run.search(first_baseline)?;
    run.d.enter(Phase::Baseline);
    let (f, x) = run.average(0.0)?;
    let baseline = (0.5 * (f + first_baseline.0), 0.5 * (x + first_baseline.1));
    let (samples, displacements) = run.sample(travel, baseline)?;
    // The baseline sample is left out of the fit: it is taken before the tip bears load, while
    // the servos sit anywhere within one encoder count (a dead band of a few µm at the point).
    let slope = fit_slope(&displacements[1..], &samples[1..], settings.fit_degree);
    let limit = settings.resolution_fraction * run.k_g;
    let beyond = !(slope.is_finite() && slope > 0.0 && slope < limit);
    Ok(ProbeMeasurement {
        point: req.point,
        direction: n,
        samples,
        point_displacements: displacements,
        measured_stiffness: if beyond { limit } else { slope },
        beyond_resolution: beyond,
        analytic_stiffness: analytic,
        torque_saturated: run.saturated,
    })
}

/// Settle: until every link has turned slower than `settle_speed` for [`CALM_TICKS`] ticks,
/// where the rig's observer can tell (an error after `settle_max_time`); for `settle_max_time`
/// otherwise.
fn settle(d: &mut Driver<'_>, settings: &ProbeSettings) -> Result<(), ExperimentError> {
    d.enter(Phase::Settle);
    if d.rig.observer().is_none() {
        for _ in 0..d.ticks_for(settings.settle_max_time) {
            d.tick()?;
        }
        return Ok(());
    }
    let start = d.rig.now();
    let mut calm = 0;
    loop {
        if d.rig.now() - start >= settings.settle_max_time {
            let speed = d.rig.observer().map_or(0.0, |o| o.largest_link_speed());
            return Err(ExperimentError::NotSettled {
                time: settings.settle_max_time,
                speed,
            });
        }
        d.tick()?;
        let speed = d.rig.observer().map_or(0.0, |o| o.largest_link_speed());
        if speed < settings.settle_speed {
            calm += 1;
            if calm >= CALM_TICKS {
                return Ok(());
            }
        } else {
            calm = 0;
        }
    }
}

/// `(stage m, gauge force N)` samples, and the point's displacement along the push at each, m.
type Samples = (Vec<(f64, f64)>, Vec<f64>);

/// What the phases of a probe share once the gauge is engaged.
struct ProbeRunState<'r, 'd> {
    d: &'r mut Driver<'d>,
    settings: &'r ProbeSettings,
    /// The robot probed, 0-based.
    robot: usize,
    /// The control point probed.
    point: ControlPointId,
    /// The push direction (unit).
    n: Point,
    /// Robots on the rig.
    robots: usize,
    /// Control ticks per recorded sample.
    every: u64,
    /// Whether the tracker reads the point (else: the stage less the gauge's deflection).
    tracked: bool,
    /// Where the point settled, world frame (where tracked).
    p0: Point,
    /// The gauge's stiffness, N/m.
    k_g: f64,
    /// Whether a servo reached its torque limit while the gauge pushed.
    saturated: bool,
}

impl<'r, 'd> ProbeRunState<'r, 'd> {
    /// Engage: the gauge's tip onto the point, then `engage_time` before the first reading.
    fn engage(
        d: &'r mut Driver<'d>,
        req: &ProbeRequest<'_>,
        settings: &'r ProbeSettings,
        n: Point,
        robots: usize,
    ) -> Result<Self, ExperimentError> {
        d.enter(Phase::Engage);
        let (robot, point) = (req.robot, req.point);
        let tracked = d.rig.tracker().is_some();
        let p0 = if tracked {
            d.control_points(robot + 1)?[robot][point.index()]
        } else {
            Point::zeros()
        };
        let phase = d.phase;
        let k_g = gauge(d)?
            .engage(robot, point, n)
            .map_err(|source| ExperimentError::Rig { phase, source })?;
        for _ in 0..d.ticks_for(settings.engage_time) {
            d.tick()?;
        }
        let every = ((settings.sample_period / d.rig.period()).round() as u64).max(1);
        Ok(ProbeRunState {
            d,
            settings,
            robot,
            point,
            n,
            robots,
            every,
            tracked,
            p0,
            k_g,
            saturated: false,
        })
    }

    /// Search: a first slow push, in [`SEARCH_STEPS`] steps, finds the travel at which the
    /// force or the point's displacement over the `baseline` (force, displacement) reaches its
    /// limit; then the stage returns. The travel, m.
    fn search(&mut self, baseline: (f64, f64)) -> Result<f64, ExperimentError> {
        self.d.enter(Phase::Search);
        let max_travel = self.settings.max_travel;
        let (f0, x0) = baseline;
        let mut stage = 0.0;
        let mut travel = max_travel;
        while stage < max_travel {
            let next = (stage + max_travel / SEARCH_STEPS).min(max_travel);
            self.move_stage(stage, next)?;
            stage = next;
            let (f, x, _) = self.read(stage)?;
            if f - f0 >= self.settings.max_force || x - x0 >= self.settings.max_displacement {
                travel = stage;
                break;
            }
        }
        self.d.enter(Phase::Return);
        self.move_stage(stage, 0.0)?;
        Ok(travel)
    }

    /// Sample: `samples` stage positions spread evenly over `travel`, each held and averaged.
    /// The `(stage, force over the baseline)` samples and the point's displacements, from the
    /// baseline's `(0, 0)`.
    fn sample(&mut self, travel: f64, (f0, x0): (f64, f64)) -> Result<Samples, ExperimentError> {
        self.d.enter(Phase::Sample);
        let count = self.settings.samples;
        let mut samples = vec![(0.0, 0.0)];
        let mut displacements = vec![0.0];
        let mut stage = 0.0;
        for i in 1..=count {
            let target = travel * i as f64 / count as f64;
            self.move_stage(stage, target)?;
            stage = target;
            let (f, x) = self.average(stage)?;
            samples.push((stage, f - f0));
            displacements.push(x - x0);
        }
        Ok((samples, displacements))
    }

    /// The gauge's force, the point's displacement along `n` and the tip, at stage position
    /// `stage`.
    fn read(&mut self, stage: f64) -> Result<(f64, f64, Point), ExperimentError> {
        let phase = self.d.phase;
        let g = gauge(self.d)?
            .read()
            .map_err(|source| ExperimentError::Rig { phase, source })?;
        let moved = if self.tracked {
            // The tip follows the point along n through the frictionless tip (they agree to
            // solver precision); the point is read directly.
            let (robot, point) = (self.robot, self.point);
            (self.d.control_points(robot + 1)?[robot][point.index()] - self.p0).dot(&self.n)
        } else {
            stage - g.force_n / self.k_g
        };
        Ok((g.force_n, moved, g.tip))
    }

    /// One tick, its saturation noted and every sample period recorded.
    fn step(&mut self, stage: f64) -> Result<(), ExperimentError> {
        self.d.tick()?;
        self.saturated |= self.d.state.joints.iter().any(|j| j.saturated);
        if self.d.ticks % self.every == 0 {
            let (force_n, moved, tip) = self.read(stage)?;
            let reading = ProbeReading {
                stage_m: stage,
                force_n,
                tip,
                direction: self.n,
                point_displacement_m: moved,
            };
            self.d.sample(self.robots, None, Some(&reading))?;
        }
        Ok(())
    }

    /// Holds the stage at `stage` for `hold` seconds; the reading (force, displacement)
    /// averaged over the second half.
    fn average(&mut self, stage: f64) -> Result<(f64, f64), ExperimentError> {
        let ticks = (self.settings.hold / self.d.rig.period())
            .round()
            .max(MIN_HOLD_TICKS) as u64;
        let (mut f, mut x, mut count) = (0.0, 0.0, 0.0);
        for i in 0..ticks {
            self.step(stage)?;
            if i >= ticks / 2 {
                let (fi, xi, _) = self.read(stage)?;
                f += fi;
                x += xi;
                count += 1.0;
            }
        }
        Ok((f / count, x / count))
    }

    /// Moves the stage from `from` to `to` at `stage_speed`.
    fn move_stage(&mut self, from: f64, to: f64) -> Result<(), ExperimentError> {
        let ds = self.settings.stage_speed * self.d.rig.period();
        let mut s = from;
        while (to - s).abs() > 0.0 {
            s = if to > s {
                (s + ds).min(to)
            } else {
                (s - ds).max(to)
            };
            let phase = self.d.phase;
            if let Some(g) = self.d.rig.gauge() {
                g.set_stage(s)
                    .map_err(|source| ExperimentError::Rig { phase, source })?;
            }
            self.step(s)?;
        }
        Ok(())
    }
}

/// The rig's force gauge, or the error that the probe needs one.
fn gauge<'d>(d: &'d mut Driver<'_>) -> Result<&'d mut dyn ForceGauge, ExperimentError> {
    d.rig.gauge().ok_or(ExperimentError::NoSensor {
        sensor: SensorKind::ForceGauge,
        needed_for: "probe",
    })
}

/// Slope at zero of the least-squares polynomial `F = c + a x + b x² + ...` of the given degree
/// through the samples: `a`. The loop stiffens measurably under load (about 6 % at 0.4 N at the
/// centre of the prototype's symmetric arch), which the slope of a straight-line fit would fold
/// in (3-6 % high); the intercept takes up the servos' one-count dead band. Over 20 points of four
/// configurations a cubic over 1 N / 0.3 mm with 0.8 s holds came within 0.09 % of the analytic
/// values, a quadratic over 0.6 N / 0.15 mm within 0.6 %, a straight line within 6 %.
fn fit_slope(x: &[f64], samples: &[(f64, f64)], degree: usize) -> f64 {
    let degree = degree.clamp(1, 4);
    let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    let m = degree + 1;
    let mut ata = nalgebra::DMatrix::<f64>::zeros(m, m);
    let mut atf = nalgebra::DVector::<f64>::zeros(m);
    for (xi, s) in x.iter().zip(samples) {
        let u = xi / scale;
        let row = nalgebra::DVector::from_fn(m, |i, _| u.powi(i as i32));
        ata += &row * row.transpose();
        atf += &row * s.1;
    }
    match ata.try_inverse() {
        Some(inv) => (inv * atf)[1] / scale,
        None => f64::NAN,
    }
}
