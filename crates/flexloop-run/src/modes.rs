//! The spring part's small oscillations with the actuators held, two ways side by side: the
//! analytic modes of the model (`flexloop_model::statics::spring_part_modes`, the generalised
//! eigenproblem `K_r x = ω² M_r x`) and the modes measured in the scene's simulation, each from
//! a free response started along the analytic shape (`flexloop modes`).
//!
//! Measured per mode: the frequency from the upward zero crossings of the modal coordinate
//! `s = φᵀ M δθ / φᵀ M φ`, and the shape as the principal direction (largest singular vector)
//! of the elastic angles' excursions `δθ(t)` over the run, compared with the analytic shape by
//! the modal assurance criterion `MAC = (φᵀ M ψ)² / (φᵀ M φ · ψᵀ M ψ)` (1 for the same shape).

use flexloop_model::mechanism::{LoopGeometry, Mechanism};
use flexloop_model::statics::{
    self, restore_closure, spring_part_mass_matrix, spring_part_modes, Equilibrium, SolveOptions,
    Start, StaticsError,
};
use flexloop_scene::Scene;
use flexloop_sim::{Placement, SimError, Simulation};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use thiserror::Error;

/// The free response starts with this excursion at the joint that moves most, rad: small
/// enough for the linearisation (a frequency shifts with the square of the amplitude), large
/// against the closure's 1e-12 rad noise.
pub const START_AMPLITUDE_RAD: f64 = 2e-3;

/// Periods of a mode's analytic frequency that its free response runs for.
pub const PERIODS: f64 = 30.0;

/// Upward zero crossings a free response needs before its frequency counts as measured.
pub const MIN_CROSSINGS: usize = 10;

/// Why the modes could not be computed or measured.
#[derive(Debug, Error)]
pub enum ModesError {
    /// The model's equilibrium or its modes failed.
    #[error(transparent)]
    Statics(#[from] StaticsError),
    /// The equilibrium is unstable: it has no oscillation about it.
    #[error("the equilibrium at these angles is unstable (smallest reduced-Hessian eigenvalue {0:.3e} N·m/rad): it has no small oscillations; choose other actuator angles")]
    Unstable(f64),
    /// The simulated world could not be built or stepped.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A displaced shape could not be put back on the loop's closure.
    #[error("mode {mode}: the shape displaced along it does not close the loop")]
    NoClosure {
        /// The mode, from 1.
        mode: usize,
    },
}

/// One mode, analytic and measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeComparison {
    /// The mode, from 1 (lowest first).
    pub mode: usize,
    /// The model's natural frequency, Hz.
    pub analytic_hz: f64,
    /// The frequency of the simulated free response, Hz; `None` when it crossed zero fewer than
    /// [`MIN_CROSSINGS`] times (a response damped out too soon).
    pub simulated_hz: Option<f64>,
    /// The model's shape over the free elastic angles, rad, scaled to 1 at its largest joint.
    pub analytic_shape: Vec<f64>,
    /// The simulated response's principal shape, rad, scaled to 1 at its largest joint and
    /// signed like the analytic one.
    pub simulated_shape: Vec<f64>,
    /// The modal assurance criterion between the two shapes (mass-weighted), 0 to 1.
    pub mac: f64,
}

/// The modes at one configuration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModesReport {
    /// Actuator angles held, rad.
    pub q: Vec<f64>,
    /// The simulation's step, s.
    pub timestep_s: f64,
    /// Every mode of the spring part with the actuators held, lowest first.
    pub modes: Vec<ModeComparison>,
}

/// The analytic and the simulated modes of `scene`'s mechanism held at actuator angles `q`,
/// simulated at the scene's step. The spring joints' damping is set to zero for both: the
/// model's modes are the undamped ones, and a damped response dies out within a few periods.
pub fn compare_modes(scene: &Scene, q: &[f64]) -> Result<ModesReport, ModesError> {
    let mut undamped = scene.clone();
    undamped.mechanism.spring.joint_damping = 0.0;
    let scene = &undamped;
    let mech = &scene.mechanism;
    let eq = statics::solve(mech, q, Start::Scratch, &[], &SolveOptions::default())?;
    if !eq.stable {
        return Err(ModesError::Unstable(eq.min_reduced_eigenvalue));
    }
    let mass = spring_part_mass_matrix(mech, &eq);
    let modes = spring_part_modes(mech, &eq)?
        .into_iter()
        .enumerate()
        .map(|(i, mode)| {
            let duration = PERIODS / mode.frequency_hz;
            let response = free_response(scene, &eq, &mode.shape, duration)
                .and_then(|r| r.ok_or(ModesError::NoClosure { mode: i + 1 }))?;
            Ok(compare(
                i + 1,
                mode.frequency_hz,
                &mode.shape,
                &response,
                &mass,
            ))
        })
        .collect::<Result<_, ModesError>>()?;
    Ok(ModesReport {
        q: q.to_vec(),
        timestep_s: scene.simulation.timestep,
        modes,
    })
}

/// A simulated free response: the times and the elastic angles' excursions from `eq`.
struct Response {
    times: Vec<f64>,
    excursions: Vec<DVector<f64>>,
}

