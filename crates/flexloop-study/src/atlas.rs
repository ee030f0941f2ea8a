//! The reachable-stiffness atlas: over a grid of held main-point positions, the range of probe
//! stiffness the planner can give each chosen control point within the scene's joint limits,
//! actuator torque limit and stability margin, and the outline of the set two points reach
//! together; and the paper check, whether the scene's named distributions are reachable.
//!
//! An extreme is planned with one far target: a probe stiffness far below (or above) anything
//! the mechanism reaches, at one point. The planner's least squares in log-stiffness,
//! `½ (ln s − ln s_far)²`, then decreases as `ln s` moves toward the far target, so it drives the
//! point to the boundary of its reachable range (`tests/atlas.rs` checks this). The outline in
//! `(ln s_a, ln s_b)` is traced by far targets in several directions about the centre of the
//! range box: the nearest reachable point to a far target lies on the boundary, on the side of
//! the target's direction.
//!
//! One run is one grid position (row-major, x fastest); the last run is the paper check.

use crate::section::{cell, get_f64, heat_map_svg, num, show, Section};
use crate::{Figure, Row, Study, StudyError, StudyFile, StudyReport};
use flexloop_control::{Plan, PlanError, PlanRequest, Planner, StiffnessTarget};
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_model::statics::{control_point_stiffness, StiffnessMethod};
use flexloop_scene::{Distribution, Scene};
use serde_json::{json, Value};

/// A probe-stiffness target far below anything a spring part of coil springs reaches, N/m: the
/// planner, pulling `ln s` toward it, finds the point's least stiffness.
pub const FAR_LOW: f64 = 1e-3;
/// A probe-stiffness target far above anything reached, N/m: the point's largest stiffness.
pub const FAR_HIGH: f64 = 1e7;
/// How far from the centre of the range box the outline's targets lie, in `ln s` (a factor
/// e²⁰ ≈ 5·10⁸, far beyond the few units of `ln s` a range spans, so the nearest reachable
/// point is close to the support point in the target's direction).
pub const FAR_LOG: f64 = 20.0;
/// A stiffness of another plan at the same held position counts as inside the range found by
/// the far targets when within this share (1e-6 relative): the planner ends each solve within
/// its barrier's 10⁻⁶ weight of the boundary, far below this.
pub const RANGE_TOLERANCE: f64 = 1e-6;

/// The keys of `[atlas]`.
const KEYS: [&str; 9] = [
    "main_point",
    "x",
    "y",
    "nx",
    "ny",
    "points",
    "direction",
    "outline_directions",
    "paper_check",
];
/// The most grid positions along one axis.
const MAX_GRID: usize = 200;

/// The atlas of a scene.
#[derive(Debug, Clone)]
pub struct AtlasStudy {
    scene: Scene,
    /// The main control point, held at each grid position.
    pub main_point: ControlPointId,
    /// Grid positions along x, m.
    pub xs: Vec<f64>,
    /// Grid positions along y, m.
    pub ys: Vec<f64>,
    /// The control points whose probe stiffness is mapped (the outline uses the first two).
    pub points: Vec<ControlPointId>,
    /// The probe direction (unit).
    pub direction: Point,
    /// Directions of the outline in `(ln s_a, ln s_b)`, a multiple of 4 (0: no outline).
    pub outline_directions: usize,
    /// Whether the last run is the paper check of the scene's distributions.
    pub paper_check: bool,
}

/// Grid positions from `lo` to `hi`, `n` of them (one: the middle).
fn grid(range: [f64; 2], n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![0.5 * (range[0] + range[1])];
    }
    (0..n)
        .map(|i| range[0] + (range[1] - range[0]) * i as f64 / (n - 1) as f64)
        .collect()
}

