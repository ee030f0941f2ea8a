//! The robustness study: Monte Carlo over a grasp scene's parameters as a lab builds them
//! (friction, the object's size and mass, its placement, the springs' rate tolerance, the
//! servos' gain), each drawn from a stated distribution, seeded by the run's index. The
//! controller plans for the nominal scene; the simulated world is the one drawn. The report
//! gives the margin's distribution and its sensitivity to each parameter (the standardised
//! regression coefficient of the margin on the drawn values, and their correlation).

use crate::file::RunDice;
use crate::{Figure, Row, Study, StudyError, StudyFile, StudyReport};
use flexloop_experiment::NoRecorder;
use flexloop_scene::{GraspObject, GraspSpec, Scene};
use nalgebra::{DMatrix, DVector};
use serde_json::json;
use std::fmt::Write;

/// A parameter of the study: what it changes in the built scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parameter {
    /// The object's friction coefficient against the links (the value drawn).
    Friction,
    /// The object's size, a factor on its circumradius or side.
    ObjectSize,
    /// The object's mass, a factor (a sponge's density).
    ObjectMass,
    /// The object's placement along the pads, an offset in m added to the scene's.
    PlacementX,
    /// Every spring's rate, a factor drawn for each spring on its own (tolerance of the coils).
    SpringRate,
    /// The simulated servos' position and integral gains, one factor for both.
    ServoGain,
}

impl Parameter {
    /// Every parameter, in the study's order (a run draws them in this order).
    pub const ALL: [Parameter; 6] = [
        Parameter::Friction,
        Parameter::ObjectSize,
        Parameter::ObjectMass,
        Parameter::PlacementX,
        Parameter::SpringRate,
        Parameter::ServoGain,
    ];

    /// Its key in the `[robustness]` section and in rows.
    pub fn key(self) -> &'static str {
        match self {
            Parameter::Friction => "friction",
            Parameter::ObjectSize => "object_size",
            Parameter::ObjectMass => "object_mass",
            Parameter::PlacementX => "placement_x",
            Parameter::SpringRate => "spring_rate",
            Parameter::ServoGain => "servo_gain",
        }
    }

    /// What the drawn value is.
    fn unit(self) -> &'static str {
        match self {
            Parameter::Friction => "μ",
            Parameter::PlacementX => "m",
            _ => "factor",
        }
    }
}

/// A parameter's distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// Uniform on `[low, high]`.
    Uniform {
        /// Lower end.
        low: f64,
        /// Upper end.
        high: f64,
    },
    /// Normal with `mean` and `sd`, cut at `mean ± CUT_SDS · sd` (a part outside is rejected
    /// by the lab's inspection).
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sd: f64,
    },
}

/// Standard deviations at which a normal draw is cut (redrawn).
pub const CUT_SDS: f64 = 3.0;

impl Distribution {
    fn draw(self, dice: &mut RunDice) -> f64 {
        match self {
            Distribution::Uniform { low, high } => low + (high - low) * dice.uniform(),
            Distribution::Normal { mean, sd } => loop {
                let z = dice.normal();
                if z.abs() <= CUT_SDS {
                    break mean + sd * z;
                }
            },
        }
    }

    fn describe(self) -> String {
        match self {
            Distribution::Uniform { low, high } => format!("uniform on [{low}, {high}]"),
            Distribution::Normal { mean, sd } => {
                format!("normal, mean {mean}, sd {sd} (cut at ±{CUT_SDS} sd)")
            }
        }
    }
}

/// The robustness study of a grasp scene.
#[derive(Debug, Clone)]
pub struct RobustnessStudy {
    scene: Scene,
    grasp: GraspSpec,
    seed: u64,
    samples: usize,
    parameters: Vec<(Parameter, Distribution)>,
}

/// Samples a study may ask for (a Monte Carlo of more runs is a cluster's job: shard it).
pub const MAX_SAMPLES: i64 = 100_000;

