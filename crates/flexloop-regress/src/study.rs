//! The disturbance study: every grasp scene held as its protocol holds it, then disturbed in
//! several ways, so that the two stiffness distributions can be compared under more than the
//! one tangential pull of the regression scenes.
//!
//! Each case of the study ([`StudyCase`]) is one of the scene's own disturbances
//! ([`flexloop_scene::Disturbance`]: a pull along a direction, a shake, a twist), some with the
//! object started off-centre or both distributions closed by force to the same squeeze; the
//! plan and the slip criterion stay the scene's.

use crate::summary::{ObjectKind, Ordering, StudyRow, Summary};
use flexloop_experiment::NoRecorder;
use flexloop_log::RecordError;
use flexloop_model::mechanism::Point;
use flexloop_run::simulate_grasp;
use flexloop_scene::{self as scene, Disturbance, GraspObject, GraspSpec};
use std::path::PathBuf;

/// A case of the disturbance study: a disturbance of the scene's kind, with the object's start
/// or the closing changed for some.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyCase {
    /// The pull along the pads (+x), the regression scenes' own.
    Tangential,
    /// The pull along the squeeze axis (+y), into the upper robot.
    Normal,
    /// The pull at 45° between the two.
    Oblique,
    /// The tangential pull with the object started [`OFF_CENTRE_M`] to the side (+x) of the
    /// robots' axis.
    OffCentre,
    /// A tangential shake at [`SHAKE_HZ`]: the pull swings through ±its amplitude.
    Shake,
    /// A torque about the object's axis (counter-clockwise), reported as the torque over the
    /// object's half-height.
    Twist,
    /// The tangential pull with both distributions closed by force to [`EQUAL_SQUEEZE_N`]
    /// instead of by the scene's 4 mm push: the comparison at equal squeeze.
    EqualSqueeze,
    /// The twist with both distributions closed to [`EQUAL_SQUEEZE_N`].
    TwistEqualSqueeze,
}

/// The squeeze both distributions are closed to for [`StudyCase::EqualSqueeze`], N: about
/// the softer distribution's (ii) position-closed squeeze (1.45-1.55 N in the bundled scenes).
pub const EQUAL_SQUEEZE_N: f64 = 1.5;

/// The shake's frequency, Hz: half the spring part's lowest mode (about 9 Hz), a hand's shake.
pub const SHAKE_HZ: f64 = 4.0;

/// How far [`StudyCase::OffCentre`] starts the object to the side of the robots' axis, m.
pub const OFF_CENTRE_M: f64 = 0.005;

/// Along the pads.
const TANGENTIAL: Point = Point::new(1.0, 0.0);

impl StudyCase {
    /// Every case of the study, in its table's order.
    pub const ALL: [StudyCase; 8] = [
        StudyCase::Tangential,
        StudyCase::Normal,
        StudyCase::Oblique,
        StudyCase::OffCentre,
        StudyCase::Shake,
        StudyCase::Twist,
        StudyCase::EqualSqueeze,
        StudyCase::TwistEqualSqueeze,
    ];

    /// Its name in tables.
    pub fn label(self) -> &'static str {
        match self {
            StudyCase::Tangential => "tangential pull",
            StudyCase::Normal => "normal pull",
            StudyCase::Oblique => "oblique pull (45°)",
            StudyCase::OffCentre => "tangential, object 5 mm off-centre",
            StudyCase::Shake => "tangential shake (4 Hz)",
            StudyCase::Twist => "twist about the axis (torque / half-height)",
            StudyCase::EqualSqueeze => "tangential, both closed to 1.5 N squeeze",
            StudyCase::TwistEqualSqueeze => "twist, both closed to 1.5 N squeeze",
        }
    }

    /// The scene disturbance it applies.
    pub fn disturbance(self) -> Disturbance {
        match self {
            StudyCase::Tangential | StudyCase::OffCentre | StudyCase::EqualSqueeze => {
                Disturbance::Pull {
                    direction: TANGENTIAL,
                }
            }
            StudyCase::Normal => Disturbance::Pull {
                direction: Point::new(0.0, 1.0),
            },
            StudyCase::Oblique => Disturbance::Pull {
                direction: Point::new(1.0, 1.0) / std::f64::consts::SQRT_2,
            },
            StudyCase::Shake => Disturbance::Shake {
                direction: TANGENTIAL,
                hz: SHAKE_HZ,
            },
            StudyCase::Twist | StudyCase::TwistEqualSqueeze => Disturbance::Twist,
        }
    }

    /// `spec` disturbed this way.
    pub fn apply(self, spec: &GraspSpec) -> GraspSpec {
        let mut out = spec.clone();
        out.disturbance = self.disturbance();
        match self {
            StudyCase::OffCentre => out.object_offset += Point::new(OFF_CENTRE_M, 0.0),
            StudyCase::EqualSqueeze | StudyCase::TwistEqualSqueeze => {
                out.squeeze_force = Some(EQUAL_SQUEEZE_N)
            }
            _ => {}
        }
        out
    }
}