impl AtlasStudy {
    /// The atlas of the study file's `[atlas]` section.
    pub fn new(file: &StudyFile) -> Result<Self, StudyError> {
        let s = Section::new(file, "atlas", &KEYS)?;
        let main_point = s.point_key("main_point", None)?;
        let points: Vec<ControlPointId> = match s.value("points") {
            Some(toml::Value::Array(a)) if !a.is_empty() => a
                .iter()
                .map(|v| s.point("points", v))
                .collect::<Result<_, _>>()?,
            Some(v) => {
                return Err(s.bad(
                    "points",
                    format!("{} is not a list of control points, e.g. [2, 4]", show(v)),
                ))
            }
            None => return Err(s.bad("points", "missing: write the control points, e.g. [2, 4]")),
        };
        let outline_directions = s.count("outline_directions", 8, 0, 64)?;
        if outline_directions % 4 != 0 {
            return Err(s.bad(
                "outline_directions",
                format!("{outline_directions} is not a multiple of 4: write 0, 4, 8, 12, …"),
            ));
        }
        if outline_directions > 0 && points.len() < 2 {
            return Err(s.bad(
                "points",
                "the outline needs two points: give two, or set outline_directions = 0",
            ));
        }
        Ok(AtlasStudy {
            main_point,
            xs: grid(s.range("x", None)?, s.count("nx", 5, 1, MAX_GRID)?),
            ys: grid(s.range("y", None)?, s.count("ny", 5, 1, MAX_GRID)?),
            points,
            direction: s.direction("direction", Point::new(0.0, 1.0))?,
            outline_directions,
            paper_check: s.flag("paper_check", true)? && !file.scene.distributions.is_empty(),
            scene: file.scene.clone(),
        })
    }

    fn positions(&self) -> usize {
        self.xs.len() * self.ys.len()
    }

    /// The held position of grid run `index` (x fastest).
    pub fn position(&self, index: usize) -> Point {
        Point::new(
            self.xs[index % self.xs.len()],
            self.ys[index / self.xs.len()],
        )
    }

