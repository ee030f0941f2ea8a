//! Comparing two runs: their signals by name (commands, joint positions, velocities, efforts,
//! control points), the time offset between them estimated from the commanded signals (or the
//! positions where a log has no commands) by cross-correlation, and per signal the RMS and the
//! largest difference over the common span. Also reading a ROS 2 bag's
//! `sensor_msgs/msg/JointState` messages as a log, its joint names mapped to the scene's.

use super::cdr::decode_joint_state;
use super::read::{LogReadError, RunLog, Stamped};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One signal: times (s) and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Times, s, increasing.
    pub times: Vec<f64>,
    /// Values.
    pub values: Vec<f64>,
}

/// Every signal of a log by name: `command/J`, `position/J`, `velocity/J`, `effort/J` (per
/// tick), `point/R/Pk/x` and `/y` (per sample).
pub fn signals(log: &RunLog) -> BTreeMap<String, Trace> {
    let mut out: BTreeMap<String, Trace> = BTreeMap::new();
    let mut push = |name: String, t: f64, v: f64| {
        let e = out.entry(name).or_insert_with(|| Trace {
            times: Vec::new(),
            values: Vec::new(),
        });
        e.times.push(t);
        e.values.push(v);
    };
    let joint = |k: usize| {
        log.joints
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("#{k}"))
    };
    for s in &log.commands {
        for (k, &v) in s.message.position.iter().enumerate() {
            push(format!("command/{}", joint(k)), s.log_time, v);
        }
    }
    for s in &log.states {
        for (group, values) in [
            ("position", &s.message.position),
            ("velocity", &s.message.velocity),
            ("effort", &s.message.effort),
        ] {
            for (k, &v) in values.iter().enumerate() {
                push(format!("{group}/{}", joint(k)), s.log_time, v);
            }
        }
    }
    for c in &log.control_points {
        for (r, pts) in c.robots.iter().enumerate() {
            for (k, p) in pts.iter().enumerate() {
                push(format!("point/{r}/P{}/x", k + 1), c.time, p.x);
                push(format!("point/{r}/P{}/y", k + 1), c.time, p.y);
            }
        }
    }
    out
}

/// Why two logs cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompareError {
    /// A signal's times go backwards.
    #[error("{file}: signal {signal}: time goes backwards at sample {index} ({before} s then {after} s)")]
    NonMonotonic {
        /// Which log.
        file: String,
        /// The signal.
        signal: String,
        /// Where.
        index: usize,
        /// The time before.
        before: f64,
        /// The time after.
        after: f64,
    },
    /// Nothing to align the logs on.
    #[error(
        "{a} and {b} share no command or joint-position signal to align on (do their joints map?)"
    )]
    NothingInCommon {
        /// The first log.
        a: String,
        /// The second.
        b: String,
    },
    /// The logs do not overlap once aligned.
    #[error("once aligned ({lag:.4} s apart) the logs do not overlap")]
    NoOverlap {
        /// The estimated lag.
        lag: f64,
    },
}

/// One signal's difference.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SignalDifference {
    /// The signal.
    pub signal: String,
    /// RMS of A − B over the common span.
    pub rms: f64,
    /// Largest |A − B|.
    pub max: f64,
    /// Samples compared.
    pub samples: usize,
}

/// The comparison of two logs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Comparison {
    /// How much later B's signals come than A's: B(t + lag) ≈ A(t), s.
    pub lag_s: f64,
    /// The signals the lag was estimated from.
    pub aligned_on: String,
    /// The common span, in A's time, s.
    pub span_s: [f64; 2],
    /// Per signal found in both.
    pub signals: Vec<SignalDifference>,
    /// Signals in one log only.
    pub only_in_a: Vec<String>,
    /// Signals in one log only.
    pub only_in_b: Vec<String>,
}

/// Two probe runs' stiffnesses, as their outcomes record them.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProbeStiffness {
    /// The control point each probed, counted from 1 (`None`: a log that does not say).
    pub points: [Option<usize>; 2],
    /// What A measured, N/m.
    pub a_n_per_m: f64,
    /// What B measured, N/m.
    pub b_n_per_m: f64,
    /// B's over A's, less 1.
    pub relative_difference: f64,
    /// The model's value, as A's outcome gives it, N/m.
    pub analytic_n_per_m: Option<f64>,
}

