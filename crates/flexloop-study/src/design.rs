//! The design search: the spring part's link lengths, spring rates and rest angles that let the
//! planner come closest to a target distribution at its held point.
//!
//! The objective is the planner's own, `Φ = ½ Σ w (ln s − ln s_d)²` at the re-planned actuator
//! angles `q` (the planner uses the exact q-sensitivities). The design gradient is by central
//! differences of the planned objective (every difference re-plans), in coordinates that map
//! each parameter's bounds to [0, 1]: lengths `s/s₀ ∈ [1 − share, 1 + share]`, rates
//! `ln(k/k₀) ∈ [ln lo, ln hi]`, rest angles `θ0 − θ0₀ ∈ [−range, range]`. The search is
//! projected gradient descent with a backtracking (Armijo) line search, so the objective of the
//! accepted steps decreases monotonically and every design stays within its bounds. A
//! symmetric mechanism keeps its symmetry: mirrored parameters are tied into one
//! (`s_i = s_(n+1−i)`, `k_i = k_(Ne+1−i)`, `θ0_i = θ0_(Ne+1−i)`).
//!
//! Runs are starts: run 0 from the nominal design, run `i` from a seeded perturbation of it
//! within the bounds ([`crate::RunDice`]). The report takes the best run and writes it as a
//! scene, the original's text with its mechanism inlined and the spring part replaced.

use crate::section::{cell, get_f64, num, numbers, show, Section};
use crate::{Figure, Row, RunDice, Study, StudyError, StudyFile, StudyReport};
use flexloop_control::{Plan, PlanError, PlanRequest, Planner, StiffnessTarget};
use flexloop_model::mechanism::{Mechanism, Point};
use flexloop_scene::Scene;
use serde_json::{json, Value};
use std::path::Path;

/// The keys of `[design]`.
const KEYS: [&str; 12] = [
    "distribution",
    "main_point",
    "main_target",
    "targets",
    "parameters",
    "length_share",
    "rate_factor",
    "rest_range_deg",
    "symmetric",
    "starts",
    "iterations",
    "difference_step",
];
/// The parameter families a design may vary.
const FAMILIES: [&str; 3] = ["lengths", "rates", "rest_angles"];
/// A perturbed start lies within this share of the box about the nominal design (half the box:
/// far enough to be another start, near enough that the planner still holds the main point).
const START_SPREAD: f64 = 0.5;
/// The first line-search step moves the largest coordinate this far (a tenth of its box).
const INITIAL_STEP: f64 = 0.1;
/// The line-search step never moves a coordinate further than this (a third of its box).
const MAX_STEP: f64 = 0.33;
/// Halvings of a line-search step before the search stops.
const HALVINGS: usize = 4;
/// Armijo's sufficient-decrease share of the gradient's prediction.
const ARMIJO: f64 = 1e-4;

/// What a design parameter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// Spring link lengths, m.
    Length,
    /// Spring rates, N·m/rad.
    Rate,
    /// Rest angles, rad.
    Rest,
}

/// One free design parameter: a family and the indices it sets (two when tied by symmetry).
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    /// Its family.
    pub family: Family,
    /// The spring links (lengths) or elastic joints (rates, rest angles) it sets, from 0.
    pub indices: Vec<usize>,
}

/// The design search of a scene for one target distribution.
#[derive(Debug, Clone)]
pub struct DesignStudy {
    scene: Scene,
    name: String,
    seed: u64,
    /// What the planner is asked (the target distribution at its held point).
    pub request: PlanRequest,
    /// The distribution's name (or `section` for targets given in the section).
    pub target_name: String,
    /// The free parameters.
    pub parameters: Vec<Parameter>,
    /// Lengths within `s₀ (1 ± length_share)`.
    pub length_share: f64,
    /// Rates within `k₀ × [lo, hi]`.
    pub rate_factor: [f64; 2],
    /// Rest angles within `θ0₀ ± rest_range`, rad.
    pub rest_range: f64,
    /// Starts (runs).
    pub starts: usize,
    /// Gradient steps per start.
    pub iterations: usize,
    /// Central-difference step in the [0, 1] coordinates.
    pub difference_step: f64,
}