    fn planner(&self) -> Planner<'_> {
        Planner::new(&self.scene.mechanism, self.scene.planner_limits)
    }

    fn request(&self, held: Point, targets: Vec<StiffnessTarget>) -> PlanRequest {
        PlanRequest {
            main_point: self.main_point,
            main_target: held,
            targets,
            tolerance: self.scene.tolerance,
        }
    }

    fn probe_target(&self, point: ControlPointId, stiffness: f64) -> StiffnessTarget {
        StiffnessTarget::Probe {
            point,
            direction: self.direction,
            stiffness,
            weight: 1.0,
        }
    }

    /// The plan of the least (`max = false`) or largest probe stiffness at `point` with the
    /// main point held at `held`: one far target.
    pub fn extreme_plan(
        &self,
        held: Point,
        point: ControlPointId,
        max: bool,
    ) -> Result<Plan, PlanError> {
        let far = if max { FAR_HIGH } else { FAR_LOW };
        self.planner()
            .plan(&self.request(held, vec![self.probe_target(point, far)]))
    }

    /// The probe stiffness of a plan at every chosen point, N/m (None where the point does
    /// not yield along the direction).
    pub fn stiffness_at_points(&self, plan: &Plan) -> Vec<Option<f64>> {
        let Ok(all) = control_point_stiffness(
            &self.scene.mechanism,
            &plan.equilibrium,
            StiffnessMethod::Exact,
        ) else {
            return vec![None; self.points.len()];
        };
        self.points
            .iter()
            .map(|p| all[p.index()].probe(self.direction))
            .collect()
    }

    fn plan_json(&self, plan: &Result<Plan, PlanError>) -> (Value, Vec<Option<f64>>) {
        match plan {
            Ok(p) => {
                let s = self.stiffness_at_points(p);
                let v = json!({
                    "stiffness": s.iter().map(|x| x.map_or(Value::Null, num)).collect::<Vec<_>>(),
                    "q": p.q.iter().map(|&x| num(x)).collect::<Vec<_>>(),
                    "binding": p.binding,
                    "error": Value::Null,
                });
                (v, s)
            }
            Err(e) => (
                json!({ "error": e.to_string() }),
                vec![None; self.points.len()],
            ),
        }
    }

    /// Run `index` of the grid: extremes and outline at one held position.
    fn grid_row(&self, index: usize) -> Row {
        let held = self.position(index);
        let mut extremes = Vec::new();
        // `range[k] = (min plan's stiffness at every point, max plan's)`.
        let mut range: Vec<[Vec<Option<f64>>; 2]> = Vec::new();
        for (k, &point) in self.points.iter().enumerate() {
            let mut pair: [Vec<Option<f64>>; 2] = Default::default();
            for (m, max) in [false, true].into_iter().enumerate() {
                let (mut v, s) = self.plan_json(&self.extreme_plan(held, point, max));
                v["point"] = json!(point.number());
                v["extreme"] = json!(if max { "max" } else { "min" });
                v["value"] = s[k].map_or(Value::Null, num);
                extremes.push(v);
                pair[m] = s;
            }
            range.push(pair);
        }
        let outline = self.outline(held, &range);
        let (best, far_alone) = self.best_range(&extremes, &outline);
        json!({
            "kind": "position",
            "index": index,
            "x": held.x,
            "y": held.y,
            "extremes": extremes,
            "outline": outline,
            "range": best,
            "far_targets_are_extremes": far_alone,
        })
    }

    /// The outline in `(ln s_a, ln s_b)`: the first two points' extremes on the axes, far
    /// targets in the directions between.
    fn outline(&self, held: Point, range: &[[Vec<Option<f64>>; 2]]) -> Value {
        let n = self.outline_directions;
        if n == 0 {
            return Value::Null;
        }
        let ln = |v: Option<f64>| v.filter(|x| *x > 0.0).map(f64::ln);
        let centre: Option<Vec<f64>> = (0..2)
            .map(|k| Some(0.5 * (ln(range[k][0][k])? + ln(range[k][1][k])?)))
            .collect();
        let Some(centre) = centre else {
            return json!({ "error": "an extreme failed: no outline" });
        };
        let vertices: Vec<Value> = (0..n)
            .map(|i| {
                let angle = std::f64::consts::TAU * i as f64 / n as f64;
                // On the axes the single-point extremes are the support points.
                let axis = match (i * 4) / n {
                    q if i * 4 % n == 0 => Some(q),
                    _ => None,
                };
                let (mut v, s) = match axis {
                    Some(q) => {
                        let (k, m) = [(0, 1), (1, 1), (0, 0), (1, 0)][q];
                        (json!({ "error": Value::Null }), range[k][m].clone())
                    }
                    None => {
                        let (c, d) = (angle.cos(), angle.sin());
                        let targets = vec![
                            self.probe_target(self.points[0], (centre[0] + FAR_LOG * c).exp()),
                            self.probe_target(self.points[1], (centre[1] + FAR_LOG * d).exp()),
                        ];
                        self.plan_json(&self.planner().plan(&self.request(held, targets)))
                    }
                };
                v["angle_deg"] = num(angle.to_degrees());
                v["ln_s"] = json!([
                    ln(s[0]).map_or(Value::Null, num),
                    ln(s[1]).map_or(Value::Null, num)
                ]);
                v
            })
            .collect();
        json!({ "centre_ln_s": centre, "vertices": vertices })
    }

    /// Each point's least and largest stiffness over every plan made at the position (the far
    /// targets' and the outline's), with the plan that gave it and its binding rules; and
    /// whether the far targets alone gave them (to [`RANGE_TOLERANCE`]), null if one failed.
    fn best_range(&self, extremes: &[Value], outline: &Value) -> (Value, Value) {
        let mut plans: Vec<(String, &Value)> = extremes
            .iter()
            .map(|e| {
                (
                    format!(
                        "far target ({} at {})",
                        e["extreme"].as_str().unwrap_or("?"),
                        e["point"]
                    ),
                    e,
                )
            })
            .collect();
        for v in outline
            .get("vertices")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            if v.get("stiffness").is_some() {
                plans.push((
                    format!("outline {}°", v["angle_deg"].as_f64().unwrap_or(0.0)),
                    v,
                ));
            }
        }
        let at = |v: &Value, k: usize| v["stiffness"].get(k).and_then(Value::as_f64);
        let mut far_alone = Some(true);
        let range: Vec<Value> = (0..self.points.len())
            .map(|k| {
                let mut entry = json!({ "point": self.points[k].number() });
                for (m, word) in ["min", "max"].into_iter().enumerate() {
                    let sign = if m == 0 { 1.0 } else { -1.0 };
                    let best = plans
                        .iter()
                        .filter_map(|(l, v)| Some((at(v, k)?, l, *v)))
                        .min_by(|a, b| (sign * a.0).total_cmp(&(sign * b.0)));
                    let far = extremes.get(2 * k + m).and_then(|e| at(e, k));
                    match (best, far) {
                        (Some((s, label, v)), Some(f)) => {
                            entry[word] = num(s);
                            entry[format!("{word}_by")] = json!(label);
                            entry[format!("{word}_binding")] = v["binding"].clone();
                            let tol = 1.0 + sign * RANGE_TOLERANCE;
                            far_alone = far_alone.map(|a| a && sign * f <= sign * s * tol);
                        }
                        _ => {
                            entry[word] = Value::Null;
                            far_alone = None;
                        }
                    }
                }
                entry
            })
            .collect();
        (json!(range), far_alone.map_or(Value::Null, Value::Bool))
    }

    /// The paper check: each named distribution planned as the scene asks.
    fn paper_row(&self, index: usize) -> Row {
        let dists: Vec<Value> = self
            .scene
            .distributions
            .iter()
            .map(|d| self.distribution_json(d))
            .collect();
        json!({ "kind": "paper", "index": index, "distributions": dists })
    }

    fn distribution_json(&self, d: &Distribution) -> Value {
        let head = json!({
            "name": d.name,
            "main_point": d.request.main_point.number(),
            "main_target": [d.request.main_target.x, d.request.main_target.y],
            "tolerance": d.request.tolerance,
        });
        let mut v = head;
        match self.planner().plan(&d.request) {
            Err(e) => v["error"] = json!(e.to_string()),
            Ok(p) => {
                v["reachable"] = json!(p.all_met);
                v["objective"] = num(p.objective);
                v["binding"] = json!(p.binding);
                v["q"] = json!(p.q.iter().map(|&x| num(x)).collect::<Vec<_>>());
                v["targets"] = p.outcomes.iter().map(outcome_json).collect();
                v["error"] = Value::Null;
            }
        }
        v
    }
}

