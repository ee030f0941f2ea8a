//! The flexibility planner: actuator angles that hold the main control point at its target
//! (hard constraint) and bring the stiffness distribution as close to the targets as the
//! redundancy allows (least squares in log-stiffness), within the joint limits, the geometric
//! rules and a stability margin (`docs/model.md` §6; paper Sec. 3.2).
//!
//! Method, deterministic:
//! 1. *Seeds*: a Halton sample of the joint-limit box, each solved from scratch; the feasible ones
//!    nearest the main target are pulled onto the main-point manifold `p_m(q) = target` by
//!    minimum-norm Newton steps (`q ← q − J_m⁺ e`) with continuation of the equilibrium.
//! 2. *Local solve* from the best few: Levenberg–Marquardt on the log-stiffness residuals in the
//!    tangent space of the manifold (null space of `J_m`), each trial step pulled back onto the
//!    manifold; the inequality rules enter as a log barrier `−μ Σ ln(h/scale)` whose weight μ is
//!    lowered from 1e-2 to 1e-6 (an interior-point continuation), so the plan ends strictly
//!    inside every rule and a rule that limits the result shows as binding.
//! 3. Every candidate is re-solved from scratch (the arch bulging toward +y) and judged on that
//!    equilibrium, so the plan is the one `flexloop stiffness` reproduces.
//!
//! Derivatives are exact (`statics::sensitivity`).

use super::constraints::{crossing_links, slacks, PlannerLimits, Slack};
use super::targets::{log_residuals, StiffnessTarget};
use flexloop_model::mechanism::{LoopGeometry, Mechanism, Point};
use flexloop_model::statics::{
    self, null_space_basis, sensitivity_for, Equilibrium, SolveOptions, Start, StaticsError,
};
use nalgebra::{DMatrix, DVector, Matrix2};
use thiserror::Error;

/// What to plan for.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    /// The main control point, 0-based.
    pub main_point: usize,
    /// Where the main point must be, m.
    pub main_target: Point,
    /// Stiffness targets.
    pub targets: Vec<StiffnessTarget>,
    /// Relative tolerance within which a target counts as met (0.1 = 10 %).
    pub tolerance: f64,
}

/// How one target came out.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetOutcome {
    /// The target asked for.
    pub target: StiffnessTarget,
    /// Achieved probe stiffness along the target's direction, N/m (probe targets).
    pub achieved_probe: Option<f64>,
    /// Achieved stiffness matrix, N/m (matrix targets, where it exists).
    pub achieved_matrix: Option<Matrix2<f64>>,
    /// Relative error `|achieved − target| / target` (Frobenius norms for matrices).
    pub relative_error: f64,
    /// Whether the relative error is within the request's tolerance.
    pub met: bool,
}

/// A planned configuration.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Actuator angles, rad.
    pub q: Vec<f64>,
    /// The equilibrium at `q` (from scratch).
    pub equilibrium: Equilibrium,
    /// Main point position, m.
    pub main_position: Point,
    /// Distance of the main point from its target, m.
    pub main_error: f64,
    /// Per target.
    pub outcomes: Vec<TargetOutcome>,
    /// Whether every target is met.
    pub all_met: bool,
    /// Local-solver iterations, summed over all starts.
    pub iterations: usize,
    /// The rules active at the plan (slack under 1 % of scale), e.g. `stability margin`.
    pub binding: Vec<String>,
    /// The least-squares objective `½ Σ w (ln s − ln s_d)²` at the plan.
    pub objective: f64,
}

/// Why no plan could be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// The request itself is inconsistent.
    #[error("impossible plan request: {0}")]
    InvalidRequest(String),
    /// The main point cannot be brought to its target within the rules.
    #[error(
        "control point P{point} cannot be held at ({x:.4}, {y:.4}) m within the joint limits, the geometric rules and the stability margin (closest reached: {closest:.4} m away); choose a target nearer the arch"
    )]
    Unreachable {
        /// Main point, 1-based.
        point: usize,
        /// Target x, m.
        x: f64,
        /// Target y, m.
        y: f64,
        /// Smallest distance any seed reached, m.
        closest: f64,
    },
    /// The statics failed where it should not.
    #[error(transparent)]
    Statics(#[from] StaticsError),
}

