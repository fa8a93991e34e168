//! Watchdog periods and the launcher's restart policy (`watchdog:` section of an experiment).
//!
//! The defaults keep every lockstep result unchanged: the watchdogs only act when a peer stops
//! answering, which a healthy run never does.

use super::error::ConfigError;
use serde::{Deserialize, Serialize};

/// Watchdogs on both sides of the bench and what the launcher does when a process dies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Real time, driver side: periods without a fresh command before zero torque.
    pub command_periods: u32,
    /// Real time, scheduler side: periods without a fresh sample before the driver is
    /// declared lost and the controller held.
    pub sample_periods: u32,
    /// The launcher restarts a driver (plant simulator) that died or stalled.
    pub restart_driver: bool,
    /// The launcher restarts a scheduler that died or stalled (a stalled one is SIGKILLed
    /// first); the new one continues the run's cycle numbering with the controller that was
    /// active, primed from the driver's new samples.
    pub restart_scheduler: bool,
    /// Restarts allowed per run and per process (driver and scheduler each); the next death
    /// of that process ends the run.
    pub restart_limit: u32,
    /// A process stopped (SIGSTOP, traced) this long is declared stalled by the launcher [s].
    pub stall_s: f64,
}

/// Default of [`WatchdogConfig::command_periods`].
pub const DEFAULT_COMMAND_PERIODS: u32 = 10;

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            command_periods: DEFAULT_COMMAND_PERIODS,
            sample_periods: 2,
            restart_driver: true,
            restart_scheduler: true,
            restart_limit: 3,
            stall_s: 0.5,
        }
    }
}

impl WatchdogConfig {
    /// Checks the ranges; errors name `file` and the field.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        if self.command_periods == 0 {
            return Err(ConfigError::invalid(
                file,
                "watchdog.command_periods",
                "must be >= 1",
            ));
        }
        if self.sample_periods == 0 {
            return Err(ConfigError::invalid(
                file,
                "watchdog.sample_periods",
                "must be >= 1",
            ));
        }
        if !(self.stall_s.is_finite() && self.stall_s > 0.0 && self.stall_s <= 1.5) {
            return Err(ConfigError::invalid(
                file,
                "watchdog.stall_s",
                format!(
                    "must be in (0, 1.5] s so a stall is reported within 2 s, got {}",
                    self.stall_s
                ),
            ));
        }
        Ok(())
    }
}
