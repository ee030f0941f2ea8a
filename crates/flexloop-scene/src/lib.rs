//! Scene files: TOML descriptions of a mechanism and its drives, read and validated into the
//! SI model the rest of flexloop uses. A scene defines its mechanism itself or names a shared
//! mechanism file (`[scene] mechanism`) that several scenes use. Every error names the file,
//! line and column that hold the fault (the scene's, or those of a file it names) and says what
//! would fix it.

mod disturbance;
pub mod spec;
mod world;

pub use disturbance::Disturbance;
use flexloop_control::{PlanRequest, PlannerLimits, StiffnessTarget};
use flexloop_model::mechanism::{
    ActuatorChain, ControlPoint, ControlPointId, DriveModel, Mechanism, Placement, Point,
    SpringPart,
};
use nalgebra::{Matrix2, Vector2};
use serde::de::DeserializeOwned;
/// The materials file a grasp scene reads when it names none, relative to its folder.
pub use spec::DEFAULT_MATERIALS;
use spec::{ActuatorSpec, ChainSpec, MechanismFile, MechanismSpec, SceneFile, SpringPartSpec};
use std::ops::Range;
use std::path::{Path, PathBuf};
use thiserror::Error;
use toml::Spanned;
pub use world::{
    GraspObject, GraspProtocol, GraspSpec, ObjectShape, ServoGains, Setting, SimSettings,
    SpongeSpec, STANDARD_GRAVITY,
};

/// A scene read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its `[scene] name`.
    pub name: String,
    /// Its `[scene] description`.
    pub description: String,
    /// The robot's mechanism, SI.
    pub mechanism: Mechanism,
    /// The shared mechanism file its mechanism and drive were read from (`[scene]
    /// mechanism`); `None` when the scene defines them itself.
    pub mechanism_file: Option<PathBuf>,
    /// The drive of every actuated joint.
    pub drive: DriveModel,
    /// Planner limits of the `[control]` section.
    pub planner_limits: PlannerLimits,
    /// Relative tolerance within which a stiffness target counts as met.
    pub tolerance: f64,
    /// Named stiffness distributions of the `[control]` section.
    pub distributions: Vec<Distribution>,
    /// Simulation settings of the `[simulation]` section.
    pub simulation: SimSettings,
    /// Robots placed in the world.
    pub robots: Vec<RobotPlacement>,
    /// Free rigid objects.
    pub objects: Vec<ObjectPlacement>,
    /// The grasp experiment of the `[grasp]` section.
    pub grasp: Option<GraspSpec>,
    /// The `[expect]` section, checked by the regression runner.
    pub expect: Option<toml::Table>,
    /// Rate of the experiments' control loop (`[control] rate_hz`), Hz.
    pub control_rate: f64,
    /// `[control] missed_reply_budget`: commands a run on a rig may leave unanswered within
    /// their period before it ends (`None`: the bridge's default).
    pub missed_reply_budget: Option<u64>,
    /// The scene file's whole text, as read (run logs carry it; a shared mechanism file's text
    /// is not in it).
    pub text: String,
}

/// A robot of the scene's mechanism, placed and holding actuator angles.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPlacement {
    /// Name.
    pub name: String,
    /// Where its mechanism frame sits.
    pub placement: Placement,
    /// Actuator angles, rad.
    pub q: Vec<f64>,
}

/// A free rigid object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectPlacement {
    /// Name.
    pub name: String,
    /// Shape.
    pub shape: ObjectShape,
    /// Centre, m.
    pub position: Point,
    /// Rotation, rad.
    pub angle: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Friction coefficient.
    pub friction: f64,
}

/// A named stiffness distribution with its held main point.
#[derive(Debug, Clone, PartialEq)]
pub struct Distribution {
    /// Its name.
    pub name: String,
    /// The planning request it stands for.
    pub request: PlanRequest,
}

/// A file a scene names besides itself, read relative to the scene file's folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// A shared mechanism file, named by `[scene] mechanism`.
    Mechanism,
    /// A materials file, named by `[grasp] materials`.
    Materials,
}

impl Part {
    /// The key that names the file.
    pub fn key(self) -> &'static str {
        match self {
            Part::Mechanism => "mechanism",
            Part::Materials => "materials",
        }
    }
}

