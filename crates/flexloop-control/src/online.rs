//! The paper's on-line flexibility control (Sec. 3.2, Fig. 3): a stiffness gradient step
//! (Eqs. 20-22) mapped to displacements of the two actuator-chain tips, and the error-history
//! linear-sum learning correction of the main point over repeated trials (Eqs. 23-25).
//!
//! Along a trajectory of main-point targets `ᵈr_i`, trial `n` commands at point `i`
//! `q_(n,i) = q̄_i + Δθ_(n,i)`, where `q̄_i` is the nominal configuration the stiffness law reaches
//! on the controller's model (computed once, in the first trial) and the learning increment is
//!
//! `Δθ_(n,i) = Δθ_(n−1,i) + J⁺ (C0 e_(n,i−1) + C1 e_(n−1,i−1) + C2 e_(n−1,i))`   (Eq. 25)
//!
//! with `e = ᵈr − r` the measured main-point error. The printed Eqs. 23-25 order the gains
//! differently; flexloop reads C0 as the gain on the current trial's error at the previous point,
//! C1 on the previous trial's error at the previous point, C2 on the previous trial's error at
//! the same point (`docs/model.md` §6.5), with `0 ≤ C0 ≤ 1`, `−1 ≤ C1 ≤ 0`, `0 ≤ C2 ≤ 1`.
//! `J⁺` is, as in Eq. 25, the pair of chain-tip Jacobian pseudo-inverses `(J_L⁺, J_R⁺)`: the
//! error is applied as a displacement of both chain tips, which moves the spring part, and so
//! the main point, by about the error.

use super::targets::{log_residuals, StiffnessTarget};
use flexloop_model::mechanism::{LoopGeometry, Mechanism, Point};
use flexloop_model::statics::{self, sensitivity, Equilibrium, SolveOptions, Start, StaticsError};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Newton iterations that put the model's main point on a trajectory point for the nominal
/// commands.
const NOMINAL_NEWTON_ITERATIONS: usize = 20;

/// How close the nominal commands put the model's main point to its trajectory point, m.
const NOMINAL_TOLERANCE: f64 = 1e-10;

/// Singular values of a chain-tip Jacobian below this count as zero in its pseudo-inverse.
const PSEUDO_INVERSE_EPS: f64 = 1e-12;

/// The learning gains of Eqs. 24-25.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningGains {
    /// Current trial, previous point (0..=1).
    pub c0: f64,
    /// Previous trial, previous point (−1..=0).
    pub c1: f64,
    /// Previous trial, same point (0..=1).
    pub c2: f64,
}

impl Default for LearningGains {
    fn default() -> Self {
        LearningGains {
            c0: 0.5,
            c1: -0.5,
            c2: 0.8,
        }
    }
}

/// Settings of the stiffness gradient step (Eqs. 20-22).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessStep {
    /// Gain `k` of Eq. 20 on the tip-displacement gradient of the log-stiffness objective, m².
    pub gain: f64,
    /// Largest tip displacement of one step, m.
    pub max_tip_step: f64,
}

impl Default for StiffnessStep {
    fn default() -> Self {
        StiffnessStep {
            gain: 2e-6,
            max_tip_step: 1e-3,
        }
    }
}

/// Why the controller stopped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlError {
    /// Bad settings or trajectory.
    #[error("invalid controller setting: {0}")]
    Invalid(String),
    /// The controller's model failed.
    #[error(transparent)]
    Model(#[from] StaticsError),
    /// A learned command left the joint limits.
    #[error("at trial {trial}, trajectory point {point}: the learned command leaves the joint limits ({detail})")]
    JointLimit {
        /// Trial, from 0.
        trial: usize,
        /// Trajectory point, from 0.
        point: usize,
        /// Which joint.
        detail: String,
    },
}

/// What one trial did.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    /// Trial index, from 0.
    pub trial: usize,
    /// Commanded actuator angles per trajectory point, rad.
    pub commands: Vec<Vec<f64>>,
    /// Measured main-point positions, m.
    pub measured: Vec<Point>,
    /// Errors `ᵈr − r`, m.
    pub errors: Vec<Point>,
    /// Largest error norm of the trial, m.
    pub max_error: f64,
}

