//! Reading a kind's section of a study file: every key checked, every error naming the file,
//! the key and the fix; and the small pieces the atlas and the design reports share.

use crate::{StudyError, StudyFile};
use flexloop_model::mechanism::{ControlPointId, Point};

/// A kind's section (`[atlas]`, `[design]`) of a study file, read key by key.
pub(crate) struct Section<'a> {
    pub(crate) file: &'a StudyFile,
    name: &'static str,
}

impl<'a> Section<'a> {
    /// The section of `file`, refusing any key not in `keys`.
    pub(crate) fn new(
        file: &'a StudyFile,
        name: &'static str,
        keys: &[&str],
    ) -> Result<Self, StudyError> {
        for key in file.section.keys() {
            if !keys.contains(&key.as_str()) {
                return Err(file.invalid(format!(
                    "[{name}] has no key `{key}`: remove or rename it (keys: {})",
                    keys.join(", ")
                )));
            }
        }
        Ok(Section { file, name })
    }

    /// An error about `key` with what is wrong and the fix.
    pub(crate) fn bad(&self, key: &str, message: impl std::fmt::Display) -> StudyError {
        self.file
            .invalid(format!("[{}] {key}: {message}", self.name))
    }

    fn get(&self, key: &str) -> Option<&toml::Value> {
        self.file.section.get(key)
    }

    /// A number (integer or float); `default` when absent.
    pub(crate) fn number(&self, key: &str, default: Option<f64>) -> Result<f64, StudyError> {
        match self.get(key) {
            None => default.ok_or_else(|| self.bad(key, "missing: add it (docs/studies.md)")),
            Some(v) => as_number(v)
                .filter(|x| x.is_finite())
                .ok_or_else(|| self.bad(key, format!("{} is not a finite number", show(v)))),
        }
    }

    /// A positive number.
    pub(crate) fn positive(&self, key: &str, default: Option<f64>) -> Result<f64, StudyError> {
        let x = self.number(key, default)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.bad(key, format!("{x} must be positive")))
        }
    }

    /// A whole number in `lo..=hi`; `default` when absent.
    pub(crate) fn count(
        &self,
        key: &str,
        default: usize,
        lo: usize,
        hi: usize,
    ) -> Result<usize, StudyError> {
        let Some(v) = self.get(key) else {
            return Ok(default);
        };
        v.as_integer()
            .and_then(|n| usize::try_from(n).ok())
            .filter(|n| (lo..=hi).contains(n))
            .ok_or_else(|| {
                self.bad(
                    key,
                    format!("{} must be a whole number from {lo} to {hi}", show(v)),
                )
            })
    }

    /// Two numbers `[a, b]` with `a ≤ b`.
    pub(crate) fn range(
        &self,
        key: &str,
        default: Option<[f64; 2]>,
    ) -> Result<[f64; 2], StudyError> {
        let Some(v) = self.get(key) else {
            return default.ok_or_else(|| self.bad(key, "missing: write [low, high]"));
        };
        let pair = numbers(v).filter(|p| p.len() == 2 && p[0] <= p[1]);
        pair.map(|p| [p[0], p[1]]).ok_or_else(|| {
            self.bad(
                key,
                format!("{} is not [low, high] with low ≤ high", show(v)),
            )
        })
    }

    /// A position `[x, y]`, m.
    pub(crate) fn point_value(&self, key: &str) -> Result<Point, StudyError> {
        let v = self
            .get(key)
            .ok_or_else(|| self.bad(key, "missing: write [x, y] in m"))?;
        numbers(v)
            .filter(|p| p.len() == 2)
            .map(|p| Point::new(p[0], p[1]))
            .ok_or_else(|| self.bad(key, format!("{} is not a position [x, y] in m", show(v))))
    }

    /// A unit direction `[x, y]` (normalised here); `default` when absent.
    pub(crate) fn direction(&self, key: &str, default: Point) -> Result<Point, StudyError> {
        let Some(v) = self.get(key) else {
            return Ok(default);
        };
        numbers(v)
            .filter(|p| p.len() == 2 && p[0].hypot(p[1]) > 0.0)
            .map(|p| Point::new(p[0], p[1]).normalize())
            .ok_or_else(|| {
                self.bad(
                    key,
                    format!("{} is not a non-zero direction [x, y]", show(v)),
                )
            })
    }

    /// A control point number `P1..Pn` of the scene's mechanism.
    pub(crate) fn point(&self, key: &str, v: &toml::Value) -> Result<ControlPointId, StudyError> {
        let count = self.file.scene.mechanism.control_points.len();
        v.as_integer()
            .and_then(|n| usize::try_from(n).ok())
            .filter(|n| (1..=count).contains(n))
            .and_then(ControlPointId::new)
            .ok_or_else(|| {
                self.bad(
                    key,
                    format!(
                        "{} is not a control point: the scene has P1..P{count}, write 1..{count}",
                        show(v)
                    ),
                )
            })
    }

    /// A control point under `key`; `default` when absent.
    pub(crate) fn point_key(
        &self,
        key: &str,
        default: Option<usize>,
    ) -> Result<ControlPointId, StudyError> {
        match (self.get(key), default) {
            (Some(v), _) => self.point(key, v),
            (None, Some(d)) => self.point(key, &toml::Value::Integer(d as i64)),
            (None, None) => Err(self.bad(key, "missing: write the control point's number")),
        }
    }

    /// Text; `default` when absent.
    pub(crate) fn text(&self, key: &str) -> Result<Option<&'a str>, StudyError> {
        match self.file.section.get(key) {
            None => Ok(None),
            Some(v) => v.as_str().map(Some).ok_or_else(|| {
                self.bad(key, format!("{} is not text: write {key} = \"…\"", show(v)))
            }),
        }
    }

    /// A yes/no; `default` when absent.
    pub(crate) fn flag(&self, key: &str, default: bool) -> Result<bool, StudyError> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_bool()
                .ok_or_else(|| self.bad(key, format!("{} is not true or false", show(v)))),
        }
    }

    /// The raw value under `key`.
    pub(crate) fn value(&self, key: &str) -> Option<&'a toml::Value> {
        self.file.section.get(key)
    }
}

