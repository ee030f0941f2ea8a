//! The force gauge of the paper's probe, simulated: a gauge on a linear stage pushes a control
//! point along a direction.
//!
//! Model: the stage is a kinematic body moved along `n`; the gauge is a stiff spring of rate
//! `k_g` with a critical damper between the stage and a light tip body, which a prismatic joint
//! keeps on the stage's axis. flexloop applies the gauge force itself each step (a force-based
//! prismatic motor on that joint was measured to act with half its nominal rate here). The tip
//! is frictionless: a pin-slot joint lets the control point slide freely across `n` and turn,
//! and transmits force only along `n`. The gauge reads `F = k_g (stage − tip)·n`. The protocol
//! that pushes and fits is an experiment (`experiment::probe`).

use super::{ForceGauge, SimError, Simulation};
use flexloop_model::mechanism::{ControlPointId, Point};
use rapier2d_f64::prelude::*;

/// The simulated gauge's hardware.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaugeSpec {
    /// Gauge spring rate, N/m.
    pub stiffness: f64,
    /// Tip mass, kg.
    pub tip_mass: f64,
}

impl Default for GaugeSpec {
    /// A 20 000 N/m gauge ([`flexloop_rig::DEFAULT_GAUGE_STIFFNESS`], the bridge's default)
    /// with a 5 g tip.
    fn default() -> Self {
        GaugeSpec {
            stiffness: flexloop_rig::DEFAULT_GAUGE_STIFFNESS,
            tip_mass: 5e-3,
        }
    }
}

/// A gauge touching a control point, with where its stage started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EngagedGauge {
    /// The gauge in the world.
    pub gauge: ForceGauge,
    /// Where the stage started (the point, as it engaged), world frame, m.
    pub origin: Point,
}

/// Puts the gauge's stage and tip on control point `point` of robot `robot`, its axis along the
/// unit direction `n`.
pub(crate) fn engage_gauge(
    sim: &mut Simulation,
    spec: GaugeSpec,
    robot: usize,
    point: ControlPointId,
    n: Point,
) -> Result<EngagedGauge, SimError> {
    let r = sim.robots.get(robot).ok_or_else(|| {
        SimError::Build(format!(
            "robot {robot} does not exist (the world has {})",
            sim.robots.len()
        ))
    })?;
    let mechanism = &r.mechanism;
    let Some(cp) = mechanism.control_point(point) else {
        return Err(SimError::Build(format!(
            "control point {point} does not exist (the mechanism has P1..P{})",
            mechanism.control_points.len()
        )));
    };
    let p0 = r.control_point_world(&sim.world, point.index());
    let link = r.spring_links[cp.link];
    let link_len = mechanism.spring.link_lengths[cp.link];
    let angle = n.y.atan2(n.x);
    // Stage and tip start at the point, the stage frame's x axis along n.
    let stage = sim.world.insert_body(
        RigidBodyBuilder::kinematic_position_based()
            .translation(Vector::new(p0.x, p0.y))
            .rotation(angle),
    );
    let tip = sim.world.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(p0.x, p0.y))
            .rotation(angle)
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(Vector::ZERO, spec.tip_mass, 1e-8)),
    );
    let k_g = spec.stiffness;
    let rail = PrismaticJointBuilder::new(Vector::X)
        .contacts_enabled(false)
        .build();
    sim.world.insert_impulse_joint(stage, tip, rail);
    let gauge = ForceGauge {
        stage,
        tip,
        direction: n,
        stiffness: k_g,
        // Critically damped: c = 2 sqrt(k m).
        damping: 2.0 * (k_g * spec.tip_mass).sqrt(),
    };
    sim.gauges.push(gauge);
    // Frictionless tip: the point slides along the tip's y axis (across n) and turns freely.
    let local_point = Vector::new(cp.fraction * link_len, 0.0);
    let slot = PinSlotJointBuilder::new(Vector::Y)
        .local_anchor1(Vector::ZERO)
        .local_anchor2(local_point)
        .contacts_enabled(false)
        .build();
    sim.world.insert_impulse_joint(tip, link, slot);
    Ok(EngagedGauge { gauge, origin: p0 })
}

impl EngagedGauge {
    /// Moves the stage to `d` along the axis from its start, for the next step.
    pub fn set_stage(&self, sim: &mut Simulation, d: f64) {
        let p = self.origin + self.gauge.direction * d;
        sim.world.bodies[self.gauge.stage].set_next_kinematic_translation(Vector::new(p.x, p.y));
    }

    /// The tip's position, world frame, m.
    pub fn tip(&self, sim: &Simulation) -> Point {
        let t = sim.world.bodies[self.gauge.tip].translation();
        Point::new(t.x, t.y)
    }
}