/// The object's size in spring-link lengths (`link` m): the octagon's face, the sponge's side.
pub fn size_in_links(spec: &GraspSpec, link: f64) -> f64 {
    match spec.object {
        GraspObject::Octagon { circumradius, .. } => {
            2.0 * circumradius * (std::f64::consts::PI / 8.0).sin() / link
        }
        GraspObject::Sponge(s) => s.side / link,
    }
}

/// `spec` with its object scaled to `size` spring-link lengths (`link` m) at the same density,
/// and the robots' ground lines moved so that the faces stay where the plan holds the centre
/// control points.
pub fn resized(spec: &GraspSpec, size: f64, link: f64) -> GraspSpec {
    let mut out = spec.clone();
    let scale = size / size_in_links(spec, link);
    match &mut out.object {
        GraspObject::Octagon {
            circumradius, mass, ..
        } => {
            *circumradius *= scale;
            *mass *= scale * scale;
        }
        GraspObject::Sponge(s) => s.side *= scale,
    }
    out.gap += 2.0 * (out.half_height() - spec.half_height());
    out
}

/// Sizes of the size study, in spring-link lengths.
pub const SIZES_IN_LINKS: [f64; 6] = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0];

/// Every grasp scene of `files` with its object at every size of [`SIZES_IN_LINKS`] (the
/// spring part's first link is the unit), under the tangential pull; rows in scene, then size
/// order.
pub fn size_study(files: &[PathBuf], jobs: usize) -> Vec<StudyRow> {
    let work: Vec<(usize, Variant)> = (0..files.len())
        .flat_map(|i| {
            SIZES_IN_LINKS
                .into_iter()
                .map(move |size| (i, Variant::Size(size)))
        })
        .collect();
    run_all(files, &work, jobs)
}

#[derive(Debug, Clone, Copy)]
enum Variant {
    Disturbed(StudyCase),
    Size(f64),
}

fn run_all(files: &[PathBuf], work: &[(usize, Variant)], jobs: usize) -> Vec<StudyRow> {
    super::in_parallel(work, jobs, |&(i, v)| run_one(&files[i], v))
}

