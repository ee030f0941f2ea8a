//! The simulated rig: a [`Simulation`] behind the rig port. Its joints are every robot's
//! actuated joints (named `L1`.. for one robot, `lower/L1`.. for several), its clock is the
//! simulation's, a tick steps the world for one control period, and it offers the sensors a
//! simulation can have: a control-point tracker, the force gauge, a pull on the object, and
//! the world observer.

use super::probe::{engage_gauge, EngagedGauge, GaugeSpec};
use super::{contacts, SimError, Simulation};
use flexloop_model::mechanism::{ControlPointId, Point};
use flexloop_rig::{
    check_command, joints_of, Backend, Clock, ClockKind, ContactForce, ForceGauge, GaugeReading,
    JointCommand, JointInfo, JointReading, JointState, Lifecycle, LifecycleState, ObjectSnapshot,
    PointContact, PointTracker, PullActuator, RigError, RigPort, RobotSnapshot, Snapshot, Tick,
    WorldObserver,
};
use rapier2d_f64::prelude::RigidBodyHandle;

/// A simulation behind the rig port.
pub struct SimRig {
    sim: Simulation,
    names: Vec<String>,
    joints: Vec<JointInfo>,
    period: f64,
    steps_per_tick: u64,
    lifecycle: LifecycleState,
    seq: u64,
    gauge_spec: GaugeSpec,
    gauge: Option<EngagedGauge>,
    pull: Point,
    twist: f64,
}

impl SimRig {
    /// The rig of a simulation whose robots all share one mechanism, named `names`, ticking
    /// every `period` seconds, which must be a whole number (at least one) of simulation steps:
    /// otherwise the control loop would silently run at another rate than the scene's.
    pub fn new(sim: Simulation, names: &[&str], period: f64) -> Result<Self, SimError> {
        let first = sim
            .robots
            .first()
            .ok_or_else(|| SimError::Build("the world has no robot to drive; add one".into()))?;
        if names.len() != sim.robots.len() {
            return Err(SimError::Build(format!(
                "{} robot names for {} robots",
                names.len(),
                sim.robots.len()
            )));
        }
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let joints = joints_of(&first.mechanism, &first.drive, &names);
        let dt = sim.settings().timestep;
        let ratio = period / dt;
        if !(ratio.round() >= 1.0 && (ratio - ratio.round()).abs() < 1e-6 * ratio.max(1.0)) {
            return Err(SimError::Build(format!(
                "the control period {:.6} ms ([control] rate_hz = {:.1}) is not a whole number of simulation steps of {:.6} ms; set rate_hz to 1/(k × timestep) for a whole k ≥ 1, e.g. {:.1} Hz",
                1e3 * period,
                1.0 / period,
                1e3 * dt,
                1.0 / (dt * ratio.round().max(1.0))
            )));
        }
        let steps_per_tick = ratio.round() as u64;
        Ok(SimRig {
            sim,
            names,
            joints,
            period: steps_per_tick as f64 * dt,
            steps_per_tick,
            lifecycle: LifecycleState::default(),
            seq: 0,
            gauge_spec: GaugeSpec::default(),
            gauge: None,
            pull: Point::zeros(),
            twist: 0.0,
        })
    }

    /// The simulation, to read.
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// The simulation, to change (tests and tools that act on the world directly).
    pub fn simulation_mut(&mut self) -> &mut Simulation {
        &mut self.sim
    }

    /// Sets the gauge the rig will engage.
    pub fn with_gauge(mut self, spec: GaugeSpec) -> Self {
        self.gauge_spec = spec;
        self
    }

    /// Sets the gauge the rig will engage next.
    pub fn set_gauge_spec(&mut self, spec: GaugeSpec) {
        self.gauge_spec = spec;
    }

    /// The bodies the pull acts on and its share on each: a sponge's nodes, or the first object.
    fn pulled_bodies(&self) -> Vec<RigidBodyHandle> {
        match self.sim.sponges.first() {
            Some(s) => s.nodes.clone(),
            None => self.sim.objects.iter().take(1).map(|(_, h)| *h).collect(),
        }
    }