/// Why a scene could not be read.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The scene file itself could not be read.
    #[error("{path}: cannot read the scene file: {reason}; check the path")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// A file the scene names (its mechanism or materials file) could not be read.
    #[error("{}", part_message(*.part, .path, .scene, *.line, *.defaulted, .reason))]
    Part {
        /// Which file.
        part: Part,
        /// Its path, resolved from the scene file's folder.
        path: PathBuf,
        /// The scene file that names it.
        scene: PathBuf,
        /// 1-based line of the scene that names it (of its section when the path is a default).
        line: usize,
        /// 1-based column there.
        column: usize,
        /// Whether the scene leaves the key out and the path is its default.
        defaulted: bool,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// A file's contents are malformed or impossible: the scene file's, or those of a file it
    /// names (then `path` is that file).
    #[error("{path}:{line}:{column}: {message}")]
    Invalid {
        /// The file that holds the fault.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong and how to fix it.
        message: String,
    },
}

/// The message of [`SceneError::Part`]: which file, named where, and how to make it found.
fn part_message(
    part: Part,
    path: &Path,
    scene: &Path,
    line: usize,
    defaulted: bool,
    reason: &std::io::Error,
) -> String {
    let (path, scene) = (path.display(), scene.display());
    let key = part.key();
    let named = if defaulted {
        format!("(the default of `{key}`, which the section at {scene} line {line} leaves out)")
    } else {
        format!("named by {scene} line {line}")
    };
    if reason.kind() != std::io::ErrorKind::NotFound {
        return format!(
            "the {key} file {path} {named} cannot be read: {reason}; make it a readable file"
        );
    }
    format!(
        "the {key} file {path} {named} does not exist; a scene names its files relative to its own folder, so a scene copied elsewhere needs them copied along: copy the file to {path}, or set `{key}` to its path from the scene's folder (or an absolute path)"
    )
}

/// Reads and validates a scene file.
pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|reason| SceneError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    parse(&text, path)
}

/// Parses and validates scene text; `path` is used in error messages, and the files the scene
/// names (mechanism, materials) are read relative to its folder.
pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let ctx = Context { text, path };
    let file: SceneFile = ctx.deserialize()?;
    let (mechanism, drive, mechanism_file) = ctx.mechanism_and_drive(&file)?;
    let c = &file.control;
    let tolerance = c.tolerance.0;
    let distributions = c
        .distributions
        .iter()
        .map(|d| ctx.distribution(d, mechanism.control_points.len(), tolerance))
        .collect::<Result<Vec<_>, _>>()?;
    let robots = ctx.robots(&file.robots, mechanism.actuated_joint_count())?;
    let objects = ctx.objects(&file.objects)?;
    let grasp = match &file.grasp {
        Some(g) => Some(ctx.grasp(g, &distributions)?),
        None => None,
    };
    Ok(Scene {
        path: path.to_path_buf(),
        name: file.scene.get_ref().name.clone(),
        description: file.scene.get_ref().description.clone(),
        mechanism,
        mechanism_file,
        drive,
        planner_limits: PlannerLimits {
            stability_margin: c.stability_margin.0,
            ground_clearance: c.ground_clearance.0,
            ceiling: None,
            actuator_torque: Some(c.torque_share.0 * drive.joint_torque_limit()),
            obstacle: None,
        },
        tolerance,
        distributions,
        simulation: simulation(&file.simulation),
        robots,
        objects,
        grasp,
        expect: file.expect.clone(),
        control_rate: c.rate_hz.0,
        missed_reply_budget: c.missed_reply_budget,
        text: text.to_string(),
    })
}

/// The drive model of an `[actuators]` section, SI.
fn drive(a: &ActuatorSpec) -> DriveModel {
    DriveModel {
        motor_rated_power: a.motor_rated_power_w.0,
        motor_rated_speed: a.motor_rated_speed_rpm.0 * std::f64::consts::TAU / 60.0,
        gear_ratio: a.gear_ratio.0,
        gear_efficiency: a.gear_efficiency.0,
        encoder_pulses_per_rev: a.encoder_pulses_per_rev.0,
        encoder_quadrature: a.encoder_quadrature.0,
        motor_rotor_inertia: a.motor_rotor_inertia_kg_m2.0,
        motor_torque_constant: a.motor_torque_constant_nm_per_a.0,
    }
}