/// Whether `v` reads the same backwards within a part in 10¹².
fn palindrome(v: &[f64]) -> bool {
    let n = v.len();
    (0..n).all(|i| (v[i] - v[n - 1 - i]).abs() <= 1e-12 * v[i].abs().max(1.0))
}

/// Whether the spring part's lengths, rates and rest angles read the same backwards and the
/// chains have equal links: the mechanism is its own mirror image.
pub(crate) fn symmetric(m: &Mechanism) -> bool {
    let s = &m.spring;
    palindrome(&s.link_lengths)
        && palindrome(&s.spring_rates)
        && palindrome(&s.rest_angles)
        && m.left.link_lengths == m.right.link_lengths
}

/// The free parameters of `families` over `count` indices, mirrored pairs tied when `tie`.
fn parameters(family: Family, count: usize, tie: bool) -> Vec<Parameter> {
    let free = if tie { count.div_ceil(2) } else { count };
    (0..free)
        .map(|i| {
            let mut indices = vec![i];
            if tie && count - 1 - i != i {
                indices.push(count - 1 - i);
            }
            Parameter { family, indices }
        })
        .collect()
}

impl DesignStudy {
    /// The design search of the study file's `[design]` section.
    pub fn new(file: &StudyFile) -> Result<Self, StudyError> {
        let s = Section::new(file, "design", &KEYS)?;
        let (target_name, request) = target(&s)?;
        let length_share = s.positive("length_share", Some(0.3))?;
        if length_share >= 1.0 {
            return Err(s.bad("length_share", format!("{length_share} would allow links of no length: write a share below 1, e.g. 0.3")));
        }
        let rate_factor = s.range("rate_factor", Some([0.25, 4.0]))?;
        if !(rate_factor[0] > 0.0 && rate_factor[0] <= 1.0 && rate_factor[1] >= 1.0) {
            return Err(s.bad("rate_factor", format!("[{}, {}] must hold the nominal rate: write [lo, hi] with 0 < lo ≤ 1 ≤ hi, e.g. [0.25, 4.0]", rate_factor[0], rate_factor[1])));
        }
        let rest_range = s.number("rest_range_deg", Some(20.0))?;
        if !(0.0..180.0).contains(&rest_range) {
            return Err(s.bad(
                "rest_range_deg",
                format!("{rest_range} must be from 0 to below 180 degrees"),
            ));
        }
        let mech = &file.scene.mechanism;
        let tie = s.flag("symmetric", symmetric(mech))?;
        if tie && !symmetric(mech) {
            return Err(s.bad(
                "symmetric",
                "the scene's mechanism is not symmetric: write symmetric = false",
            ));
        }
        let mut params = Vec::new();
        for family in families(&s)? {
            let (f, n) = match family {
                "lengths" => (Family::Length, mech.spring.link_lengths.len()),
                "rates" => (Family::Rate, mech.spring.spring_rates.len()),
                _ => (Family::Rest, mech.spring.rest_angles.len()),
            };
            params.extend(parameters(f, n, tie));
        }
        Ok(DesignStudy {
            scene: file.scene.clone(),
            name: file.name.clone(),
            seed: file.seed,
            request,
            target_name,
            parameters: params,
            length_share,
            rate_factor,
            rest_range: rest_range.to_radians(),
            starts: s.count("starts", 4, 1, 1000)?,
            iterations: s.count("iterations", 5, 0, 1000)?,
            difference_step: s.positive("difference_step", Some(1e-3))?,
        })
    }

    /// The `[0, 1]` coordinates of the nominal design.
    pub fn nominal(&self) -> Vec<f64> {
        let lo = self.rate_factor[0].ln();
        let width = self.rate_factor[1].ln() - lo;
        self.parameters
            .iter()
            .map(|p| match p.family {
                Family::Rate if width > 0.0 => -lo / width,
                _ => 0.5,
            })
            .collect()
    }