impl RobustnessStudy {
    /// Reads the `[robustness]` section of `file`: `samples` and a distribution for any of the
    /// parameters (`friction = { uniform = [0.2, 0.4] }`, `spring_rate = { normal = [1.0, 0.05] }`).
    pub fn new(file: &StudyFile) -> Result<Self, StudyError> {
        let grasp = file.scene.grasp.clone().ok_or_else(|| {
            file.invalid(format!(
                "a robustness study needs a grasp scene; {} has no [grasp] section",
                file.scene_path.display()
            ))
        })?;
        let s = &file.section;
        let samples = s
            .get("samples")
            .and_then(toml::Value::as_integer)
            .filter(|n| (1..=MAX_SAMPLES).contains(n))
            .ok_or_else(|| {
                file.invalid(format!(
                    "[robustness] samples must be a whole number from 1 to {MAX_SAMPLES}"
                ))
            })? as usize;
        let mut parameters = Vec::new();
        for (key, value) in s {
            if key == "samples" {
                continue;
            }
            let p = Parameter::ALL
                .into_iter()
                .find(|p| p.key() == key)
                .ok_or_else(|| {
                    let keys: Vec<&str> = Parameter::ALL.iter().map(|p| p.key()).collect();
                    file.invalid(format!(
                        "[robustness] has no parameter `{key}` (samples, {})",
                        keys.join(", ")
                    ))
                })?;
            parameters.push((p, distribution(file, key, value)?));
        }
        parameters.sort_by_key(|(p, _)| Parameter::ALL.iter().position(|q| q == p));
        if parameters.is_empty() {
            return Err(file.invalid(
                "[robustness] varies nothing: give a distribution for at least one parameter",
            ));
        }
        Ok(RobustnessStudy {
            scene: file.scene.clone(),
            grasp,
            seed: file.seed,
            samples,
            parameters,
        })
    }

    /// The scene and grasp as built for run `index`, and the values drawn (a spring factor per
    /// spring for [`Parameter::SpringRate`]).
    fn draw(&self, index: usize) -> (Scene, GraspSpec, Vec<(Parameter, Vec<f64>)>) {
        let mut dice = RunDice::new(self.seed, index);
        let (mut scene, mut grasp) = (self.scene.clone(), self.grasp.clone());
        let mut drawn = Vec::new();
        for &(p, d) in &self.parameters {
            let n = match p {
                Parameter::SpringRate => scene.mechanism.spring.spring_rates.len(),
                _ => 1,
            };
            let v: Vec<f64> = (0..n).map(|_| d.draw(&mut dice)).collect();
            apply(p, &v, &mut scene, &mut grasp);
            drawn.push((p, v));
        }
        (scene, grasp, drawn)
    }
}

fn distribution(
    file: &StudyFile,
    key: &str,
    value: &toml::Value,
) -> Result<Distribution, StudyError> {
    let bad = || {
        file.invalid(format!(
            "[robustness] {key}: write {{ uniform = [LOW, HIGH] }} or {{ normal = [MEAN, SD] }} (finite, LOW < HIGH, SD > 0)"
        ))
    };
    let t = value.as_table().filter(|t| t.len() == 1).ok_or_else(bad)?;
    let (kind, pair) = t.iter().next().ok_or_else(bad)?;
    let pair = crate::section::numbers(pair)
        .filter(|v| v.len() == 2)
        .ok_or_else(bad)?;
    let d = match kind.as_str() {
        "uniform" if pair[0] < pair[1] => Distribution::Uniform {
            low: pair[0],
            high: pair[1],
        },
        "normal" if pair[1] > 0.0 => Distribution::Normal {
            mean: pair[0],
            sd: pair[1],
        },
        _ => return Err(bad()),
    };
    let lo = match d {
        Distribution::Uniform { low, .. } => low,
        Distribution::Normal { mean, sd } => mean - CUT_SDS * sd,
    };
    let positive = !matches!(key, "placement_x");
    if positive && lo <= 0.0 {
        return Err(file.invalid(format!(
            "[robustness] {key} reaches {lo} (at its low end or {CUT_SDS} sd below its mean): a {} must stay above 0",
            if key == "friction" { "friction coefficient" } else { "factor" }
        )));
    }
    Ok(d)
}