fn outcome_json(o: &flexloop_control::TargetOutcome) -> Value {
    let target = match o.target {
        StiffnessTarget::Probe { stiffness, .. } => num(stiffness),
        StiffnessTarget::Matrix { .. } => Value::Null,
    };
    json!({
        "point": o.target.point().number(),
        "target": target,
        "achieved": o.achieved_probe.map_or(Value::Null, num),
        "relative_error": num(o.relative_error),
        "met": o.met,
    })
}

impl Study for AtlasStudy {
    fn runs(&self) -> usize {
        self.positions() + usize::from(self.paper_check)
    }

    fn run(&self, index: usize) -> Result<Row, StudyError> {
        match index {
            i if i < self.positions() => Ok(self.grid_row(i)),
            i if i < self.runs() => Ok(self.paper_row(i)),
            _ => Err(StudyError::Run {
                index,
                message: format!("the atlas has {} runs", self.runs()),
            }),
        }
    }

    fn report(&self, rows: &[Row]) -> Result<StudyReport, StudyError> {
        let mut md = self.range_table(rows);
        md.push_str(&self.findings(rows));
        md.push_str(&paper_section(rows));
        Ok(StudyReport {
            title: "Reachable-stiffness atlas".into(),
            markdown: md,
            json: json!({
                "main_point": self.main_point.number(),
                "points": self.points.iter().map(|p| p.number()).collect::<Vec<_>>(),
                "direction": [self.direction.x, self.direction.y],
                "x": self.xs,
                "y": self.ys,
                "rows": rows,
            }),
            figures: self.figures(rows),
            files: Vec::new(),
        })
    }
}

/// The stiffness a row's extreme gave its own point, N/m.
fn extreme(row: &Row, point: ControlPointId, max: bool) -> Option<f64> {
    range_entry(row, point).and_then(|e| get_f64(e, if max { "max" } else { "min" }))
}

fn range_entry(row: &Row, point: ControlPointId) -> Option<&Value> {
    row["range"]
        .as_array()?
        .iter()
        .find(|e| e["point"].as_u64() == Some(point.number() as u64))
}

/// The rules binding at an extreme, and the plan that found it when not its far target.
fn binding_of(row: &Row, point: ControlPointId, max: bool) -> String {
    let word = if max { "max" } else { "min" };
    let Some(e) = range_entry(row, point).filter(|e| !e[word].is_null()) else {
        return "plan failed".into();
    };
    let b: Vec<&str> = e[format!("{word}_binding")]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let by = e[format!("{word}_by")].as_str().unwrap_or("");
    let mut text = if b.is_empty() {
        "none".to_string()
    } else {
        b.join(", ")
    };
    if !by.starts_with("far target") {
        text.push_str(&format!(" [{by}]"));
    }
    text
}

