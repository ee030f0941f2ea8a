//! Streaming runs to the Rerun viewer, live or to an `.rrd` recording (rerun SDK 0.36.3).
//!
//! Every run (a grasp scene, a probe measurement) is one recording, named after it, of the
//! application `flexloop`; several targets (`spawn`, `connect`, `save=`) can take the same
//! recordings at once, and the recordings of a regression suite share them. Each recording
//! carries its viewer layout (a blueprint), and a static mirror on the spatial roots, since
//! Rerun's 2D views draw y downward.
//!
//! Entity tree (timelines `step`, the simulation step, and `sim_time`, seconds):
//!
//! ```text
//! robots/{lower,upper|robot0,..}/actuator_chains  LineStrips2D: the two chains
//! robots/NAME/spring_part                 LineStrips2D: the spring links
//! robots/NAME/elastic_joints              Points2D, labelled J1..JNe
//! robots/NAME/control_points              Points2D, labelled P1..
//! robots/NAME/stiffness                   LineStrips2D: stiffness ellipses, labelled
//!                                         `P3 616–1041 N/m` (principal stiffnesses)
//! robots/NAME/actuator_angles/{L1,..}     Scalars, rad
//! robots/NAME/spring_torques/{J1,..}      Scalars, N·m
//! robots/NAME/internal_force/{x,y}        Scalars, N (closing joint, robot frame)
//! robots/NAME/main_point_error            Scalars, m (grasp runs: main point vs its model)
//! objects/{octagon,sponge,..}             LineStrips2D: outlines (a sponge: every cell)
//! contacts/points                         Points2D: link–object contact points
//! contacts/forces                         Arrows2D: force on the object, 40 mm per N, labelled
//! grasp/pull_force                        Scalars, N
//! grasp/slip                              Scalars, m
//! grasp/contact_force/{lower,upper}       Scalars, N
//! grasp/margin                            Scalars, N (once, at the end of the run)
//! probe/gauge                             Points2D + Arrows2D: the tip and its force, labelled
//! probe/force                             Scalars, N
//! probe/displacement                      Scalars, m (the point's, along the push)
//! ```

use super::frame::{
    ellipses_of, model_at_targets, CHAIN_COLOUR, CONTACT_ARROW_M_PER_N, CONTACT_COLOUR,
    ELLIPSE_COLOUR, OBJECT_COLOUR, POINT_COLOUR, PROBE_ARROW_M_PER_N, SPRING_COLOUR,
};
use super::live_sink::LiveSink;
use super::VizError;
use flexloop_experiment::{
    Event, Outcome, ProbeReading, Recorder, RunInfo, RunKind, Sample, SeriesRow, TickRecord,
};
use flexloop_model::mechanism::{ControlPointId, Mechanism, Point};
use flexloop_rig::Snapshot;
use re_sdk::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, TimeSeriesView,
    Vertical,
};
use re_sdk::sink::{FileSink, LogSink, SinkFlushError};
use re_sdk::{RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{Arrows2D, LineStrips2D, Points2D, Scalars, Transform3D};
use re_sdk_types::components::Color;
use std::net::{TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// How long a flush waits for the targets to take everything logged.
pub const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

/// What to do when `connect` finds nothing listening.
const CONNECT_REMEDY: &str = "start the viewer first (`rerun`), or use --rerun spawn";

/// Where runs are streamed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// Spawn a viewer (the `rerun` binary on PATH) and stream to it.
    Spawn,
    /// Stream to a running viewer or server over gRPC (default URL if `None`).
    Connect(Option<String>),
    /// Save to an `.rrd` file.
    Save(PathBuf),
}

impl FromStr for RerunTarget {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spawn" => Ok(RerunTarget::Spawn),
            "connect" => Ok(RerunTarget::Connect(None)),
            _ => {
                if let Some(url) = s.strip_prefix("connect=") {
                    Ok(RerunTarget::Connect(Some(url.to_string())))
                } else if let Some(path) = s.strip_prefix("save=") {
                    if path.is_empty() {
                        return Err("save= needs a file name, e.g. save=run.rrd".into());
                    }
                    Ok(RerunTarget::Save(PathBuf::from(path)))
                } else {
                    Err(format!(
                        "`{s}`: use spawn, connect, connect=URL or save=FILE.rrd"
                    ))
                }
            }
        }
    }
}

