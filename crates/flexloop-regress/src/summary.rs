//! The summaries of runs: one scene's outcome in a regression suite and the suite's summary
//! (`summary.json`), as the report and the regression gate read them; the studies' rows and
//! orderings, typed by object and distribution.

use crate::metric::Metric;
use flexloop_experiment::grasp::{GraspMetrics, PlannedStiffness};
use flexloop_scene::GraspObject;
use serde::Serialize;
use thiserror::Error;

/// One metric's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// The metric (its name in `summary.json`).
    pub metric: Metric,
    /// The expectation, as text.
    pub expected: String,
    /// What the run measured, as text.
    pub got: String,
    /// Whether it meets the expectation.
    pub pass: bool,
}

/// One scene's outcome (an entry of `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SceneOutcome {
    /// Scene name (the file stem if the file could not be read).
    pub scene: String,
    /// Whether every expectation was met.
    pub pass: bool,
    /// Why the scene could not be run, if it could not.
    pub error: Option<String>,
    /// The metrics, if it ran.
    pub metrics: Option<GraspMetrics>,
    /// Per metric.
    pub checks: Vec<Check>,
    /// Why the picture at the hold could not be drawn, if it could not (the checks stand).
    pub picture_error: Option<String>,
    /// Why streaming the run to Rerun failed, if it did (the checks stand).
    pub stream_error: Option<String>,
    /// The grasp plan's stiffness targets and planned values.
    pub planned_stiffness: Vec<PlannedStiffness>,
    /// `(time s, pull N, slip m)` during the pull, for the report.
    #[serde(skip)]
    pub pull: Vec<(f64, f64, f64)>,
}

/// The suite's summary (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Per scene, in file-name order.
    pub scenes: Vec<SceneOutcome>,
}

impl Summary {
    /// Whether every scene passed.
    pub fn all_pass(&self) -> bool {
        self.scenes.iter().all(|s| s.pass)
    }
}

/// The object a grasp holds, as the studies group their rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// The rigid octagonal prism.
    Octagon,
    /// The deformable sponge cube.
    Sponge,
}

impl ObjectKind {
    /// The kind of a scene's grasp object.
    pub fn of(object: &GraspObject) -> ObjectKind {
        match object {
            GraspObject::Octagon { .. } => ObjectKind::Octagon,
            GraspObject::Sponge(_) => ObjectKind::Sponge,
        }
    }

    /// Its name in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Octagon => "octagon",
            ObjectKind::Sponge => "sponge",
        }
    }

    /// The distribution the paper finds holds this object better (Sec. 4): (i), the stiff
    /// centre, presses into the soft sponge; (ii), softer at the centre and stiff outside, lets
    /// the shape follow the rigid octagon's faces.
    pub fn paper_better(self) -> Distribution {
        match self {
            ObjectKind::Sponge => Distribution::I,
            ObjectKind::Octagon => Distribution::Ii,
        }
    }
}

/// The name, padded as the formatter asks.
impl std::fmt::Display for ObjectKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// One of the paper's two stiffness distributions (Sec. 4), as a scene's
/// `[[control.distributions]]` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Distribution {
    /// (i): stiff at the centre control point.
    I,
    /// (ii): soft at the centre, stiff outside it.
    Ii,
}

impl Distribution {
    /// Both, in the paper's order.
    pub const ALL: [Distribution; 2] = [Distribution::I, Distribution::Ii];

    /// Its name: `i` or `ii`.
    pub fn name(self) -> &'static str {
        match self {
            Distribution::I => "i",
            Distribution::Ii => "ii",
        }
    }
}

/// The name, padded as the formatter asks.
impl std::fmt::Display for Distribution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// A distribution name that is none of the paper's.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("distribution `{name}` is not one of the paper's (`i`, `ii`), which the studies compare; plan the scene for `i` or `ii`")]
pub struct UnknownDistribution {
    /// The name given.
    pub name: String,
}

impl std::str::FromStr for Distribution {
    type Err = UnknownDistribution;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Distribution::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| UnknownDistribution { name: s.into() })
    }
}

/// One grasp scene under one disturbance (a row of the disturbance study).
#[derive(Debug, Clone, Serialize)]
pub struct StudyRow {
    /// The scene.
    pub scene: String,
    /// The object (`None` where the scene could not be read).
    pub object: Option<ObjectKind>,
    /// The stiffness distribution both robots planned for (`None` where the scene could not be
    /// read or plans another).
    pub distribution: Option<Distribution>,
    /// The disturbance (see `regress::study::Disturbance`).
    pub disturbance: String,
    /// The object's size in spring-link lengths: the octagon's face, the sponge's side.
    pub size_in_links: f64,
    /// How finely the run measures its margin, N: the pull's growth in one control tick
    /// (`pull_rate` over the control rate), since the margin is the pull of the last tick before
    /// the slip passed the slip distance.
    pub margin_resolution_n: f64,
    /// Why the run could not be made, if it could not.
    pub error: Option<String>,
    /// The metrics, if it ran.
    pub metrics: Option<flexloop_experiment::grasp::GraspMetrics>,
}

