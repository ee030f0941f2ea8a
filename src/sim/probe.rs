//! The force-gauge probe of the paper's experiment: a gauge on a linear stage pushes a control
//! point slowly along a direction; the reaction force is recorded against the stage
//! displacement and the stiffness is the slope of a linear fit over a small range.
//!
//! Model: the stage is a kinematic body moved along `n`; the gauge is a stiff spring of rate
//! `k_g` with a critical damper between the stage and a light tip body, which a prismatic joint
//! keeps on the stage's axis. flexloop applies the gauge force itself each step (a force-based
//! prismatic motor on that joint was measured to act with half its nominal rate here). The tip is
//! frictionless: a pin-slot joint lets the control point slide freely across `n` and turn, and
//! transmits force only along `n`. The gauge reads `F = k_g (stage − tip)·n`. The point's own displacement along `n` is the stage's less the
//! gauge's deflection `F/k_g` (a real gauge's compliance is known and subtracted the same way);
//! the fit of `F` against it is the measured probe stiffness.

use super::{ForceGauge, Placement, SimError, SimSettings, Simulation};
use crate::mechanism::{DriveModel, Mechanism, Point};
use crate::statics::{self, probe_stiffness, SolveOptions, Start, StiffnessMethod};
use rapier2d_f64::prelude::*;

/// Settings of a probe measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeSettings {
    /// Gauge spring rate, N/m.
    pub gauge_stiffness: f64,
    /// Tip mass, kg.
    pub tip_mass: f64,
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
}

impl Default for ProbeSettings {
    fn default() -> Self {
        ProbeSettings {
            gauge_stiffness: 2e4,
            tip_mass: 5e-3,
            max_travel: 1.5e-3,
            max_force: 1.0,
            max_displacement: 3e-4,
            samples: 12,
            stage_speed: 2e-3,
            hold: 0.8,
            resolution_fraction: 0.5,
            fit_degree: 3,
        }
    }
}

/// What a probe measurement found.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeMeasurement {
    /// Control point, 0-based.
    pub point: usize,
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

/// What the gauge reads at one moment of a probe measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeReading {
    /// Stage displacement along the push direction from where the point settled, m.
    pub stage_m: f64,
    /// Gauge force (pushing the point along `direction`), N.
    pub force_n: f64,
    /// Where the gauge's tip is, world frame, m.
    pub tip: Point,
    /// Push direction (unit).
    pub direction: Point,
    /// The control point's displacement along `direction` from where it settled, m.
    pub point_displacement_m: f64,
}

/// What an observer of a probe measurement sees every 10 ms: the world and the gauge.
pub type ProbeObserver<'a> = dyn FnMut(&Simulation, &ProbeReading) + 'a;

/// What to probe: a robot of `mechanism` driven by `drive` holding actuator angles `q`, pushed
/// at control point `point` (0-based) along `direction`.
#[derive(Debug, Clone, Copy)]
pub struct ProbeRequest<'a> {
    /// The mechanism.
    pub mechanism: &'a Mechanism,
    /// Its drive (servo limits, encoders).
    pub drive: &'a DriveModel,
    /// Actuator angles held, rad (left chain first).
    pub q: &'a [f64],
    /// Control point, 0-based.
    pub point: usize,
    /// Push direction (normalised here).
    pub direction: Point,
}

/// Settles the robot of `req`, pushes its control point with the gauge and fits the stiffness.
pub fn measure_probe_stiffness(
    req: &ProbeRequest<'_>,
    settings: &ProbeSettings,
    sim_settings: SimSettings,
) -> Result<ProbeMeasurement, SimError> {
    measure_probe_stiffness_observed(req, settings, sim_settings, &mut |_, _| {})
}