impl AtlasStudy {
    fn grid_rows<'r>(&self, rows: &'r [Row]) -> impl Iterator<Item = &'r Row> {
        rows.iter().filter(|r| r["kind"] == "position")
    }

    fn range_table(&self, rows: &[Row]) -> String {
        let mut head = "| held x, m | held y, m |".to_string();
        let mut rule = "|---:|---:|".to_string();
        for p in &self.points {
            head.push_str(&format!(
                " {p} min, N/m | {p} max, N/m | binding at {p} min / max |"
            ));
            rule.push_str("---:|---:|---|");
        }
        let mut md = format!(
            "## Reachable probe stiffness along ({:.3}, {:.3}), main point {} held\n\n{head}\n{rule}\n",
            self.direction.x, self.direction.y, self.main_point
        );
        for r in self.grid_rows(rows) {
            md.push_str(&format!(
                "| {:.4} | {:.4} |",
                get_f64(r, "x").unwrap_or(0.0),
                get_f64(r, "y").unwrap_or(0.0)
            ));
            for &p in &self.points {
                md.push_str(&format!(
                    " {} | {} | {} / {} |",
                    cell(extreme(r, p, false)),
                    cell(extreme(r, p, true)),
                    binding_of(r, p, false),
                    binding_of(r, p, true)
                ));
            }
            md.push('\n');
        }
        md.push('\n');
        md
    }

    /// The grid row nearest the paper's held point (the first distribution's), or the grid's
    /// middle.
    fn reference_row<'r>(&self, rows: &'r [Row]) -> Option<&'r Row> {
        let at = self.scene.distributions.first().map_or_else(
            || Point::new(self.xs[self.xs.len() / 2], self.ys[self.ys.len() / 2]),
            |d| d.request.main_target,
        );
        let dist = |r: &Row| {
            (get_f64(r, "x").unwrap_or(f64::INFINITY) - at.x)
                .hypot(get_f64(r, "y").unwrap_or(f64::INFINITY) - at.y)
        };
        self.grid_rows(rows)
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
    }

    fn findings(&self, rows: &[Row]) -> String {
        let mut md = "## Findings\n\n".to_string();
        let grid: Vec<&Row> = self.grid_rows(rows).collect();
        let failed = grid
            .iter()
            .filter(|r| {
                self.points
                    .iter()
                    .any(|&p| extreme(r, p, true).is_none() || extreme(r, p, false).is_none())
            })
            .count();
        md.push_str(&format!("{} of {} held positions have every extreme planned ({failed} with a failed plan: the main point cannot be held there within the rules).\n\n", grid.len() - failed, grid.len()));
        if let Some(r) = self.reference_row(rows) {
            let (x, y) = (
                get_f64(r, "x").unwrap_or(0.0),
                get_f64(r, "y").unwrap_or(0.0),
            );
            for &p in &self.points {
                let (lo, hi) = (extreme(r, p, false), extreme(r, p, true));
                let ratio = lo.zip(hi).map(|(a, b)| b / a);
                md.push_str(&format!("With {} held at ({x:.4}, {y:.4}) m, {p} reaches {} to {} N/m (a factor {}; binding at the minimum: {}; at the maximum: {}).\n\n", self.main_point, cell(lo), cell(hi), cell(ratio), binding_of(r, p, false), binding_of(r, p, true)));
            }
        }
        for &p in &self.points {
            let lows: Vec<f64> = grid.iter().filter_map(|r| extreme(r, p, false)).collect();
            let highs: Vec<f64> = grid.iter().filter_map(|r| extreme(r, p, true)).collect();
            let lo = lows.iter().copied().reduce(f64::min);
            let hi = highs.iter().copied().reduce(f64::max);
            md.push_str(&format!(
                "Over the grid, {p} reaches {} N/m at the least and {} N/m at the most.\n\n",
                cell(lo),
                cell(hi)
            ));
        }
        let inside = grid
            .iter()
            .filter(|r| r["far_targets_are_extremes"] == true)
            .count();
        md.push_str(&format!("The ranges are the extremes over every plan made at a position. At {inside} of {} positions the far targets alone found them (to a share of {RANGE_TOLERANCE:e}); at the others an outline plan found a more extreme value (marked in the table): the planner is a multi-start local method, so a range is the widest found, not a proven bound.\n\n", grid.len()));
        md.push_str(&self.mirror_statement(&grid));
        if let Some(r) = self.reference_row(rows) {
            md.push_str(&self.targets_against_ranges(r));
        }
        md
    }

    /// Each distribution held where row `r` is: its targets at the mapped points against the
    /// ranges found there.
    fn targets_against_ranges(&self, r: &Row) -> String {
        let at = Point::new(
            get_f64(r, "x").unwrap_or(f64::NAN),
            get_f64(r, "y").unwrap_or(f64::NAN),
        );
        let mut md = String::new();
        for d in &self.scene.distributions {
            if d.request.main_point != self.main_point || (d.request.main_target - at).norm() > 1e-9
            {
                continue;
            }
            for t in &d.request.targets {
                let StiffnessTarget::Probe {
                    point,
                    direction,
                    stiffness,
                    ..
                } = *t
                else {
                    continue;
                };
                let (Some(lo), Some(hi)) = (extreme(r, point, false), extreme(r, point, true))
                else {
                    continue;
                };
                if (direction - self.direction).norm() > 1e-12 {
                    continue;
                }
                let place = if stiffness < lo {
                    format!("below the least {point} reaches there ({} N/m): no weighting of the targets reaches it", cell(Some(lo)))
                } else if stiffness > hi {
                    format!("above the largest {point} reaches there ({} N/m): no weighting of the targets reaches it", cell(Some(hi)))
                } else {
                    format!(
                        "within the range {point} reaches there ({} to {} N/m)",
                        cell(Some(lo)),
                        cell(Some(hi))
                    )
                };
                md.push_str(&format!(
                    "Distribution ({}) asks {} N/m at {point}, {place}.\n\n",
                    d.name,
                    cell(Some(stiffness))
                ));
            }
        }
        md
    }

    /// For a symmetric mechanism, main point and probe direction: how far the ranges at
    /// mirrored positions and mirrored points disagree (they would agree for global extremes).
    fn mirror_statement(&self, grid: &[&Row]) -> String {
        let n = self.scene.mechanism.control_points.len() + 1;
        let mirrored = crate::design::symmetric(&self.scene.mechanism)
            && self.main_point.number() * 2 == n
            && self.direction.x.abs() < 1e-12;
        if !mirrored {
            return String::new();
        }
        let mut worst = [0.0f64; 2];
        for r in grid {
            let (x, y) = (
                get_f64(r, "x").unwrap_or(0.0),
                get_f64(r, "y").unwrap_or(0.0),
            );
            let Some(m) = grid.iter().find(|m| {
                (get_f64(m, "x").unwrap_or(f64::NAN) + x).abs() < 1e-12
                    && (get_f64(m, "y").unwrap_or(f64::NAN) - y).abs() < 1e-12
            }) else {
                continue;
            };
            for &p in &self.points {
                let Some(q) =
                    ControlPointId::new(n - p.number()).filter(|q| self.points.contains(q))
                else {
                    continue;
                };
                for (i, max) in [false, true].into_iter().enumerate() {
                    if let (Some(a), Some(b)) = (extreme(r, p, max), extreme(m, q, max)) {
                        worst[i] = worst[i].max((a - b).abs() / a.max(b));
                    }
                }
            }
        }
        format!("The mechanism is symmetric, so a point's range at (x, y) equals its mirror point's at (−x, y) for global extremes: the found minima differ by up to {:.2} % between mirrored positions, the maxima by up to {:.1} % (the local solves do not always reach the largest stiffness).\n\n", 100.0 * worst[0], 100.0 * worst[1])
    }

    fn figures(&self, rows: &[Row]) -> Vec<Figure> {
        let mut figs = Vec::new();
        for &p in &self.points {
            for max in [false, true] {
                let word = if max { "max" } else { "min" };
                let mut values = vec![vec![None; self.xs.len()]; self.ys.len()];
                for r in self.grid_rows(rows) {
                    let i = r["index"].as_u64().unwrap_or(0) as usize;
                    if i < self.positions() {
                        values[i / self.xs.len()][i % self.xs.len()] =
                            extreme(r, p, max).map(f64::log10);
                    }
                }
                figs.push(Figure {
                    file: format!("atlas-{p}-{word}.svg"),
                    caption: format!("log10 of the {word} reachable probe stiffness at {p} (N/m) over the held positions of {}", self.main_point),
                    svg: heat_map_svg(&format!("{p} {word}, log10 N/m"), &self.xs, &self.ys, &values, "log10 N/m"),
                });
            }
        }
        if let Some(fig) = self.outline_figure(rows) {
            figs.push(fig);
        }
        figs
    }

    fn outline_figure(&self, rows: &[Row]) -> Option<Figure> {
        let r = self.reference_row(rows)?;
        let mut pts: Vec<(f64, f64)> = r["outline"]["vertices"]
            .as_array()?
            .iter()
            .filter_map(|v| {
                let a = v["ln_s"].as_array()?;
                Some((
                    a.first()?.as_f64()?.exp().log10(),
                    a.get(1)?.as_f64()?.exp().log10(),
                ))
            })
            .collect();
        pts.push(*pts.first()?);
        let (a, b) = (self.points[0], self.points[1]);
        let mut series = vec![("reachable outline", "#1f77b4", pts)];
        let mut marks = Vec::new();
        for d in &self.scene.distributions {
            let at = |p: ControlPointId| {
                d.request
                    .targets
                    .iter()
                    .find(|t| t.point() == p)
                    .and_then(|t| match *t {
                        StiffnessTarget::Probe { stiffness, .. } => Some(stiffness.log10()),
                        _ => None,
                    })
            };
            if let (Some(x), Some(y)) = (at(a), at(b)) {
                marks.push((
                    format!("target ({})", d.name),
                    vec![
                        (x - 0.05, y),
                        (x + 0.05, y),
                        (x, y),
                        (x, y - 0.05),
                        (x, y + 0.05),
                    ],
                ));
            }
        }
        for (name, m) in &marks {
            series.push((name.as_str(), "#d62728", m.clone()));
        }
        let (x, y) = (get_f64(r, "x")?, get_f64(r, "y")?);
        Some(Figure {
            file: "atlas-outline.svg".into(),
            caption: format!("Outline of the probe stiffness {a} and {b} reach together (log10 N/m) with {} held at ({x:.4}, {y:.4}) m, and the scene's distributions' targets (crosses)", self.main_point),
            svg: flexloop_viz::plot::line_plot_svg_fitted(&format!("{a} and {b} together, main point at ({x:.3}, {y:.3})"), &format!("log10 s at {a}, N/m"), &format!("log10 s at {b}, N/m"), &series),
        })
    }
}

