//! One elastic closed-loop robot in a rapier2d world.
//!
//! The robot is one multibody rooted at its fixed ground link: ground → left chain → spring links
//! S_1..S_(Ne−1) is one branch, ground → right chain the other; every actuated and elastic joint
//! is a revolute multibody joint whose coordinate is exactly the joint angle of `docs/model.md` §1
//! (each link body has its origin at its first joint and its x axis along the link). A multibody
//! is a tree and cannot hold the loop, so the loop is closed by one impulse joint at the last
//! elastic joint `J_Ne`, between the last spring link and the right tip link, its second frame
//! turned by π so that its angle is `θENe` itself (0 when straight, far from the ±π wrap of
//! impulse-joint angles).
//!
//! Elastic joints carry the coil spring and its damper, `τ = −k(θ − θ0) − c θ̇` in N·m/rad. The
//! spring flexloop applies itself every step as equal and opposite torques on the two bodies of
//! the joint; rapier's integrator (semi-implicit Euler) then treats it symplectically. The damper
//! is implicit: the multibody's joint damping on `J_1..J_(Ne−1)` and a force-based velocity
//! motor on the closing joint at `J_Ne`. An explicit damper is stable only while
//! `c dt / I < 2`, which the refined loops' short links break (at 12 joints
//! `0.004 × 0.25 ms / 3.9e-7 kg·m² = 2.6`: the loop shook itself apart in 5 ms). Neither of
//! rapier's own options is exact here: its multibody joint spring is integrated by backward
//! Euler (`−k(q − rest) − k dt v⁺`), a numerical damping of `k dt` that would drain the energy of
//! an undamped spring part within seconds, and the force-based motor of a joint between links of
//! one multibody measures the angle error as `sin(θ/2)`, half the stiffness and not linear. The
//! explicit spring is stable while `ω dt < 2` (the prototype's fastest mode, 37.8 Hz, gives
//! `ω dt = 0.06` at 0.25 ms); a loop cut so fine that it would not be gets a stabilising
//! armature on its elastic joints ([`needs_stabilising`]).
//! The multibody's default joint damping is replaced everywhere by the scene's values (zero on
//! the actuated joints, whose servos damp them).
//!
//! Actuated joints are driven by [`super::servo::Servo`]s through force-based velocity motors
//! with the drive's torque limit; the motors' rotor inertia through the gear is the joints'
//! armature.

use super::inertia::LoopInertia;
use super::servo::{Servo, ServoSettings};
use super::SimError;
use flexloop_model::mechanism::{wrap_angle, DriveModel, Mechanism, Placement, Point};
use flexloop_model::statics::Equilibrium;
use rapier2d_f64::prelude::*;

pub use flexloop_model::mechanism::LINK_RADIUS;

/// The torque that holds a stuck joint (a seized gear), N·m.
const STUCK_TORQUE: f64 = 1e3;
/// The stiffness of a stuck joint's hold, N·m/rad.
const STUCK_STIFFNESS: f64 = 1e3;

