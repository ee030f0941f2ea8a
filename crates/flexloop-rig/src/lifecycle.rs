//! The rig's lifecycle, as ros2_control's hardware components have it, with the transitions
//! every backend shares.

use super::RigError;
use serde::{Deserialize, Serialize};

/// Where a rig is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lifecycle {
    /// Made, not yet reached or checked.
    Unconfigured,
    /// Configured; the motors take no commands.
    Inactive,
    /// The motors take commands.
    Active,
    /// Stopped by an emergency stop, latched until re-armed.
    EmergencyStopped,
    /// Shut down for good.
    Finalized,
}

impl Lifecycle {
    /// What gets a rig in this state going again.
    pub fn fix(&self) -> &'static str {
        match self {
            Lifecycle::Unconfigured => "configure and activate it first",
            Lifecycle::Inactive => "activate it first",
            Lifecycle::Active => "deactivate it first",
            Lifecycle::EmergencyStopped => "re-arm it, then activate it",
            Lifecycle::Finalized => "it was shut down; make a new one",
        }
    }
}

impl std::fmt::Display for Lifecycle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Lifecycle::Unconfigured => "unconfigured",
            Lifecycle::Inactive => "inactive",
            Lifecycle::Active => "active",
            Lifecycle::EmergencyStopped => "emergency-stopped",
            Lifecycle::Finalized => "finalized",
        })
    }
}

/// A lifecycle state with the allowed transitions; every backend keeps one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LifecycleState(Lifecycle);

impl Default for LifecycleState {
    fn default() -> Self {
        LifecycleState(Lifecycle::Unconfigured)
    }
}

impl LifecycleState {
    /// The present state.
    pub fn get(&self) -> Lifecycle {
        self.0
    }

    fn go(&mut self, action: &'static str, from: Lifecycle, to: Lifecycle) -> Result<(), RigError> {
        if self.0 != from {
            return Err(RigError::WrongState {
                action,
                state: self.0,
            });
        }
        self.0 = to;
        Ok(())
    }

    /// Unconfigured → inactive.
    pub fn configure(&mut self) -> Result<(), RigError> {
        self.go("configure", Lifecycle::Unconfigured, Lifecycle::Inactive)
    }

    /// Inactive → active.
    pub fn activate(&mut self) -> Result<(), RigError> {
        self.go("activate", Lifecycle::Inactive, Lifecycle::Active)
    }

    /// Active → inactive.
    pub fn deactivate(&mut self) -> Result<(), RigError> {
        self.go("deactivate", Lifecycle::Active, Lifecycle::Inactive)
    }

    /// Emergency-stopped → inactive.
    pub fn rearm(&mut self) -> Result<(), RigError> {
        self.go("re-arm", Lifecycle::EmergencyStopped, Lifecycle::Inactive)
    }

    /// Any state but finalized → emergency-stopped.
    pub fn emergency_stop(&mut self) {
        if self.0 != Lifecycle::Finalized {
            self.0 = Lifecycle::EmergencyStopped;
        }
    }

    /// Any state → finalized.
    pub fn shutdown(&mut self) {
        self.0 = Lifecycle::Finalized;
    }

    /// Fails unless active: the check before a command.
    pub fn require_active(&self, action: &'static str) -> Result<(), RigError> {
        match self.0 {
            Lifecycle::Active => Ok(()),
            Lifecycle::EmergencyStopped => Err(RigError::EmergencyStopped),
            state => Err(RigError::WrongState { action, state }),
        }
    }
}
