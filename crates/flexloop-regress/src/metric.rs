//! The metrics a grasp scene's `[expect]` section can check, defined once: their names (the
//! `[expect]` keys, the table's and `summary.json`'s `metric`), their units and how each is read
//! from a run's [`GraspMetrics`].

use flexloop_experiment::grasp::GraspMetrics;
use serde::{Serialize, Serializer};
use thiserror::Error;

/// A metric of a grasp run that an expectation can check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Metric {
    /// Whether both robots held the object at the end of the hold.
    Held,
    /// The largest pull borne before the object slipped the slip distance, N.
    GraspMarginN,
    /// Whether the pull reached its maximum without slip (the margin a lower bound).
    MarginCapped,
    /// The object's slip relative to the pads at the end of the pull, m.
    SlipM,
    /// The squeeze (the lower robot's contact forces) at the end of the hold, N.
    SqueezeForceN,
    /// The normal contact forces on the object where it began to slide, N.
    SlipNormalN,
    /// What the contact normals bore of the pull where the object began to slide, N.
    NormalResistanceN,
    /// The pull at the slide's onset over Coulomb's bound there.
    CoulombRatio,
    /// The margin over the hold's squeeze (compared with 2μ).
    MarginOverSqueeze,
    /// The deepest link–object penetration at the end of the hold, m.
    PenetrationM,
    /// The sponge's compression along the squeeze axis at the end of the hold, m.
    CompressionM,
    /// The control points in contact at the end of the hold (both robots).
    ContactPoints,
    /// The centre point's simulated deflection over the model's, the robot furthest from 1.
    CentreDeflectionRatio,
    /// The centre's contact stiffness over the plan's `K₃`, averaged over the robots.
    CentreStiffnessRatio,
}

/// What a metric's values are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// A yes/no flag: expectations write `true` or `false`.
    Flag,
    /// Newtons.
    Newton,
    /// Metres.
    Metre,
    /// A ratio of two quantities of one kind (dimensionless).
    Ratio,
    /// A count.
    Count,
}

impl Unit {
    /// The unit's symbol as the docs write it (`flag` for a flag, `1` for a ratio).
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Flag => "flag",
            Unit::Newton => "N",
            Unit::Metre => "m",
            Unit::Ratio => "1",
            Unit::Count => "count",
        }
    }
}

/// A metric's value in one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricValue {
    /// A flag's value.
    Bool(bool),
    /// A number, in the metric's [`Unit`] (a count as a float).
    Number(f64),
}

/// A name that is no [`Metric`]'s.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown metric `{name}`; the metrics are {}", Metric::names().join(", "))]
pub struct UnknownMetric {
    /// The name given.
    pub name: String,
}

impl Metric {
    /// Every metric, in the order the docs list them.
    pub const ALL: [Metric; 14] = [
        Metric::Held,
        Metric::GraspMarginN,
        Metric::MarginCapped,
        Metric::SlipM,
        Metric::SqueezeForceN,
        Metric::SlipNormalN,
        Metric::NormalResistanceN,
        Metric::CoulombRatio,
        Metric::MarginOverSqueeze,
        Metric::PenetrationM,
        Metric::CompressionM,
        Metric::ContactPoints,
        Metric::CentreDeflectionRatio,
        Metric::CentreStiffnessRatio,
    ];

