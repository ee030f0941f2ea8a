//! The faults a joint reports, and their codes on the wire.

use crate::DecodeError;
use core::fmt;

/// A fault a joint reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum FaultKind {
    /// The joint does not move although its motor pushes.
    Stall,
    /// The joint stays where it is whatever is commanded.
    Stuck,
    /// The motor is held at its torque limit.
    OverTorque,
    /// The encoder's reading is implausible.
    Encoder,
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FaultKind::Stall => "stall",
            FaultKind::Stuck => "stuck joint",
            FaultKind::OverTorque => "over torque",
            FaultKind::Encoder => "encoder fault",
        })
    }
}

/// Fault codes on the wire: 0 none, 1 stall, 2 stuck, 3 over-torque, 4 encoder.
pub fn fault_code(f: Option<FaultKind>) -> u8 {
    match f {
        None => 0,
        Some(FaultKind::Stall) => 1,
        Some(FaultKind::Stuck) => 2,
        Some(FaultKind::OverTorque) => 3,
        Some(FaultKind::Encoder) => 4,
    }
}

/// The fault of a wire code.
pub(crate) fn fault_from(c: u8) -> Result<Option<FaultKind>, DecodeError> {
    Ok(match c {
        0 => None,
        1 => Some(FaultKind::Stall),
        2 => Some(FaultKind::Stuck),
        3 => Some(FaultKind::OverTorque),
        4 => Some(FaultKind::Encoder),
        _ => return Err(DecodeError::BadValue("fault code")),
    })
}