/// Main-point tolerance of a plan, m (the hard constraint holds to this).
pub const MAIN_POINT_TOLERANCE: f64 = 1e-9;

/// Halton seeds in the joint-limit box.
const SEEDS: usize = 400;
/// Seeds nearest the main target pulled onto the main-point manifold.
const RESTORED_SEEDS: usize = 24;
/// Restored seeds a local solve starts from.
const LOCAL_STARTS: usize = 8;
/// The log barrier's weights, one local solve stage each, decreasing.
const BARRIER_WEIGHTS: [f64; 5] = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6];
/// Two restored seeds are distinct when some actuator angle differs by more than this, rad.
const DISTINCT_SEEDS: f64 = 1e-3;
/// A unit direction's norm may differ from 1 by less than this.
const UNIT_TOLERANCE: f64 = 1e-9;
/// A stiffness matrix is symmetric when its off-diagonal entries differ by less than this share
/// of its norm.
const SYMMETRY_TOLERANCE: f64 = 1e-12;
/// The elastic angles of an equilibrium on the scratch branch agree with the one solved from
/// scratch to this, rad.
const SAME_BRANCH: f64 = 1e-7;

/// The largest move of any joint in one step of [`Planner::restore`] (minimum-norm Newton
/// toward the main target), rad. The two step caps bound a joint-space step's largest
/// component alike ([`cap_step`]) but for two purposes: a restoring step starts from a Halton
/// seed far from the manifold and is halved until it gets closer, so a wide cap lets seeds
/// travel; a tangent step is restored onto the manifold right after, so a tighter cap keeps it
/// where that restoration holds to the same branch. They stay apart: with one value the plans
/// (and every grasp built on them) would move.
const RESTORE_STEP_CAP: f64 = 0.2;
/// The largest move of any joint in one Levenberg–Marquardt step of [`Planner::local_solve`]
/// in the manifold's tangent space, rad (see [`RESTORE_STEP_CAP`]).
const TANGENT_STEP_CAP: f64 = 0.1;
/// Newton steps of a restoration.
const RESTORE_ITERATIONS: usize = 40;
/// Halvings of a restoring step that does not bring the main point closer.
const RESTORE_HALVINGS: usize = 8;
/// The main point's distance to its target below which the restoration switches to chord
/// iterations with the last Jacobian, m.
const CHORD_DISTANCE: f64 = 1e-4;
/// Chord iterations of a restoration's end.
const CHORD_ITERATIONS: usize = 20;
/// Levenberg–Marquardt iterations per barrier weight.
const LOCAL_ITERATIONS: usize = 80;
/// The damping a barrier weight's solve starts from, a share of the reduced Hessian's trace.
const INITIAL_DAMPING: f64 = 1e-3;
/// The smallest damping an accepted step may bring it down to.
const MIN_DAMPING: f64 = 1e-9;
/// Above this damping no step is tried any more: the solve for that weight has converged.
const MAX_DAMPING: f64 = 1e8;
/// Steps rejected in a row (their merit not lower) before the solve gives up on the weight.
const MAX_REJECTIONS: usize = 6;
/// The damping's factor after an accepted step.
const DAMPING_DECREASE: f64 = 0.25;
/// The damping's factor after a rejected step.
const DAMPING_INCREASE: f64 = 8.0;
/// The damping's factor when the damped reduced Hessian is not positive definite.
const DAMPING_INCREASE_INDEFINITE: f64 = 10.0;
/// The tangent gradient's norm below which a barrier weight's solve has converged.
const GRADIENT_TOLERANCE: f64 = 1e-12;
/// The solve has converged when the undamped Gauss–Newton step promises less than this share
/// of `1 + |merit|`.
const PREDICTED_DECREASE_TOLERANCE: f64 = 1e-10;
/// Floor of the reduced Hessian's trace that scales the damping.
const MIN_TRACE: f64 = 1e-12;
/// An accepted step that moved no joint more than this has stalled the solve, rad.
const STALLED_STEP: f64 = 1e-12;

