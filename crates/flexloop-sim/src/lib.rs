//! The rapier2d simulation of elastic closed-loop robots: robots as multibodies with torsional
//! spring joints and a loop-closing joint, position servos with the prototype's limits, and the
//! force-gauge probe. SI units; the plane of the table is the simulation plane (gravity acts
//! into the table, so it is zero here).
//!
//! flexloop uses `rapier2d-f64` (rapier 0.36.1 in double precision): the static agreement with
//! the analytic model is judged at 1e-4 rad and the probe at 1 %, where single precision's
//! 1e-7 relative error on 0.2 m lever arms and stiff servo loops would eat into the margin.

mod contacts;
pub mod emulator;
pub mod grasp;
mod inertia;
pub mod instruments;
mod object;
mod probe;
mod rig;
mod robot;
mod self_contact;
mod servo;
mod speed;
mod sponge;

pub use contacts::{contact_forces, ContactForce};
pub use grasp::{build_grasp_world, grasp_placements, GRASP_ROBOTS};
pub use object::{collider as object_collider, insert_object, ObjectShape};
pub use probe::GaugeSpec;
pub use rig::SimRig;
pub use robot::{
    needs_stabilising, SimRobot, EXPLICIT_SPRING_LIMIT, LINK_RADIUS, STABILISING_ARMATURE,
};
pub use self_contact::{SelfContactFilter, SELF_CONTACT_ARC};
pub use servo::{Servo, ServoSettings};
pub use speed::{measure_speed, SpeedReport};
pub use sponge::{rapier_soft_block, Sponge, SpongeSpec, SPONGE_GROUP};

pub use flexloop_model::mechanism::Placement;
use flexloop_model::mechanism::{DriveModel, Mechanism, MechanismError};
use flexloop_model::statics::{self, SolveOptions, Start, StaticsError};
pub use flexloop_scene::SimSettings;
use rapier2d_f64::prelude::*;
use thiserror::Error;

/// Why a simulation could not be built or run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// Bad actuator angles.
    #[error(transparent)]
    Mechanism(#[from] MechanismError),
    /// The start shape could not be solved.
    #[error(transparent)]
    Statics(#[from] StaticsError),
    /// The world could not be assembled.
    #[error("cannot build the simulation: {0}")]
    Build(String),
    /// The state became non-finite or a body moved impossibly fast.
    #[error("the simulation blew up at t = {time:.4} s: a body moves at {speed:.1} m/s, {spin:.0} rad/s (infinite: not finite); try a smaller timestep")]
    Diverged {
        /// Simulation time, s.
        time: f64,
        /// The body's linear speed, m/s (infinite when not finite).
        speed: f64,
        /// The body's angular speed, rad/s (infinite when not finite).
        spin: f64,
    },
    /// The robot did not come to rest in time.
    #[error("the robot did not settle within {time:.2} s (largest joint speed {speed:.3e} rad/s)")]
    NotSettled {
        /// Time waited, s.
        time: f64,
        /// Largest joint speed at the end, rad/s.
        speed: f64,
    },
}

/// A rapier world with robots in it.
pub struct Simulation {
    /// The rapier world.
    pub world: PhysicsWorld,
    /// The robots.
    pub robots: Vec<SimRobot>,
    /// Simulated time, s.
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Force gauges pressing on the robots.
    pub gauges: Vec<ForceGauge>,
    /// Free objects, with their names.
    pub objects: Vec<(String, RigidBodyHandle)>,
    /// Deformable sponges.
    pub sponges: Vec<Sponge>,
    /// Bodies sliding on the table, with their Coulomb friction force `μ m g`, N.
    pub table_friction: Vec<(RigidBodyHandle, f64)>,
    /// External forces for the next step (body, force N), e.g. a pull.
    pub external: Vec<(RigidBodyHandle, flexloop_model::mechanism::Point)>,
    /// External torques for the next step (body, torque N·m), e.g. a twist.
    pub external_torques: Vec<(RigidBodyHandle, f64)>,
    /// The robots' link pairs kept from touching themselves (see [`SelfContactFilter`]).
    pub self_contact: SelfContactFilter,
    settings: SimSettings,
}

/// Linear speed beyond which a step counts as blowing up, m/s.
pub const MAX_SPEED: f64 = 20.0;
/// Angular speed beyond which a step counts as blowing up, rad/s.
pub const MAX_SPIN: f64 = 2000.0;

/// Below this sliding speed the table's Coulomb friction is regularised to a viscous law, m/s.
pub const TABLE_STICTION_SPEED: f64 = 1e-3;

/// A gauge spring between a stage body and a tip body along a direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceGauge {
    /// The stage (kinematic).
    pub stage: RigidBodyHandle,
    /// The tip.
    pub tip: RigidBodyHandle,
    /// Unit direction of the gauge axis (world).
    pub direction: flexloop_model::mechanism::Point,
    /// Spring rate, N/m.
    pub stiffness: f64,
    /// Damping, N·s/m.
    pub damping: f64,
}

