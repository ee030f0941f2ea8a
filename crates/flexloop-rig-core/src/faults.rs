//! The faults a joint's firmware detects (`docs/rig-protocol.md`, "Faults the firmware
//! reports"): stuck, over-torque and encoder. A joint keeps its first fault; `FAULT` is sent
//! once, when it begins.

use crate::{
    JointSensors, ENCODER_JUMP_FACTOR, ENCODER_JUMP_SLACK_COUNTS, OVER_TORQUE_FACTOR,
    OVER_TORQUE_PERIODS, STUCK_DISTANCE_RAD, STUCK_PERIODS, STUCK_SPEED_RAD_S,
};
use flexloop_rig_protocol::FaultKind;

/// One joint's fault detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JointWatch {
    /// The joint's first fault.
    pub fault: Option<FaultKind>,
    reported: bool,
    stuck_periods: u32,
    over_periods: u32,
    last_counts: Option<i32>,
}

impl JointWatch {
    /// Counting starts again (the motors have just taken over at `counts`).
    pub fn restart(&mut self, counts: i32) {
        self.stuck_periods = 0;
        self.over_periods = 0;
        self.last_counts = Some(counts);
    }

    /// One control period of a driven joint: its target (counts), its sensors, radians per
    /// count, and its current limit (mA). Whether a fault began now.
    ///
    /// - stuck: more than [`STUCK_DISTANCE_RAD`] from the target, slower than
    ///   [`STUCK_SPEED_RAD_S`], for [`STUCK_PERIODS`] periods in a row;
    /// - over-torque: a measured current above [`OVER_TORQUE_FACTOR`] × the limit (the drive
    ///   is not limiting it) for [`OVER_TORQUE_PERIODS`] periods in a row.
    pub fn period(&mut self, target: i32, s: JointSensors, res: f64, limit_ma: f64) -> bool {
        let far = (f64::from(target) - f64::from(s.counts)).abs() * res > STUCK_DISTANCE_RAD;
        let still = (f64::from(s.velocity) * res).abs() < STUCK_SPEED_RAD_S;
        self.stuck_periods = if far && still {
            self.stuck_periods + 1
        } else {
            0
        };
        let over = f64::from(s.current_ma).abs() > OVER_TORQUE_FACTOR * limit_ma;
        self.over_periods = if over { self.over_periods + 1 } else { 0 };
        let kind = if self.over_periods >= OVER_TORQUE_PERIODS {
            Some(FaultKind::OverTorque)
        } else if self.stuck_periods >= STUCK_PERIODS {
            Some(FaultKind::Stuck)
        } else {
            None
        };
        self.raise(kind)
    }

    /// One servo interval's encoder reading, against the most counts the joint can turn in
    /// it (`max_step`): a reading further from the last than [`ENCODER_JUMP_FACTOR`] ×
    /// `max_step` + [`ENCODER_JUMP_SLACK_COUNTS`] is an encoder fault. Whether it began now.
    pub fn encoder(&mut self, counts: i32, max_step: f64) -> bool {
        let last = self.last_counts.replace(counts);
        let Some(last) = last else { return false };
        let jump = (f64::from(counts) - f64::from(last)).abs();
        let bound = ENCODER_JUMP_FACTOR * max_step + f64::from(ENCODER_JUMP_SLACK_COUNTS);
        self.raise((jump > bound).then_some(FaultKind::Encoder))
    }

    /// The fault set and not yet sent, marked sent.
    pub fn unreported(&mut self) -> Option<FaultKind> {
        if self.reported {
            return None;
        }
        let f = self.fault?;
        self.reported = true;
        Some(f)
    }

    fn raise(&mut self, kind: Option<FaultKind>) -> bool {
        match (self.fault, kind) {
            (None, Some(k)) => {
                self.fault = Some(k);
                true
            }
            _ => false,
        }
    }
}

/// Whether a fault zeroes the outputs: an over-torque (the drive is not limiting its current)
/// and an encoder fault (the servo no longer knows where the joint is) do; a stuck joint keeps
/// its servo (the host ends the run, naming it).
pub fn stops_the_motors(fault: Option<FaultKind>) -> bool {
    matches!(fault, Some(FaultKind::OverTorque | FaultKind::Encoder))
}