/// A value as the study file writes it (for messages).
pub(crate) fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Array(a) => {
            format!("[{}]", a.iter().map(show).collect::<Vec<_>>().join(", "))
        }
        _ => "a table".into(),
    }
}

fn as_number(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// The numbers of an array value.
pub(crate) fn numbers(v: &toml::Value) -> Option<Vec<f64>> {
    v.as_array()?
        .iter()
        .map(|x| as_number(x).filter(|x| x.is_finite()))
        .collect()
}

/// A finite number as JSON, anything else as null (a row never holds NaN).
pub(crate) fn num(x: f64) -> serde_json::Value {
    if x.is_finite() {
        serde_json::json!(x)
    } else {
        serde_json::Value::Null
    }
}

/// A row's number, `None` for null or absent.
pub(crate) fn get_f64(v: &serde_json::Value, key: &str) -> Option<f64> {
    v.get(key).and_then(serde_json::Value::as_f64)
}

/// A number for a table: three significant figures, `–` when missing.
pub(crate) fn cell(x: Option<f64>) -> String {
    match x {
        Some(x) if x.abs() >= 100.0 => format!("{x:.0}"),
        Some(x) if x.abs() >= 10.0 => format!("{x:.1}"),
        Some(x) => format!("{x:.3}"),
        None => "–".into(),
    }
}

/// Colour of a heat map's cell, blue (0) to red (1).
fn heat_colour(t: f64) -> String {
    let t = t.clamp(0.0, 1.0);
    let r = (255.0 * t) as u8;
    let b = (255.0 * (1.0 - t)) as u8;
    format!(
        "rgb({r},{},{b})",
        (120.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8
    )
}

/// A heat map of `values[iy][ix]` (None: grey) over the `x` × `y` grid as SVG, with the value
/// range in the title.
pub(crate) fn heat_map_svg(
    title: &str,
    x: &[f64],
    y: &[f64],
    values: &[Vec<Option<f64>>],
    unit: &str,
) -> String {
    use flexloop_viz::plot::esc;
    let (w, h, ml, mb, mt) = (360.0, 300.0, 60.0, 45.0, 30.0);
    let (pw, ph) = (w - ml - 20.0, h - mt - mb);
    let all: Vec<f64> = values.iter().flatten().flatten().copied().collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (cw, ch) = (pw / x.len().max(1) as f64, ph / y.len().max(1) as f64);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n<text x=\"{}\" y=\"18\" text-anchor=\"middle\">{} ({} to {} {})</text>\n",
        w / 2.0, esc(title), cell(lo.is_finite().then_some(lo)), cell(hi.is_finite().then_some(hi)), esc(unit)
    );
    for (iy, row) in values.iter().enumerate() {
        for (ix, v) in row.iter().enumerate() {
            let fill = v.map_or("#ccc".to_string(), |v| {
                heat_colour(if hi > lo { (v - lo) / (hi - lo) } else { 0.5 })
            });
            let (px, py) = (ml + ix as f64 * cw, mt + ph - (iy + 1) as f64 * ch);
            s.push_str(&format!(
                "<rect x=\"{px:.1}\" y=\"{py:.1}\" width=\"{cw:.1}\" height=\"{ch:.1}\" fill=\"{fill}\"><title>{}</title></rect>\n",
                cell(*v)
            ));
        }
    }
    for (i, xv) in x.iter().enumerate() {
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{xv:.3}</text>\n",
            ml + (i as f64 + 0.5) * cw,
            mt + ph + 14.0
        ));
    }
    for (i, yv) in y.iter().enumerate() {
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{yv:.3}</text>\n",
            ml - 4.0,
            mt + ph - (i as f64 + 0.5) * ch + 4.0
        ));
    }
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">held x, m</text>\n<text x=\"14\" y=\"{:.1}\" transform=\"rotate(-90 14 {:.1})\" text-anchor=\"middle\">held y, m</text>\n</svg>\n",
        ml + pw / 2.0, h - 8.0, mt + ph / 2.0, mt + ph / 2.0
    ));
    s
}
