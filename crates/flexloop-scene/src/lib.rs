//! Scene files: TOML descriptions of a mechanism and its drives, read and validated into the
//! SI model the rest of flexloop uses. Every error names the file, line and column and says
//! what would fix it.

mod disturbance;
pub mod spec;
mod world;

pub use disturbance::Disturbance;
use flexloop_control::{PlanRequest, PlannerLimits, StiffnessTarget};
use flexloop_model::mechanism::{
    ActuatorChain, ControlPoint, DriveModel, Mechanism, Placement, Point, SpringPart,
};
use nalgebra::{Matrix2, Vector2};
use spec::{ChainSpec, SceneFile, SpringPartSpec};
use std::ops::Range;
use std::path::{Path, PathBuf};
use thiserror::Error;
use toml::Spanned;
pub use world::{
    GraspObject, GraspProtocol, GraspSpec, ObjectShape, ServoGains, Setting, SimSettings,
    SpongeSpec, STANDARD_GRAVITY,
};

/// A scene read from a file.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its `[scene] name`.
    pub name: String,
    /// Its `[scene] description`.
    pub description: String,
    /// The robot's mechanism, SI.
    pub mechanism: Mechanism,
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
    /// The scene file's whole text, as read (run logs carry it).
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

/// Why a scene could not be read.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: cannot read the scene file: {reason}; check the path")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: std::io::Error,
    },
    /// The file's contents are malformed or impossible.
    #[error("{path}:{line}:{column}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong and how to fix it.
        message: String,
    },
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

/// Parses and validates scene text; `path` is used in error messages.
pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let ctx = Context { text, path };
    let file: SceneFile = toml::from_str(text).map_err(|e| {
        let span = e.span().unwrap_or(0..0);
        ctx.error(span, &with_fix(e.message()))
    })?;
    let m = &file.mechanism;
    let half = 0.5 * m.base_width.0;
    let left = ctx.chain(&m.left_chain, Point::new(-half, 0.0), "left_chain")?;
    let right = ctx.chain(&m.right_chain, Point::new(half, 0.0), "right_chain")?;
    let spring = ctx.spring_part(&m.spring_part)?;
    let control_points = match &m.control_points {
        None => (0..spring.free_count())
            .map(|link| ControlPoint {
                link,
                fraction: 0.5,
            })
            .collect(),
        Some(list) => {
            if list.get_ref().is_empty() {
                return Err(ctx.error(
                    list.span(),
                    "the control point list is empty: give at least one [[mechanism.control_points]] or leave the key out for the midpoint of every spring link",
                ));
            }
            let mut out = Vec::new();
            for cp in list.get_ref() {
                let link = *cp.link.get_ref();
                if link == 0 || link > spring.free_count() {
                    return Err(ctx.error(
                        cp.link.span(),
                        &format!(
                            "control point on spring link {link}, but the spring part has links 1..={}: name one of them",
                            spring.free_count()
                        ),
                    ));
                }
                out.push(ControlPoint {
                    link: link - 1,
                    fraction: cp.fraction.0,
                });
            }
            out
        }
    };
    let a = &file.actuators;
    let drive = DriveModel {
        motor_rated_power: a.motor_rated_power_w.0,
        motor_rated_speed: a.motor_rated_speed_rpm.0 * std::f64::consts::TAU / 60.0,
        gear_ratio: a.gear_ratio.0,
        gear_efficiency: a.gear_efficiency.0,
        encoder_pulses_per_rev: a.encoder_pulses_per_rev.0,
        encoder_quadrature: a.encoder_quadrature.0,
        motor_rotor_inertia: a.motor_rotor_inertia_kg_m2.0,
        motor_torque_constant: a.motor_torque_constant_nm_per_a.0,
    };
    let c = &file.control;
    let tolerance = c.tolerance.0;
    let distributions = c
        .distributions
        .iter()
        .map(|d| ctx.distribution(d, control_points.len(), tolerance))
        .collect::<Result<Vec<_>, _>>()?;
    let sim = &file.simulation;
    let simulation = SimSettings {
        timestep: sim.timestep.0,
        solver_iterations: sim.substeps.0 as usize,
        pgs_iterations: sim.pgs_iterations.0 as usize,
        link_friction: sim.link_friction.0,
        contact_frequency_hz: sim.contact_frequency_hz.0,
        contact_damping_ratio: sim.contact_damping_ratio.0,
        servo: ServoGains {
            position_gain: sim.servo_position_gain.0,
            integral_gain: sim.servo_integral_gain.0,
            velocity_gain: sim.servo_velocity_gain.0,
        },
        ..SimSettings::default()
    };
    let nq = left.joint_count() + right.joint_count();
    let mut robots = Vec::new();
    for r in &file.robots {
        if r.q_deg.get_ref().len() != nq {
            return Err(ctx.error(
                r.q_deg.span(),
                &format!(
                    "robot `{}` lists {} actuator angles but the mechanism has {nq} actuated joints: give one per joint, left chain first",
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
    let mut objects = Vec::new();
    for o in &file.objects {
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
                    return Err(ctx.error(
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
    let grasp = match &file.grasp {
        Some(g) => Some(ctx.grasp(g, &distributions)?),
        None => None,
    };
    Ok(Scene {
        path: path.to_path_buf(),
        name: file.scene.name,
        description: file.scene.description,
        mechanism: Mechanism {
            left,
            right,
            spring,
            control_points,
        },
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
        simulation,
        robots,
        objects,
        grasp,
        expect: file.expect.clone(),
        control_rate: c.rate_hz.0,
        text: text.to_string(),
    })
}

/// Adds the usual fix to serde's messages.
fn with_fix(message: &str) -> String {
    let fix = if message.starts_with("unknown field") {
        "; remove or rename the key (the README's scene format lists every key)"
    } else if message.starts_with("missing field") {
        "; add the key (the README's scene format lists every key)"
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
    fn error(&self, span: Range<usize>, message: &str) -> SceneError {
        let start = span.start.min(self.text.len());
        let before = &self.text[..start];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = self.text[line_start..start].chars().count() + 1;
        let source_line = self.text[line_start..].lines().next().unwrap_or("").trim();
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

    fn grasp(
        &self,
        g: &spec::GraspSpecFile,
        distributions: &[Distribution],
    ) -> Result<GraspSpec, SceneError> {
        let dir = self.path.parent().unwrap_or(Path::new("."));
        let materials_path = dir.join(&g.materials);
        let text = std::fs::read_to_string(&materials_path).map_err(|reason| SceneError::Io {
            path: materials_path.clone(),
            reason,
        })?;
        let materials: spec::MaterialsFile = toml::from_str(&text).map_err(|e| {
            let mctx = Context {
                text: &text,
                path: &materials_path,
            };
            mctx.error(e.span().unwrap_or(0..0), &with_fix(e.message()))
        })?;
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
    ) -> Result<usize, SceneError> {
        let v = *p.get_ref();
        if v == 0 || v > count {
            return Err(self.error(
                p.span(),
                &format!("{what} P{v} does not exist: the control points are P1..P{count}"),
            ));
        }
        Ok(v - 1)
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