/// One sink shared by several recordings (a suite's scenes run on several threads); the file
/// behind a [`FileSink`] is finished when the last recording and the [`RerunSinks`] are gone.
struct SharedSink(Arc<dyn LogSink>);

impl LogSink for SharedSink {
    fn send(&self, msg: re_sdk::log::LogMsg) {
        self.0.send(msg);
    }

    fn flush_blocking(&self, timeout: std::time::Duration) -> Result<(), SinkFlushError> {
        self.0.flush_blocking(timeout)
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        self.0.defers_finalization_to_shutdown()
    }
}

/// The targets of a session's recordings, opened once: a spawned viewer, gRPC connections,
/// `.rrd` files.
pub struct RerunSinks {
    sinks: Vec<Arc<dyn LogSink>>,
}

impl RerunSinks {
    /// Opens every target: spawns the viewer, parses the URLs, creates the files.
    pub fn open(targets: &[RerunTarget]) -> Result<Self, VizError> {
        let grpc = |url: &str, remedy: &'static str| -> Result<Arc<dyn LogSink>, VizError> {
            let bad = |reason: String| VizError::ViewerAddress {
                url: url.to_string(),
                reason,
            };
            match url.parse::<re_sdk::external::re_uri::RedapUri>() {
                Ok(re_sdk::external::re_uri::RedapUri::Proxy(uri)) => {
                    // The SDK would queue for a viewer that is not there and block at the end;
                    // one that does not answer now is an error now.
                    let address = format!("{}:{}", uri.origin.host, uri.origin.port);
                    let answers = address.to_socket_addrs().into_iter().flatten().any(|a| {
                        TcpStream::connect_timeout(&a, std::time::Duration::from_secs(3)).is_ok()
                    });
                    if !answers {
                        return Err(VizError::ViewerAbsent {
                            address,
                            url: url.to_string(),
                            remedy,
                        });
                    }
                    Ok(Arc::new(LiveSink::new(uri, FLUSH_TIMEOUT)))
                }
                Ok(_) => Err(bad("not a viewer's proxy address".into())),
                Err(e) => Err(bad(e.to_string())),
            }
        };
        let mut sinks = Vec::new();
        for t in targets {
            sinks.push(match t {
                RerunTarget::Spawn => {
                    let info = re_sdk::spawn(&re_sdk::SpawnOptions::default())
                        .map_err(|e| VizError::Spawn(e.to_string()))?;
                    grpc(
                        &format!("rerun+http://127.0.0.1:{}/proxy", info.port),
                        "the spawned viewer did not start (see its own message; without a display, use --rerun save=FILE.rrd and open the file where there is one)",
                    )?
                }
                RerunTarget::Connect(None) => grpc(
                    &format!(
                        "rerun+http://127.0.0.1:{}/proxy",
                        re_sdk::DEFAULT_SERVER_PORT
                    ),
                    CONNECT_REMEDY,
                )?,
                RerunTarget::Connect(Some(url)) => grpc(url, CONNECT_REMEDY)?,
                RerunTarget::Save(path) => {
                    Arc::new(FileSink::new(path.clone()).map_err(|e| {
                        VizError::RecordingFile {
                            path: path.display().to_string(),
                            reason: e.to_string(),
                        }
                    })?)
                }
            });
        }
        Ok(RerunSinks { sinks })
    }

    /// A new recording named `name` to every target.
    pub fn recording(&self, name: &str) -> Result<RerunStream, VizError> {
        let sinks: Vec<Box<dyn LogSink>> = self
            .sinks
            .iter()
            .map(|s| Box::new(SharedSink(s.clone())) as Box<dyn LogSink>)
            .collect();
        let rec = RecordingStreamBuilder::new("flexloop")
            .recording_name(name)
            .set_sinks(sinks)
            .map_err(|e| VizError::Stream(e.to_string()))?;
        Ok(RerunStream::new(rec))
    }
}

