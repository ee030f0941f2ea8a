//! A joint's position servo, as on the prototype (`docs/model.md`, §7): a PI position loop on
//! the encoder reading commands a joint velocity within the speed limit, and a velocity loop
//! turns the velocity error into a joint torque within the current (torque) limit; the
//! saturation flag is set while the velocity loop asks for the limit or more.

/// Gains and limits of one joint's servo, SI units at the joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoSettings {
    /// Proportional gain of the position loop, 1/s.
    pub position_gain: f64,
    /// Integral gain of the position loop, 1/s².
    pub integral_gain: f64,
    /// Velocity-loop gain (joint torque per unit velocity error), N·m·s/rad.
    pub velocity_gain: f64,
    /// Joint torque limit (the motor's current limit through the gear), N·m.
    pub torque_limit: f64,
    /// Joint speed limit, rad/s.
    pub speed_limit: f64,
}

impl ServoSettings {
    /// Whether every gain and limit is finite and positive (the integral gain may be zero).
    pub fn is_valid(&self) -> bool {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        pos(self.position_gain)
            && self.integral_gain.is_finite()
            && self.integral_gain >= 0.0
            && pos(self.velocity_gain)
            && pos(self.torque_limit)
            && pos(self.speed_limit)
    }
}

/// The position loop's state: its integrator, rad·s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PositionLoop {
    integral: f64,
}

impl PositionLoop {
    /// Starts the integrator at the state that holds `torque` (N·m) without error.
    pub fn preload(&mut self, s: &ServoSettings, torque: f64) {
        self.integral = if s.integral_gain > 0.0 {
            torque / (s.velocity_gain * s.integral_gain)
        } else {
            0.0
        };
    }

    /// Empties the integrator.
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    /// One servo interval of `dt` s: the joint velocity to command (rad/s) for `target` and the
    /// encoder's `reading` (rad), within the speed limit; the integrator stops while the
    /// command saturates (anti-windup).
    pub fn velocity_command(
        &mut self,
        s: &ServoSettings,
        target: f64,
        reading: f64,
        dt: f64,
    ) -> f64 {
        let error = target - reading;
        let unclamped = s.position_gain * error + s.integral_gain * (self.integral + error * dt);
        if unclamped.abs() < s.speed_limit {
            self.integral += error * dt;
        }
        (s.position_gain * error + s.integral_gain * self.integral)
            .clamp(-s.speed_limit, s.speed_limit)
    }
}

/// The velocity loop: the torque for `command` at `velocity` (rad/s) plus `feed_forward`
/// (N·m), within the limit, and whether it asked for the limit or more.
pub fn velocity_loop(
    s: &ServoSettings,
    command: f64,
    velocity: f64,
    feed_forward: f64,
) -> (f64, bool) {
    let torque = s.velocity_gain * (command - velocity) + feed_forward;
    let saturated = torque.abs() >= s.torque_limit;
    (torque.clamp(-s.torque_limit, s.torque_limit), saturated)
}