/// Changes `scene` and `grasp` by parameter `p`'s drawn values `v`.
fn apply(p: Parameter, v: &[f64], scene: &mut Scene, grasp: &mut GraspSpec) {
    let x = v.first().copied().unwrap_or(1.0);
    match (p, &mut grasp.object) {
        (Parameter::Friction, GraspObject::Octagon { friction, .. }) => *friction = x,
        (Parameter::Friction, GraspObject::Sponge(s)) => s.friction = x,
        (Parameter::ObjectSize, GraspObject::Octagon { circumradius, .. }) => *circumradius *= x,
        (Parameter::ObjectSize, GraspObject::Sponge(s)) => s.side *= x,
        (Parameter::ObjectMass, GraspObject::Octagon { mass, .. }) => *mass *= x,
        (Parameter::ObjectMass, GraspObject::Sponge(s)) => s.density *= x,
        (Parameter::PlacementX, _) => grasp.object_offset.x += x,
        (Parameter::SpringRate, _) => {
            for (k, f) in scene.mechanism.spring.spring_rates.iter_mut().zip(v) {
                *k *= f;
            }
        }
        (Parameter::ServoGain, _) => {
            scene.simulation.servo.position_gain *= x;
            scene.simulation.servo.integral_gain *= x;
        }
    }
}

impl Study for RobustnessStudy {
    fn runs(&self) -> usize {
        self.samples
    }

    fn run(&self, index: usize) -> Result<Row, StudyError> {
        let (scene, grasp, drawn) = self.draw(index);
        let mut values = serde_json::Map::new();
        for (p, v) in &drawn {
            values.insert(p.key().into(), json!(summary_value(*p, v)));
            if *p == Parameter::SpringRate {
                values.insert("spring_rate_each".into(), json!(v));
            }
        }
        let run = flexloop_run::simulate_grasp_as_built(
            (&self.scene, &self.grasp),
            (&scene, &grasp),
            &mut NoRecorder,
        );
        let mut row = json!({ "index": index, "drawn": values });
        match run.map(|r| r.metrics) {
            Ok(Some(m)) if m.grasp_margin_n.is_finite() => {
                row["margin_n"] = json!(m.grasp_margin_n);
                row["margin_capped"] = json!(m.margin_capped);
                row["held"] = json!(m.held);
                row["squeeze_n"] = json!(m.squeeze_force_n);
                row["slip_mm"] = json!(m.slip_m * 1e3);
            }
            Ok(Some(_)) => row["error"] = json!("the grasp's margin is not a number"),
            Ok(None) => row["error"] = json!("the simulated rig observed no grasp"),
            Err(e) => row["error"] = json!(e.to_string()),
        }
        Ok(row)
    }

