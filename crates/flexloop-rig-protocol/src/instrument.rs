//! Version 2's instruments, as the paper measures with them: a linear stage that pushes a
//! control point, a force gauge on the stage that reads the push, and a load cell that reads the
//! pull on a held object. Their descriptors (`HELLO_REPLY`), readings (`STATE`) and the stage's
//! target (`COMMAND`), and the capability bits that say which are present.
//!
//! Lengths are µm and forces µN, both `i32`: µN/µm is N/m, the stiffness's own unit; ±2 147 N
//! is beyond any bench gauge or load cell the rig carries (the grasp's pulls are a few newtons)
//! and 1 µN is finer than the finest gauge's resolution (0.1 mN).

use crate::Refusal;
use core::fmt;

/// The bits of `HELLO_REPLY`'s `capabilities`.
pub mod capability {
    /// Bit 0: `STATE` carries tracked control points.
    pub const TRACKER: u8 = 1 << 0;
    /// Bit 1: reserved for lockstep (the emulator's; no descriptor follows).
    pub const LOCKSTEP: u8 = 1 << 1;
    /// Bit 2: a linear stage; its descriptor follows the joint names.
    pub const LINEAR_STAGE: u8 = 1 << 2;
    /// Bit 3: a force gauge on the stage; its descriptor follows.
    pub const FORCE_GAUGE: u8 = 1 << 3;
    /// Bit 4: a load cell for the pull; its descriptor follows.
    pub const LOAD_CELL: u8 = 1 << 4;
    /// The instruments' bits, which also flag `STATE`'s readings.
    pub const INSTRUMENTS: u8 = LINEAR_STAGE | FORCE_GAUGE | LOAD_CELL;
    /// Bits 5-7: reserved, zero.
    pub const RESERVED: u8 = !(TRACKER | LOCKSTEP | INSTRUMENTS);
}

/// The bits of `COMMAND`'s `flags`.
pub mod command_flag {
    /// Bit 0: one velocity per joint follows the targets.
    pub const VELOCITIES: u8 = 1 << 0;
    /// Bit 1: one torque per joint follows.
    pub const TORQUES: u8 = 1 << 1;
    /// Bit 2 (version 2): a stage target follows, last.
    pub const STAGE_TARGET: u8 = 1 << 2;
    /// Bits 3-7: reserved, zero.
    pub const RESERVED: u8 = !(VELOCITIES | TORQUES | STAGE_TARGET);
}

/// The bits of a stage reading's `flags`.
pub mod stage_flag {
    /// Bit 0: at the end stop of the travel's low end.
    pub const AT_MIN_STOP: u8 = 1 << 0;
    /// Bit 1: at the end stop of the travel's high end.
    pub const AT_MAX_STOP: u8 = 1 << 1;
    /// Bit 2: moving toward its target (clear: settled).
    pub const MOVING: u8 = 1 << 2;
    /// Bits 3-7: reserved, zero.
    pub const RESERVED: u8 = !(AT_MIN_STOP | AT_MAX_STOP | MOVING);
}

/// Bytes of a stage descriptor on the wire: travel min and max, speed limit.
pub const STAGE_DESCRIPTOR_BYTES: usize = 4 + 4 + 4;
/// Bytes of a force gauge descriptor: resolution, range, sample period.
pub const GAUGE_DESCRIPTOR_BYTES: usize = 4 + 4 + 4;
/// Bytes of a load cell descriptor: resolution, range.
pub const LOAD_CELL_DESCRIPTOR_BYTES: usize = 4 + 4;
/// Bytes of a stage target in `COMMAND`: target, speed.
pub const STAGE_TARGET_BYTES: usize = 4 + 4;
/// Bytes of a stage reading in `STATE`: position, flags.
pub const STAGE_READING_BYTES: usize = 4 + 1;
/// Bytes of a force gauge reading: force, the rig time of its sample.
pub const GAUGE_READING_BYTES: usize = 4 + 8;
/// Bytes of a load cell reading: force.
pub const LOAD_CELL_READING_BYTES: usize = 4;