/// The on-line flexibility controller with learning.
#[derive(Debug, Clone)]
pub struct OnlineController<'a> {
    model: &'a Mechanism,
    main_point: usize,
    targets: Vec<StiffnessTarget>,
    trajectory: Vec<Point>,
    gains: LearningGains,
    step: StiffnessStep,
    nominal: Vec<Vec<f64>>,
    corrections: Vec<DVector<f64>>,
    previous_errors: Vec<Point>,
    trial: usize,
    /// `J⁺` of Eq. 25 at each nominal point (nq × 2).
    error_maps: Vec<DMatrix<f64>>,
    /// The trial under way.
    progress: TrialProgress,
}

/// What the trial under way has commanded and measured so far.
#[derive(Debug, Clone, Default, PartialEq)]
struct TrialProgress {
    commands: Vec<Vec<f64>>,
    deltas: Vec<DVector<f64>>,
    measured: Vec<Point>,
    errors: Vec<Point>,
}

impl<'a> OnlineController<'a> {
    /// A controller for `model` that moves control point `main_point` (0-based) along
    /// `trajectory`, starting from actuator angles `q_start` (e.g. a plan for the first point),
    /// shaping the stiffness toward `targets` on the way.
    pub fn new(
        model: &'a Mechanism,
        main_point: usize,
        targets: Vec<StiffnessTarget>,
        trajectory: Vec<Point>,
        q_start: &[f64],
        gains: LearningGains,
        step: StiffnessStep,
    ) -> Result<Self, ControlError> {
        let g = gains;
        if !(0.0..=1.0).contains(&g.c0)
            || !(-1.0..=0.0).contains(&g.c1)
            || !(0.0..=1.0).contains(&g.c2)
        {
            return Err(ControlError::Invalid(format!(
                "learning gains C0 = {}, C1 = {}, C2 = {} must satisfy 0 ≤ C0 ≤ 1, −1 ≤ C1 ≤ 0, 0 ≤ C2 ≤ 1",
                g.c0, g.c1, g.c2
            )));
        }
        if trajectory.is_empty() {
            return Err(ControlError::Invalid("the trajectory has no point".into()));
        }
        if main_point >= model.control_points.len() {
            return Err(ControlError::Invalid(format!(
                "main point P{} does not exist",
                main_point + 1
            )));
        }
        let mut ctl = OnlineController {
            model,
            main_point,
            targets,
            trajectory,
            gains,
            step,
            nominal: Vec::new(),
            corrections: Vec::new(),
            previous_errors: Vec::new(),
            trial: 0,
            error_maps: Vec::new(),
            progress: TrialProgress::default(),
        };
        ctl.build_nominal(q_start)?;
        Ok(ctl)
    }

    /// The nominal configurations `q̄_i` along the trajectory.
    pub fn nominal(&self) -> &[Vec<f64>] {
        &self.nominal
    }

    /// Runs the model along the trajectory: at every point one stiffness gradient step, then
    /// the main point brought onto its target on the model.
    fn build_nominal(&mut self, q_start: &[f64]) -> Result<(), ControlError> {
        let mut q = q_start.to_vec();
        let mut eq = statics::solve(
            self.model,
            &q,
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )?;
        for i in 0..self.trajectory.len() {
            let (dq, _) = self.stiffness_update(&eq)?;
            eq = self.step_model(&mut q, &dq, &eq)?;
            // Newton on the model's main point.
            for _ in 0..NOMINAL_NEWTON_ITERATIONS {
                let e = self.trajectory[i] - self.main_position(&eq);
                if e.norm() < NOMINAL_TOLERANCE {
                    break;
                }
                let s = sensitivity(self.model, &eq)?;
                let jm = &s.positions[self.main_point];
                let gram = (jm * jm.transpose()).try_inverse().ok_or_else(|| {
                    ControlError::Invalid("main point Jacobian is singular".into())
                })?;
                let dq = jm.transpose() * gram * DVector::from_column_slice(e.as_slice());
                eq = self.step_model(&mut q, &dq, &eq)?;
            }
            self.model
                .check_joint_limits(&q)
                .map_err(|e| ControlError::JointLimit {
                    trial: 0,
                    point: i,
                    detail: e.to_string(),
                })?;
            self.error_maps.push(self.tip_error_map(&q)?);
            self.nominal.push(q.clone());
        }
        let nq = q.len();
        self.corrections = vec![DVector::zeros(nq); self.trajectory.len()];
        self.previous_errors = vec![Point::zeros(); self.trajectory.len()];
        Ok(())
    }

