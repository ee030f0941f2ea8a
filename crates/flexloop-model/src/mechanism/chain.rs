//! Actuator chains: serial chains of motor-driven revolute joints from a ground pivot.

use super::Point;
use nalgebra::DMatrix;

/// A serial actuator chain. The first joint angle is absolute (from +x), every later one is
/// relative to the previous link (`docs/model.md` §1: `φ1 = qL1`, `φ2 = qL1 + qL2`, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorChain {
    /// Ground pivot (`O_L` or `O_R`), m.
    pub pivot: Point,
    /// Link lengths, from the pivot outward, m.
    pub link_lengths: Vec<f64>,
    /// Lower joint limits, rad.
    pub joint_min: Vec<f64>,
    /// Upper joint limits, rad.
    pub joint_max: Vec<f64>,
    /// Link masses, kg (used by the simulation).
    pub link_masses: Vec<f64>,
    /// Link moments of inertia about their centres of mass, kg·m² (used by the simulation).
    pub link_inertias: Vec<f64>,
}

/// Forward kinematics of one chain for given joint angles.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainPose {
    /// Joint positions from the pivot to the tip: `joints[0]` is the pivot, the last is the tip.
    pub joints: Vec<Point>,
    /// Absolute link directions (`φ1, φ2, ..`), rad.
    pub directions: Vec<f64>,
    /// Absolute direction of the tip link, rad.
    pub tip_direction: f64,
}

impl ChainPose {
    /// The chain tip, m.
    pub fn tip(&self) -> Point {
        *self
            .joints
            .last()
            .expect("a chain pose always holds its pivot")
    }
}

impl ActuatorChain {
    /// Number of actuated joints.
    pub fn joint_count(&self) -> usize {
        self.link_lengths.len()
    }

    /// `(min, max)` joint limits in joint order, rad.
    pub fn limits(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.joint_min
            .iter()
            .copied()
            .zip(self.joint_max.iter().copied())
    }

    /// Forward kinematics: joint positions and absolute link directions.
    pub fn forward(&self, q: &[f64]) -> ChainPose {
        let mut joints = Vec::with_capacity(q.len() + 1);
        let mut directions = Vec::with_capacity(q.len());
        let mut p = self.pivot;
        let mut dir = 0.0;
        joints.push(p);
        for (&qi, &len) in q.iter().zip(&self.link_lengths) {
            dir += qi;
            p += len * Point::new(dir.cos(), dir.sin());
            joints.push(p);
            directions.push(dir);
        }
        ChainPose {
            joints,
            directions,
            tip_direction: dir,
        }
    }

    /// Jacobian of the tip position with respect to the chain's joint angles (2 × N).
    /// The tip direction's derivative is 1 for every joint.
    pub fn tip_jacobian(&self, pose: &ChainPose) -> DMatrix<f64> {
        self.joint_jacobian(pose, self.joint_count())
    }

    /// Jacobian of `pose.joints[m]` (the end of link m; `m = N` is the tip) with respect to the
    /// chain's joint angles (2 × N): `∂p_m/∂q_i = ẑ × (p_m − p_(i−1))` for `i ≤ m`, else 0.
    pub fn joint_jacobian(&self, pose: &ChainPose, m: usize) -> DMatrix<f64> {
        let p = pose.joints[m];
        let mut j = DMatrix::zeros(2, self.joint_count());
        for i in 0..m {
            let r = p - pose.joints[i];
            j[(0, i)] = -r.y;
            j[(1, i)] = r.x;
        }
        j
    }
}