/// A Rerun recording of one flexloop run.
pub struct RerunStream {
    rec: RecordingStream,
    main_point: Option<ControlPointId>,
    layout_sent: AtomicBool,
}

/// The viewer layout of a recording: the world on the left, the time series stacked on the
/// right, each robot's series of a kind in one plot.
fn layout(robots: &[String], kind: RunKind) -> Blueprint {
    let per_robot = |title: &str, part: &str| -> ContainerLike {
        TimeSeriesView::new(title)
            .with_contents(robots.iter().map(|r| format!("/robots/{r}/{part}/**")))
            .into()
    };
    let mut plots = vec![
        per_robot("actuator angles [rad]", "actuator_angles"),
        per_robot("spring torques [N·m]", "spring_torques"),
        per_robot("internal force [N]", "internal_force"),
    ];
    match kind {
        RunKind::Grasp => {
            plots.push(
                TimeSeriesView::new("pull, contact forces, margin [N]")
                    .with_contents([
                        "/grasp/pull_force",
                        "/grasp/contact_force/**",
                        "/grasp/margin",
                    ])
                    .into(),
            );
            let mut lengths = vec!["/grasp/slip".to_string()];
            lengths.extend(
                robots
                    .iter()
                    .map(|r| format!("/robots/{r}/main_point_error")),
            );
            plots.push(
                TimeSeriesView::new("slip, main-point error [m]")
                    .with_contents(lengths)
                    .into(),
            );
        }
        RunKind::Learning | RunKind::Replay => {}
        RunKind::Probe => {
            plots.push(
                TimeSeriesView::new("gauge force [N]")
                    .with_contents(["/probe/force"])
                    .into(),
            );
            plots.push(
                TimeSeriesView::new("point displacement [m]")
                    .with_contents(["/probe/displacement"])
                    .into(),
            );
        }
    }
    let world = ContainerLike::from(Spatial2DView::new("world").with_origin("/"));
    Blueprint::new(
        Horizontal::new([world, Vertical::new(plots).into()]).with_column_shares([3.0, 2.0]),
    )
}

fn colour(c: [u8; 4]) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

fn strip(points: &[Point]) -> Vec<[f32; 2]> {
    points.iter().map(|p| [p.x as f32, p.y as f32]).collect()
}

/// A closed outline as a strip: its first point again at the end.
fn closed_strip(points: &[Point]) -> Vec<[f32; 2]> {
    let mut p = strip(points);
    if let Some(&first) = p.first() {
        p.push(first);
    }
    p
}

/// Whether the world has objects (and so contacts) to log.
fn has_objects(snapshot: &Snapshot) -> bool {
    !snapshot.objects.is_empty()
}

fn xy(p: Point) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

impl RerunStream {
    fn new(rec: RecordingStream) -> Self {
        RerunStream {
            rec,
            main_point: None,
            layout_sent: AtomicBool::new(false),
        }
    }

    /// Sends the viewer layout with the first state logged.
    fn send_layout_once(&self, snapshot: &Snapshot, kind: RunKind) -> Result<(), VizError> {
        if self.layout_sent.swap(true, Ordering::SeqCst) {
            return Ok(());
        }
        let names: Vec<String> = snapshot.robots.iter().map(|r| r.name.clone()).collect();
        layout(&names, kind)
            .send(&self.rec, BlueprintActivation::default())
            .map_err(|e| VizError::Stream(e.to_string()))?;
        // Rerun's 2D views draw y downward (image coordinates); the world's y is up. A mirror on
        // each spatial root shows the scene upright and leaves the logged values as they are.
        let roots = [
            ("robots", true),
            ("objects", has_objects(snapshot)),
            ("contacts", has_objects(snapshot)),
            ("probe", kind == RunKind::Probe),
        ];
        for (root, _) in roots.iter().filter(|(_, present)| *present) {
            self.rec
                .log_static(*root, &Transform3D::from_scale([1.0, -1.0, 1.0]))
                .map_err(|e| VizError::Stream(e.to_string()))?;
        }
        Ok(())
    }