    /// Its name: the `[expect]` key, the table's and `summary.json`'s `metric` (the field's
    /// name in [`GraspMetrics`] where it is a stored field).
    pub fn name(self) -> &'static str {
        match self {
            Metric::Held => "held",
            Metric::GraspMarginN => "grasp_margin_n",
            Metric::MarginCapped => "margin_capped",
            Metric::SlipM => "slip_m",
            Metric::SqueezeForceN => "squeeze_force_n",
            Metric::SlipNormalN => "slip_normal_n",
            Metric::NormalResistanceN => "normal_resistance_n",
            Metric::CoulombRatio => "coulomb_ratio",
            Metric::MarginOverSqueeze => "margin_over_squeeze",
            Metric::PenetrationM => "penetration_m",
            Metric::CompressionM => "compression_m",
            Metric::ContactPoints => "contact_points",
            Metric::CentreDeflectionRatio => "centre_deflection_ratio",
            Metric::CentreStiffnessRatio => "centre_stiffness_ratio",
        }
    }

    /// Every metric's name, in [`Metric::ALL`]'s order.
    pub fn names() -> Vec<&'static str> {
        Metric::ALL.iter().map(|m| m.name()).collect()
    }

    /// What its values are measured in.
    pub fn unit(self) -> Unit {
        match self {
            Metric::Held | Metric::MarginCapped => Unit::Flag,
            Metric::GraspMarginN
            | Metric::SqueezeForceN
            | Metric::SlipNormalN
            | Metric::NormalResistanceN => Unit::Newton,
            Metric::SlipM | Metric::PenetrationM | Metric::CompressionM => Unit::Metre,
            Metric::CoulombRatio
            | Metric::MarginOverSqueeze
            | Metric::CentreDeflectionRatio
            | Metric::CentreStiffnessRatio => Unit::Ratio,
            Metric::ContactPoints => Unit::Count,
        }
    }

    /// Its value in a run's metrics; `None` where it is undefined for the run (the object did
    /// not slide, there was no squeeze, or a robot's centre check is undefined).
    pub fn read(self, m: &GraspMetrics) -> Option<MetricValue> {
        use MetricValue::{Bool, Number};
        Some(match self {
            Metric::Held => Bool(m.held),
            Metric::MarginCapped => Bool(m.margin_capped),
            Metric::GraspMarginN => Number(m.grasp_margin_n),
            Metric::SlipM => Number(m.slip_m),
            Metric::SqueezeForceN => Number(m.squeeze_force_n),
            Metric::SlipNormalN => Number(m.slip_normal_n),
            Metric::NormalResistanceN => Number(m.normal_resistance_n),
            Metric::CoulombRatio => Number(m.coulomb_ratio()?),
            Metric::MarginOverSqueeze => Number(m.margin_over_squeeze()?),
            Metric::PenetrationM => Number(m.penetration_m),
            Metric::CompressionM => Number(m.compression_m),
            Metric::ContactPoints => Number(m.contact_points as f64),
            Metric::CentreDeflectionRatio => Number(m.centre_deflection_ratio()?),
            Metric::CentreStiffnessRatio => Number(m.centre_stiffness_ratio()?),
        })
    }
}

impl std::str::FromStr for Metric {
    type Err = UnknownMetric;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Metric::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownMetric { name: s.into() })
    }
}

/// The name, padded as the formatter asks (the table's columns).
impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// Serialised as its name.
impl Serialize for Metric {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_to_its_metric_and_no_two_share_one() {
        for m in Metric::ALL {
            assert_eq!(m.name().parse::<Metric>(), Ok(m));
        }
        let mut names = Metric::names();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), Metric::ALL.len());
    }

    #[test]
    fn an_unknown_name_is_refused_with_every_valid_name() {
        let e = "grasp_margin".parse::<Metric>().unwrap_err();
        let text = e.to_string();
        assert!(text.contains("`grasp_margin`"), "{text}");
        for m in Metric::ALL {
            assert!(text.contains(m.name()), "{text} lacks {}", m.name());
        }
    }

    #[test]
    fn docs_regress_lists_every_metric_with_its_unit() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/regress.md");
        let doc = std::fs::read_to_string(path).expect("docs/regress.md is readable");
        for m in Metric::ALL {
            let row = format!("| `{}` | {} |", m.name(), m.unit().symbol());
            assert!(doc.contains(&row), "docs/regress.md lacks the row {row}");
        }
    }

    #[test]
    fn the_table_pads_a_metric_as_it_padded_its_name() {
        assert_eq!(format!("{:<16}|", Metric::Held), format!("{:<16}|", "held"));
        assert_eq!(
            serde_json::to_string(&Metric::CoulombRatio).unwrap(),
            "\"coulomb_ratio\""
        );
    }
}