fn run_one(path: &PathBuf, v: Variant) -> StudyRow {
    let stem = path
        .file_stem()
        .map_or("?".into(), |s| s.to_string_lossy().into_owned());
    let mut row = StudyRow {
        scene: stem,
        object: None,
        distribution: None,
        disturbance: match v {
            Variant::Disturbed(d) => d.label().into(),
            Variant::Size(size) => {
                format!("{}, {size:.2} spring links", StudyCase::Tangential.label())
            }
        },
        size_in_links: f64::NAN,
        margin_resolution_n: f64::NAN,
        error: None,
        metrics: None,
    };
    let scene = match scene::load(path) {
        Ok(s) => s,
        Err(e) => {
            row.error = Some(e.to_string());
            return row;
        }
    };
    row.scene.clone_from(&scene.name);
    let Some(spec) = scene.grasp.clone() else {
        row.error = Some(format!("{}: no [grasp] section", path.display()));
        return row;
    };
    row.object = Some(ObjectKind::of(&spec.object));
    match spec.distribution.parse() {
        Ok(d) => row.distribution = Some(d),
        Err(e) => {
            row.error = Some(format!("{}: {e}", path.display()));
            return row;
        }
    }
    let link = scene.mechanism.spring.link_lengths[0];
    let mut scene = scene;
    let disturbed = match v {
        Variant::Disturbed(d) => d.apply(&spec),
        Variant::Size(size) => {
            let resized = resized(&spec, size, link);
            // A smaller sponge's lattice is stiffer per node mass (its highest frequency goes
            // as 1/side), and it is integrated explicitly: the step shrinks with the side, the
            // control loop still ticking with every step.
            if let (GraspObject::Sponge(a), GraspObject::Sponge(b)) =
                (&resized.object, &spec.object)
            {
                let scale = a.side / b.side;
                if scale < 1.0 {
                    scene.simulation.timestep *= scale;
                    scene.control_rate /= scale;
                }
            }
            StudyCase::Tangential.apply(&resized)
        }
    };
    row.size_in_links = size_in_links(&disturbed, link);
    row.margin_resolution_n = disturbed.load_rate / scene.control_rate;
    match simulate_grasp(&scene, &disturbed, &mut NoRecorder) {
        Ok(run) => row.metrics = run.metrics,
        Err(e) => row.error = Some(format!("{}: {e}", path.display())),
    }
    row
}

/// Every grasp scene of `files` under every [`StudyCase`], on `jobs` threads; rows in scene,
/// then case order.
pub fn disturbance_study(files: &[PathBuf], jobs: usize) -> Vec<StudyRow> {
    let work: Vec<(usize, Variant)> = (0..files.len())
        .flat_map(|i| {
            StudyCase::ALL
                .into_iter()
                .map(move |d| (i, Variant::Disturbed(d)))
        })
        .collect();
    run_all(files, &work, jobs)
}

/// Per object and disturbance, the distributions' margins and which bore more.
pub fn orderings(rows: &[StudyRow]) -> Vec<Ordering> {
    let mut out: Vec<Ordering> = Vec::new();
    for r in rows {
        let (Some(m), Some(object), Some(distribution)) = (&r.metrics, r.object, r.distribution)
        else {
            continue;
        };
        let margin = if m.held { m.grasp_margin_n } else { 0.0 };
        let at = match out
            .iter()
            .position(|o| o.object == object && o.disturbance == r.disturbance)
        {
            Some(i) => i,
            None => {
                out.push(Ordering::new(object, r.disturbance.clone()));
                out.len() - 1
            }
        };
        out[at].add(distribution, margin, r.margin_resolution_n);
    }
    out
}

/// Both studies of a suite's scenes, with their orderings.
#[derive(Debug, Clone)]
pub struct Studies {
    /// [`disturbance_study`]'s rows.
    pub disturbances: Vec<StudyRow>,
    /// Their orderings.
    pub disturbance_orderings: Vec<Ordering>,
    /// [`size_study`]'s rows.
    pub sizes: Vec<StudyRow>,
    /// Their orderings.
    pub size_orderings: Vec<Ordering>,
}

impl Studies {
    /// Runs both studies over `files` on `jobs` threads.
    pub fn run(files: &[PathBuf], jobs: usize) -> Studies {
        let disturbances = disturbance_study(files, jobs);
        let sizes = size_study(files, jobs);
        Studies {
            disturbance_orderings: orderings(&disturbances),
            size_orderings: orderings(&sizes),
            disturbances,
            sizes,
        }
    }

    /// Writes `dir/study.json`, `dir/sizes.json`, and `dir/report.html` for `summary` with the
    /// studies' tables first.
    pub fn write(&self, dir: &std::path::Path, summary: &Summary) -> Result<(), RecordError> {
        flexloop_log::write_json(&dir.join("study.json"), &self.disturbances)?;
        flexloop_log::write_json(&dir.join("sizes.json"), &self.sizes)?;
        flexloop_log::write_atomically(
            &dir.join("report.html"),
            crate::report::report_html_with_studies(
                summary,
                Some((&self.disturbances, &self.disturbance_orderings)),
                Some((&self.sizes, &self.size_orderings)),
            )
            .as_bytes(),
        )
    }
}