    /// A recording kept in memory (for tests).
    pub fn memory() -> Result<(Self, re_sdk::sink::MemorySinkStorage), VizError> {
        let (rec, storage) = RecordingStreamBuilder::new("flexloop")
            .memory()
            .map_err(|e| VizError::Stream(e.to_string()))?;
        Ok((RerunStream::new(rec), storage))
    }

    /// Also logs each robot's main-point error: control point `main_point` against
    /// where the model at the servo targets puts it.
    pub fn with_main_point(mut self, main_point: ControlPointId) -> Self {
        self.main_point = Some(main_point);
        self
    }

    fn log(&self, path: &str, what: &impl re_sdk::AsComponents) -> Result<(), VizError> {
        self.rec
            .log(path, what)
            .map_err(|e| VizError::Stream(e.to_string()))
    }

    fn scalar(&self, path: &str, v: f64) -> Result<(), VizError> {
        self.log(path, &Scalars::new([v]))
    }

    fn set_time(&self, step: u64, time: f64) {
        self.rec.set_time_sequence("step", step as i64);
        self.rec.set_duration_secs("sim_time", time);
    }

    /// Logs a snapshot of a run: robots, objects, contacts; the stiffness ellipses and the
    /// main-point error from `mechanism`'s model at each robot's servo targets.
    pub fn log_state(
        &self,
        snapshot: &Snapshot,
        mechanism: &Mechanism,
        kind: RunKind,
    ) -> Result<(), VizError> {
        self.send_layout_once(snapshot, kind)?;
        self.set_time(snapshot.step, snapshot.time);
        for (i, r) in snapshot.robots.iter().enumerate() {
            let base = format!("robots/{}", r.name);
            self.log(
                &format!("{base}/actuator_chains"),
                &LineStrips2D::new([strip(&r.left_chain), strip(&r.right_chain)])
                    .with_colors([colour(CHAIN_COLOUR)]),
            )?;
            let spring = &r.spring_part;
            self.log(
                &format!("{base}/spring_part"),
                &LineStrips2D::new([strip(spring)]).with_colors([colour(SPRING_COLOUR)]),
            )?;
            // The spring part's vertices are its elastic joints J1 (left tip) .. JNe (right tip).
            self.log(
                &format!("{base}/elastic_joints"),
                &Points2D::new(strip(spring))
                    .with_colors([colour(SPRING_COLOUR)])
                    .with_radii([-3.0])
                    .with_labels((1..=spring.len()).map(|k| format!("J{k}")))
                    .with_show_labels(false),
            )?;
            let pts = &r.control_points;
            self.log(
                &format!("{base}/control_points"),
                &Points2D::new(pts.iter().map(|&p| xy(p)))
                    .with_colors([colour(POINT_COLOUR)])
                    .with_radii([-4.0])
                    .with_labels((1..=pts.len()).map(|k| format!("P{k}")))
                    .with_show_labels(false),
            )?;
            if let Ok(model) = model_at_targets(mechanism, r) {
                let ellipses = ellipses_of(r, i, &model);
                self.log(
                    &format!("{base}/stiffness"),
                    &LineStrips2D::new(ellipses.iter().map(|e| closed_strip(&e.outline)))
                        .with_colors([colour(ELLIPSE_COLOUR)])
                        .with_labels(ellipses.iter().map(|e| e.label())),
                )?;
                if let Some(k) = self
                    .main_point
                    .map(ControlPointId::index)
                    .filter(|&k| k < model.len() && k < pts.len())
                {
                    let target = r.placement.to_world(model[k].position);
                    self.scalar(
                        &format!("{base}/main_point_error"),
                        (pts[k] - target).norm(),
                    )?;
                }
            }
            for (name, angle) in mechanism
                .actuated_joint_names()
                .iter()
                .zip(&r.actuator_angles)
            {
                self.scalar(&format!("{base}/actuator_angles/{name}"), *angle)?;
            }
            let s = &mechanism.spring;
            for (k, ((t, rate), rest)) in r
                .elastic_angles
                .iter()
                .zip(&s.spring_rates)
                .zip(&s.rest_angles)
                .enumerate()
            {
                self.scalar(
                    &format!("{base}/spring_torques/J{}", k + 1),
                    -rate * (t - rest),
                )?;
            }
            let f = r.internal_force;
            self.scalar(&format!("{base}/internal_force/x"), f.x)?;
            self.scalar(&format!("{base}/internal_force/y"), f.y)?;
        }
        for o in &snapshot.objects {
            self.log(
                &format!("objects/{}", o.name),
                &LineStrips2D::new(o.outlines.iter().map(|l| closed_strip(l)))
                    .with_colors([colour(OBJECT_COLOUR)]),
            )?;
        }
        if has_objects(snapshot) {
            let contacts = &snapshot.contacts;
            self.log(
                "contacts/points",
                &Points2D::new(contacts.iter().map(|c| xy(c.position)))
                    .with_colors([colour(CONTACT_COLOUR)])
                    .with_radii([-3.0]),
            )?;
            self.log(
                "contacts/forces",
                &Arrows2D::from_vectors(
                    contacts.iter().map(|c| xy(c.force * CONTACT_ARROW_M_PER_N)),
                )
                .with_origins(contacts.iter().map(|c| xy(c.position)))
                .with_colors([colour(CONTACT_COLOUR)])
                .with_labels(contacts.iter().map(|c| format!("{:.2} N", c.force.norm()))),
            )?;
        }
        Ok(())
    }