    /// The mechanism of design coordinates `x` (each in [0, 1]).
    pub fn mechanism(&self, x: &[f64]) -> Mechanism {
        let nominal = &self.scene.mechanism.spring;
        let mut mech = self.scene.mechanism.clone();
        let (lo, hi) = (self.rate_factor[0].ln(), self.rate_factor[1].ln());
        for (p, &t) in self.parameters.iter().zip(x) {
            for &i in &p.indices {
                match p.family {
                    Family::Length => {
                        mech.spring.link_lengths[i] =
                            nominal.link_lengths[i] * (1.0 + self.length_share * (2.0 * t - 1.0));
                    }
                    Family::Rate => {
                        mech.spring.spring_rates[i] =
                            nominal.spring_rates[i] * (lo + (hi - lo) * t).exp()
                    }
                    Family::Rest => {
                        mech.spring.rest_angles[i] =
                            nominal.rest_angles[i] + self.rest_range * (2.0 * t - 1.0)
                    }
                }
            }
        }
        mech
    }

    /// The plan of design `x`: its objective is the design's.
    pub fn plan(&self, x: &[f64]) -> Result<Plan, PlanError> {
        let mech = self.mechanism(x);
        Planner::new(&mech, self.scene.planner_limits).plan(&self.request)
    }

    fn objective(&self, x: &[f64], plans: &mut usize) -> f64 {
        *plans += 1;
        self.plan(x).map_or(f64::INFINITY, |p| p.objective)
    }

    /// The design gradient at `x` by central differences of the planned objective (one-sided
    /// at a bound or where one side cannot be planned; 0 where neither can).
    pub fn gradient(&self, x: &[f64], plans: &mut usize) -> Vec<f64> {
        let h = self.difference_step;
        (0..x.len())
            .map(|i| {
                let at = |t: f64| {
                    let mut y = x.to_vec();
                    y[i] = t.clamp(0.0, 1.0);
                    y
                };
                let (up, down) = (at(x[i] + h), at(x[i] - h));
                let (fu, fd) = (self.objective(&up, plans), self.objective(&down, plans));
                match (fu.is_finite(), fd.is_finite()) {
                    (true, true) if up[i] > down[i] => (fu - fd) / (up[i] - down[i]),
                    (true, false) | (false, true) => {
                        let f0 = self.objective(x, plans);
                        let (f, t) = if fu.is_finite() {
                            (fu, up[i])
                        } else {
                            (fd, down[i])
                        };
                        if f0.is_finite() && t != x[i] {
                            (f - f0) / (t - x[i])
                        } else {
                            0.0
                        }
                    }
                    _ => 0.0,
                }
            })
            .collect()
    }

    /// The start of run `index`: the nominal design, or a seeded perturbation within bounds.
    pub fn start(&self, index: usize) -> Vec<f64> {
        let mut x = self.nominal();
        if index > 0 {
            let mut dice = RunDice::new(self.seed, index);
            for t in &mut x {
                *t = (*t + START_SPREAD * (dice.uniform() - 0.5)).clamp(0.0, 1.0);
            }
        }
        x
    }

    /// One projected-gradient step with a backtracking line search from `(x, f)`; the accepted
    /// design and objective, or `None` when no step decreases it.
    fn step(
        &self,
        x: &[f64],
        f: f64,
        step: &mut f64,
        plans: &mut usize,
    ) -> Option<(Vec<f64>, f64)> {
        let g = self.gradient(x, plans);
        let d: Vec<f64> = x
            .iter()
            .zip(&g)
            .map(|(&t, &gi)| {
                let at_bound = (t <= 0.0 && gi > 0.0) || (t >= 1.0 && gi < 0.0);
                if at_bound {
                    0.0
                } else {
                    -gi
                }
            })
            .collect();
        let big = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if big == 0.0 {
            return None;
        }
        let mut t = *step / big;
        for halving in 0..=HALVINGS {
            let y: Vec<f64> = x
                .iter()
                .zip(&d)
                .map(|(a, b)| (a + t * b).clamp(0.0, 1.0))
                .collect();
            let predicted: f64 = g
                .iter()
                .zip(y.iter().zip(x))
                .map(|(gi, (a, b))| gi * (a - b))
                .sum();
            let fy = self.objective(&y, plans);
            if fy <= f + ARMIJO * predicted && fy < f {
                *step = if halving == 0 {
                    (*step * 2.0).min(MAX_STEP)
                } else {
                    t * big
                };
                return Some((y, fy));
            }
            t *= 0.5;
        }
        None
    }

