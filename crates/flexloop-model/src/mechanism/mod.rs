//! Geometry and kinematics of the elastic closed loop: two actuator chains from two ground
//! pivots and the spring part (a chain of elastic joints) that joins their tips
//! (`docs/model.md`, §1).
//!
//! All quantities are SI (m, rad, kg). The mechanism's own frame has the ground link along +x and
//! the robot on the +y side of it.

mod chain;
mod drive;
mod placement;
mod spring_part;

pub use chain::{ActuatorChain, ChainPose};
pub use drive::DriveModel;
pub use placement::Placement;
pub use spring_part::{LoopGeometry, SpringPart};

use nalgebra::Vector2;
use thiserror::Error;

/// Half the thickness of every link (the simulation's capsule radius), m.
pub const LINK_RADIUS: f64 = 0.004;

/// A point of the plane, in metres.
pub type Point = Vector2<f64>;

/// Where a control point sits: on spring link `link` (0-based), at `fraction` of its length
/// from the link's first joint (0.5 = the paper's midpoint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlPoint {
    /// Spring link carrying the point, 0-based.
    pub link: usize,
    /// Position along the link, 0 at its first joint, 1 at its second.
    pub fraction: f64,
}

/// Which control point: the paper's P1 … Pn. The one counting base of the API, the CLI and the
/// scenes is the paper's, from 1: it is what [`ControlPointId::number`], `Display` ("P3") and
/// serde (the number 3) give. [`ControlPointId::index`] is only the point's place in
/// [`Mechanism::control_points`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ControlPointId {
    index: usize,
}

impl ControlPointId {
    /// The paper's P`number`, counted from 1; `None` for 0.
    pub const fn new(number: usize) -> Option<Self> {
        match number.checked_sub(1) {
            Some(index) => Some(Self { index }),
            None => None,
        }
    }

    /// The control point at `index` of [`Mechanism::control_points`] (P`index + 1`).
    pub fn at_index(index: usize) -> Self {
        Self { index }
    }

    /// Its number, counted from 1 (P3 → 3).
    pub fn number(self) -> usize {
        self.index + 1
    }

    /// Its place in [`Mechanism::control_points`], from 0.
    pub fn index(self) -> usize {
        self.index
    }
}

impl std::fmt::Display for ControlPointId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "P{}", self.number())
    }
}

/// A control point written neither as a number from 1 nor as `P` and one.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("control point `{0}`: write its number from 1 (3 or P3 for the paper's P3)")]
pub struct ControlPointParseError(String);

impl std::str::FromStr for ControlPointId {
    type Err = ControlPointParseError;

    /// Reads `3` or `P3` (the paper's P3).
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let t = text.trim();
        let digits = t.strip_prefix(['P', 'p']).unwrap_or(t);
        digits
            .parse::<usize>()
            .ok()
            .and_then(Self::new)
            .ok_or_else(|| ControlPointParseError(text.to_string()))
    }
}

impl serde::Serialize for ControlPointId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(self.number() as u64)
    }
}

impl<'de> serde::Deserialize<'de> for ControlPointId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let number = <usize as serde::Deserialize>::deserialize(d)?;
        Self::new(number).ok_or_else(|| {
            serde::de::Error::custom("control points are counted from 1 (P1 is the first)")
        })
    }
}

/// Errors of the kinematic model: actuator angles that do not fit the mechanism.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MechanismError {
    /// The actuator vector has the wrong length.
    #[error("expected {expected} actuator angles (left chain first, then right), got {got}")]
    WrongJointCount {
        /// Number of actuated joints of the mechanism.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// A commanded angle is outside its joint's limits; it is refused, never clipped.
    #[error(
        "actuated joint {joint} = {value_deg:.4}° is outside its limits [{min_deg:.4}°, {max_deg:.4}°]; command an angle inside them"
    )]
    JointOutOfLimits {
        /// Joint name, e.g. `L1` or `R2`.
        joint: String,
        /// Commanded angle, degrees.
        value_deg: f64,
        /// Lower limit, degrees.
        min_deg: f64,
        /// Upper limit, degrees.
        max_deg: f64,
    },
    /// A spring part needs at least four elastic joints to move (Ne − 3 degrees of freedom).
    #[error("a loop with {requested} elastic joints cannot move; ask for at least 4")]
    TooFewElasticJoints {
        /// The number asked for.
        requested: usize,
    },
    /// An actuator angle is NaN or infinite.
    #[error("actuated joint {joint} is not a finite number ({value})")]
    NotFinite {
        /// Joint name.
        joint: String,
        /// The offending value.
        value: f64,
    },
}