    /// Adds `dq` to `q` and follows the model's equilibrium there from `eq`.
    fn step_model(
        &self,
        q: &mut [f64],
        dq: &DVector<f64>,
        eq: &Equilibrium,
    ) -> Result<Equilibrium, ControlError> {
        for (a, d) in q.iter_mut().zip(dq.iter()) {
            *a += d;
        }
        Ok(statics::solve(
            self.model,
            q,
            Start::Warm(&eq.theta),
            &[],
            &SolveOptions::default(),
        )?)
    }

    fn main_position(&self, eq: &Equilibrium) -> Point {
        LoopGeometry::new(&self.model.spring, eq.tips, &eq.theta)
            .point_position(self.model.control_points[self.main_point])
    }

    /// `blockdiag(J_L⁺, J_R⁺)` stacked for a common tip displacement: nq × 2.
    fn tip_error_map(&self, q: &[f64]) -> Result<DMatrix<f64>, ControlError> {
        let (lp, rp) = self.model.chain_poses(q).map_err(StaticsError::from)?;
        let jl = self.model.left.tip_jacobian(&lp);
        let jr = self.model.right.tip_jacobian(&rp);
        let pinv = |j: DMatrix<f64>| {
            j.clone()
                .pseudo_inverse(PSEUDO_INVERSE_EPS)
                .map_err(|e| ControlError::Invalid(format!("tip Jacobian: {e}")))
        };
        let (pl, pr) = (pinv(jl)?, pinv(jr)?);
        let nl = pl.nrows();
        let mut m = DMatrix::zeros(nl + pr.nrows(), 2);
        m.view_mut((0, 0), (nl, 2)).copy_from(&pl);
        m.view_mut((nl, 0), (pr.nrows(), 2)).copy_from(&pr);
        Ok(m)
    }

    /// One stiffness gradient step (Eqs. 20-22) at a model equilibrium: the gradient of the
    /// log-stiffness objective with respect to the two tip positions, restricted to tip motions
    /// that leave the main point in place to first order, scaled by the gain, capped, and mapped
    /// to the actuators by the chain-tip Jacobian inverses. Returns the actuator increment and
    /// the objective value before the step.
    pub fn stiffness_update(&self, eq: &Equilibrium) -> Result<(DVector<f64>, f64), ControlError> {
        let sens = sensitivity(self.model, eq)?;
        let (r, jr) = log_residuals(&self.targets, &sens);
        let (lp, rp) = self.model.chain_poses(&eq.q).map_err(StaticsError::from)?;
        let nl = self.model.left.joint_count();
        let nq = eq.q.len();
        // T: dq → d(A, B).
        let mut t = DMatrix::zeros(4, nq);
        t.view_mut((0, 0), (2, nl))
            .copy_from(&self.model.left.tip_jacobian(&lp));
        t.view_mut((2, nl), (2, nq - nl))
            .copy_from(&self.model.right.tip_jacobian(&rp));
        let tinv = t
            .pseudo_inverse(PSEUDO_INVERSE_EPS)
            .map_err(|e| ControlError::Invalid(format!("tip Jacobian: {e}")))?;
        // ∂φ/∂r_tips = T⁺ᵀ ∇_q φ; the main point moves by J_m T⁺ Δr_tips.
        let grad_q = jr.transpose() * &r;
        let grad_tips = tinv.transpose() * grad_q;
        let jm_tips = &sens.positions[self.main_point] * &tinv;
        let gram = (&jm_tips * jm_tips.transpose())
            .try_inverse()
            .ok_or_else(|| {
                ControlError::Invalid("main point does not move with the tips".into())
            })?;
        let projector = DMatrix::identity(4, 4) - jm_tips.transpose() * gram * &jm_tips;
        let mut dtips = -(projector * grad_tips) * self.step.gain;
        let big = dtips.amax();
        if big > self.step.max_tip_step {
            dtips *= self.step.max_tip_step / big;
        }
        Ok((tinv * dtips, 0.5 * r.norm_squared()))
    }