    /// The design search from run `index`'s start.
    fn search(&self, index: usize) -> Row {
        let x0 = self.start(index);
        let mut plans = 1;
        let first = match self.plan(&x0) {
            Ok(p) => p,
            Err(e) => {
                return json!({ "start": index, "x_start": x0, "error": format!("the start cannot be planned: {e}") })
            }
        };
        let (mut x, mut f) = (x0.clone(), first.objective);
        let mut history = vec![f];
        let mut step = INITIAL_STEP;
        for _ in 0..self.iterations {
            match self.step(&x, f, &mut step, &mut plans) {
                Some((y, fy)) => {
                    (x, f) = (y, fy);
                    history.push(f);
                }
                None => break,
            }
        }
        plans += 1;
        let last = match self.plan(&x) {
            Ok(p) => p,
            Err(e) => {
                return json!({ "start": index, "x_start": x0, "error": format!("the final design cannot be re-planned: {e}") })
            }
        };
        json!({
            "start": index,
            "x_start": x0,
            "x": x,
            "initial": plan_json(&first),
            "final": plan_json(&last),
            "history": history.iter().map(|&v| num(v)).collect::<Vec<_>>(),
            "steps": history.len() - 1,
            "plans": plans,
            "design": self.design_json(&x),
            "within_bounds": x.iter().all(|t| (0.0..=1.0).contains(t)),
            "error": Value::Null,
        })
    }

    fn design_json(&self, x: &[f64]) -> Value {
        let s = self.mechanism(x).spring;
        json!({
            "link_lengths": s.link_lengths.iter().map(|&v| num(v)).collect::<Vec<_>>(),
            "spring_rates": s.spring_rates.iter().map(|&v| num(v)).collect::<Vec<_>>(),
            "rest_angles_deg": s.rest_angles.iter().map(|&v| num(v.to_degrees())).collect::<Vec<_>>(),
        })
    }
}

/// The target distribution: a scene's named one, or targets in the section.
fn target(s: &Section<'_>) -> Result<(String, PlanRequest), StudyError> {
    let scene = &s.file.scene;
    if let Some(name) = s.text("distribution")? {
        for key in ["main_point", "main_target", "targets"] {
            if s.value(key).is_some() {
                return Err(s.bad(
                    key,
                    "is given with a distribution: give the distribution or the targets, not both",
                ));
            }
        }
        let names: Vec<&str> = scene
            .distributions
            .iter()
            .map(|d| d.name.as_str())
            .collect();
        return scene
            .distributions
            .iter()
            .find(|d| d.name == name)
            .map(|d| (name.to_string(), d.request.clone()))
            .ok_or_else(|| {
                s.bad(
                    "distribution",
                    format!(
                        "\"{name}\" is not a distribution of scene {}: write one of {names:?}",
                        scene.name
                    ),
                )
            });
    }
    let main_point = s.point_key("main_point", None)?;
    let main_target = s.point_value("main_target")?;
    let Some(toml::Value::Array(list)) = s.value("targets") else {
        return Err(s.bad("targets", "missing: write distribution = \"NAME\", or main_point, main_target and targets = [{ point = 2, stiffness = 100.0 }, …]"));
    };
    let targets = list
        .iter()
        .map(|t| probe_target(s, t))
        .collect::<Result<Vec<_>, _>>()?;
    let request = PlanRequest {
        main_point,
        main_target,
        targets,
        tolerance: scene.tolerance,
    };
    Planner::new(&scene.mechanism, scene.planner_limits)
        .validate(&request)
        .map_err(|e| s.bad("targets", e))?;
    Ok(("section".into(), request))
}