/// The probe stiffness both logs measured, where both are probe runs.
pub fn probe_stiffness(a: &RunLog, b: &RunLog) -> Option<ProbeStiffness> {
    use super::log::OutcomeMsg;
    let probe = |l: &RunLog| match &l.outcome {
        Some(OutcomeMsg::Probe {
            point,
            measured_stiffness,
            analytic_stiffness,
            ..
        }) => Some((*point, *measured_stiffness, *analytic_stiffness)),
        _ => None,
    };
    let ((pa, ka, analytic), (pb, kb, _)) = (probe(a)?, probe(b)?);
    Some(ProbeStiffness {
        points: [pa, pb],
        a_n_per_m: ka,
        b_n_per_m: kb,
        relative_difference: kb / ka - 1.0,
        analytic_n_per_m: analytic,
    })
}

impl std::fmt::Display for ProbeStiffness {
    /// `probe stiffness at P3: A .. N/m, B .. N/m (+0.123 %); analytic .. N/m`, naming both
    /// points where they differ.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name =
            |p: Option<usize>| p.map_or("an unrecorded point".to_string(), |p| format!("P{p}"));
        match self.points {
            [a, b] if a == b => write!(f, "probe stiffness at {}: ", name(a))?,
            [a, b] => write!(
                f,
                "probe stiffness at {} (A) and {} (B): ",
                name(a),
                name(b)
            )?,
        }
        write!(
            f,
            "A {:.2} N/m, B {:.2} N/m ({:+.3} %)",
            self.a_n_per_m,
            self.b_n_per_m,
            100.0 * self.relative_difference
        )?;
        match self.analytic_n_per_m {
            Some(k) => write!(f, "; analytic {k:.2} N/m"),
            None => Ok(()),
        }
    }
}

/// Linear interpolation of a trace at `t`; `None` outside its span.
pub fn value_at(trace: &Trace, t: f64) -> Option<f64> {
    at(trace, t)
}

/// Linear interpolation of a trace at `t` (inside its span).
fn at(trace: &Trace, t: f64) -> Option<f64> {
    let ts = &trace.times;
    if ts.is_empty() || t < ts[0] || t > *ts.last()? {
        return None;
    }
    let i = ts.partition_point(|&x| x <= t);
    if i == 0 {
        return Some(trace.values[0]);
    }
    if i >= ts.len() {
        return trace.values.last().copied();
    }
    let (t0, t1) = (ts[i - 1], ts[i]);
    let (v0, v1) = (trace.values[i - 1], trace.values[i]);
    Some(if t1 > t0 {
        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    } else {
        v1
    })
}

fn check_monotonic(file: &str, name: &str, t: &Trace) -> Result<(), CompareError> {
    for (i, w) in t.times.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(CompareError::NonMonotonic {
                file: file.into(),
                signal: name.into(),
                index: i + 1,
                before: w[0],
                after: w[1],
            });
        }
    }
    Ok(())
}

/// The lag (s) that best aligns B's signals with A's, `B(t + lag) ≈ A(t)`, from the
/// cross-correlation of their differences on a grid of `step` seconds, over lags up to
/// `max_lag`; refined between grid points by a parabola through the peak.
pub fn estimate_lag(a: &[&Trace], b: &[&Trace], step: f64, max_lag: f64) -> f64 {
    let grid = |t: &Trace, t0: f64, n: usize| -> Vec<f64> {
        let v: Vec<f64> = (0..n)
            .map(|i| at(t, t0 + i as f64 * step).unwrap_or(f64::NAN))
            .collect();
        // Differences: the correlation of the changes peaks sharply where ramps start and end.
        v.windows(2)
            .map(|w| {
                if w[0].is_finite() && w[1].is_finite() {
                    w[1] - w[0]
                } else {
                    0.0
                }
            })
            .collect()
    };
    let span = |t: &Trace| (t.times[0], *t.times.last().unwrap_or(&t.times[0]));
    let t0 = a
        .iter()
        .chain(b)
        .map(|t| span(t).0)
        .fold(f64::INFINITY, f64::min);
    let t1 = a
        .iter()
        .chain(b)
        .map(|t| span(t).1)
        .fold(f64::NEG_INFINITY, f64::max);
    let n = (((t1 - t0) / step).ceil() as usize + 2).min(2_000_000);
    let k_max = (max_lag / step).round() as isize;
    let mut score = vec![0.0; (2 * k_max + 1) as usize];
    for (ta, tb) in a.iter().zip(b) {
        let (ga, gb) = (grid(ta, t0, n), grid(tb, t0, n));
        let norm = (ga.iter().map(|x| x * x).sum::<f64>() * gb.iter().map(|x| x * x).sum::<f64>())
            .sqrt()
            .max(1e-300);
        for k in -k_max..=k_max {
            let mut s = 0.0;
            for (i, &x) in ga.iter().enumerate() {
                let j = i as isize + k;
                if j >= 0 && (j as usize) < gb.len() {
                    s += x * gb[j as usize];
                }
            }
            score[(k + k_max) as usize] += s / norm;
        }
    }
    let (best, _) =
        score
            .iter()
            .enumerate()
            .fold((k_max as usize, f64::NEG_INFINITY), |m, (i, &s)| {
                if s > m.1 {
                    (i, s)
                } else {
                    m
                }
            });
    let mut offset = 0.0;
    if best > 0 && best + 1 < score.len() {
        let (l, c, r) = (score[best - 1], score[best], score[best + 1]);
        let den = l - 2.0 * c + r;
        if den.abs() > 1e-300 {
            offset = (0.5 * (l - r) / den).clamp(-0.5, 0.5);
        }
    }
    ((best as isize - k_max) as f64 + offset) * step
}