    /// The command for trajectory point `i` of the current trial, given the errors measured so
    /// far in this trial (`current[..i]`): Eq. 25.
    fn command(&self, i: usize, current: &[Point]) -> (Vec<f64>, DVector<f64>) {
        let g = self.gains;
        let zero = Point::zeros();
        let e_cur_prev = if i > 0 { current[i - 1] } else { zero };
        let e_prev_prev = if i > 0 {
            self.previous_errors[i - 1]
        } else {
            zero
        };
        let e_prev_same = self.previous_errors[i];
        let u = g.c0 * e_cur_prev + g.c1 * e_prev_prev + g.c2 * e_prev_same;
        let delta =
            &self.corrections[i] + &self.error_maps[i] * DVector::from_column_slice(u.as_slice());
        let q = self.nominal[i]
            .iter()
            .zip(delta.iter())
            .map(|(a, d)| a + d)
            .collect();
        (q, delta)
    }

    /// The trial under way, from 0.
    pub fn trial(&self) -> usize {
        self.trial
    }

    /// The main control point, 0-based.
    pub fn main_point(&self) -> usize {
        self.main_point
    }

    /// The command for the next trajectory point of the trial under way (Eq. 25; the nominal
    /// configuration in the first trial), or `None` when every point has been measured. A
    /// command outside the joint limits is an error, not clipped.
    pub fn next_command(&mut self) -> Result<Option<Vec<f64>>, ControlError> {
        let i = self.progress.measured.len();
        if i >= self.trajectory.len() {
            return Ok(None);
        }
        if self.progress.commands.len() > i {
            return Ok(Some(self.progress.commands[i].clone()));
        }
        let (q, delta) = if self.trial == 0 {
            (self.nominal[i].clone(), self.corrections[i].clone())
        } else {
            self.command(i, &self.progress.errors)
        };
        self.model
            .check_joint_limits(&q)
            .map_err(|e| ControlError::JointLimit {
                trial: self.trial,
                point: i,
                detail: e.to_string(),
            })?;
        self.progress.commands.push(q.clone());
        self.progress.deltas.push(delta);
        Ok(Some(q))
    }

    /// Records where the main point was measured (m, in the model's frame) after the last
    /// command; when the trajectory's last point is in, the trial ends and its record is
    /// returned, and the corrections for the next trial are learned from it.
    pub fn record_measurement(&mut self, r: Point) -> Option<TrialRecord> {
        let i = self.progress.measured.len();
        if i >= self.progress.commands.len() {
            return None;
        }
        self.progress.errors.push(self.trajectory[i] - r);
        self.progress.measured.push(r);
        if self.progress.measured.len() < self.trajectory.len() {
            return None;
        }
        let p = std::mem::take(&mut self.progress);
        self.corrections = p.deltas;
        self.previous_errors = p.errors.clone();
        let record = TrialRecord {
            trial: self.trial,
            commands: p.commands,
            measured: p.measured,
            max_error: p.errors.iter().map(|e| e.norm()).fold(0.0, f64::max),
            errors: p.errors,
        };
        self.trial += 1;
        Some(record)
    }

    /// Drops what the trial under way has measured: the next command starts it again.
    pub fn abort_trial(&mut self) {
        self.progress = TrialProgress::default();
    }
}