/// One `{ point, stiffness, direction = [0, 1], weight = 1 }` of `targets`.
fn probe_target(s: &Section<'_>, t: &toml::Value) -> Result<StiffnessTarget, StudyError> {
    let bad = || {
        s.bad(
            "targets",
            format!(
                "{} is not {{ point = N, stiffness = N/m, direction = [x, y], weight = w }}",
                show(t)
            ),
        )
    };
    let table = t.as_table().ok_or_else(bad)?;
    if table
        .keys()
        .any(|k| !["point", "stiffness", "direction", "weight"].contains(&k.as_str()))
    {
        return Err(bad());
    }
    let point = s.point("targets", table.get("point").ok_or_else(bad)?)?;
    let number = |k: &str, d: f64| {
        table.get(k).map_or(Some(d), |v| {
            v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
        })
    };
    let direction = match table.get("direction") {
        None => Point::new(0.0, 1.0),
        Some(v) => numbers(v)
            .filter(|p| p.len() == 2 && p[0].hypot(p[1]) > 0.0)
            .map(|p| Point::new(p[0], p[1]).normalize())
            .ok_or_else(bad)?,
    };
    Ok(StiffnessTarget::Probe {
        point,
        direction,
        stiffness: number("stiffness", f64::NAN).ok_or_else(bad)?,
        weight: number("weight", 1.0).ok_or_else(bad)?,
    })
}

/// The families under `parameters` (default all).
fn families<'a>(s: &Section<'a>) -> Result<Vec<&'a str>, StudyError> {
    let Some(v) = s.value("parameters") else {
        return Ok(FAMILIES.to_vec());
    };
    let list: Option<Vec<&str>> = v.as_array().and_then(|a| {
        a.iter()
            .map(|x| x.as_str().filter(|x| FAMILIES.contains(x)))
            .collect()
    });
    list.filter(|l| !l.is_empty()).ok_or_else(|| {
        s.bad(
            "parameters",
            format!("{} is not a list of {FAMILIES:?}", show(v)),
        )
    })
}

fn plan_json(p: &Plan) -> Value {
    json!({
        "objective": num(p.objective),
        "all_met": p.all_met,
        "binding": p.binding,
        "q": p.q.iter().map(|&v| num(v)).collect::<Vec<_>>(),
        "targets": p.outcomes.iter().map(|o| json!({
            "point": o.target.point().number(),
            "target": match o.target { StiffnessTarget::Probe { stiffness, .. } => num(stiffness), StiffnessTarget::Matrix { .. } => Value::Null },
            "achieved": o.achieved_probe.map_or(Value::Null, num),
            "relative_error": num(o.relative_error),
            "met": o.met,
        })).collect::<Vec<_>>(),
    })
}

impl Study for DesignStudy {
    fn runs(&self) -> usize {
        self.starts
    }

    fn run(&self, index: usize) -> Result<Row, StudyError> {
        if index >= self.starts {
            return Err(StudyError::Run {
                index,
                message: format!("the design search has {} starts", self.starts),
            });
        }
        Ok(self.search(index))
    }

    fn report(&self, rows: &[Row]) -> Result<StudyReport, StudyError> {
        let best = best_row(rows);
        let mut md = self.starts_table(rows);
        let mut files = Vec::new();
        if let Some(b) = best {
            md.push_str(&self.parameter_table(b));
            md.push_str(&target_table(rows, b));
            md.push_str(&self.findings(rows, b));
            let x: Vec<f64> = b["x"]
                .as_array()
                .map(|a| a.iter().filter_map(Value::as_f64).collect())
                .unwrap_or_default();
            let file = self.scene_file_name();
            let name = file.trim_end_matches(".toml");
            let (text, materials) =
                designed_scene(&self.scene, &self.name, name, &self.mechanism(&x))?;
            files.push((file, text));
            files.extend(materials);
        } else {
            md.push_str("No start could be planned: no design is written.\n\n");
        }
        Ok(StudyReport {
            title: format!("Design search for distribution ({})", self.target_name),
            markdown: md,
            json: json!({
                "distribution": self.target_name,
                "best_start": best.and_then(|b| b["start"].as_u64()),
                "rows": rows,
            }),
            figures: vec![history_figure(rows)],
            files,
        })
    }
}