    /// Logs two runs' signals in one recording, the second shifted by `lag` onto the first's
    /// time: `compare/a/SIGNAL`, `compare/b/SIGNAL` and `compare/difference/SIGNAL` on the
    /// `sim_time` timeline (the first run's seconds), so the two overlay in one plot.
    pub fn log_comparison(
        &self,
        a: &std::collections::BTreeMap<String, flexloop_log::compare::Trace>,
        b: &std::collections::BTreeMap<String, flexloop_log::compare::Trace>,
        lag: f64,
    ) -> Result<(), VizError> {
        for (name, x) in a {
            for (&t, &v) in x.times.iter().zip(&x.values) {
                self.rec.set_duration_secs("sim_time", t);
                self.scalar(&format!("compare/a/{name}"), v)?;
                if let Some(w) = b
                    .get(name)
                    .and_then(|y| flexloop_log::compare::value_at(y, t + lag))
                {
                    self.scalar(&format!("compare/b/{name}"), w)?;
                    self.scalar(&format!("compare/difference/{name}"), v - w)?;
                }
            }
        }
        self.flush()
    }

    /// Logs a grasp's series row (at the time last set).
    pub fn log_grasp_row(&self, row: &SeriesRow) -> Result<(), VizError> {
        self.scalar("grasp/pull_force", row.pull_n)?;
        self.scalar("grasp/slip", row.slip_m)?;
        self.scalar("grasp/contact_force/lower", row.lower_contact_n)?;
        self.scalar("grasp/contact_force/upper", row.upper_contact_n)
    }

    /// Logs a finished grasp run's margin, at its last step.
    pub fn log_grasp_margin(&self, step: u64, time: f64, margin: f64) -> Result<(), VizError> {
        self.set_time(step, time);
        self.scalar("grasp/margin", margin)
    }