    /// The pull and the twist as forces and torques on the object's bodies: the pull shared
    /// equally, the twist a torque on a rigid object or, on a sponge (whose nodes cannot turn),
    /// forces about its centroid taken at its present shape.
    fn apply_disturbance(&mut self) {
        let bodies = self.pulled_bodies();
        let share = self.pull / bodies.len().max(1) as f64;
        self.sim.external.clear();
        self.sim.external_torques.clear();
        if self.pull != Point::zeros() {
            self.sim.external.extend(bodies.iter().map(|&h| (h, share)));
        }
        if self.twist != 0.0 {
            match self.sim.sponges.first() {
                Some(s) => {
                    let forces = s.twist_forces(&self.sim.world, self.twist);
                    self.sim.external.extend(forces);
                }
                None => self
                    .sim
                    .external_torques
                    .extend(bodies.iter().map(|&h| (h, self.twist))),
            }
        }
    }

    /// Simulation steps per control period.
    pub fn steps_per_tick(&self) -> u64 {
        self.steps_per_tick
    }

    /// One simulation step (a tick is [`steps_per_tick`](Self::steps_per_tick) of them); it
    /// fails only when the world blows up.
    pub fn step(&mut self) -> Result<(), RigError> {
        self.sim.step().map_err(|e| match e {
            SimError::Diverged { time, speed, spin } => RigError::Diverged {
                time_s: time,
                speed: speed.max(spin),
            },
            _ => RigError::Diverged {
                time_s: self.sim.time,
                speed: f64::INFINITY,
            },
        })
    }

    fn joints_per_robot(&self) -> usize {
        self.joints.len() / self.names.len().max(1)
    }
}

impl Clock for SimRig {
    fn now(&self) -> f64 {
        self.sim.time
    }
    fn clock_kind(&self) -> ClockKind {
        ClockKind::Simulation
    }
}

impl RigPort for SimRig {
    fn joints(&self) -> &[JointInfo] {
        &self.joints
    }
    fn backend(&self) -> Backend {
        Backend::Sim
    }
    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle.get()
    }
    fn configure(&mut self) -> Result<(), RigError> {
        self.lifecycle.configure()
    }
    fn activate(&mut self) -> Result<(), RigError> {
        self.lifecycle.activate()?;
        for r in &mut self.sim.robots {
            r.motors_off = false;
        }
        Ok(())
    }
    fn deactivate(&mut self) -> Result<(), RigError> {
        self.lifecycle.deactivate()
    }
    fn shutdown(&mut self) -> Result<(), RigError> {
        self.lifecycle.shutdown();
        Ok(())
    }
    fn emergency_stop(&mut self) {
        self.lifecycle.emergency_stop();
        // Zero output: the motors let go and the loop relaxes.
        for r in &mut self.sim.robots {
            r.motors_off = true;
        }
    }
    fn rearm(&mut self) -> Result<(), RigError> {
        self.lifecycle.rearm()
    }
    fn write(&mut self, cmd: &JointCommand) -> Result<(), RigError> {
        self.lifecycle.require_active("write a command")?;
        check_command(&self.joints, cmd)?;
        let per = self.joints_per_robot();
        for (r, targets) in self.sim.robots.iter_mut().zip(cmd.targets.chunks(per)) {
            for (servo, &t) in r.servos.iter_mut().zip(targets) {
                servo.target = t;
            }
        }
        Ok(())
    }
    fn read(&mut self) -> Result<JointState, RigError> {
        let mut joints = Vec::with_capacity(self.joints.len());
        for r in &self.sim.robots {
            let positions = r.encoder_angles(&self.sim.world);
            let velocities = r.actuator_velocities(&self.sim.world);
            for (i, servo) in r.servos.iter().enumerate() {
                joints.push(JointReading {
                    target: servo.target,
                    position: positions[i],
                    velocity: velocities[i],
                    effort: r.efforts[i],
                    saturated: r.saturated[i],
                    fault: None,
                });
            }
        }
        let state = JointState {
            seq: self.seq,
            host_time: self.sim.time,
            rig_time: self.sim.time,
            joints,
        };
        self.seq += 1;
        Ok(state)
    }
    fn tick(&mut self) -> Result<Tick, RigError> {
        for _ in 0..self.steps_per_tick {
            self.step()?;
        }
        Ok(Tick::Fresh)
    }
    fn period(&self) -> f64 {
        self.period
    }
    fn tracker(&mut self) -> Option<&mut dyn PointTracker> {
        Some(self)
    }
    fn gauge(&mut self) -> Option<&mut dyn ForceGauge> {
        Some(self)
    }
    fn pull(&mut self) -> Option<&mut dyn PullActuator> {
        if self.pulled_bodies().is_empty() {
            None
        } else {
            Some(self)
        }
    }
    fn observer(&self) -> Option<&dyn WorldObserver> {
        Some(self)
    }
}