/// The whole elastic closed-loop mechanism: actuator chains, spring part and control points.
#[derive(Debug, Clone, PartialEq)]
pub struct Mechanism {
    /// Left actuator chain (joints `J_L1..J_LNl`), rooted at `O_L`.
    pub left: ActuatorChain,
    /// Right actuator chain (joints `J_R1..J_RNr`), rooted at `O_R`.
    pub right: ActuatorChain,
    /// The spring part joining the two chain tips.
    pub spring: SpringPart,
    /// Control points `P_1..`, in the paper's numbering order.
    pub control_points: Vec<ControlPoint>,
}

/// The spring part's boundary, set by the actuators: left tip `A` with the direction of the
/// left tip link (`φ_Nl`), right tip `B` with the direction of the right tip link (`ρ_Nr`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tips {
    /// Left chain tip `A` (= elastic joint `J_1`).
    pub a: Point,
    /// Absolute direction of the left tip link, `φ_Nl` (rad).
    pub phi: f64,
    /// Right chain tip `B` (= last elastic joint).
    pub b: Point,
    /// Absolute direction of the right tip link, `ρ_Nr` (rad), pointing from its elbow to `B`.
    pub rho: f64,
}

impl Mechanism {
    /// Where control point `id` sits; `None` when the mechanism has no such point.
    pub fn control_point(&self, id: ControlPointId) -> Option<ControlPoint> {
        self.control_points.get(id.index()).copied()
    }

    /// The mechanism's control points, P1 first.
    pub fn control_point_ids(&self) -> impl Iterator<Item = ControlPointId> {
        (0..self.control_points.len()).map(ControlPointId::at_index)
    }

    /// Number of actuated joints, left chain first.
    pub fn actuated_joint_count(&self) -> usize {
        self.left.joint_count() + self.right.joint_count()
    }

    /// Names of the actuated joints in `q` order (`L1, L2, .., R1, R2, ..`).
    pub fn actuated_joint_names(&self) -> Vec<String> {
        (1..=self.left.joint_count())
            .map(|i| format!("L{i}"))
            .chain((1..=self.right.joint_count()).map(|i| format!("R{i}")))
            .collect()
    }