impl ForceGauge {
    /// The gauge force on the tip along its direction, N (positive when the stage pushes).
    pub fn force(&self, world: &PhysicsWorld) -> f64 {
        let s = world.bodies[self.stage].translation();
        let t = world.bodies[self.tip].translation();
        let n = self.direction;
        self.stiffness * ((s.x - t.x) * n.x + (s.y - t.y) * n.y)
    }

    fn apply(&self, world: &mut PhysicsWorld) {
        let n = self.direction;
        let vs = world.bodies[self.stage].linvel();
        let vt = world.bodies[self.tip].linvel();
        let rate = (vt.x - vs.x) * n.x + (vt.y - vs.y) * n.y;
        let f = self.force(world) - self.damping * rate;
        let tip = &mut world.bodies[self.tip];
        tip.reset_forces(false);
        tip.add_force(Vector::new(f * n.x, f * n.y), false);
    }
}

impl Simulation {
    /// An empty world without gravity in the plane.
    pub fn new(settings: SimSettings) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = settings.timestep;
        world.integration_parameters.length_unit = settings.length_unit;
        if let Some(d) = settings.contact_recycle_distance {
            world
                .integration_parameters
                .normalized_contact_recycle_distance = d / settings.length_unit;
        }
        world.integration_parameters.num_solver_iterations = settings.solver_iterations;
        world.integration_parameters.num_internal_pgs_iterations = settings.pgs_iterations;
        world
            .integration_parameters
            .contact_softness
            .natural_frequency = settings.contact_frequency_hz;
        world.integration_parameters.contact_softness.damping_ratio =
            settings.contact_damping_ratio;
        Simulation {
            world,
            robots: Vec::new(),
            time: 0.0,
            steps: 0,
            gauges: Vec::new(),
            objects: Vec::new(),
            sponges: Vec::new(),
            table_friction: Vec::new(),
            external: Vec::new(),
            external_torques: Vec::new(),
            self_contact: SelfContactFilter::default(),
            settings,
        }
    }

    /// The world of a scene: its `[simulation]` settings, every `[[robots]]` entry holding its
    /// actuator angles, every `[[objects]]` entry.
    pub fn from_scene(scene: &flexloop_scene::Scene) -> Result<Self, SimError> {
        if scene.robots.is_empty() {
            return Err(SimError::Build(format!(
                "{}: the scene has no [[robots]] to simulate; add one with name, origin, angle_deg and q_deg",
                scene.path.display()
            )));
        }
        let mut sim = Simulation::new(scene.simulation);
        for r in &scene.robots {
            sim.add_robot(&scene.mechanism, &scene.drive, r.placement, &r.q)
                .map_err(|e| SimError::Build(format!("robot `{}`: {e}", r.name)))?;
        }
        for o in &scene.objects {
            let h = insert_object(
                &mut sim.world,
                &o.shape,
                o.position,
                o.angle,
                o.mass,
                o.friction,
            )?;
            sim.objects.push((o.name.clone(), h));
        }
        Ok(sim)
    }

    /// The settings the world was made with.
    pub fn settings(&self) -> SimSettings {
        self.settings
    }

    /// The internal force robot `robot`'s loop carries, read off its closing joint in the last
    /// step, in the robot's frame, N (see [`SimRobot::internal_force`]).
    pub fn internal_force(&self, robot: usize) -> flexloop_model::mechanism::Point {
        self.robots[robot].internal_force()
    }

    /// The length of one solver substep, s: joint and contact impulses are per substep.
    pub fn substep(&self) -> f64 {
        self.settings.timestep / self.settings.solver_iterations.max(1) as f64
    }

    /// Adds a robot holding actuator angles `q`, starting at rest in its analytic equilibrium
    /// (the arch bulging away from its ground link). Returns its index.
    pub fn add_robot(
        &mut self,
        mechanism: &Mechanism,
        drive: &DriveModel,
        placement: Placement,
        q: &[f64],
    ) -> Result<usize, SimError> {
        mechanism.check_joint_limits(q)?;
        let eq = statics::solve(mechanism, q, Start::Scratch, &[], &SolveOptions::default())?;
        self.add_robot_at(mechanism, drive, placement, &eq)
    }

    /// Adds a robot at rest in the shape of a given equilibrium (which may carry loads: without
    /// them the spring part is then out of balance and starts to move). Returns its index.
    pub fn add_robot_at(
        &mut self,
        mechanism: &Mechanism,
        drive: &DriveModel,
        placement: Placement,
        shape: &statics::Equilibrium,
    ) -> Result<usize, SimError> {
        mechanism.check_joint_limits(&shape.q)?;
        let robot = SimRobot::build(
            &mut self.world,
            mechanism,
            drive,
            placement,
            shape,
            self.settings.link_friction,
            self.settings.servo,
        )?;
        self.self_contact.add_robot(&mut self.world, &robot);
        self.robots.push(robot);
        Ok(self.robots.len() - 1)
    }

    /// One time step: servos, then rapier. Fails if any body's state is no longer finite.
    pub fn step(&mut self) -> Result<(), SimError> {
        let dt = self.settings.timestep;
        for r in &mut self.robots {
            r.update_servos(&mut self.world, dt);
            r.apply_spring_torques(&mut self.world);
        }
        for g in &self.gauges {
            g.apply(&mut self.world);
        }
        self.apply_object_forces();
        if self.self_contact.is_empty() {
            self.world.step();
        } else {
            self.world.step_with_events(&self.self_contact, &());
        }
        let substep = self.substep();
        for r in &mut self.robots {
            r.absorb_closing_force(&mut self.world, substep);
        }
        self.time += dt;
        self.steps += 1;
        for (_, b) in self.world.bodies.iter() {
            let t = b.translation();
            let finite = |v: f64| if v.is_finite() { v } else { f64::INFINITY };
            if !(t.x.is_finite() && t.y.is_finite() && b.angvel().is_finite()) {
                return Err(SimError::Diverged {
                    time: self.time,
                    speed: finite(b.linvel().length()),
                    spin: finite(b.angvel().abs()),
                });
            }
            // Nothing in these scenes moves at 20 m/s or spins at 2000 rad/s (the servos are
            // limited to 9 rad/s): such speeds mean the integration is blowing up.
            let (v, w) = (b.linvel().length(), b.angvel().abs());
            if v > MAX_SPEED || w > MAX_SPIN {
                return Err(SimError::Diverged {
                    time: self.time,
                    speed: v,
                    spin: w,
                });
            }
        }
        Ok(())
    }

    /// Sponge lattice forces, table friction and external forces for the next step.
    fn apply_object_forces(&mut self) {
        for s in &self.sponges {
            for &h in &s.nodes {
                self.world.bodies[h].reset_forces(false);
            }
        }
        for (_, h) in &self.objects {
            self.world.bodies[*h].reset_forces(false);
            self.world.bodies[*h].reset_torques(false);
        }
        for s in &self.sponges {
            s.apply_forces(&mut self.world);
        }
        for &(h, f) in &self.table_friction {
            let b = &mut self.world.bodies[h];
            let v = b.linvel();
            let speed = v.length();
            // Coulomb friction against the motion, regularised below the stiction speed.
            let force = -v * (f / speed.max(TABLE_STICTION_SPEED));
            b.add_force(force, false);
        }
        for &(h, f) in &self.external {
            self.world.bodies[h].add_force(Vector::new(f.x, f.y), false);
        }
        for &(h, t) in &self.external_torques {
            self.world.bodies[h].add_torque(t, false);
        }
    }

    /// Steps for `duration` seconds.
    pub fn run_for(&mut self, duration: f64) -> Result<(), SimError> {
        let n = (duration / self.settings.timestep).round() as u64;
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Largest joint speed of all robots' links (body angular speeds), rad/s.
    pub fn largest_speed(&self) -> f64 {
        self.robots
            .iter()
            .flat_map(|r| r.all_links())
            .filter_map(|h| self.world.bodies.get(h))
            .map(|b| b.angvel().abs())
            .fold(0.0, f64::max)
    }

    /// Steps until every link turns slower than `speed` rad/s for 50 consecutive steps, at most
    /// `max_time` seconds.
    pub fn settle(&mut self, speed: f64, max_time: f64) -> Result<(), SimError> {
        let start = self.time;
        let mut calm = 0;
        while self.time - start < max_time {
            self.step()?;
            if self.largest_speed() < speed {
                calm += 1;
                if calm >= 50 {
                    return Ok(());
                }
            } else {
                calm = 0;
            }
        }
        Err(SimError::NotSettled {
            time: max_time,
            speed: self.largest_speed(),
        })
    }
}