/// The simulation settings of a `[simulation]` section.
fn simulation(sim: &spec::SimulationSpec) -> SimSettings {
    SimSettings {
        timestep: sim.timestep.0,
        solver_iterations: sim.substeps.0 as usize,
        pgs_iterations: sim.pgs_iterations.0 as usize,
        link_friction: sim.link_friction.0,
        contact_frequency_hz: sim.contact_frequency_hz.0,
        contact_damping_ratio: sim.contact_damping_ratio.0,
        contact_recycle_distance: sim.contact_recycle_distance.map(|d| d.0),
        servo: ServoGains {
            position_gain: sim.servo_position_gain.0,
            integral_gain: sim.servo_integral_gain.0,
            velocity_gain: sim.servo_velocity_gain.0,
        },
        ..SimSettings::default()
    }
}

/// Adds the usual fix to serde's messages.
fn with_fix(message: &str) -> String {
    let fix = if message.starts_with("invalid type: string")
        && message.contains("expected struct MechanismSpec")
    {
        "; a shared mechanism file is named under [scene], as `mechanism = \"PATH\"` (docs/scenes.md)"
    } else if message.starts_with("unknown field") {
        "; remove or rename the key (docs/scenes.md lists every key)"
    } else if message.starts_with("missing field") {
        "; add the key (docs/scenes.md lists every key)"
    } else if message.starts_with("invalid type") || message.starts_with("invalid value") {
        "; write a value of the expected type"
    } else {
        ""
    };
    format!("{message}{fix}")
}

struct Context<'a> {
    text: &'a str,
    path: &'a Path,
}