/// Releases the scene's robot, actuators locked, from `eq` displaced along `shape`, and records
/// its elastic angles for `duration` s; `None` when the displaced shape does not close.
fn free_response(
    scene: &Scene,
    eq: &Equilibrium,
    shape: &DVector<f64>,
    duration: f64,
) -> Result<Option<Response>, ModesError> {
    let mech = &scene.mechanism;
    let Some(start) = displaced(mech, eq, &(shape * (START_AMPLITUDE_RAD / shape.amax()))) else {
        return Ok(None);
    };
    let mut sim = Simulation::new(scene.simulation);
    let r = sim.add_robot_at(mech, &scene.drive, Placement::default(), &start)?;
    sim.robots[r].locked = true;
    let mut response = Response {
        times: Vec::new(),
        excursions: Vec::new(),
    };
    while sim.time < duration {
        sim.step()?;
        let theta = sim.robots[r].elastic_angles(&sim.world);
        response.times.push(sim.time);
        // The simulation's free elastic angles, in the model's order.
        let excursion: Vec<f64> = theta.iter().zip(&eq.theta).map(|(a, b)| a - b).collect();
        response.excursions.push(DVector::from_vec(excursion));
    }
    Ok(Some(response))
}

/// `eq` with its free elastic angles moved by `delta` and put back on the closure.
fn displaced(mech: &Mechanism, eq: &Equilibrium, delta: &DVector<f64>) -> Option<Equilibrium> {
    let moved = eq
        .theta
        .iter()
        .zip(delta.iter())
        .map(|(a, d)| a + d)
        .collect();
    let theta = restore_closure(mech, &eq.tips, moved)?;
    let mut out = eq.clone();
    out.theta_e = LoopGeometry::new(&mech.spring, eq.tips, &theta).theta_e();
    out.theta = theta;
    Some(out)
}

/// Mode `mode`'s analytic frequency and shape against what its free response shows.
fn compare(
    mode: usize,
    analytic_hz: f64,
    shape: &DVector<f64>,
    response: &Response,
    mass: &DMatrix<f64>,
) -> ModeComparison {
    let weights = mass * shape;
    let norm = shape.dot(&weights);
    let modal: Vec<f64> = response
        .excursions
        .iter()
        .map(|d| d.dot(&weights) / norm)
        .collect();
    let principal = principal_shape(&response.excursions, shape);
    let mac =
        shape.dot(&(mass * &principal)).powi(2) / (norm * principal.dot(&(mass * &principal)));
    ModeComparison {
        mode,
        analytic_hz,
        simulated_hz: crossing_frequency(&response.times, &modal),
        analytic_shape: unit_peak(shape).iter().copied().collect(),
        simulated_shape: unit_peak(&principal).iter().copied().collect(),
        mac,
    }
}

/// The frequency of a signal from its upward zero crossings (linearly interpolated), Hz.
fn crossing_frequency(times: &[f64], signal: &[f64]) -> Option<f64> {
    let crossings: Vec<f64> = times
        .windows(2)
        .zip(signal.windows(2))
        .filter(|(_, s)| s[0] < 0.0 && s[1] >= 0.0)
        .map(|(t, s)| t[0] + (t[1] - t[0]) * (-s[0]) / (s[1] - s[0]))
        .collect();
    (crossings.len() >= MIN_CROSSINGS)
        .then(|| (crossings.len() - 1) as f64 / (crossings[crossings.len() - 1] - crossings[0]))
}

/// The excursions' principal direction (the left singular vector of the largest singular value
/// of the joints × samples matrix), signed to agree with `like`.
fn principal_shape(excursions: &[DVector<f64>], like: &DVector<f64>) -> DVector<f64> {
    let n = like.len();
    let samples = DMatrix::from_fn(n, excursions.len(), |i, j| excursions[j][i]);
    // The n × n scatter matrix's leading eigenvector is the leading left singular vector.
    let scatter = &samples * samples.transpose();
    let eig = scatter.symmetric_eigen();
    let lead = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(lead).into_owned();
    if v.dot(like) < 0.0 {
        -v
    } else {
        v
    }
}

/// `v` scaled to 1 at its largest component (by magnitude), keeping its sign.
fn unit_peak(v: &DVector<f64>) -> DVector<f64> {
    let peak = v
        .iter()
        .copied()
        .fold(0.0_f64, |m, x| if x.abs() > m.abs() { x } else { m });
    if peak == 0.0 {
        v.clone()
    } else {
        v / peak.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sampled_sine_has_its_frequency() {
        let f = 7.3;
        let times: Vec<f64> = (0..20_000).map(|i| i as f64 * 1e-4).collect();
        let signal: Vec<f64> = times
            .iter()
            .map(|t| (std::f64::consts::TAU * f * t - 0.4).sin())
            .collect();
        let measured = crossing_frequency(&times, &signal).unwrap();
        assert!((measured / f - 1.0).abs() < 1e-6, "{measured}");
        assert!(crossing_frequency(&times[..1000], &signal[..1000]).is_none());
    }

    #[test]
    fn the_principal_shape_of_a_pure_mode_is_that_mode() {
        let shape = DVector::from_vec(vec![0.2, -1.0, 0.5]);
        let other = DVector::from_vec(vec![1.0, 0.3, 0.2]);
        let excursions: Vec<DVector<f64>> = (0..500)
            .map(|i| {
                let t = i as f64 * 1e-3;
                &shape * (30.0 * t).sin() + &other * (1e-3 * (97.0 * t).sin())
            })
            .collect();
        let p = unit_peak(&principal_shape(&excursions, &shape));
        assert!((&p - unit_peak(&shape)).amax() < 1e-2, "{p}");
    }
}