/// The paper check's table and statement.
fn paper_section(rows: &[Row]) -> String {
    let Some(r) = rows.iter().find(|r| r["kind"] == "paper") else {
        return String::new();
    };
    let mut md = "## Paper check: the scene's distributions\n\n| distribution | point | target, N/m | achieved, N/m | relative error | met |\n|---|---|---:|---:|---:|---|\n".to_string();
    let mut verdicts = Vec::new();
    for d in r["distributions"].as_array().into_iter().flatten() {
        let name = d["name"].as_str().unwrap_or("?");
        if let Some(e) = d["error"].as_str() {
            verdicts.push(format!("({name}) could not be planned: {e}."));
            continue;
        }
        let mut worst = (0.0, 0);
        for t in d["targets"].as_array().into_iter().flatten() {
            let err = get_f64(t, "relative_error");
            if err.unwrap_or(f64::INFINITY) > worst.0 {
                worst = (
                    err.unwrap_or(f64::INFINITY),
                    t["point"].as_u64().unwrap_or(0),
                );
            }
            md.push_str(&format!(
                "| ({name}) | P{} | {} | {} | {} | {} |\n",
                t["point"],
                cell(get_f64(t, "target")),
                cell(get_f64(t, "achieved")),
                cell(err),
                if t["met"] == true { "yes" } else { "no" }
            ));
        }
        let tol = get_f64(d, "tolerance").unwrap_or(0.0);
        verdicts.push(if d["reachable"] == true {
            format!("({name}) is reachable: the planner meets every target within the scene's tolerance of {:.0} % (largest relative error {:.3}, at P{}).", tol * 100.0, worst.0, worst.1)
        } else {
            format!("({name}) is not reachable: the nearest distribution the planner reaches misses P{} by a relative error of {} (tolerance {:.0} %).", worst.1, cell(Some(worst.0)), tol * 100.0)
        });
    }
    md.push('\n');
    md.push_str(&verdicts.join("\n\n"));
    md.push_str("\n\n");
    md
}