/// The run with the least final objective.
fn best_row(rows: &[Row]) -> Option<&Row> {
    rows.iter()
        .filter(|r| r["error"].is_null())
        .filter_map(|r| Some((get_f64(&r["final"], "objective")?, r)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, r)| r)
}

impl DesignStudy {
    fn starts_table(&self, rows: &[Row]) -> String {
        let mut md = "## Starts\n\nThe design gradient is by central differences of the planned objective (each difference re-plans with the planner, which itself uses the exact q-sensitivities); steps are projected onto the bounds and accepted by a backtracking line search.\n\n| start | from | initial objective | final objective | accepted steps | plans | error |\n|---:|---|---:|---:|---:|---:|---|\n".to_string();
        for r in rows {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} |\n",
                r["start"],
                if r["start"] == 0 {
                    "nominal"
                } else {
                    "perturbed"
                },
                cell(get_f64(&r["initial"], "objective")),
                cell(get_f64(&r["final"], "objective")),
                r["steps"].as_u64().map_or("–".into(), |v| v.to_string()),
                r["plans"].as_u64().map_or("–".into(), |v| v.to_string()),
                r["error"].as_str().unwrap_or("")
            ));
        }
        md.push('\n');
        md
    }

    fn parameter_table(&self, best: &Row) -> String {
        let nominal = self.design_json(&self.nominal());
        let mut md = format!("## The best design (start {})\n\n| parameter | nominal | designed | bounds |\n|---|---:|---:|---|\n", best["start"]);
        let n = &self.scene.mechanism.spring;
        let (lo, hi) = (self.rate_factor[0], self.rate_factor[1]);
        let rows_of = |key: &str, label: &str, unit: &str, bounds: &dyn Fn(usize) -> String| {
            let mut out = String::new();
            for (i, v) in nominal[key].as_array().into_iter().flatten().enumerate() {
                out.push_str(&format!(
                    "| {label}{} | {} {unit} | {} {unit} | {} |\n",
                    i + 1,
                    cell(v.as_f64()),
                    cell(best["design"][key][i].as_f64()),
                    bounds(i)
                ));
            }
            out
        };
        md.push_str(&rows_of("link_lengths", "s", "m", &|i| {
            format!(
                "{:.4} to {:.4} m",
                n.link_lengths[i] * (1.0 - self.length_share),
                n.link_lengths[i] * (1.0 + self.length_share)
            )
        }));
        md.push_str(&rows_of("spring_rates", "k", "N·m/rad", &|i| {
            format!(
                "{:.4} to {:.4} N·m/rad",
                n.spring_rates[i] * lo,
                n.spring_rates[i] * hi
            )
        }));
        md.push_str(&rows_of("rest_angles_deg", "θ0_", "°", &|i| {
            format!(
                "{:.1}° to {:.1}°",
                (n.rest_angles[i] - self.rest_range).to_degrees(),
                (n.rest_angles[i] + self.rest_range).to_degrees()
            )
        }));
        md.push('\n');
        md
    }

    fn findings(&self, rows: &[Row], best: &Row) -> String {
        let before = rows
            .first()
            .and_then(|r| get_f64(&r["initial"], "objective"));
        let after = get_f64(&best["final"], "objective");
        let tied = self.parameters.iter().any(|p| p.indices.len() > 1);
        let missed: Vec<String> = best["final"]["targets"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|t| t["met"] != true)
            .map(|t| {
                format!(
                    "P{} ({} N/m against {})",
                    t["point"],
                    cell(get_f64(t, "achieved")),
                    cell(get_f64(t, "target"))
                )
            })
            .collect();
        let at_bound = self.parameters_at_bounds(best);
        let verdict = if missed.is_empty() {
            "meets every target".to_string()
        } else {
            format!("still misses {}", missed.join(" and "))
        };
        format!(
            "## Findings\n\nDesign gradient by central differences of the planned objective. The planned objective ½ Σ w (ln s − ln s_d)² for distribution ({}) goes from {} with the nominal design to {} with the best design ({} free parameters{}). With it the planner {verdict} (tolerance {:.0} %). {at_bound} The designed scene is `{}` (this folder): `flexloop plan` reads it, and `flexloop run` does when the scene has a `[grasp]`.\n\n",
            self.target_name,
            cell(before),
            cell(after),
            self.parameters.len(),
            if tied { ", mirrored parameters tied: the mechanism is symmetric" } else { "" },
            self.request.tolerance * 100.0,
            self.scene_file_name()
        )
    }

    /// Which parameters of the best design sit at a bound (coordinate 0 or 1).
    fn parameters_at_bounds(&self, best: &Row) -> String {
        let x = best["x"].as_array().cloned().unwrap_or_default();
        let names: Vec<String> = self
            .parameters
            .iter()
            .zip(&x)
            .filter_map(|(p, t)| {
                let t = t.as_f64()?;
                let side = if t <= 0.0 {
                    "lower"
                } else if t >= 1.0 {
                    "upper"
                } else {
                    return None;
                };
                let symbol = match p.family {
                    Family::Length => "s",
                    Family::Rate => "k",
                    Family::Rest => "θ0_",
                };
                let list: Vec<String> = p
                    .indices
                    .iter()
                    .map(|i| format!("{symbol}{}", i + 1))
                    .collect();
                Some(format!("{} ({side})", list.join(" = ")))
            })
            .collect();
        if names.is_empty() {
            "No parameter sits at a bound.".into()
        } else {
            format!(
                "At a bound (the bounds limit the design): {}.",
                names.join(", ")
            )
        }
    }

    /// The designed scene's file name: `design-<scene>-<distribution>.toml`.
    pub fn scene_file_name(&self) -> String {
        format!("design-{}-{}.toml", self.scene.name, self.target_name)
    }
}