/// A robot in the world: its bodies and joints.
#[derive(Debug, Clone)]
pub struct SimRobot {
    /// The mechanism it was built from.
    pub mechanism: Mechanism,
    /// Its drive model.
    pub drive: DriveModel,
    /// Its placement.
    pub placement: Placement,
    /// The fixed ground link.
    pub ground: RigidBodyHandle,
    /// Left chain links, from the pivot.
    pub left_links: Vec<RigidBodyHandle>,
    /// Right chain links, from the pivot.
    pub right_links: Vec<RigidBodyHandle>,
    /// Spring links S_1..S_(Ne−1).
    pub spring_links: Vec<RigidBodyHandle>,
    /// The loop-closing impulse joint at J_Ne.
    pub closing_joint: ImpulseJointHandle,
    /// Servos of the actuated joints, left chain first.
    pub servos: Vec<Servo>,
    /// Whether the actuated joints are locked rigidly (kinematic) instead of servoed.
    pub locked: bool,
    /// Whether the motors are off: the actuated joints then carry no torque.
    pub motors_off: bool,
    /// Per actuated joint: stuck at this angle (rad), held there whatever its servo asks (an
    /// injected fault: a seized gear).
    pub stuck: Vec<Option<f64>>,
    /// Per actuated joint, the drive an outside servo gives (the rig core's, in the emulator):
    /// its velocity command and torque limit take the place of this robot's own servos'.
    /// `None`: the robot's servos drive.
    pub drives: Option<Vec<flexloop_rig_core::Drive>>,
    /// Steps in which some servo asked for more than its torque limit.
    pub saturated_steps: u64,
    /// Each actuated joint's motor torque in the last step, N·m.
    pub efforts: Vec<f64>,
    /// The loop's internal force carried as an applied force pair at `J_Ne` (world frame, the
    /// force on the last spring link; the right tip link takes the opposite): the closing
    /// joint's total force of the step before, so the joint's own impulse carries only its
    /// change over one step (see [`SimRobot::apply_spring_torques`]).
    pub closing_force: Vector,
    /// Whether each actuated joint's motor was at its torque limit in the last step.
    pub saturated: Vec<bool>,
    /// Whether the elastic joints carry the stabilising armature `β dt² k` (see
    /// [`needs_stabilising`]).
    pub stabilised: bool,
    /// The multibody's tree, masses and closing-joint ends, for the energy corrections of
    /// [`SimRobot::apply_spring_torques`].
    inertia: LoopInertia,
}

fn vec(p: Point) -> Vector {
    Vector::new(p.x, p.y)
}

fn point(v: Vector) -> Point {
    Point::new(v.x, v.y)
}

/// One link body to insert: a capsule along its local x axis from its first joint.
struct LinkBody {
    start: Point,
    angle: f64,
    length: f64,
    mass: f64,
    inertia: f64,
}

impl LinkBody {
    fn insert(&self, world: &mut PhysicsWorld, friction: f64) -> RigidBodyHandle {
        let body = RigidBodyBuilder::dynamic()
            .translation(vec(self.start))
            .rotation(self.angle)
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                Vector::new(0.5 * self.length, 0.0),
                self.mass,
                self.inertia,
            ));
        let collider = ColliderBuilder::capsule_from_endpoints(
            Vector::ZERO,
            Vector::new(self.length, 0.0),
            LINK_RADIUS,
        )
        .density(0.0)
        .friction(friction);
        world.insert(body, collider).0
    }
}

/// The largest `ω dt` of the spring part's small oscillations (actuators held) at which its
/// explicit coil springs need no help.
pub const EXPLICIT_SPRING_LIMIT: f64 = 1.0;

/// The stabilising armature of an elastic joint, in units of `dt² k`.
pub const STABILISING_ARMATURE: f64 = 0.5;

/// Whether the spring part's fastest small-oscillation mode about `start` turns faster than
/// [`EXPLICIT_SPRING_LIMIT`] radians per step of `dt` (or its modes cannot be found).
///
/// The coil springs are explicit torques, stable while every mode keeps `ω dt < 2`. Cutting
/// the spring part finer raises its fastest mode as the square of the joint count (37.8 Hz at
/// the prototype's 6 joints, 1.1 kHz at 24, 4.6 kHz at 48), far past any step worth taking. Such
/// a loop's elastic joints get an armature `β dt² k` each, `β` = [`STABILISING_ARMATURE`]
/// (MuJoCo's remedy for stiff joints): with `M + β dt² K` for mass the springs' `K` can turn no
/// mode faster than `ω dt = 1/√β = √2`, inside the limit of 2, and a mode of frequency `ω` slows
/// by about `½ β (ω dt)²` of itself (0.02 % for a 24-joint loop's 12.7 Hz fundamental at 0.5 ms,
/// 0.65 % for its 52 Hz third mode). The prototype (`ω dt ≤ 0.24` up to 1 ms) gets none.
pub fn needs_stabilising(mechanism: &Mechanism, start: &Equilibrium, dt: f64) -> bool {
    match flexloop_model::statics::spring_part_modes(mechanism, start) {
        Ok(modes) => modes.last().is_some_and(|fastest| {
            2.0 * std::f64::consts::PI * fastest.frequency_hz * dt > EXPLICIT_SPRING_LIMIT
        }),
        Err(_) => true,
    }
}