    fn report(&self, rows: &[Row]) -> Result<StudyReport, StudyError> {
        let margins: Vec<(usize, f64)> = rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| Some((i, r.get("margin_n")?.as_f64()?)))
            .collect();
        let failed = rows.len() - margins.len();
        let held = rows
            .iter()
            .filter(|r| r.get("held").and_then(|h| h.as_bool()) == Some(true))
            .count();
        let spread = Spread::of(margins.iter().map(|m| m.1).collect());
        let sens = self.sensitivities(rows, &margins);
        let mut md = String::new();
        let _ = writeln!(md, "## What was drawn\n");
        let _ = writeln!(
            md,
            "| parameter | drawn value | distribution |\n|---|---|---|"
        );
        for (p, d) in &self.parameters {
            let what = if *p == Parameter::SpringRate {
                "factor on each spring's rate, drawn per spring (the table's value: their mean)"
            } else {
                p.unit()
            };
            let _ = writeln!(md, "| {} | {what} | {} |", p.key(), d.describe());
        }
        let _ = writeln!(md, "\n## The grasp margin\n");
        let _ = writeln!(
            md,
            "{} runs: {} held, {failed} without a margin (plan or run failed).\n",
            rows.len(),
            held
        );
        if let Some(s) = &spread {
            let _ = writeln!(
                md,
                "| mean | sd | min | 5 % | median | 95 % | max |\n|---|---|---|---|---|---|---|\n| {:.3} N | {:.3} N | {:.3} N | {:.3} N | {:.3} N | {:.3} N | {:.3} N |",
                s.mean, s.sd, s.min, s.p05, s.p50, s.p95, s.max
            );
        }
        let _ = writeln!(md, "\n## Sensitivity of the margin\n");
        let _ = writeln!(md, "Standardised regression coefficient (SRC: the margin's change in its sd per sd of the parameter, all parameters at once, least squares) and correlation; |SRC| ranks what the margin depends on.\n");
        let _ = writeln!(
            md,
            "| parameter | SRC | correlation | margin per unit, N |\n|---|---|---|---|"
        );
        for s in &sens {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                s.key,
                fmt(s.src, 3),
                fmt(s.correlation, 3),
                fmt(s.slope, 4)
            );
        }
        let figures = vec![
            histogram(&margins.iter().map(|m| m.1).collect::<Vec<_>>()),
            sensitivity_bars(&sens),
        ];
        let json = json!({
            "kind": "robustness",
            "samples": rows.len(),
            "held": held,
            "failed": failed,
            "margin": spread.as_ref().map(Spread::to_json),
            "sensitivity": sens.iter().map(|s| json!({
                "parameter": s.key, "src": s.src, "correlation": s.correlation, "slope_n_per_unit": s.slope,
            })).collect::<Vec<_>>(),
            "rows": rows,
        });
        Ok(StudyReport {
            title: format!("Robustness of {}", self.scene.name),
            markdown: md,
            json,
            figures,
            files: Vec::new(),
        })
    }
}

/// The value a row reports for a parameter: the drawn value, or the mean of the springs'.
fn summary_value(p: Parameter, v: &[f64]) -> f64 {
    match p {
        Parameter::SpringRate => v.iter().sum::<f64>() / v.len().max(1) as f64,
        _ => v.first().copied().unwrap_or(f64::NAN),
    }
}

/// A distribution's summary.
#[derive(Debug, Clone, PartialEq)]
struct Spread {
    mean: f64,
    sd: f64,
    min: f64,
    p05: f64,
    p50: f64,
    p95: f64,
    max: f64,
}

/// The mean and the sample standard deviation of `v` (0 for fewer than two values).
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (mean, sd)
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Option<Spread> {
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len() as f64;
        let (mean, sd) = mean_sd(&v);
        // Percentiles by linear interpolation between order statistics.
        let q = |p: f64| {
            let r = p * (n - 1.0);
            let (i, f) = (r.floor() as usize, r.fract());
            v[i] + f * (v[(i + 1).min(v.len() - 1)] - v[i])
        };
        Some(Spread {
            mean,
            sd,
            min: v[0],
            p05: q(0.05),
            p50: q(0.5),
            p95: q(0.95),
            max: v[v.len() - 1],
        })
    }

    fn to_json(&self) -> serde_json::Value {
        json!({"mean_n": self.mean, "sd_n": self.sd, "min_n": self.min, "p05_n": self.p05,
               "median_n": self.p50, "p95_n": self.p95, "max_n": self.max})
    }
}

/// A parameter's effect on the margin.
#[derive(Debug, Clone)]
struct Sensitivity {
    key: &'static str,
    /// Standardised regression coefficient; `None` where the fit is not determined.
    src: Option<f64>,
    correlation: Option<f64>,
    /// The regression's margin per unit of the parameter, N.
    slope: Option<f64>,
}