/// As [`measure_probe_stiffness`], calling `observer` every 10 ms of the push (from when the
/// gauge touches), e.g. to stream the measurement to a viewer.
pub fn measure_probe_stiffness_observed(
    req: &ProbeRequest<'_>,
    settings: &ProbeSettings,
    sim_settings: SimSettings,
    observer: &mut ProbeObserver<'_>,
) -> Result<ProbeMeasurement, SimError> {
    let ProbeRequest {
        mechanism,
        drive,
        q,
        point,
        direction,
    } = *req;
    if point >= mechanism.control_points.len() {
        return Err(SimError::Build(format!(
            "control point P{} does not exist (the mechanism has P1..P{})",
            point + 1,
            mechanism.control_points.len()
        )));
    }
    let n = direction
        .try_normalize(1e-12)
        .ok_or_else(|| SimError::Build("the probe direction is zero".into()))?;
    let eq = statics::solve(mechanism, q, Start::Scratch, &[], &SolveOptions::default())?;
    let analytic = if eq.stable {
        statics::control_point_stiffness(mechanism, &eq, StiffnessMethod::Exact)?
            .get(point)
            .and_then(|p| probe_stiffness(&p.compliance, n))
    } else {
        None
    };

    let mut sim = Simulation::new(sim_settings);
    let r = sim.add_robot(mechanism, drive, Placement::default(), q)?;
    sim.settle(2e-3, 5.0)?;
    let p0 = sim.robots[r].control_point_world(&sim.world, point);
    let cp = mechanism.control_points[point];
    let link = sim.robots[r].spring_links[cp.link];
    let link_len = mechanism.spring.link_lengths[cp.link];
    let angle = n.y.atan2(n.x);
    // Stage and tip start at the point, the stage frame's x axis along n.
    let stage = sim.world.insert_body(
        RigidBodyBuilder::kinematic_position_based()
            .translation(Vector::new(p0.x, p0.y))
            .rotation(angle),
    );
    let tip = sim.world.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(p0.x, p0.y))
            .rotation(angle)
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(Vector::ZERO, settings.tip_mass, 1e-8)),
    );
    let k_g = settings.gauge_stiffness;
    let rail = PrismaticJointBuilder::new(Vector::X)
        .contacts_enabled(false)
        .build();
    sim.world.insert_impulse_joint(stage, tip, rail);
    sim.gauges.push(ForceGauge {
        stage,
        tip,
        direction: n,
        stiffness: k_g,
        // Critically damped: c = 2 sqrt(k m).
        damping: 2.0 * (k_g * settings.tip_mass).sqrt(),
    });
    // Frictionless tip: the point slides along the tip's y axis (across n) and turns freely.
    let local_point = Vector::new(cp.fraction * link_len, 0.0);
    let slot = PinSlotJointBuilder::new(Vector::Y)
        .local_anchor1(Vector::ZERO)
        .local_anchor2(local_point)
        .contacts_enabled(false)
        .build();
    sim.world.insert_impulse_joint(tip, link, slot);
    sim.run_for(0.1)?;

    let gauge = *sim.gauges.last().expect("the gauge just added");
    let saturated_before = sim.robots[r].saturated_steps;
    let read = |sim: &Simulation| -> (f64, f64) {
        // The tip follows the point along n through the pin-slot joint (checked: they agree to
        // solver precision); the point is read directly.
        let p = sim.robots[r].control_point_world(&sim.world, point);
        let moved = (p - p0).dot(&n);
        (gauge.force(&sim.world), moved)
    };
    let dt = sim_settings.timestep;
    let every = ((0.01 / dt).round() as u64).max(1);
    let mut watch = |sim: &Simulation, stage_m: f64| {
        if sim.steps % every == 0 {
            let (force_n, moved) = read(sim);
            let t = sim.world.bodies[tip].translation();
            observer(
                sim,
                &ProbeReading {
                    stage_m,
                    force_n,
                    tip: Point::new(t.x, t.y),
                    direction: n,
                    point_displacement_m: moved,
                },
            );
        }
    };
    let (f0, x0) = average(&mut sim, settings.hold, read, 0.0, &mut watch)?;
    // A first slow push finds the travel that reaches the force limit; the samples then spread
    // evenly over it.
    let mut stage_d = 0.0;
    let move_stage = |sim: &mut Simulation,
                      from: f64,
                      to: f64,
                      watch: &mut dyn FnMut(&Simulation, f64)|
     -> Result<(), SimError> {
        let mut d = from;
        while (to - d).abs() > 0.0 {
            let step = settings.stage_speed * dt;
            d = if to > d {
                (d + step).min(to)
            } else {
                (d - step).max(to)
            };
            let p = p0 + n * d;
            sim.world.bodies[stage].set_next_kinematic_translation(Vector::new(p.x, p.y));
            sim.step()?;
            watch(sim, d);
        }
        Ok(())
    };
    let mut travel = settings.max_travel;
    while stage_d < settings.max_travel {
        let next = (stage_d + settings.max_travel / 50.0).min(settings.max_travel);
        move_stage(&mut sim, stage_d, next, &mut watch)?;
        stage_d = next;
        let (f, x) = read(&sim);
        if f - f0 >= settings.max_force || x - x0 >= settings.max_displacement {
            travel = stage_d;
            break;
        }
    }
    move_stage(&mut sim, stage_d, 0.0, &mut watch)?;
    let (f0, x0) = {
        let (f, x) = average(&mut sim, settings.hold, read, 0.0, &mut watch)?;
        (0.5 * (f + f0), 0.5 * (x + x0))
    };
    let mut samples = vec![(0.0, 0.0)];
    let mut displacements = vec![0.0];
    stage_d = 0.0;
    for i in 1..=settings.samples {
        let target = travel * i as f64 / settings.samples as f64;
        move_stage(&mut sim, stage_d, target, &mut watch)?;
        stage_d = target;
        let (f, x) = average(&mut sim, settings.hold, read, stage_d, &mut watch)?;
        samples.push((stage_d, f - f0));
        displacements.push(x - x0);
    }
    // The baseline sample is left out of the fit: it is taken before the tip bears load, while
    // the servos sit anywhere within one encoder count (a dead band of a few µm at the point).
    let slope = fit_slope(&displacements[1..], &samples[1..], settings.fit_degree);
    let limit = settings.resolution_fraction * k_g;
    let beyond = !(slope.is_finite() && slope > 0.0 && slope < limit);
    Ok(ProbeMeasurement {
        point,
        direction: n,
        samples,
        point_displacements: displacements,
        measured_stiffness: if beyond { limit } else { slope },
        beyond_resolution: beyond,
        analytic_stiffness: analytic,
        torque_saturated: sim.robots[r].saturated_steps > saturated_before,
    })
}

/// Holds the stage at `stage_m` for `hold` seconds and averages the reading over the second half.
fn average(
    sim: &mut Simulation,
    hold: f64,
    read: impl Fn(&Simulation) -> (f64, f64),
    stage_m: f64,
    watch: &mut dyn FnMut(&Simulation, f64),
) -> Result<(f64, f64), SimError> {
    let steps = (hold / sim.settings().timestep).round().max(2.0) as usize;
    let (mut f, mut x, mut count) = (0.0, 0.0, 0.0);
    for i in 0..steps {
        sim.step()?;
        watch(sim, stage_m);
        if i >= steps / 2 {
            let (fi, xi) = read(sim);
            f += fi;
            x += xi;
            count += 1.0;
        }
    }
    Ok((f / count, x / count))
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