impl SimRobot {
    /// Builds the robot in `world` at the shape of a solved equilibrium of `mechanism` (so that
    /// it starts at rest). Links joined by a joint do not collide (every joint disables contacts
    /// between its two bodies); all other pairs, within the robot and with other robots and
    /// objects, do.
    pub fn build(
        world: &mut PhysicsWorld,
        mechanism: &Mechanism,
        drive: &DriveModel,
        placement: Placement,
        start: &Equilibrium,
        friction: f64,
        gains: flexloop_scene::ServoGains,
    ) -> Result<SimRobot, SimError> {
        let m = mechanism;
        let ground = world.insert_body(
            RigidBodyBuilder::fixed()
                .translation(vec(placement.origin))
                .rotation(placement.angle),
        );
        let (lp, rp) = m.chain_poses(&start.q)?;
        let geo = flexloop_model::mechanism::LoopGeometry::new(&m.spring, start.tips, &start.theta);
        let spring_joints = geo.joint_positions();
        let psi = geo.link_directions().to_vec();
        let add_chain = |world: &mut PhysicsWorld,
                         chain: &flexloop_model::mechanism::ActuatorChain,
                         pose: &flexloop_model::mechanism::ChainPose|
         -> Vec<RigidBodyHandle> {
            (0..chain.joint_count())
                .map(|i| {
                    LinkBody {
                        start: placement.to_world(pose.joints[i]),
                        angle: placement.angle + pose.directions[i],
                        length: chain.link_lengths[i],
                        mass: chain.link_masses[i],
                        inertia: chain.link_inertias[i],
                    }
                    .insert(world, friction)
                })
                .collect()
        };
        let left_links = add_chain(world, &m.left, &lp);
        let right_links = add_chain(world, &m.right, &rp);
        let spring_links: Vec<RigidBodyHandle> = (0..m.spring.free_count())
            .map(|k| {
                LinkBody {
                    start: placement.to_world(spring_joints[k]),
                    angle: placement.angle + psi[k],
                    length: m.spring.link_lengths[k],
                    mass: m.spring.link_masses[k],
                    inertia: m.spring.link_inertias[k],
                }
                .insert(world, friction)
            })
            .collect();

        let revolute = |anchor1: Point| {
            RevoluteJointBuilder::new()
                .local_anchor1(vec(anchor1))
                .local_anchor2(Vector::ZERO)
                .contacts_enabled(false)
        };
        let insert = |world: &mut PhysicsWorld,
                      a: RigidBodyHandle,
                      b: RigidBodyHandle,
                      joint: RevoluteJointBuilder| {
            world
                .insert_multibody_joint(a, b, joint)
                .ok_or_else(|| SimError::Build("a multibody joint would close a loop".into()))
        };
        // Left chain and spring part.
        let mut parent = ground;
        let mut anchor = m.left.pivot;
        for (i, &link) in left_links.iter().enumerate() {
            insert(world, parent, link, revolute(anchor))?;
            parent = link;
            anchor = Point::new(m.left.link_lengths[i], 0.0);
        }
        for (k, &link) in spring_links.iter().enumerate() {
            insert(world, parent, link, revolute(anchor))?;
            parent = link;
            anchor = Point::new(m.spring.link_lengths[k], 0.0);
        }
        // Right chain.
        let mut rparent = ground;
        let mut ranchor = m.right.pivot;
        for (i, &link) in right_links.iter().enumerate() {
            insert(world, rparent, link, revolute(ranchor))?;
            rparent = link;
            ranchor = Point::new(m.right.link_lengths[i], 0.0);
        }
        // Loop closure at J_Ne (its coil spring is applied as body torques).
        let last_len = *m.spring.link_lengths.last().expect("spring links");
        let tip_len = *m.right.link_lengths.last().expect("right links");
        // Its damper is the joint's velocity motor (force based: a torque −c θ̇ENe), which
        // rapier's solver treats implicitly, like the multibody's damping of the other
        // elastic joints.
        // An undamped loop gets no motor: with a zero gain the motor still damped the undamped
        // loop's oscillation (−4.7 % of its energy in 10 s, measured).
        let mut closing = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::translation(last_len, 0.0))
            .local_frame2(Pose::new(Vector::new(tip_len, 0.0), std::f64::consts::PI))
            .contacts_enabled(false);
        if m.spring.joint_damping > 0.0 {
            closing = closing
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_velocity(JointAxis::AngX, 0.0, m.spring.joint_damping);
        }
        let closing = closing.build();
        let closing_joint = world.insert_impulse_joint(
            *spring_links.last().expect("spring links"),
            *right_links.last().expect("right links"),
            closing,
        );