/// The mean square difference of the signals with B shifted by `lag`.
fn misfit(a: &[&Trace], b: &[&Trace], lag: f64) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (x, y) in a.iter().zip(b) {
        // Every fourth sample is plenty to place the minimum.
        for (&t, &v) in x.times.iter().zip(&x.values).step_by(4) {
            if let Some(w) = at(y, t + lag) {
                sum += (v - w) * (v - w);
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::INFINITY
    } else {
        sum / n as f64
    }
}

/// Refines a lag found on the grid: the lag within a grid step of it that minimises the mean
/// square difference of the signals themselves, by two scans (a hundredth of a step, then a
/// ten-thousandth).
fn refine_lag(a: &[&Trace], b: &[&Trace], coarse: f64, step: f64) -> f64 {
    let mut best = coarse;
    let mut width = step;
    for _ in 0..2 {
        let (lo, n) = (best - width, 200);
        let mut best_misfit = f64::INFINITY;
        for i in 0..=n {
            let lag = lo + 2.0 * width * i as f64 / n as f64;
            let m = misfit(a, b, lag);
            if m < best_misfit {
                best_misfit = m;
                best = lag;
            }
        }
        width /= 100.0;
    }
    best
}

/// Compares B with A: aligns them, then the difference of every signal both have.
pub fn compare(
    a_name: &str,
    a: &BTreeMap<String, Trace>,
    b_name: &str,
    b: &BTreeMap<String, Trace>,
    max_lag: f64,
) -> Result<Comparison, CompareError> {
    for (file, sig) in [(a_name, a), (b_name, b)] {
        for (name, t) in sig {
            check_monotonic(file, name, t)?;
        }
    }
    let common = |prefix: &str| -> Vec<String> {
        a.keys()
            .filter(|k| k.starts_with(prefix) && b.contains_key(*k))
            .cloned()
            .collect()
    };
    let (group, keys) = match common("command/") {
        c if !c.is_empty() => ("commands", c),
        _ => ("joint positions", common("position/")),
    };
    if keys.is_empty() {
        return Err(CompareError::NothingInCommon {
            a: a_name.into(),
            b: b_name.into(),
        });
    }
    // The grid: A's median sampling step of the aligning signals, at most 1 ms.
    let ta = &a[&keys[0]].times;
    let mut dts: Vec<f64> = ta
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    dts.sort_by(f64::total_cmp);
    let step = dts
        .get(dts.len() / 2)
        .copied()
        .unwrap_or(1e-3)
        .clamp(1e-5, 1e-3);
    let ra: Vec<&Trace> = keys.iter().map(|k| &a[k]).collect();
    let rb: Vec<&Trace> = keys.iter().map(|k| &b[k]).collect();
    let coarse = estimate_lag(&ra, &rb, step, max_lag);
    let lag = refine_lag(&ra, &rb, coarse, step);
    let mut lo = f64::NEG_INFINITY;
    let mut hi = f64::INFINITY;
    for k in &keys {
        let (x, y) = (&a[k], &b[k]);
        lo = lo.max(x.times[0]).max(y.times[0] - lag);
        hi = hi
            .min(*x.times.last().unwrap())
            .min(*y.times.last().unwrap() - lag);
    }
    if hi.is_nan() || lo.is_nan() || hi <= lo {
        return Err(CompareError::NoOverlap { lag });
    }
    let mut out = Vec::new();
    for (name, x) in a {
        let Some(y) = b.get(name) else { continue };
        let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
        for (&t, &v) in x.times.iter().zip(&x.values) {
            if t < lo || t > hi {
                continue;
            }
            if let Some(w) = at(y, t + lag) {
                let d = v - w;
                sum += d * d;
                max = max.max(d.abs());
                n += 1;
            }
        }
        if n > 0 {
            out.push(SignalDifference {
                signal: name.clone(),
                rms: (sum / n as f64).sqrt(),
                max,
                samples: n,
            });
        }
    }
    Ok(Comparison {
        lag_s: lag,
        aligned_on: group.into(),
        span_s: [lo, hi],
        signals: out,
        only_in_a: a.keys().filter(|k| !b.contains_key(*k)).cloned().collect(),
        only_in_b: b.keys().filter(|k| !a.contains_key(*k)).cloned().collect(),
    })
}

/// Reads a ROS 2 bag (MCAP) as a log: every `sensor_msgs/msg/JointState` message (CDR) as a
/// joint state, its joint names mapped through `map` (bag name → scene name; names already the
/// scene's may be left out). A joint that maps to no scene joint is an error naming it.
pub fn read_bag(
    path: &Path,
    map: &BTreeMap<String, String>,
    scene_joints: &[String],
) -> Result<RunLog, LogReadError> {
    let buf = std::fs::read(path).map_err(|reason| LogReadError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    let bad = |topic: &str, index: usize, reason: String| LogReadError::Message {
        path: path.to_path_buf(),
        topic: topic.into(),
        index,
        reason,
    };
    let stream =
        mcap::MessageStream::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| LogReadError::NotMcap {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
    let mut log = RunLog::empty(path);
    let mut order: Option<Vec<usize>> = None;
    let mut index = 0;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(mcap::McapError::UnsupportedCompression(compression)) => {
                return Err(LogReadError::Compressed {
                    path: path.to_path_buf(),
                    compression,
                })
            }
            Err(e) => {
                log.truncated = Some(e.to_string());
                break;
            }
        };
        let is_js = m
            .channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name == "sensor_msgs/msg/JointState");
        if !is_js {
            continue;
        }
        let topic = m.channel.topic.clone();
        let msg = decode_joint_state(&m.data).map_err(|e| bad(&topic, index, e.to_string()))?;
        // The order of the scene's joints in this message.
        let perm = match &order {
            Some(p) => p.clone(),
            None => {
                let mut p = Vec::new();
                for j in scene_joints {
                    let found = msg.name.iter().position(|n| map.get(n).unwrap_or(n) == j);
                    match found {
                        Some(i) => p.push(i),
                        None => {
                            return Err(bad(
                                &topic,
                                index,
                                format!(
                                    "no joint maps to the scene's `{j}` (the bag has {}); map one with --map BAG_NAME={j}",
                                    msg.name.join(", ")
                                ),
                            ))
                        }
                    }
                }
                order = Some(p.clone());
                p
            }
        };
        let pick = |v: &[f64]| -> Vec<f64> {
            if v.is_empty() {
                Vec::new()
            } else {
                perm.iter()
                    .map(|&i| v.get(i).copied().unwrap_or(f64::NAN))
                    .collect()
            }
        };
        let t = m.log_time as f64 * 1e-9;
        log.states.push(Stamped {
            log_time: t,
            publish_time: m.publish_time as f64 * 1e-9,
            message: super::cdr::JointStateMsg {
                stamp: msg.stamp,
                frame_id: msg.frame_id.clone(),
                name: scene_joints.to_vec(),
                position: pick(&msg.position),
                velocity: pick(&msg.velocity),
                effort: pick(&msg.effort),
            },
        });
        index += 1;
    }
    if log.states.is_empty() {
        return Err(bad(
            "/joint_states",
            0,
            "the bag has no sensor_msgs/msg/JointState message".into(),
        ));
    }
    log.joints = scene_joints.to_vec();
    Ok(log)
}