/// The planner for one mechanism.
#[derive(Debug, Clone)]
pub struct Planner<'a> {
    mech: &'a Mechanism,
    limits: PlannerLimits,
}

/// One evaluated configuration.
#[derive(Debug, Clone)]
struct State {
    q: Vec<f64>,
    eq: Equilibrium,
    slacks: Vec<Slack>,
    residuals: DVector<f64>,
    residual_jacobian: DMatrix<f64>,
    main: Point,
    main_jacobian: DMatrix<f64>,
}

impl State {
    fn least_squares(&self) -> f64 {
        0.5 * self.residuals.norm_squared()
    }

    fn merit(&self, mu: f64) -> f64 {
        self.least_squares()
            - mu * self
                .slacks
                .iter()
                .map(|s| (s.value / s.scale).ln())
                .sum::<f64>()
    }
}

impl<'a> Planner<'a> {
    /// A planner with the given limits.
    pub fn new(mech: &'a Mechanism, limits: PlannerLimits) -> Self {
        Planner { mech, limits }
    }

    /// Checks a request for consistency.
    pub fn validate(&self, req: &PlanRequest) -> Result<(), PlanError> {
        let count = self.mech.control_points.len();
        let bad = |m: String| Err(PlanError::InvalidRequest(m));
        if req.main_point >= count {
            return bad(format!(
                "main point P{} does not exist (the mechanism has P1..P{count})",
                req.main_point + 1
            ));
        }
        if !req.main_target.x.is_finite() || !req.main_target.y.is_finite() {
            return bad("the main target position is not finite".into());
        }
        if !(req.tolerance.is_finite() && req.tolerance > 0.0) {
            return bad(format!(
                "tolerance {} must be a positive fraction",
                req.tolerance
            ));
        }
        if req.targets.is_empty() {
            return bad("no stiffness target given".into());
        }
        for t in &req.targets {
            let p = t.point() + 1;
            if t.point() >= count {
                return bad(format!(
                    "stiffness target at P{p}, but the mechanism has P1..P{count}"
                ));
            }
            if !(t.weight().is_finite() && t.weight() > 0.0) {
                return bad(format!(
                    "target at P{p}: weight {} must be positive",
                    t.weight()
                ));
            }
            match *t {
                StiffnessTarget::Probe {
                    direction,
                    stiffness,
                    ..
                } => {
                    if !(stiffness.is_finite() && stiffness > 0.0) {
                        return bad(format!(
                            "target at P{p}: stiffness {stiffness} N/m must be positive"
                        ));
                    }
                    if (direction.norm() - 1.0).abs().is_nan()
                        || (direction.norm() - 1.0).abs() >= UNIT_TOLERANCE
                    {
                        return bad(format!(
                            "target at P{p}: the probe direction must be a unit vector"
                        ));
                    }
                }
                StiffnessTarget::Matrix { stiffness, .. } => {
                    let sym = (stiffness[(0, 1)] - stiffness[(1, 0)]).abs()
                        <= SYMMETRY_TOLERANCE * stiffness.norm();
                    if !sym || stiffness.cholesky().is_none() {
                        return bad(format!("target at P{p}: a stiffness matrix must be symmetric positive definite"));
                    }
                }
            }
        }
        Ok(())
    }