impl PointTracker for SimRig {
    fn control_points(&mut self, robot: usize) -> Result<Vec<Point>, RigError> {
        let r = self
            .sim
            .robots
            .get(robot)
            .ok_or(RigError::NoSensor(flexloop_rig::SensorKind::Tracker))?;
        Ok((0..r.mechanism.control_points.len())
            .map(|k| r.control_point_world(&self.sim.world, k))
            .collect())
    }
}

impl ForceGauge for SimRig {
    fn engage(
        &mut self,
        robot: usize,
        point: ControlPointId,
        direction: Point,
    ) -> Result<f64, RigError> {
        let engaged = engage_gauge(&mut self.sim, self.gauge_spec, robot, point, direction)
            .map_err(|_| RigError::NoSensor(flexloop_rig::SensorKind::ForceGauge))?;
        self.gauge = Some(engaged);
        Ok(self.gauge_spec.stiffness)
    }
    fn set_stage(&mut self, displacement: f64) -> Result<(), RigError> {
        let g = self
            .gauge
            .ok_or(RigError::NoSensor(flexloop_rig::SensorKind::ForceGauge))?;
        g.set_stage(&mut self.sim, displacement);
        Ok(())
    }
    fn read(&mut self) -> Result<GaugeReading, RigError> {
        let g = self
            .gauge
            .ok_or(RigError::NoSensor(flexloop_rig::SensorKind::ForceGauge))?;
        Ok(GaugeReading {
            force_n: g.gauge.force(&self.sim.world),
            tip: g.tip(&self.sim),
        })
    }
}

impl PullActuator for SimRig {
    fn set_pull(&mut self, force: Point) -> Result<(), RigError> {
        self.pull = force;
        self.apply_disturbance();
        Ok(())
    }
    fn set_twist(&mut self, torque: f64) -> Result<(), RigError> {
        self.twist = torque;
        self.apply_disturbance();
        Ok(())
    }
    fn load(&mut self) -> Result<f64, RigError> {
        Ok(self.pull.norm())
    }
}