/// For one object and disturbance: which distribution bore more, and whether that is the
/// paper's finding.
#[derive(Debug, Clone, Serialize)]
pub struct Ordering {
    /// The object.
    pub object: ObjectKind,
    /// The disturbance.
    pub disturbance: String,
    /// `(distribution, margin N)` for each distribution that ran, in scene order (0 for a
    /// grasp that did not hold).
    pub margins: Vec<(Distribution, f64)>,
    /// Margins closer than this are a tie, N: half the coarsest
    /// [`StudyRow::margin_resolution_n`] of the runs compared. A margin is a whole number of
    /// ticks' pull growth, so margins a tick apart lie on disjoint intervals and are ordered,
    /// while margins of the same tick differ only by rounding, far below half a tick.
    pub tie_band_n: f64,
    /// The distribution with the larger margin; `None` for a tie.
    pub better: Option<Distribution>,
    /// The distribution the paper finds holds this object better.
    pub paper: Distribution,
}

impl Ordering {
    /// No margins yet for `object` under `disturbance`.
    pub fn new(object: ObjectKind, disturbance: String) -> Ordering {
        Ordering {
            object,
            disturbance,
            margins: Vec::new(),
            tie_band_n: 0.0,
            better: None,
            paper: object.paper_better(),
        }
    }

    /// Adds a distribution's margin, measured to `resolution` N, and decides again which is
    /// better: the one whose margin exceeds every other's by at least the tie band, else a tie.
    pub fn add(&mut self, distribution: Distribution, margin: f64, resolution: f64) {
        self.margins.push((distribution, margin));
        self.tie_band_n = self.tie_band_n.max(0.5 * resolution);
        let best = self
            .margins
            .iter()
            .map(|m| m.1)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut near_best = self
            .margins
            .iter()
            .filter(|m| m.1 > best - self.tie_band_n || m.1 == best);
        self.better = match (near_best.next(), near_best.next()) {
            (Some(&(d, _)), None) => Some(d),
            _ => None,
        };
    }

    /// Whether the simulation orders the distributions as the paper does.
    pub fn agrees(&self) -> bool {
        self.better == Some(self.paper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_closer_than_the_tie_band_are_a_tie_and_farther_ones_are_ordered() {
        // One tick's growth of a 2 N/s pull at 2 kHz: 1 mN.
        let resolution = 2.0 / 2000.0;
        let mut o = Ordering::new(ObjectKind::Octagon, "tangential pull".into());
        o.add(Distribution::I, 1.000, resolution);
        assert_eq!(
            o.better,
            Some(Distribution::I),
            "a single margin is the better"
        );
        // The same tick reached by sums of different rounding: a tie.
        o.add(Distribution::Ii, 1.000 + 1e-12, resolution);
        assert_eq!(o.better, None, "the same tick: a tie");
        assert!(!o.agrees());
        // One tick apart, the sum's rounding either way: ordered.
        for tick in [resolution * (1.0 - 1e-9), resolution * (1.0 + 1e-9)] {
            let mut o = Ordering::new(ObjectKind::Octagon, "tangential pull".into());
            o.add(Distribution::I, 1.000, resolution);
            o.add(Distribution::Ii, 1.000 + tick, resolution);
            assert_eq!(o.better, Some(Distribution::Ii));
            assert!(o.agrees(), "the paper finds (ii) better for the octagon");
            assert_eq!(o.tie_band_n, 0.5 * resolution);
        }
    }

    #[test]
    fn equal_margins_tie_even_without_a_band() {
        let mut o = Ordering::new(ObjectKind::Sponge, "twist".into());
        o.add(Distribution::I, 6.0, 0.0);
        o.add(Distribution::Ii, 6.0, 0.0);
        assert_eq!(o.better, None);
        assert_eq!(o.paper, Distribution::I);
    }

    #[test]
    fn a_distribution_parses_from_its_name_only() {
        for d in Distribution::ALL {
            assert_eq!(d.name().parse::<Distribution>(), Ok(d));
        }
        let e = "iii".parse::<Distribution>().unwrap_err().to_string();
        assert!(e.contains("`iii`") && e.contains("`i`, `ii`"), "{e}");
        assert_eq!(format!("({:<3})", Distribution::I), "(i  )");
    }
}