    /// Logs a probe reading (at the time last set).
    pub fn log_probe(&self, reading: &ProbeReading) -> Result<(), VizError> {
        // The gauge pushes the point along the direction: the arrow ends at the tip.
        let arrow = reading.direction * (reading.force_n * PROBE_ARROW_M_PER_N);
        self.log(
            "probe/gauge",
            &Points2D::new([xy(reading.tip)])
                .with_colors([colour(CONTACT_COLOUR)])
                .with_radii([-5.0]),
        )?;
        self.log(
            "probe/gauge",
            &Arrows2D::from_vectors([xy(arrow)])
                .with_origins([xy(reading.tip - arrow)])
                .with_colors([colour(CONTACT_COLOUR)])
                .with_labels([format!("{:.3} N", reading.force_n)]),
        )?;
        self.scalar("probe/force", reading.force_n)?;
        self.scalar("probe/displacement", reading.point_displacement_m)
    }

    /// Waits until everything logged has reached the sinks, at most [`FLUSH_TIMEOUT`].
    pub fn flush(&self) -> Result<(), VizError> {
        self.rec
            .flush_with_timeout(FLUSH_TIMEOUT)
            .map_err(|e| match e {
                SinkFlushError::Timeout => VizError::Stream(format!(
                    "the recording did not reach every target within {} s (did the viewer stop?)",
                    FLUSH_TIMEOUT.as_secs()
                )),
                e => VizError::Stream(e.to_string()),
            })
    }
}

/// A run streamed to a recording as it goes: every sample with a snapshot (robots, objects,
/// contacts, ellipses), the grasp's series or the probe's gauge, and the grasp's margin at the
/// end. A streaming failure stops the streaming, not the run: it is kept for [`Self::close`].
pub struct RerunRecorder {
    stream: RerunStream,
    mechanism: Mechanism,
    kind: RunKind,
    last: (u64, f64),
    failed: Option<VizError>,
}

impl RerunRecorder {
    /// Streams runs of `mechanism`'s robots to `stream`.
    pub fn new(stream: RerunStream, mechanism: Mechanism) -> Self {
        RerunRecorder {
            stream,
            mechanism,
            kind: RunKind::Grasp,
            last: (0, 0.0),
            failed: None,
        }
    }

    fn attempt(&mut self, f: impl FnOnce(&RerunStream) -> Result<(), VizError>) {
        if self.failed.is_none() {
            self.failed = f(&self.stream).err();
        }
    }

    /// Flushes the recording; the first streaming error of the run, if there was one.
    pub fn close(mut self) -> Result<(), VizError> {
        self.attempt(|s| s.flush());
        match self.failed {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

impl Recorder for RerunRecorder {
    fn start(&mut self, info: &RunInfo<'_>) {
        self.kind = info.kind;
        if let Some(k) = info.main_point.filter(|_| info.kind == RunKind::Grasp) {
            self.stream.main_point = Some(k);
        }
    }

    fn tick(&mut self, _: &TickRecord<'_>) {}

    fn sample(&mut self, s: &Sample<'_>) {
        let (kind, mechanism) = (self.kind, &self.mechanism);
        let step = s.snapshot.map_or(s.tick, |snap| snap.step);
        self.last = (step, s.time);
        let failed = &mut self.failed;
        let stream = &self.stream;
        let mut attempt = |f: &dyn Fn(&RerunStream) -> Result<(), VizError>| {
            if failed.is_none() {
                *failed = f(stream).err();
            }
        };
        match s.snapshot {
            Some(snap) => attempt(&|st| st.log_state(snap, mechanism, kind)),
            None => attempt(&|st| {
                st.set_time(step, s.time);
                Ok(())
            }),
        }
        if let Some(row) = s.grasp {
            attempt(&|st| st.log_grasp_row(row));
        }
        if let Some(p) = s.probe {
            attempt(&|st| st.log_probe(p));
        }
    }

    fn event(&mut self, _: &Event) {}

    fn finish(&mut self, outcome: &Outcome<'_>) {
        if let Outcome::Grasp(run) = outcome {
            if let Some(m) = &run.metrics {
                let margin = m.grasp_margin_n;
                let (step, time) = (m.steps, m.sim_time_s);
                self.attempt(|s| s.log_grasp_margin(step, time, margin));
            }
        }
    }
}