    /// Plans actuator angles for the request.
    pub fn plan(&self, req: &PlanRequest) -> Result<Plan, PlanError> {
        self.validate(req)?;
        let mut closest = f64::INFINITY;
        // 1. Seeds.
        // Screen by the main point's distance alone (no derivatives), then evaluate fully.
        let mut seeds: Vec<(f64, Vec<f64>)> = Vec::new();
        for q in self.halton_seeds(SEEDS) {
            let Ok(eq) =
                statics::solve(self.mech, &q, Start::Scratch, &[], &SolveOptions::default())
            else {
                continue;
            };
            if eq.stable {
                let geo = LoopGeometry::new(&self.mech.spring, eq.tips, &eq.theta);
                let main = geo.point_position(self.mech.control_points[req.main_point]);
                seeds.push(((main - req.main_target).norm(), q));
            }
        }
        seeds.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Seeds are pulled onto the manifold under the geometric rules only (the way there may
        // need more torque than the motors have); each restored seed is then judged under every
        // rule.
        let geometric = Planner::new(
            self.mech,
            PlannerLimits {
                actuator_torque: None,
                ..self.limits
            },
        );
        let mut restored: Vec<State> = Vec::new();
        let mut tried = 0;
        for (_, q) in seeds {
            if tried == RESTORED_SEEDS {
                break;
            }
            let Some(st) = geometric.evaluate(req, &q, Start::Scratch) else {
                continue;
            };
            tried += 1;
            closest = closest.min((st.main - req.main_target).norm());
            let restored_here = geometric
                .restore(req, st, &mut closest)
                .and_then(|r| self.evaluate(req, &r.q, Start::Warm(&r.eq.theta)));
            if let Some(r) = restored_here {
                let distinct = restored.iter().all(|o| {
                    o.q.iter()
                        .zip(&r.q)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max)
                        > DISTINCT_SEEDS
                });
                if distinct {
                    restored.push(r);
                }
            }
        }
        if restored.is_empty() {
            return Err(PlanError::Unreachable {
                point: req.main_point + 1,
                x: req.main_target.x,
                y: req.main_target.y,
                closest,
            });
        }
        restored.sort_by(|a, b| {
            a.merit(BARRIER_WEIGHTS[0])
                .total_cmp(&b.merit(BARRIER_WEIGHTS[0]))
        });
        // 2. Local solves.
        let mut iterations = 0;
        let mut best: Option<(f64, State)> = None;
        for start in restored.into_iter().take(LOCAL_STARTS) {
            let end = self.local_solve(req, start, &mut iterations);
            // Every accepted state is on the scratch branch (checked in `restore`).
            let value = end.least_squares();
            if best.as_ref().is_none_or(|(b, _)| value < *b) {
                best = Some((value, end));
            }
        }
        let (_, st) = best.expect("at least one local start");
        self.report(req, st, iterations)
    }

    fn report(&self, req: &PlanRequest, st: State, iterations: usize) -> Result<Plan, PlanError> {
        let eq = statics::solve(
            self.mech,
            &st.q,
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )?;
        let points =
            statics::control_point_stiffness(self.mech, &eq, statics::StiffnessMethod::Exact)?;
        let geo = LoopGeometry::new(&self.mech.spring, eq.tips, &eq.theta);
        let main_position = geo.point_position(self.mech.control_points[req.main_point]);
        let outcomes: Vec<TargetOutcome> = req
            .targets
            .iter()
            .map(|t| {
                let p = &points[t.point()];
                match *t {
                    StiffnessTarget::Probe {
                        direction,
                        stiffness,
                        ..
                    } => {
                        let achieved = p.probe(direction);
                        let err =
                            achieved.map_or(f64::INFINITY, |a| (a - stiffness).abs() / stiffness);
                        TargetOutcome {
                            target: *t,
                            achieved_probe: achieved,
                            achieved_matrix: None,
                            relative_error: err,
                            met: err <= req.tolerance,
                        }
                    }
                    StiffnessTarget::Matrix { stiffness, .. } => {
                        let err = p
                            .stiffness
                            .map_or(f64::INFINITY, |k| (k - stiffness).norm() / stiffness.norm());
                        TargetOutcome {
                            target: *t,
                            achieved_probe: None,
                            achieved_matrix: p.stiffness,
                            relative_error: err,
                            met: err <= req.tolerance,
                        }
                    }
                }
            })
            .collect();
        let all_met = outcomes.iter().all(|o| o.met);
        Ok(Plan {
            q: st.q.clone(),
            main_position,
            main_error: (main_position - req.main_target).norm(),
            outcomes,
            all_met,
            iterations,
            binding: st
                .slacks
                .iter()
                .filter(|s| s.is_binding())
                .map(|s| s.name.clone())
                .collect(),
            objective: st.least_squares(),
            equilibrium: eq,
        })
    }