impl Context<'_> {
    /// 1-based line and column of a byte offset into the text.
    fn position(&self, offset: usize) -> (usize, usize) {
        let start = offset.min(self.text.len());
        let before = &self.text[..start];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        (line, self.text[line_start..start].chars().count() + 1)
    }

    fn error(&self, span: Range<usize>, message: &str) -> SceneError {
        let (line, column) = self.position(span.start);
        let source_line = self.text.lines().nth(line - 1).unwrap_or("").trim();
        let message = if source_line.is_empty() {
            message.to_string()
        } else {
            format!("{message} (at `{source_line}`)")
        };
        SceneError::Invalid {
            path: self.path.to_path_buf(),
            line,
            column,
            message,
        }
    }

    /// The text as `T`, a fault reported at its place in the text.
    fn deserialize<T: DeserializeOwned>(&self) -> Result<T, SceneError> {
        toml::from_str(self.text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            self.error(span, &with_fix(e.message()))
        })
    }

    /// Reads a file the scene names at `span` (or whose default path applies, for the section
    /// at `span`), relative to the scene file's folder; returns its path and text.
    fn read_part(
        &self,
        part: Part,
        name: &str,
        span: Range<usize>,
        defaulted: bool,
    ) -> Result<(PathBuf, String), SceneError> {
        let path = self.path.parent().unwrap_or(Path::new(".")).join(name);
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok((path, text)),
            Err(reason) => {
                let (line, column) = self.position(span.start);
                Err(SceneError::Part {
                    part,
                    path,
                    scene: self.path.to_path_buf(),
                    line,
                    column,
                    defaulted,
                    reason,
                })
            }
        }
    }

    /// The scene's mechanism and drive, from the shared mechanism file it names or from its
    /// own `[mechanism]` and `[actuators]`, and the shared file's path if it names one.
    fn mechanism_and_drive(
        &self,
        file: &SceneFile,
    ) -> Result<(Mechanism, DriveModel, Option<PathBuf>), SceneError> {
        let inline_drive = || match &file.actuators {
            Some(a) => drive(a.get_ref()),
            None => drive(&ActuatorSpec::default()),
        };
        let Some(named) = &file.scene.get_ref().mechanism else {
            return match &file.mechanism {
                Some(m) => Ok((self.mechanism(m.get_ref())?, inline_drive(), None)),
                None => Err(self.error(
                    file.scene.span(),
                    "the scene has no mechanism: name a shared mechanism file under [scene] (`mechanism = \"mechanisms/prototype-10r.toml\"`, relative to the scene's folder) or write a [mechanism] section",
                )),
            };
        };
        let inline = [
            file.mechanism.as_ref().map(|m| (m.span(), "[mechanism]")),
            file.actuators.as_ref().map(|a| (a.span(), "[actuators]")),
        ];
        if let Some((span, section)) = inline.into_iter().flatten().next() {
            let (key_line, _) = self.position(named.span().start);
            return Err(self.error(
                span,
                &format!(
                    "{section} is defined here, but line {key_line} names the shared mechanism file `{}`, which holds the scene's [mechanism] and [actuators]: keep one, either delete this scene's [mechanism] and [actuators] sections or delete the `mechanism` key of [scene]",
                    named.get_ref()
                ),
            ));
        }
        let (path, text) = self.read_part(Part::Mechanism, named.get_ref(), named.span(), false)?;
        let part = Context {
            text: &text,
            path: &path,
        };
        let spec: MechanismFile = part.deserialize()?;
        let mechanism = part.mechanism(&spec.mechanism)?;
        Ok((mechanism, drive(&spec.actuators), Some(path)))
    }

    /// The mechanism of a `[mechanism]` section, SI.
    fn mechanism(&self, m: &MechanismSpec) -> Result<Mechanism, SceneError> {
        let half = 0.5 * m.base_width.0;
        let left = self.chain(&m.left_chain, Point::new(-half, 0.0), "left_chain")?;
        let right = self.chain(&m.right_chain, Point::new(half, 0.0), "right_chain")?;
        let spring = self.spring_part(&m.spring_part)?;
        let control_points = self.control_points(m.control_points.as_ref(), spring.free_count())?;
        Ok(Mechanism {
            left,
            right,
            spring,
            control_points,
        })
    }

    /// The control points of `[[mechanism.control_points]]` on a spring part of `links` links
    /// (absent: the midpoint of every link).
    fn control_points(
        &self,
        list: Option<&Spanned<Vec<spec::ControlPointSpec>>>,
        links: usize,
    ) -> Result<Vec<ControlPoint>, SceneError> {
        let Some(list) = list else {
            return Ok((0..links)
                .map(|link| ControlPoint {
                    link,
                    fraction: 0.5,
                })
                .collect());
        };
        if list.get_ref().is_empty() {
            return Err(self.error(
                list.span(),
                "the control point list is empty: give at least one [[mechanism.control_points]] or leave the key out for the midpoint of every spring link",
            ));
        }
        let mut out = Vec::new();
        for cp in list.get_ref() {
            let link = *cp.link.get_ref();
            if link == 0 || link > links {
                return Err(self.error(
                    cp.link.span(),
                    &format!(
                        "control point on spring link {link}, but the spring part has links 1..={links}: name one of them"
                    ),
                ));
            }
            out.push(ControlPoint {
                link: link - 1,
                fraction: cp.fraction.0,
            });
        }
        Ok(out)
    }

    /// The `[[robots]]`, each holding one angle per actuated joint of the mechanism.
    fn robots(
        &self,
        specs: &[spec::RobotSpec],
        joints: usize,
    ) -> Result<Vec<RobotPlacement>, SceneError> {
        let mut robots = Vec::new();
        for r in specs {
            if r.q_deg.get_ref().len() != joints {
                return Err(self.error(
                    r.q_deg.span(),
                    &format!(
                        "robot `{}` lists {} actuator angles but the mechanism has {joints} actuated joints: give one per joint, left chain first",
                        r.name,
                        r.q_deg.get_ref().len()
                    ),
                ));
            }
            robots.push(RobotPlacement {
                name: r.name.clone(),
                placement: Placement {
                    origin: Point::new(r.origin[0].0, r.origin[1].0),
                    angle: r.angle_deg.0.to_radians(),
                },
                q: r.q_deg.get_ref().iter().map(|v| v.0.to_radians()).collect(),
            });
        }
        Ok(robots)
    }

    /// The `[[objects]]`.
    fn objects(&self, specs: &[spec::ObjectSpec]) -> Result<Vec<ObjectPlacement>, SceneError> {
        let mut objects = Vec::new();
        for o in specs {
            let shape = match o.shape.get_ref() {
                spec::ShapeSpec::Box { size } => ObjectShape::Box {
                    width: size[0].0,
                    height: size[1].0,
                },
                spec::ShapeSpec::RegularPolygon {
                    sides,
                    circumradius,
                } => {
                    if sides.0 < 3 {
                        return Err(self.error(
                            o.shape.span(),
                            &format!(
                                "object `{}`: a polygon needs at least 3 sides, got {}",
                                o.name, sides.0
                            ),
                        ));
                    }
                    ObjectShape::RegularPolygon {
                        sides: sides.0 as usize,
                        circumradius: circumradius.0,
                    }
                }
            };
            objects.push(ObjectPlacement {
                name: o.name.clone(),
                shape,
                position: Point::new(o.position[0].0, o.position[1].0),
                angle: o.angle_deg.0.to_radians(),
                mass: o.mass.0,
                friction: o.friction.0,
            });
        }
        Ok(objects)
    }

    fn grasp(
        &self,
        section: &Spanned<spec::GraspSpecFile>,
        distributions: &[Distribution],
    ) -> Result<GraspSpec, SceneError> {
        let g = section.get_ref();
        let (materials_path, text) = match &g.materials {
            Some(m) => self.read_part(Part::Materials, m.get_ref(), m.span(), false)?,
            None => self.read_part(Part::Materials, DEFAULT_MATERIALS, section.span(), true)?,
        };
        let materials: spec::MaterialsFile = Context {
            text: &text,
            path: &materials_path,
        }
        .deserialize()?;
        let name = g.material.get_ref();
        let m = materials.materials.get(name).ok_or_else(|| {
            let known: Vec<&str> = materials.materials.keys().map(String::as_str).collect();
            self.error(
                g.material.span(),
                &format!(
                    "unknown material `{name}`; {} defines: {}",
                    materials_path.display(),
                    known.join(", ")
                ),
            )
        })?;
        let d = distributions
            .iter()
            .find(|d| &d.name == g.distribution.get_ref())
            .ok_or_else(|| {
                let known: Vec<&str> = distributions.iter().map(|d| d.name.as_str()).collect();
                self.error(
                    g.distribution.span(),
                    &format!(
                        "no [[control.distributions]] named `{}` (the scene has: {})",
                        g.distribution.get_ref(),
                        known.join(", ")
                    ),
                )
            })?;
        let object = match g.object.get_ref().as_str() {
            "sponge-cube" => {
                if (m.poisson_ratio.0 - 1.0 / 3.0).abs() > 0.1 {
                    return Err(self.error(
                        g.material.span(),
                        &format!(
                            "material `{name}` has Poisson ratio {}, but the sponge lattice has 1/3; use a material with ν within 0.1 of it",
                            m.poisson_ratio.0
                        ),
                    ));
                }
                GraspObject::Sponge(SpongeSpec {
                    center: Point::zeros(),
                    side: g.size.0,
                    depth: g.depth.0,
                    nodes: g.sponge_nodes.0 as usize,
                    density: m.density_kg_m3.0,
                    youngs_modulus: m.youngs_modulus_pa.0,
                    friction: m.friction_on_links.0,
                    damping_ratio: g.sponge_damping_ratio.0,
                })
            }
            "octagon" => {
                let r = g.size.0;
                let area = 2.0 * std::f64::consts::SQRT_2 * r * r;
                GraspObject::Octagon {
                    circumradius: r,
                    mass: m.density_kg_m3.0 * area * g.depth.0,
                    friction: m.friction_on_links.0,
                }
            }
            other => {
                return Err(self.error(
                    g.object.span(),
                    &format!("unknown grasp object `{other}`: use `sponge-cube` or `octagon`"),
                ))
            }
        };
        let setting = match g.setting.get_ref().as_str() {
            "table" => Setting::Table,
            "vertical" => Setting::Vertical,
            other => {
                return Err(self.error(
                    g.setting.span(),
                    &format!("unknown setting `{other}`: use `table` or `vertical`"),
                ))
            }
        };
        Ok(GraspSpec {
            object,
            distribution: d.name.clone(),
            table_friction: m.friction_on_table.0,
            setting,
            targets: d.request.targets.clone(),
            main_point: d.request.main_point,
            gap: g.gap.0,
            object_offset: Point::new(g.object_offset[0].0, g.object_offset[1].0),
            squeeze: g.squeeze.0,
            squeeze_force: g.squeeze_force.map(|f| f.0),
            approach: g.approach.0,
            close_time: g.close_time.0,
            hold_time: g.hold_time.0,
            disturbance: self.disturbance(g)?,
            load_rate: g.pull_rate.0,
            load_max: g.pull_max.0,
            slip_distance: g.slip_distance.0,
            protocol: GraspProtocol {
                ceiling_offset: g.ceiling_offset.0,
                plan_around_object: g.plan_around_object,
                settle_time: g.settle_time.0,
                approach_speed_share: g.approach_speed_share.0,
                overshoot_time: g.overshoot_time.0,
                sample_period: g.sample_period.0,
                contact_threshold: g.contact_threshold.0,
            },
        })
    }

    fn point_index(
        &self,
        p: &Spanned<usize>,
        count: usize,
        what: &str,
    ) -> Result<ControlPointId, SceneError> {
        let v = *p.get_ref();
        match ControlPointId::new(v) {
            Some(id) if id.index() < count => Ok(id),
            _ => Err(self.error(
                p.span(),
                &format!("{what} P{v} does not exist: the control points are P1..P{count}"),
            )),
        }
    }

    fn distribution(
        &self,
        d: &spec::DistributionSpec,
        count: usize,
        tolerance: f64,
    ) -> Result<Distribution, SceneError> {
        let main_point = self.point_index(&d.main_point, count, "main point")?;
        if d.targets.get_ref().is_empty() {
            return Err(self.error(
                d.targets.span(),
                &format!(
                    "distribution `{}` has no targets: give at least one",
                    d.name
                ),
            ));
        }
        let mut targets = Vec::new();
        for t in d.targets.get_ref() {
            let point = self.point_index(&t.point, count, "stiffness target at")?;
            let weight = t.weight.0;
            let target = match (&t.direction, t.stiffness, &t.matrix) {
                (Some(dir), Some(s), None) => {
                    let v = Vector2::new(dir.get_ref()[0].0, dir.get_ref()[1].0);
                    if v.norm() == 0.0 {
                        return Err(self.error(dir.span(), "the probe direction is zero: give a direction such as [0.0, 1.0]"));
                    }
                    StiffnessTarget::Probe {
                        point,
                        direction: v.normalize(),
                        stiffness: s.0,
                        weight,
                    }
                }
                (None, None, Some(m)) => {
                    let [kxx, kxy, kyy] = m.get_ref().map(|v| v.0);
                    let k = Matrix2::new(kxx, kxy, kxy, kyy);
                    if k.cholesky().is_none() {
                        return Err(self.error(m.span(), "the stiffness matrix [kxx, kxy, kyy] is not positive definite: kxx > 0 and kxx·kyy > kxy² are needed"));
                    }
                    StiffnessTarget::Matrix {
                        point,
                        stiffness: k,
                        weight,
                    }
                }
                _ => {
                    return Err(self.error(
                        t.point.span(),
                        "a stiffness target takes either `direction` and `stiffness` (a probe stiffness) or `matrix` = [kxx, kxy, kyy]",
                    ))
                }
            };
            targets.push(target);
        }
        Ok(Distribution {
            name: d.name.clone(),
            request: PlanRequest {
                main_point,
                main_target: Point::new(d.main_target[0].0, d.main_target[1].0),
                targets,
                tolerance,
            },
        })
    }

    fn same_length<T>(
        &self,
        list: &Spanned<Vec<T>>,
        expected: usize,
        what: &str,
        of: &str,
    ) -> Result<(), SceneError> {
        let got = list.get_ref().len();
        if got != expected {
            return Err(self.error(
                list.span(),
                &format!("{what} has {got} entries but {of}: give exactly {expected}"),
            ));
        }
        Ok(())
    }

    fn chain(
        &self,
        spec: &ChainSpec,
        pivot: Point,
        name: &str,
    ) -> Result<ActuatorChain, SceneError> {
        let n = spec.link_lengths.get_ref().len();
        if n == 0 {
            return Err(self.error(
                spec.link_lengths.span(),
                &format!("the {name} has no links: give at least one link length (m)"),
            ));
        }
        let of = format!("the {name} has {n} links");
        self.same_length(&spec.joint_min_deg, n, "joint_min_deg", &of)?;
        self.same_length(&spec.joint_max_deg, n, "joint_max_deg", &of)?;
        self.same_length(&spec.link_masses, n, "link_masses", &of)?;
        self.same_length(&spec.link_inertias, n, "link_inertias", &of)?;
        let min: Vec<f64> = spec.joint_min_deg.get_ref().iter().map(|v| v.0).collect();
        let max: Vec<f64> = spec.joint_max_deg.get_ref().iter().map(|v| v.0).collect();
        for (i, (lo, hi)) in min.iter().zip(&max).enumerate() {
            if lo >= hi {
                return Err(self.error(
                    spec.joint_max_deg.span(),
                    &format!(
                        "joint {} of the {name}: joint_max_deg {hi} is not above joint_min_deg {lo}; make the upper limit the larger",
                        i + 1
                    ),
                ));
            }
        }
        Ok(ActuatorChain {
            pivot,
            link_lengths: values(&spec.link_lengths),
            joint_min: min.iter().map(|d| d.to_radians()).collect(),
            joint_max: max.iter().map(|d| d.to_radians()).collect(),
            link_masses: values(&spec.link_masses),
            link_inertias: values(&spec.link_inertias),
        })
    }

    fn spring_part(&self, spec: &SpringPartSpec) -> Result<SpringPart, SceneError> {
        let links = spec.link_lengths.get_ref().len();
        if links < 3 {
            return Err(self.error(
                spec.link_lengths.span(),
                &format!(
                    "the spring part has {links} links; closure takes 2 degrees of freedom, so give at least 3 links (4 elastic joints) to leave it any freedom"
                ),
            ));
        }
        let joints = links + 1;
        let of = format!("the spring part has {links} links");
        let of_joints = format!("the spring part has {joints} elastic joints ({links} links + 1)");
        let spring_rates = match (&spec.spring_rates, &spec.spring_rates_n_mm_per_deg) {
            (Some(si), None) => {
                self.same_length(si, joints, "spring_rates", &of_joints)?;
                values(si)
            }
            (None, Some(cat)) => {
                self.same_length(cat, joints, "spring_rates_n_mm_per_deg", &of_joints)?;
                // N·mm/deg → N·m/rad: × 1e-3 m/mm × 180/π deg/rad.
                values(cat).iter().map(|k| k * 1e-3 * 180.0 / std::f64::consts::PI).collect()
            }
            (Some(si), Some(_)) => {
                return Err(self.error(
                    si.span(),
                    "both spring_rates (N·m/rad) and spring_rates_n_mm_per_deg are given: keep one",
                ))
            }
            (None, None) => {
                return Err(self.error(
                    spec.link_lengths.span(),
                    "the spring part has no spring rates: add spring_rates (N·m/rad) or spring_rates_n_mm_per_deg",
                ))
            }
        };
        let rest_angles = match &spec.rest_angles_deg {
            Some(r) => {
                self.same_length(r, joints, "rest_angles_deg", &of_joints)?;
                r.get_ref().iter().map(|v| v.0.to_radians()).collect()
            }
            None => vec![0.0; joints],
        };
        self.same_length(&spec.link_masses, links, "link_masses", &of)?;
        self.same_length(&spec.link_inertias, links, "link_inertias", &of)?;
        Ok(SpringPart {
            link_lengths: values(&spec.link_lengths),
            spring_rates,
            rest_angles,
            link_masses: values(&spec.link_masses),
            link_inertias: values(&spec.link_inertias),
            joint_damping: spec.joint_damping.0,
        })
    }
}

fn values(list: &Spanned<Vec<spec::Positive>>) -> Vec<f64> {
    list.get_ref().iter().map(|v| v.0).collect()
}