    /// Splits `q` into the left and right chain's angles, checking count and finiteness.
    pub fn split_q<'a>(&self, q: &'a [f64]) -> Result<(&'a [f64], &'a [f64]), MechanismError> {
        if q.len() != self.actuated_joint_count() {
            return Err(MechanismError::WrongJointCount {
                expected: self.actuated_joint_count(),
                got: q.len(),
            });
        }
        for (name, &v) in self.actuated_joint_names().iter().zip(q) {
            if !v.is_finite() {
                return Err(MechanismError::NotFinite {
                    joint: name.clone(),
                    value: v,
                });
            }
        }
        Ok(q.split_at(self.left.joint_count()))
    }

    /// Refuses actuator angles outside the joint limits (`docs/model.md` §1: refused, not clipped).
    pub fn check_joint_limits(&self, q: &[f64]) -> Result<(), MechanismError> {
        let (ql, qr) = self.split_q(q)?;
        let names = self.actuated_joint_names();
        let limits = self.left.limits().chain(self.right.limits());
        for ((name, &v), (lo, hi)) in names.iter().zip(ql.iter().chain(qr)).zip(limits) {
            if v < lo || v > hi {
                return Err(MechanismError::JointOutOfLimits {
                    joint: name.clone(),
                    value_deg: v.to_degrees(),
                    min_deg: lo.to_degrees(),
                    max_deg: hi.to_degrees(),
                });
            }
        }
        Ok(())
    }

    /// Forward kinematics of both actuator chains.
    pub fn chain_poses(&self, q: &[f64]) -> Result<(ChainPose, ChainPose), MechanismError> {
        let (ql, qr) = self.split_q(q)?;
        Ok((self.left.forward(ql), self.right.forward(qr)))
    }

    /// The spring part's boundary for actuator angles `q`.
    pub fn tips(&self, q: &[f64]) -> Result<Tips, MechanismError> {
        let (l, r) = self.chain_poses(q)?;
        Ok(Tips {
            a: l.tip(),
            phi: l.tip_direction,
            b: r.tip(),
            rho: r.tip_direction,
        })
    }

    /// Mirror image of `q` about the y axis (x → −x) for a mechanism symmetric about it:
    /// the left chain takes the right chain's mirrored angles and vice versa.
    ///
    /// First joints are absolute (`q → π − q`), the others relative (`q → −q`).
    pub fn mirror_q(&self, q: &[f64]) -> Result<Vec<f64>, MechanismError> {
        let (ql, qr) = self.split_q(q)?;
        let mirror = |chain: &[f64]| -> Vec<f64> {
            chain
                .iter()
                .enumerate()
                .map(|(i, &v)| if i == 0 { std::f64::consts::PI - v } else { -v })
                .collect()
        };
        let mut out = mirror(qr);
        out.extend(mirror(ql));
        Ok(out)
    }

    /// Total length of the spring part (its reach when straight), m.
    pub fn spring_reach(&self) -> f64 {
        self.spring.link_lengths.iter().sum()
    }

    /// The same loop with `elastic_joints` elastic joints: the spring part cut into
    /// `elastic_joints − 1` equal links of the same total length, mass and bending stiffness,
    /// for studies of hyper-redundant loops. Per link: mass `m/n`, slender-rod inertia
    /// `(m/n)(L/n)²/12`. Per joint: the rate and damping scaled by the ratio of link counts (a
    /// chain of coil springs bends like a beam of stiffness `k·s`, so `k·s` is kept), and the
    /// rest angles spread evenly (their sum, the rest turning, is kept). Control points keep
    /// their arc-length positions along the spring part. At least 4 joints (one degree of
    /// freedom).
    pub fn with_elastic_joints(&self, elastic_joints: usize) -> Result<Mechanism, MechanismError> {
        if elastic_joints < 4 {
            return Err(MechanismError::TooFewElasticJoints {
                requested: elastic_joints,
            });
        }
        let s = &self.spring;
        let (n0, n) = (s.link_lengths.len() as f64, (elastic_joints - 1) as f64);
        let length = self.spring_reach();
        let mass: f64 = s.link_masses.iter().sum();
        let rate_mean = s.spring_rates.iter().sum::<f64>() / s.spring_rates.len() as f64;
        let rest_total: f64 = s.rest_angles.iter().sum();
        let link = length / n;
        let link_mass = mass / n;
        // Arc length from J_1 to each control point, mapped onto the new links.
        let starts: Vec<f64> = s
            .link_lengths
            .iter()
            .scan(0.0, |acc, l| {
                let start = *acc;
                *acc += l;
                Some(start)
            })
            .collect();
        let control_points = self
            .control_points
            .iter()
            .map(|cp| {
                let arc = starts[cp.link] + cp.fraction * s.link_lengths[cp.link];
                let k = ((arc / link).floor() as usize).min(elastic_joints - 2);
                ControlPoint {
                    link: k,
                    fraction: (arc - k as f64 * link) / link,
                }
            })
            .collect();
        Ok(Mechanism {
            left: self.left.clone(),
            right: self.right.clone(),
            spring: SpringPart {
                link_lengths: vec![link; elastic_joints - 1],
                spring_rates: vec![rate_mean * n / n0; elastic_joints],
                rest_angles: vec![rest_total / elastic_joints as f64; elastic_joints],
                link_masses: vec![link_mass; elastic_joints - 1],
                link_inertias: vec![link_mass * link * link / 12.0; elastic_joints - 1],
                joint_damping: s.joint_damping * n / n0,
            },
            control_points,
        })
    }
}

/// The parameter `t ∈ [0, 1]` of the point of segment `a b` closest to `p` (0 for a segment of
/// no length).
pub fn closest_on_segment(a: Point, b: Point, p: Point) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    if l2 == 0.0 {
        0.0
    } else {
        ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut w = a.rem_euclid(TAU);
    if w > PI {
        w -= TAU;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::{wrap_angle, ControlPointId};
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(0.1) - 0.1).abs() < 1e-15);
    }

    /// One counting base: the paper's P3 is number 3, shown "P3", read from "3" or "P3", and
    /// sits at index 2 of the mechanism's control points; P0 does not exist.
    #[test]
    fn control_points_count_from_one() {
        let p3 = ControlPointId::new(3).unwrap();
        assert_eq!((p3.number(), p3.index()), (3, 2));
        assert_eq!(p3, ControlPointId::at_index(2));
        assert_eq!(p3.to_string(), "P3");
        assert_eq!("3".parse::<ControlPointId>(), Ok(p3));
        assert_eq!(" P3".parse::<ControlPointId>(), Ok(p3));
        assert!(ControlPointId::new(0).is_none());
        for bad in ["0", "P0", "-1", "x", ""] {
            let e = bad.parse::<ControlPointId>().unwrap_err();
            assert!(e.to_string().contains("from 1"), "{bad}: {e}");
        }
    }
}