fn target_table(rows: &[Row], best: &Row) -> String {
    let mut md = "## Targets: nominal and designed\n\n| point | target, N/m | nominal, N/m | designed, N/m | designed relative error | met |\n|---|---:|---:|---:|---:|---|\n".to_string();
    let nominal = rows.first().map(|r| &r["initial"]["targets"]);
    for (i, t) in best["final"]["targets"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        let nom = nominal.and_then(|n| get_f64(&n[i], "achieved"));
        md.push_str(&format!(
            "| P{} | {} | {} | {} | {} | {} |\n",
            t["point"],
            cell(get_f64(t, "target")),
            cell(nom),
            cell(get_f64(t, "achieved")),
            cell(get_f64(t, "relative_error")),
            if t["met"] == true { "yes" } else { "no" }
        ));
    }
    md.push('\n');
    md
}

fn history_figure(rows: &[Row]) -> Figure {
    const COLOURS: [&str; 6] = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
    ];
    let names: Vec<String> = rows
        .iter()
        .map(|r| format!("start {}", r["start"]))
        .collect();
    let series: Vec<flexloop_viz::plot::Series<'_>> = rows
        .iter()
        .zip(&names)
        .enumerate()
        .map(|(i, (r, n))| {
            let pts = r["history"]
                .as_array()
                .into_iter()
                .flatten()
                .enumerate()
                .filter_map(|(k, v)| Some((k as f64, v.as_f64()?)))
                .collect();
            (n.as_str(), COLOURS[i % COLOURS.len()], pts)
        })
        .collect();
    Figure {
        file: "design-objective.svg".into(),
        caption: "The planned objective over the accepted steps of every start".into(),
        svg: flexloop_viz::plot::line_plot_svg(
            "Planned objective per accepted step",
            "accepted step",
            "objective",
            &series,
        ),
    }
}