impl RobustnessStudy {
    /// The margin regressed on every parameter's drawn value (standardised), least squares.
    fn sensitivities(&self, rows: &[Row], margins: &[(usize, f64)]) -> Vec<Sensitivity> {
        let keys: Vec<&'static str> = self.parameters.iter().map(|(p, _)| p.key()).collect();
        let x: Vec<Vec<f64>> = margins
            .iter()
            .map(|&(i, _)| {
                keys.iter()
                    .map(|k| rows[i]["drawn"][*k].as_f64().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        let y: Vec<f64> = margins.iter().map(|m| m.1).collect();
        let (ym, ysd) = mean_sd(&y);
        let cols: Vec<(f64, f64)> = (0..keys.len())
            .map(|j| mean_sd(&x.iter().map(|r| r[j]).collect::<Vec<_>>()))
            .collect();
        let z = DMatrix::from_fn(y.len(), keys.len(), |i, j| {
            (x[i][j] - cols[j].0) / cols[j].1
        });
        let zy = DVector::from_fn(y.len(), |i, _| (y[i] - ym) / ysd);
        let enough = y.len() > keys.len() + 1 && ysd > 0.0 && cols.iter().all(|c| c.1 > 0.0);
        let src = enough
            .then(|| z.clone().svd(true, true).solve(&zy, 1e-12).ok())
            .flatten()
            .filter(|b| b.iter().all(|v| v.is_finite()));
        keys.iter()
            .enumerate()
            .map(|(j, &key)| {
                let corr = (enough).then(|| z.column(j).dot(&zy) / (y.len() as f64 - 1.0));
                let b = src.as_ref().map(|b| b[j]);
                Sensitivity {
                    key,
                    src: b,
                    correlation: corr.filter(|c| c.is_finite()),
                    slope: b.map(|b| b * ysd / cols[j].1),
                }
            })
            .collect()
    }
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "not determined".into(), |v| format!("{v:+.digits$}"))
}

/// Bins of the margin's histogram.
const HISTOGRAM_BINS: usize = 12;

fn histogram(margins: &[f64]) -> Figure {
    let (lo, hi) = margins
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &m| {
            (a.min(m), b.max(m))
        });
    let width = if hi > lo {
        (hi - lo) / HISTOGRAM_BINS as f64
    } else {
        1.0
    };
    let mut counts = [0usize; HISTOGRAM_BINS];
    for &m in margins {
        let b = (((m - lo) / width) as usize).min(HISTOGRAM_BINS - 1);
        counts[b] += 1;
    }
    // A step outline of the bins.
    let mut pts = Vec::new();
    for (b, &c) in counts.iter().enumerate() {
        let x0 = lo + b as f64 * width;
        pts.extend([(x0, c as f64), (x0 + width, c as f64)]);
    }
    if margins.is_empty() {
        pts.clear();
    }
    Figure {
        file: "robustness-margin.svg".into(),
        caption: "The grasp margin's histogram over the runs".into(),
        svg: flexloop_viz::plot::line_plot_svg(
            "grasp margin over the runs",
            "grasp margin [N]",
            "runs per bin",
            &[("runs", "#1f77b4", pts)],
        ),
    }
}

fn sensitivity_bars(sens: &[Sensitivity]) -> Figure {
    let series: Vec<flexloop_viz::plot::Series<'_>> = sens
        .iter()
        .enumerate()
        .filter_map(|(j, s)| {
            let b = s.src?;
            Some((
                s.key,
                PALETTE[j % PALETTE.len()],
                vec![(j as f64, 0.0), (j as f64, b)],
            ))
        })
        .collect();
    Figure {
        file: "robustness-sensitivity.svg".into(),
        caption: "Standardised regression coefficient of the margin on each parameter (a bar each, in the table's order)".into(),
        svg: flexloop_viz::plot::line_plot_svg(
            "sensitivity of the grasp margin",
            "parameter (table order)",
            "SRC",
            &series,
        ),
    }
}

/// Colours of the sensitivity bars.
const PALETTE: [&str; 6] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
];