/// The linear stage: its travel between its end stops and its speed limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageDescriptor {
    /// Position of the end stop at the travel's low end, µm.
    pub travel_min_um: i32,
    /// Position of the end stop at the travel's high end, µm (not below `travel_min_um`).
    pub travel_max_um: i32,
    /// The fastest the stage moves, µm/s (above 0).
    pub speed_limit_um_s: u32,
}

impl StageDescriptor {
    /// Why the stage refuses to move to `target`: beyond an end stop, or a speed of 0 or over
    /// the limit; `None` if it takes it.
    pub fn refusal(&self, target: &StageTarget) -> Option<Refusal> {
        if !(self.travel_min_um..=self.travel_max_um).contains(&target.target_um) {
            Some(Refusal::StageTravel)
        } else if target.speed_um_s == 0 || target.speed_um_s > self.speed_limit_um_s {
            Some(Refusal::StageSpeed)
        } else {
            None
        }
    }
}

/// The force gauge on the stage, which reads the force the stage pushes with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GaugeDescriptor {
    /// Its smallest step, µN (above 0).
    pub resolution_un: u32,
    /// It reads −range..=+range, µN (at least its resolution, at most `i32::MAX`).
    pub range_un: u32,
    /// Its own sample period, µs (above 0): `STATE` carries its latest sample.
    pub sample_period_us: u32,
}

/// The load cell that reads the pull on a held object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoadCellDescriptor {
    /// Its smallest step, µN (above 0).
    pub resolution_un: u32,
    /// It reads −range..=+range, µN (at least its resolution, at most `i32::MAX`).
    pub range_un: u32,
}

/// The instruments a rig has, as `HELLO_REPLY` describes them (`None`: not present).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Instruments {
    /// The linear stage (capability bit 2).
    pub stage: Option<StageDescriptor>,
    /// The force gauge on the stage (capability bit 3).
    pub gauge: Option<GaugeDescriptor>,
    /// The load cell for the pull (capability bit 4).
    pub load_cell: Option<LoadCellDescriptor>,
}

impl Instruments {
    /// No instrument: a version 1 rig, or a version 2 rig without them.
    pub const NONE: Instruments = Instruments {
        stage: None,
        gauge: None,
        load_cell: None,
    };

    /// The capability bits of the instruments present.
    pub fn capability_bits(&self) -> u8 {
        bit(self.stage.is_some(), capability::LINEAR_STAGE)
            | bit(self.gauge.is_some(), capability::FORCE_GAUGE)
            | bit(self.load_cell.is_some(), capability::LOAD_CELL)
    }

    /// Checks every descriptor present; the first field out of its range.
    pub fn check(&self) -> Result<(), DescriptorError> {
        if let Some(s) = self.stage {
            if s.travel_min_um > s.travel_max_um {
                return Err(DescriptorError::StageTravel);
            }
            if s.speed_limit_um_s == 0 {
                return Err(DescriptorError::StageSpeedLimit);
            }
        }
        if let Some(g) = self.gauge {
            check_force(
                g.resolution_un,
                g.range_un,
                DescriptorError::GaugeResolution,
                DescriptorError::GaugeRange,
            )?;
            if g.sample_period_us == 0 {
                return Err(DescriptorError::GaugeSamplePeriod);
            }
        }
        if let Some(l) = self.load_cell {
            check_force(
                l.resolution_un,
                l.range_un,
                DescriptorError::LoadCellResolution,
                DescriptorError::LoadCellRange,
            )?;
        }
        Ok(())
    }
}

fn check_force(
    resolution_un: u32,
    range_un: u32,
    resolution: DescriptorError,
    range: DescriptorError,
) -> Result<(), DescriptorError> {
    if resolution_un == 0 {
        return Err(resolution);
    }
    if range_un < resolution_un || range_un > i32::MAX as u32 {
        return Err(range);
    }
    Ok(())
}