/// The scene of a design: the original scene's text with its shared mechanism file inlined
/// (so the scene loads from any folder) and the spring part's lengths, rates and rest angles
/// replaced, named `new_name`; for a grasp scene also its materials file, `(file name, text)`,
/// to be written beside it (the scene names it so).
pub fn designed_scene(
    scene: &Scene,
    study: &str,
    new_name: &str,
    mech: &Mechanism,
) -> Result<(String, Option<(String, String)>), StudyError> {
    let text = designed_scene_text(scene, study, new_name, mech)?;
    if scene.grasp.is_none() {
        return Ok((text, None));
    }
    let table: toml::Table = scene.text.parse().unwrap_or_default();
    let named = table
        .get("grasp")
        .and_then(|g| g.get("materials"))
        .and_then(toml::Value::as_str)
        .unwrap_or(flexloop_scene::DEFAULT_MATERIALS);
    let path = scene.path.parent().unwrap_or(Path::new(".")).join(named);
    let materials = std::fs::read_to_string(&path).map_err(|source| StudyError::Read {
        path: path.clone(),
        source,
    })?;
    let file = format!("{new_name}-materials.toml");
    let text = edit_section(
        &text,
        "grasp",
        &["materials"],
        &[format!("materials = {file:?}")],
    );
    Ok((text, Some((file, materials))))
}

fn designed_scene_text(
    scene: &Scene,
    study: &str,
    new_name: &str,
    mech: &Mechanism,
) -> Result<String, StudyError> {
    let s = &mech.spring;
    let list = |v: &[f64]| {
        format!(
            "[{}]",
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let lines = vec![
        format!("link_lengths = {}", list(&s.link_lengths)),
        format!("spring_rates = {}", list(&s.spring_rates)),
        format!(
            "rest_angles_deg = {}",
            list(
                &s.rest_angles
                    .iter()
                    .map(|r| r.to_degrees())
                    .collect::<Vec<_>>()
            )
        ),
    ];
    let name = format!("name = {new_name:?}");
    let header = format!("# Scene {} with the spring part found by the design study `{study}` (flexloop study):\n# the original scene's text, its mechanism inlined, the spring part's link lengths (m),\n# spring rates (N·m/rad) and rest angles (degrees) replaced.\n\n", scene.name);
    let body = match &scene.mechanism_file {
        Some(path) => {
            let mech_text = std::fs::read_to_string(path).map_err(|source| StudyError::Read {
                path: path.clone(),
                source,
            })?;
            let scene_text = edit_section(&scene.text, "scene", &["mechanism", "name"], &[name]);
            format!(
                "{scene_text}\n# The mechanism, from {}, with the designed spring part.\n{}",
                path.file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
                edit_section(
                    &mech_text,
                    "mechanism.spring_part",
                    &[
                        "link_lengths",
                        "spring_rates",
                        "spring_rates_n_mm_per_deg",
                        "rest_angles_deg"
                    ],
                    &lines
                )
            )
        }
        None => edit_section(
            &edit_section(&scene.text, "scene", &["name"], &[name]),
            "mechanism.spring_part",
            &[
                "link_lengths",
                "spring_rates",
                "spring_rates_n_mm_per_deg",
                "rest_angles_deg",
            ],
            &lines,
        ),
    };
    Ok(header + &body)
}

/// `text` with the keys `remove` of table `[section]` taken out (multi-line arrays too) and
/// `insert` written right after its header.
fn edit_section(text: &str, section: &str, remove: &[&str], insert: &[String]) -> String {
    let header = format!("[{section}]");
    let (mut out, mut inside, mut open) = (String::new(), false, 0i32);
    for line in text.lines() {
        let t = line.trim();
        if open > 0 {
            open += bracket_balance(t);
            continue;
        }
        if t.starts_with('[') {
            inside = t == header;
        }
        let key = t.split('=').next().unwrap_or("").trim();
        if inside && t.contains('=') && remove.contains(&key) {
            open = bracket_balance(t.split_once('=').map_or("", |(_, v)| v));
            continue;
        }
        out.push_str(line);
        out.push('\n');
        if t == header {
            for l in insert {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out
}

/// Opening less closing brackets of a line's value (comments left out).
fn bracket_balance(t: &str) -> i32 {
    let code = t.split('#').next().unwrap_or("");
    code.matches('[').count() as i32 - code.matches(']').count() as i32
}