    /// Deterministic Halton points inside the joint-limit box (bases 2, 3, 5, 7, ...).
    fn halton_seeds(&self, count: usize) -> Vec<Vec<f64>> {
        const PRIMES: [u32; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
        let bounds: Vec<(f64, f64)> = self
            .mech
            .left
            .limits()
            .chain(self.mech.right.limits())
            .collect();
        (1..=count)
            .map(|i| {
                bounds
                    .iter()
                    .enumerate()
                    .map(|(d, &(lo, hi))| {
                        let base = PRIMES[d % PRIMES.len()];
                        let (mut f, mut r, mut n) = (1.0, 0.0, i as u32);
                        while n > 0 {
                            f /= f64::from(base);
                            r += f * f64::from(n % base);
                            n /= base;
                        }
                        lo + (hi - lo) * r
                    })
                    .collect()
            })
            .collect()
    }

    /// Solves, differentiates and checks a configuration; `None` if it breaks any rule.
    fn evaluate(&self, req: &PlanRequest, q: &[f64], start: Start<'_>) -> Option<State> {
        let mech = self.mech;
        mech.check_joint_limits(q).ok()?;
        let eq = statics::solve(mech, q, start, &[], &SolveOptions::default()).ok()?;
        if !eq.stable {
            return None;
        }
        let points: Vec<usize> = req.targets.iter().map(|t| t.point()).collect();
        let sens = sensitivity_for(mech, &eq, &points).ok()?;
        let slacks = slacks(mech, &self.limits, &eq, &sens);
        if slacks.iter().any(|s| s.value.is_nan() || s.value <= 0.0)
            || crossing_links(mech, &eq).is_some()
        {
            return None;
        }
        let (residuals, residual_jacobian) = log_residuals(&req.targets, &sens);
        if residuals.iter().any(|r| !r.is_finite()) {
            return None;
        }
        let geo = LoopGeometry::new(&mech.spring, eq.tips, &eq.theta);
        let main = geo.point_position(mech.control_points[req.main_point]);
        Some(State {
            q: q.to_vec(),
            main_jacobian: sens.positions[req.main_point].clone(),
            eq,
            slacks,
            residuals,
            residual_jacobian,
            main,
        })
    }

    /// Whether the equilibrium of a state is the one reached from scratch (the arch bulging
    /// toward +y), so that the plan is reproducible from its actuator angles alone.
    fn on_scratch_branch(&self, st: &State) -> bool {
        statics::solve(
            self.mech,
            &st.q,
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )
        .map(|e| {
            e.theta
                .iter()
                .zip(&st.eq.theta)
                .all(|(a, b)| (a - b).abs() < SAME_BRANCH)
        })
        .unwrap_or(false)
    }

    /// Pulls a state onto the main-point manifold by minimum-norm Newton steps.
    fn restore(&self, req: &PlanRequest, mut st: State, closest: &mut f64) -> Option<State> {
        for _ in 0..RESTORE_ITERATIONS {
            let e = st.main - req.main_target;
            *closest = closest.min(e.norm());
            if e.norm() <= MAIN_POINT_TOLERANCE {
                return self.on_scratch_branch(&st).then_some(st);
            }
            if e.norm() < CHORD_DISTANCE {
                // Close: chord iterations with the last Jacobian, equilibria only, then one full
                // evaluation at the end.
                return self.finish_restore(req, st);
            }
            let mut step = self.min_norm_step(&st.main_jacobian, e)?;
            let mut next = None;
            for _ in 0..RESTORE_HALVINGS {
                let q: Vec<f64> = st.q.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
                if let Some(n) = self.evaluate(req, &q, Start::Warm(&st.eq.theta)) {
                    if (n.main - req.main_target).norm() < e.norm() {
                        next = Some(n);
                        break;
                    }
                }
                step *= 0.5;
            }
            st = next?;
        }
        None
    }

    /// `−J⁺ e`, capped at [`RESTORE_STEP_CAP`] per joint.
    fn min_norm_step(&self, jm: &DMatrix<f64>, e: Point) -> Option<DVector<f64>> {
        let gram = (jm * jm.transpose()).try_inverse()?;
        let step = -(jm.transpose() * gram * DVector::from_column_slice(e.as_slice()));
        Some(cap_step(step, RESTORE_STEP_CAP))
    }

    fn finish_restore(&self, req: &PlanRequest, st: State) -> Option<State> {
        let jm = st.main_jacobian.clone();
        let mut q = st.q.clone();
        let mut theta = st.eq.theta.clone();
        let mut e = st.main - req.main_target;
        for _ in 0..CHORD_ITERATIONS {
            if e.norm() <= MAIN_POINT_TOLERANCE {
                let full = self.evaluate(req, &q, Start::Warm(&theta))?;
                return self.on_scratch_branch(&full).then_some(full);
            }
            let step = self.min_norm_step(&jm, e)?;
            let trial: Vec<f64> = q.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            let eq = statics::solve(
                self.mech,
                &trial,
                Start::Warm(&theta),
                &[],
                &SolveOptions::default(),
            )
            .ok()?;
            let main = LoopGeometry::new(&self.mech.spring, eq.tips, &eq.theta)
                .point_position(self.mech.control_points[req.main_point]);
            let e_next = main - req.main_target;
            if e_next.norm() >= e.norm() {
                return None;
            }
            q = trial;
            theta = eq.theta;
            e = e_next;
        }
        None
    }

    /// Levenberg–Marquardt in the manifold's tangent space with a decreasing log barrier.
    fn local_solve(&self, req: &PlanRequest, mut st: State, iterations: &mut usize) -> State {
        let nq = st.q.len();
        for mu in BARRIER_WEIGHTS {
            let mut damping: f64 = INITIAL_DAMPING;
            for _ in 0..LOCAL_ITERATIONS {
                *iterations += 1;
                let Some(tangent) = null_space_basis(&st.main_jacobian) else {
                    return st;
                };
                let jr = &st.residual_jacobian;
                let mut grad = jr.transpose() * &st.residuals;
                let mut hess = jr.transpose() * jr;
                for s in &st.slacks {
                    grad -= (mu / s.value) * &s.gradient;
                    hess += (mu / (s.value * s.value)) * &s.gradient * s.gradient.transpose();
                }
                let g = tangent.transpose() * &grad;
                let h = tangent.transpose() * &hess * &tangent;
                if g.norm() < GRADIENT_TOLERANCE {
                    break;
                }
                // Converged when even the undamped Gauss–Newton step promises next to nothing.
                let predicted = h
                    .clone()
                    .cholesky()
                    .map_or(f64::INFINITY, |c| 0.5 * g.dot(&c.solve(&g)));
                if predicted < PREDICTED_DECREASE_TOLERANCE * (1.0 + st.merit(mu).abs()) {
                    break;
                }
                let scale = h.trace().max(MIN_TRACE);
                let mut accepted = false;
                let mut rejections = 0;
                while damping < MAX_DAMPING && rejections < MAX_REJECTIONS {
                    let lhs = &h + DMatrix::identity(nq - 2, nq - 2) * (damping * scale);
                    let Some(y) = lhs.cholesky().map(|c| -c.solve(&g)) else {
                        damping *= DAMPING_INCREASE_INDEFINITE;
                        continue;
                    };
                    let step = cap_step(&tangent * y, TANGENT_STEP_CAP);
                    let q: Vec<f64> = st.q.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
                    let mut ignore = f64::INFINITY;
                    let trial = self
                        .evaluate(req, &q, Start::Warm(&st.eq.theta))
                        .and_then(|t| self.restore(req, t, &mut ignore));
                    match trial {
                        Some(t) if t.merit(mu) < st.merit(mu) => {
                            let moved = step.amax();
                            st = t;
                            damping = (damping * DAMPING_DECREASE).max(MIN_DAMPING);
                            accepted = moved > STALLED_STEP;
                            break;
                        }
                        _ => {
                            damping *= DAMPING_INCREASE;
                            rejections += 1;
                        }
                    }
                }
                if !accepted {
                    break;
                }
            }
        }
        st
    }
}

/// `step` scaled down, where needed, so that no joint moves more than `cap` rad.
fn cap_step(mut step: DVector<f64>, cap: f64) -> DVector<f64> {
    let big = step.amax();
    if big > cap {
        step *= cap / big;
    }
    step
}