/// An instrument descriptor's field out of its range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DescriptorError {
    /// The stage's `travel_min_um` is above its `travel_max_um`.
    StageTravel,
    /// The stage's `speed_limit_um_s` is 0.
    StageSpeedLimit,
    /// The force gauge's `resolution_un` is 0.
    GaugeResolution,
    /// The force gauge's `range_un` is below its resolution or above `i32::MAX`.
    GaugeRange,
    /// The force gauge's `sample_period_us` is 0.
    GaugeSamplePeriod,
    /// The load cell's `resolution_un` is 0.
    LoadCellResolution,
    /// The load cell's `range_un` is below its resolution or above `i32::MAX`.
    LoadCellRange,
}

impl DescriptorError {
    /// The field, as the decoder's errors name it.
    pub fn field(&self) -> &'static str {
        match self {
            DescriptorError::StageTravel => "stage travel",
            DescriptorError::StageSpeedLimit => "stage speed limit",
            DescriptorError::GaugeResolution => "gauge resolution",
            DescriptorError::GaugeRange => "gauge range",
            DescriptorError::GaugeSamplePeriod => "gauge sample period",
            DescriptorError::LoadCellResolution => "load cell resolution",
            DescriptorError::LoadCellRange => "load cell range",
        }
    }
}

impl fmt::Display for DescriptorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rule = match self {
            DescriptorError::StageTravel => "travel_min_um is above travel_max_um",
            DescriptorError::StageSpeedLimit => "speed_limit_um_s is 0",
            DescriptorError::GaugeResolution | DescriptorError::LoadCellResolution => {
                "resolution_un is 0"
            }
            DescriptorError::GaugeRange | DescriptorError::LoadCellRange => {
                "range_un is below resolution_un or above 2 147 483 647 µN"
            }
            DescriptorError::GaugeSamplePeriod => "sample_period_us is 0",
        };
        write!(f, "`{}` out of range: {rule}", self.field())
    }
}

impl core::error::Error for DescriptorError {}

/// Where the host sends the linear stage (`COMMAND`, flag bit 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTarget {
    /// The position to move to, µm, between the end stops.
    pub target_um: i32,
    /// How fast, µm/s: above 0, at most the stage's speed limit.
    pub speed_um_s: u32,
}

/// The linear stage as `STATE` reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageReading {
    /// Its position, µm.
    pub position_um: i32,
    /// At the end stop of the travel's low end.
    pub at_min_stop: bool,
    /// At the end stop of the travel's high end.
    pub at_max_stop: bool,
    /// Moving toward its target; `false`: settled (at its target, or held where a stop left
    /// it).
    pub moving: bool,
}

/// A force gauge's latest sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ForceSample {
    /// The force, µN, positive pushing (the gauge's tip in compression).
    pub force_un: i32,
    /// When it was sampled, µs of rig time (the clock of `STATE`'s `rig_time_us`).
    pub sampled_at_us: u64,
}

/// The instruments' readings in one `STATE` (`None`: not present, or not read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InstrumentReadings {
    /// The linear stage.
    pub stage: Option<StageReading>,
    /// The force gauge's latest sample.
    pub gauge: Option<ForceSample>,
    /// The load cell's force, µN, positive pulling (the cell in tension).
    pub load_cell_un: Option<i32>,
}

impl InstrumentReadings {
    /// No reading: a version 1 `STATE`, or a rig without instruments.
    pub const NONE: InstrumentReadings = InstrumentReadings {
        stage: None,
        gauge: None,
        load_cell_un: None,
    };

    /// The flags of the readings present: the instruments' capability bits.
    pub fn flags(&self) -> u8 {
        bit(self.stage.is_some(), capability::LINEAR_STAGE)
            | bit(self.gauge.is_some(), capability::FORCE_GAUGE)
            | bit(self.load_cell_un.is_some(), capability::LOAD_CELL)
    }
}

/// `bit` if `on`, else 0.
fn bit(on: bool, bit: u8) -> u8 {
    if on {
        bit
    } else {
        0
    }
}