        let settings = ServoSettings::for_drive(drive, gains);
        // Each servo starts holding the torque the start shape needs.
        let holding = flexloop_model::statics::actuator_torques(m, start)?;
        let servos = start
            .q
            .iter()
            .zip(&holding)
            .map(|(&q, &t)| {
                let mut s = Servo::new(settings, q);
                s.preload(t);
                s
            })
            .collect();
        let mut robot = SimRobot {
            mechanism: m.clone(),
            drive: *drive,
            placement,
            ground,
            left_links,
            right_links,
            spring_links,
            closing_joint,
            servos,
            locked: false,
            motors_off: false,
            stuck: vec![None; m.actuated_joint_count()],
            drives: None,
            saturated_steps: 0,
            efforts: vec![0.0; m.actuated_joint_count()],
            saturated: vec![false; m.actuated_joint_count()],
            // The start shape's internal force: −λ acts on the spring part.
            closing_force: vec(-placement.rotate_to_world(start.internal_force)),
            stabilised: false,
            inertia: LoopInertia::default(),
        };
        robot.settle_layout(world, start)?;
        Ok(robot)
    }

    /// Finishes the multibody once its fixed root has become 0-DoF: joint coordinates set to the
    /// start shape, springs, damping and armature set on every degree of freedom.
    fn settle_layout(
        &mut self,
        world: &mut PhysicsWorld,
        start: &Equilibrium,
    ) -> Result<(), SimError> {
        let dt = world.integration_parameters.dt;
        world.integration_parameters.dt = 0.0;
        world.step();
        world.integration_parameters.dt = dt;
        let armature = self.drive.reflected_rotor_inertia();
        // (link, start angle, elastic?, damping, armature)
        let mut coords: Vec<(RigidBodyHandle, f64, bool, f64, f64)> = Vec::new();
        for (i, &h) in self.left_links.iter().enumerate() {
            coords.push((h, start.q[i], false, 0.0, armature));
        }
        let nl = self.left_links.len();
        for (i, &h) in self.right_links.iter().enumerate() {
            coords.push((h, start.q[nl + i], false, 0.0, armature));
        }
        let damping = self.mechanism.spring.joint_damping;
        self.stabilised = needs_stabilising(&self.mechanism, start, dt);
        for (k, &h) in self.spring_links.iter().enumerate() {
            let stabilising = if self.stabilised {
                STABILISING_ARMATURE * dt * dt * self.mechanism.spring.spring_rates[k]
            } else {
                0.0
            };
            coords.push((h, start.theta[k], true, damping, stabilising));
        }
        let (mb_index, _) = {
            let link = world
                .multibody_joints
                .rigid_body_link(self.ground)
                .ok_or_else(|| SimError::Build("the ground is not in a multibody".into()))?;
            (link.multibody, link.id)
        };
        let mb = world
            .multibody_joints
            .get_multibody_mut(mb_index)
            .ok_or_else(|| SimError::Build("multibody missing".into()))?;
        let mut disp = vec![0.0; mb.ndofs()];
        let mut links = Vec::new();
        for (h, angle, elastic, damping, arm) in coords {
            let id = mb
                .links()
                .position(|l| l.rigid_body_handle() == h)
                .ok_or_else(|| SimError::Build("link missing from the multibody".into()))?;
            let link = mb.link(id).expect("link id");
            let dof = link.assembly_id();
            disp[dof] = angle - link.joint().coords()[2];
            links.push((id, dof, elastic, damping, arm));
        }
        mb.apply_displacements(&disp);
        for (id, dof, elastic, damping, arm) in links {
            mb.damping_mut()[dof] = damping;
            mb.armature_mut()[dof] = arm;
            let link = mb.link_mut(id).expect("link id");
            if !elastic {
                link.joint
                    .data
                    .set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                link.joint
                    .data
                    .set_motor_max_force(JointAxis::AngX, self.servos[0].settings.torque_limit);
                link.joint.data.set_motor_velocity(
                    JointAxis::AngX,
                    0.0,
                    self.servos[0].settings.velocity_gain,
                );
            }
        }
        mb.forward_kinematics(&world.bodies, false);
        mb.update_rigid_bodies(&mut world.bodies, false);
        let last = *self.spring_links.last().expect("spring links");
        let tip = *self.right_links.last().expect("right links");
        self.inertia = LoopInertia::new(mb, &world.bodies, last, tip).ok_or_else(|| {
            SimError::Build("the closing joint's links are not in the multibody".into())
        })?;
        for h in self.all_links() {
            if let Some(b) = world.bodies.get_mut(h) {
                b.set_linvel(Vector::ZERO, true);
                b.set_angvel(0.0, true);
            }
        }
        Ok(())
    }

    /// Every link body of the robot.
    pub fn all_links(&self) -> Vec<RigidBodyHandle> {
        self.left_links
            .iter()
            .chain(&self.spring_links)
            .chain(&self.right_links)
            .copied()
            .collect()
    }

    /// The pairs of links not joined to each other but separated along the loop (left chain,
    /// spring part, right chain from its tip) by less than `arc` of the links between them, m.
    pub fn close_link_pairs(&self, arc: f64) -> Vec<(RigidBodyHandle, RigidBodyHandle)> {
        let m = &self.mechanism;
        let around: Vec<(RigidBodyHandle, f64)> = self
            .left_links
            .iter()
            .copied()
            .zip(m.left.link_lengths.iter().copied())
            .chain(
                self.spring_links
                    .iter()
                    .copied()
                    .zip(m.spring.link_lengths.iter().copied()),
            )
            .chain(
                self.right_links
                    .iter()
                    .copied()
                    .zip(m.right.link_lengths.iter().copied())
                    .rev(),
            )
            .collect();
        let mut pairs = Vec::new();
        for i in 0..around.len() {
            let mut between = 0.0;
            for j in i + 2..around.len() {
                between += around[j - 1].1;
                if between >= arc {
                    break;
                }
                pairs.push((around[i].0, around[j].0));
            }
        }
        pairs
    }

    /// The actuated links in `q` order.
    pub fn actuated_links(&self) -> Vec<RigidBodyHandle> {
        self.left_links
            .iter()
            .chain(&self.right_links)
            .copied()
            .collect()
    }

    fn with_link<T>(
        world: &PhysicsWorld,
        h: RigidBodyHandle,
        f: impl FnOnce(&Multibody, &MultibodyLink) -> T,
    ) -> Option<T> {
        let link = world.multibody_joints.rigid_body_link(h)?;
        let mb = world.multibody_joints.get_multibody(link.multibody)?;
        Some(f(mb, mb.link(link.id)?))
    }

    /// True actuated joint angles (multibody coordinates), rad.
    pub fn actuator_angles(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.actuated_links()
            .iter()
            .map(|&h| Self::with_link(world, h, |_, l| l.joint().coords()[2]).unwrap_or(f64::NAN))
            .collect()
    }

    /// Actuated joint velocities, rad/s.
    pub fn actuator_velocities(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.actuated_links()
            .iter()
            .map(|&h| {
                Self::with_link(world, h, |mb, l| mb.joint_velocity(l)[0]).unwrap_or(f64::NAN)
            })
            .collect()
    }

    /// Encoder readings of the actuated joints (quantised), rad.
    pub fn encoder_angles(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.actuator_angles(world)
            .into_iter()
            .map(|a| self.drive.quantise(a))
            .collect()
    }

    fn body_angle(world: &PhysicsWorld, h: RigidBodyHandle) -> f64 {
        world
            .bodies
            .get(h)
            .map_or(f64::NAN, |b| b.rotation().angle())
    }

    /// All elastic joint angles `θE1..θENe`, rad: the multibody coordinates of `J_1..J_(Ne−1)`
    /// and, for the closing joint, `wrap(ρ_Nr + π − ψ_(Ne−1))` from the body orientations.
    pub fn elastic_angles(&self, world: &PhysicsWorld) -> Vec<f64> {
        let mut out: Vec<f64> = self
            .spring_links
            .iter()
            .map(|&h| Self::with_link(world, h, |_, l| l.joint().coords()[2]).unwrap_or(f64::NAN))
            .collect();
        let rho = Self::body_angle(world, *self.right_links.last().unwrap());
        let psi = Self::body_angle(world, *self.spring_links.last().unwrap());
        out.push(wrap_angle(rho + std::f64::consts::PI - psi));
        out
    }

    /// The internal force the loop carried at `J_Ne` in the last step, in the robot's own frame
    /// (the analytic model's), N: the counterpart of [`Equilibrium::internal_force`] `λ`, so
    /// `−λ` is the force the right chain's tip exerts on the spring part. It is
    /// [`SimRobot::closing_force`] once the step's joint impulse has been absorbed into it. One
    /// step's reading dithers with the servos' encoder-count limit cycle (up to 0.7 % at the
    /// prototype's resolution); its mean over tens of milliseconds is the static force.
    pub fn internal_force(&self) -> Point {
        // Force on the spring part is −λ; λ is expressed in the robot's frame.
        -self.placement.rotate_to_local(point(self.closing_force))
    }

    /// The force the closing joint's own impulse put on the last spring link in the last
    /// step, world frame, N. Rapier stores the joint's last impulse in the basis of its first
    /// frame (the last spring link's), from the last solver substep; divided by that substep's
    /// length it is a force.
    fn closing_impulse_force(&self, world: &PhysicsWorld, substep: f64) -> Vector {
        let Some(joint) = world.impulse_joints.get(self.closing_joint) else {
            return Vector::new(f64::NAN, f64::NAN);
        };
        let psi = Self::body_angle(world, *self.spring_links.last().unwrap());
        let (s, c) = psi.sin_cos();
        let local = Vector::new(joint.impulses[0], joint.impulses[1]) / substep;
        Vector::new(c * local.x - s * local.y, s * local.x + c * local.y)
    }

    /// Whether the step is corrected to the momentum form (the multibody's momentum `M v`
    /// stepped instead of its velocity, see `inertia.rs`). Off by default: measured, it moves
    /// the undamped loop's energy further than the velocity form (docs/results/sim-dynamics.md).
    pub fn set_momentum_form(&mut self, on: bool) {
        self.inertia.momentum_form = on;
    }

    /// After a step: the momentum form's `M(qₙ₊₁)⁻¹ M(qₙ)` velocity map (when on), then the
    /// closing joint's force of that step becomes the applied force pair of the next (see
    /// [`SimRobot::apply_spring_torques`]).
    pub(crate) fn absorb_closing_force(&mut self, world: &mut PhysicsWorld, substep: f64) {
        if let Some(link) = world.multibody_joints.rigid_body_link(self.ground).copied() {
            if let Some(mb) = world.multibody_joints.get_multibody_mut(link.multibody) {
                self.inertia.carry_momentum(mb, &mut world.bodies);
            }
        }
        let residual = self.closing_impulse_force(world, substep);
        if residual.x.is_finite() && residual.y.is_finite() {
            self.closing_force += residual;
        }
    }

    /// The analytic model of this robot at its servo targets: the equilibrium (from scratch) and
    /// every control point's position and stiffness there, in the robot's frame. What the
    /// simulated robot should settle to when nothing touches it.
    pub fn model_at_targets(
        &self,
    ) -> Result<
        (Equilibrium, Vec<flexloop_model::statics::PointStiffness>),
        flexloop_model::statics::StaticsError,
    > {
        use flexloop_model::statics::{
            control_point_stiffness, solve, SolveOptions, Start, StiffnessMethod,
        };
        let q: Vec<f64> = self.servos.iter().map(|s| s.target).collect();
        let eq = solve(
            &self.mechanism,
            &q,
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )?;
        let points = control_point_stiffness(&self.mechanism, &eq, StiffnessMethod::Exact)?;
        Ok((eq, points))
    }

    /// World position of a control point (0-based), m.
    pub fn control_point_world(&self, world: &PhysicsWorld, index: usize) -> Point {
        let cp = self.mechanism.control_points[index];
        let h = self.spring_links[cp.link];
        let len = self.mechanism.spring.link_lengths[cp.link];
        world
            .bodies
            .get(h)
            .map_or(Point::new(f64::NAN, f64::NAN), |b| {
                point(
                    b.position()
                        .transform_point(Vector::new(cp.fraction * len, 0.0)),
                )
            })
    }

    /// Kinetic energy of the robot's links, J.
    pub fn kinetic_energy(&self, world: &PhysicsWorld) -> f64 {
        self.all_links()
            .iter()
            .filter_map(|&h| world.bodies.get(h))
            .map(|b| b.kinetic_energy())
            .sum()
    }

    /// Spring energy `Σ ½ k (θE − θ0)²`, J.
    pub fn spring_energy(&self, world: &PhysicsWorld) -> f64 {
        let s = &self.mechanism.spring;
        self.elastic_angles(world)
            .iter()
            .zip(&s.spring_rates)
            .zip(&s.rest_angles)
            .map(|((t, k), r)| 0.5 * k * (t - r) * (t - r))
            .sum()
    }

    /// The bodies on either side of every elastic joint `J_1..J_Ne`, as (parent, child).
    fn elastic_joint_bodies(&self) -> Vec<(RigidBodyHandle, RigidBodyHandle)> {
        let mut pairs = vec![(*self.left_links.last().unwrap(), self.spring_links[0])];
        pairs.extend(self.spring_links.windows(2).map(|w| (w[0], w[1])));
        pairs.push((
            *self.spring_links.last().unwrap(),
            *self.right_links.last().unwrap(),
        ));
        pairs
    }

    /// Applies the coil springs of the elastic joints as body torques for the next step,
    /// `τ = −k(θ − θ0)`, `+τ` on the child body and `−τ` on the parent (their dampers are
    /// implicit, set up when the robot is built), and the loop's internal force as the force
    /// pair [`SimRobot::closing_force`] at `J_Ne`.
    ///
    /// The pair is what keeps the undamped spring part's energy: rapier divides applied forces
    /// by the multibody's mass matrix augmented with `dt ×` its linearised Coriolis terms, but
    /// a joint impulse by the plain mass matrix. The spring torques that the internal force
    /// balances would otherwise leave a residual linear in the velocities and proportional to
    /// `dt λ`, which pumps energy into the lowest mode. Applied as a force, the internal force
    /// takes the spring torques' path, and the closing joint corrects only its change over
    /// one step.
    pub fn apply_spring_torques(&mut self, world: &mut PhysicsWorld) {
        let last = *self.spring_links.last().unwrap();
        let tip = *self.right_links.last().unwrap();
        let len = *self
            .mechanism
            .spring
            .link_lengths
            .last()
            .expect("spring links");
        let at = world.bodies[last]
            .position()
            .transform_point(Vector::new(len, 0.0));
        let angles = self.elastic_angles(world);
        let s = &self.mechanism.spring;
        let pairs = self.elastic_joint_bodies();
        for h in self.all_links() {
            if let Some(b) = world.bodies.get_mut(h) {
                b.reset_torques(false);
                b.reset_forces(false);
            }
        }
        for (i, (parent, child)) in pairs.into_iter().enumerate() {
            let tau = -s.spring_rates[i] * (angles[i] - s.rest_angles[i]);
            world.bodies[child].add_torque(tau, false);
            world.bodies[parent].add_torque(-tau, false);
        }
        if let Some(link) = world.multibody_joints.rigid_body_link(self.ground).copied() {
            if let Some(mb) = world.multibody_joints.get_multibody_mut(link.multibody) {
                let dt = world.integration_parameters.dt;
                self.inertia.correct(mb, &mut world.bodies, at, dt);
            }
        }
        let f = self.closing_force;
        for (h, force) in [(last, f), (tip, -f)] {
            let b = &mut world.bodies[h];
            // The moment arm from the body's centre of mass, taken from its pose: rapier's
            // cached world centre of mass is stale until the first step after the layout.
            let com = b.position().transform_point(b.local_center_of_mass());
            b.add_force(force, false);
            b.add_torque((at - com).perp_dot(force), false);
        }
    }

    /// Runs the servos for one step: velocity commands from encoder readings. A locked robot's
    /// joints hold rigidly (kinematic; set it before the first step only); with its motors off
    /// they carry no torque at all; a stuck joint holds still whatever its servo asks, its servo
    /// pushing in vain. Each motor's torque limit is its servo's.
    pub fn update_servos(&mut self, world: &mut PhysicsWorld, dt: f64) {
        let readings = self.encoder_angles(world);
        let velocities = self.actuator_velocities(world);
        let (locked, off) = (self.locked, self.motors_off);
        let driven: Vec<bool> = (0..readings.len()).map(|_| !locked && !off).collect();
        let commands: Vec<f64> = match &self.drives {
            Some(drives) => (0..readings.len())
                .map(|i| match (driven[i], drives.get(i)) {
                    (true, Some(d)) => d.velocity,
                    _ => 0.0,
                })
                .collect(),
            None => self
                .servos
                .iter_mut()
                .zip(&readings)
                .zip(&driven)
                .map(|((s, &r), &d)| if d { s.velocity_command(r, dt) } else { 0.0 })
                .collect(),
        };
        let limits: Vec<f64> = (0..readings.len())
            .map(|i| match self.drives.as_ref().and_then(|d| d.get(i)) {
                Some(d) => d.torque_limit,
                None => self.servos[i].settings.torque_limit,
            })
            .collect();
        let gain = self
            .servos
            .first()
            .map_or(0.0, |s| s.settings.velocity_gain);
        for (i, (c, v)) in commands.iter().zip(&velocities).enumerate() {
            let limit = limits[i];
            let torque = gain * (c - v);
            self.saturated[i] = driven[i] && torque.abs() >= limit;
            self.efforts[i] = if driven[i] {
                torque.clamp(-limit, limit)
            } else {
                0.0
            };
        }
        if self.saturated.iter().any(|&s| s) {
            self.saturated_steps += 1;
        }
        for (i, (h, v)) in self.actuated_links().into_iter().zip(commands).enumerate() {
            // A stuck joint is a seized gear: a stiff position hold with any torque it needs.
            // (Making one joint of a multibody kinematic mid-run is not supported by rapier.)
            let kinematic = locked;
            let stuck = self.stuck[i];
            let limit = limits[i];
            if let Some(link) = world.multibody_joints.rigid_body_link(h).copied() {
                if let Some(mb) = world.multibody_joints.get_multibody_mut(link.multibody) {
                    let dof = mb.link(link.id).map(|l| l.assembly_id());
                    if let Some(l) = mb.link_mut(link.id) {
                        // A kinematic joint keeps its (zero) velocity; it must carry no motor.
                        l.joint.kinematic = kinematic;
                        let data = &mut l.joint.data;
                        if let (Some(angle), false) = (stuck, kinematic) {
                            data.set_motor_max_force(JointAxis::AngX, STUCK_TORQUE);
                            data.set_motor(JointAxis::AngX, angle, 0.0, STUCK_STIFFNESS, gain);
                        } else if kinematic || off {
                            data.motor_axes.remove(JointAxesMask::ANG_X);
                        } else {
                            data.set_motor_max_force(JointAxis::AngX, limit);
                            data.set_motor_velocity(JointAxis::AngX, v, gain);
                        }
                    }
                    if let (true, Some(dof)) = (kinematic, dof) {
                        mb.generalized_velocity_mut()[dof] = 0.0;
                    }
                }
            }
        }
    }
}