impl WorldObserver for SimRig {
    fn snapshot(&self) -> Snapshot {
        let sim = &self.sim;
        let world = &sim.world;
        let robots = sim
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let chain = |links: &[RigidBodyHandle], lengths: &[f64]| -> Vec<Point> {
                    let mut pts = Vec::new();
                    for (&h, &l) in links.iter().zip(lengths) {
                        let b = &world.bodies[h];
                        let t = b.translation();
                        let a = b.rotation().angle();
                        let p = Point::new(t.x, t.y);
                        if pts.is_empty() {
                            pts.push(p);
                        }
                        pts.push(p + l * Point::new(a.cos(), a.sin()));
                    }
                    pts
                };
                let m = &r.mechanism;
                RobotSnapshot {
                    name: self.names[i].clone(),
                    placement: r.placement,
                    left_chain: chain(&r.left_links, &m.left.link_lengths),
                    right_chain: chain(&r.right_links, &m.right.link_lengths),
                    spring_part: chain(&r.spring_links, &m.spring.link_lengths),
                    control_points: (0..m.control_points.len())
                        .map(|k| r.control_point_world(world, k))
                        .collect(),
                    targets: r.servos.iter().map(|s| s.target).collect(),
                    actuator_angles: r.actuator_angles(world),
                    elastic_angles: r.elastic_angles(world),
                    internal_force: sim.internal_force(i),
                }
            })
            .collect();
        Snapshot {
            time: sim.time,
            step: sim.steps,
            robots,
            objects: object_outlines(sim)
                .into_iter()
                .map(|(name, outlines)| ObjectSnapshot { name, outlines })
                .collect(),
            contacts: contacts::contact_forces(sim),
        }
    }
    fn steps(&self) -> u64 {
        self.sim.steps
    }
    fn object_center(&self) -> Option<Point> {
        let sim = &self.sim;
        if let Some(s) = sim.sponges.first() {
            return Some(s.centroid(&sim.world));
        }
        sim.objects.first().map(|(_, h)| {
            let t = sim.world.bodies[*h].translation();
            Point::new(t.x, t.y)
        })
    }
    fn object_angle(&self) -> Option<f64> {
        let sim = &self.sim;
        if let Some(s) = sim.sponges.first() {
            return Some(s.rotation(&sim.world));
        }
        sim.objects
            .first()
            .map(|(_, h)| sim.world.bodies[*h].rotation().angle())
    }
    fn object_extent(&self, direction: Point) -> Option<f64> {
        let sim = &self.sim;
        sim.sponges.first().map(|s| s.extent(&sim.world, direction))
    }
    fn object_rest_extent(&self) -> Option<f64> {
        self.sim.sponges.first().map(|s| s.spec.side)
    }
    fn contacts(&self) -> Vec<ContactForce> {
        contacts::contact_forces(&self.sim)
    }
    fn point_contacts(&self) -> Vec<PointContact> {
        contacts::point_contacts(&self.sim)
    }
    fn contact_force(&self, robot: usize) -> f64 {
        contacts::contact_force(&self.sim, robot, None)
    }
    fn deepest_penetration(&self) -> f64 {
        contacts::deepest_penetration(&self.sim)
    }
    fn largest_link_speed(&self) -> f64 {
        self.sim.largest_speed()
    }
}

/// Every object's outlines by name, world frame: a rigid object's collider polygons, a sponge's
/// cells (`sponge`, or `sponge0`, `sponge1`, .. if there are several).
pub fn object_outlines(sim: &Simulation) -> Vec<(String, Vec<Vec<Point>>)> {
    use rapier2d_f64::math::Vector;
    let mut out = Vec::new();
    for (name, h) in &sim.objects {
        let b = &sim.world.bodies[*h];
        let mut outlines = Vec::new();
        for &c in b.colliders() {
            let col = &sim.world.colliders[c];
            // Outline vertices in the collider's frame: a convex polygon's, or a box's corners.
            let local: Vec<Vector> = if let Some(poly) = col.shape().as_convex_polygon() {
                poly.points().to_vec()
            } else if let Some(cub) = col.shape().as_cuboid() {
                let h = cub.half_extents;
                [(-h.x, -h.y), (h.x, -h.y), (h.x, h.y), (-h.x, h.y)]
                    .iter()
                    .map(|&(x, y)| Vector::new(x, y))
                    .collect()
            } else {
                continue;
            };
            outlines.push(
                local
                    .into_iter()
                    .map(|p| {
                        let w = col.position().transform_point(p);
                        Point::new(w.x, w.y)
                    })
                    .collect(),
            );
        }
        out.push((name.clone(), outlines));
    }
    for (i, s) in sim.sponges.iter().enumerate() {
        let name = if sim.sponges.len() == 1 {
            "sponge".to_string()
        } else {
            format!("sponge{i}")
        };
        let half = 0.5 * s.spec.side / s.spec.nodes as f64;
        let cells = s
            .nodes
            .iter()
            .map(|&h| {
                let t = sim.world.bodies[h].translation();
                let c = Point::new(t.x, t.y);
                [(-half, -half), (half, -half), (half, half), (-half, half)]
                    .iter()
                    .map(|&(x, y)| c + Point::new(x, y))
                    .collect()
            })
            .collect();
        out.push((name, cells));
    }
    out
}
