//! The paper's equilibrium solver: gradient projection (Eq. 4),
//! `θ̇_E = h (I − J⁺J)(−k_1 θ_1 … −k_Ne θ_Ne)ᵀ`, iterated until the projected gradient is small.
//!
//! Each explicit step is followed by the closure restoration the continuous law leaves implicit
//! (a discrete step drifts off the constraint). The gain `h` is `1 / λ_max(∇²E)` bounded by
//! `Σ k`, halved whenever a step would raise the energy. It converges linearly, at a rate set by
//! the conditioning of the reduced Hessian: it is the baseline the Newton solver is measured
//! against, not a production path.

use super::equilibrium::{evaluate, restore_closure, SolveOptions};
use super::{PointLoad, StaticsError};
use crate::mechanism::{Mechanism, Tips};

pub(crate) fn run(
    mech: &Mechanism,
    tips: &Tips,
    mut theta: Vec<f64>,
    loads: &[PointLoad],
    options: &SolveOptions,
) -> Result<(Vec<f64>, usize), StaticsError> {
    let k_max = mech.spring.max_rate();
    let k_sum: f64 = mech.spring.spring_rates.iter().sum();
    let singular = || StaticsError::singular(mech, tips);
    let mut gain = 1.0 / k_sum;
    let mut ev = evaluate(mech, tips, &theta, loads).ok_or_else(singular)?;
    for iteration in 0..options.max_iterations {
        let rnorm = ev.reduced_gradient_norm() / k_max;
        if !rnorm.is_finite() {
            return Err(singular());
        }
        if rnorm <= options.tolerance {
            return Ok((theta, iteration));
        }
        // Eq. 4: (I − G⁺G)(−∇E), with G⁺ = Gᵀ(GGᵀ)⁻¹ (the evaluation's projected gradient).
        let step = -&ev.projected_gradient;
        loop {
            let trial: Vec<f64> = theta
                .iter()
                .zip(step.iter())
                .map(|(t, s)| t + gain * s)
                .collect();
            let next = restore_closure(mech, tips, trial)
                .and_then(|t| evaluate(mech, tips, &t, loads).map(|e| (t, e)));
            match next {
                Some((t, e)) if e.merit <= ev.merit + 16.0 * f64::EPSILON * ev.merit.abs() => {
                    theta = t;
                    ev = e;
                    break;
                }
                _ => {
                    gain *= 0.5;
                    if gain < 1e-12 / k_sum {
                        return Err(StaticsError::NotConverged {
                            iterations: iteration + 1,
                            reduced_gradient: rnorm,
                            tolerance: options.tolerance,
                        });
                    }
                }
            }
        }
    }
    Err(StaticsError::NotConverged {
        iterations: options.max_iterations,
        reduced_gradient: ev.reduced_gradient_norm() / k_max,
        tolerance: options.tolerance,
    })
}
