//! Range and consistency checks of core's part of an experiment, and the checks drivers reuse
//! for their own sections.

use super::error::ConfigError;
use super::schema::{Change, Experiment, MAX_RETIRE_AFTER};

/// Most control cycles a run may have: 10^9 (27.8 h at 10 kHz, 11.6 days at 1 kHz).
///
/// No process keeps per-cycle memory, so the bound is not about memory: it keeps the cycle
/// count well inside u64 and `k·T` exact enough as a time stamp (10^9 < 2^53 / 10^6), and it
/// turns a typo such as `--duration 1e300` into an error instead of a run that never ends.
pub const MAX_CYCLES: u64 = 1_000_000_000;

/// Highest control rate [Hz].
pub const MAX_RATE_HZ: f64 = 100_000.0;

/// Lowest control rate [Hz]: a period of at most 1 s. The period becomes a `Duration` (the
/// scheduler's sample watchdog), so a rate such as `1e-300` would overflow one; no
/// control loop of this bench runs slower than once a second.
pub const MIN_RATE_HZ: f64 = 1.0;

/// Longest `startup_timeout_s` [s]: an hour. Each process waits this long for its peer, as a
/// `Duration`; a longer wait is a typo (`1e20` would overflow the `Duration`).
pub const MAX_STARTUP_TIMEOUT_S: f64 = 3600.0;

/// `v` as a person reads it: plain for ordinary magnitudes, in exponent form for very large
/// or very small ones (Rust's `Display` writes 1e-300 with 300 zeros).
pub fn show(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() || (1e-4..1e15).contains(&a) {
        v.to_string()
    } else {
        format!("{v:e}")
    }
}

/// Checks that `v` is finite and > 0; the error names `file` and `field`.
pub fn positive(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be a finite number > 0, got {}", show(v)),
        ))
    }
}

/// Checks that `v` is finite and >= 0; the error names `file` and `field`.
pub fn non_negative(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be a finite number >= 0, got {}", show(v)),
        ))
    }
}

/// Checks that `v` is finite; the error names `file` and `field`.
pub fn finite(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be finite, got {}", show(v)),
        ))
    }
}

impl Experiment {
    /// Checks ranges and consistency of core's fields; errors name `file` and the field.
    /// Driver sections are the driver's to check.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        self.validate_loop(file)?;
        self.validate_controllers(file)?;
        self.validate_faults(file)?;
        self.inject.validate(file, self.mode)?;
        self.watchdog.validate(file)?;
        self.realtime.validate(file)?;
        self.validate_schedule(file)
    }

    fn validate_loop(&self, file: &str) -> Result<(), ConfigError> {
        positive(file, "rate_hz", self.rate_hz)?;
        if self.rate_hz > MAX_RATE_HZ {
            return Err(ConfigError::invalid(
                file,
                "rate_hz",
                format!("{} Hz is above the supported 100 kHz", show(self.rate_hz)),
            ));
        }
        if self.rate_hz < MIN_RATE_HZ {
            return Err(ConfigError::invalid(
                file,
                "rate_hz",
                format!(
                    "{} Hz is below the supported {MIN_RATE_HZ} Hz (a period of at most 1 s)",
                    show(self.rate_hz)
                ),
            ));
        }
        positive(file, "duration_s", self.duration_s)?;
        let cycles = self.duration_s * self.rate_hz;
        if !cycles.is_finite() || cycles.round() > MAX_CYCLES as f64 {
            return Err(ConfigError::invalid(
                file,
                "duration_s",
                format!(
                    "{} s at {} Hz is {cycles:e} cycles; at most {MAX_CYCLES} are allowed ({} s at this rate)",
                    show(self.duration_s),
                    self.rate_hz,
                    MAX_CYCLES as f64 / self.rate_hz
                ),
            ));
        }
        if self.cycles() == 0 {
            return Err(ConfigError::invalid(
                file,
                "duration_s",
                "shorter than one control period",
            ));
        }
        positive(file, "startup_timeout_s", self.startup_timeout_s)?;
        if self.startup_timeout_s > MAX_STARTUP_TIMEOUT_S {
            return Err(ConfigError::invalid(
                file,
                "startup_timeout_s",
                format!(
                    "{} s is above the supported {MAX_STARTUP_TIMEOUT_S} s (one hour)",
                    show(self.startup_timeout_s)
                ),
            ));
        }
        if let Some(i) = &self.instance
            && (i.is_empty()
                || i.len() > 64
                || !i
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
        {
            return Err(ConfigError::invalid(
                file,
                "instance",
                format!("`{i}`: use 1 to 64 characters of [A-Za-z0-9_-]"),
            ));
        }
        Ok(())
    }

    fn validate_controllers(&self, file: &str) -> Result<(), ConfigError> {
        if let Some(g) = &self.graph {
            g.plan().map_err(|source| ConfigError::Graph {
                file: file.to_string(),
                source: Box::new(source),
            })?;
        }
        if self.controller.plugin.is_empty() {
            return Err(ConfigError::invalid(
                file,
                "controller.plugin",
                "empty plug-in name",
            ));
        }
        if !self.controller.params.is_object() {
            return Err(ConfigError::invalid(
                file,
                "controller.params",
                "must be a struct like (k_p: 1.0) or ()",
            ));
        }
        if let Some(f) = &self.fallback
            && (f.plugin.is_empty() || !f.params.is_object())
        {
            return Err(ConfigError::invalid(
                file,
                "fallback",
                "needs a plug-in and struct parameters",
            ));
        }
        Ok(())
    }

    fn validate_faults(&self, file: &str) -> Result<(), ConfigError> {
        let f = &self.faults;
        non_negative(file, "faults.torque_limit", f.torque_limit)?;
        non_negative(file, "faults.step_budget_us", f.step_budget_us)?;
        if !(1..=MAX_RETIRE_AFTER).contains(&f.retire_after) {
            return Err(ConfigError::invalid(
                file,
                "faults.retire_after",
                format!("must be 1 to {MAX_RETIRE_AFTER}, got {}", f.retire_after),
            ));
        }
        if f.retire_window == 0 {
            return Err(ConfigError::invalid(
                file,
                "faults.retire_window",
                "must be at least 1 cycle",
            ));
        }
        Ok(())
    }

    /// Entries must be ascending, from cycle 1 to the run's last cycle (`cycles() - 1`): an
    /// entry past the end would silently never be applied.
    fn validate_schedule(&self, file: &str) -> Result<(), ConfigError> {
        let mut last = 0;
        let end = self.cycles();
        for (i, c) in self.schedule.iter().enumerate() {
            if c.cycle == 0 || c.cycle < last {
                return Err(ConfigError::invalid(
                    file,
                    &format!("schedule[{i}].cycle"),
                    format!("cycles must be >= 1 and ascending, got {}", c.cycle),
                ));
            }
            if c.cycle >= end {
                return Err(ConfigError::invalid(
                    file,
                    &format!("schedule[{i}].cycle"),
                    format!(
                        "cycle {} is beyond the run, whose last cycle is {} ({} s at {} Hz)",
                        c.cycle,
                        end - 1,
                        self.duration_s,
                        self.rate_hz
                    ),
                ));
            }
            last = c.cycle;
            let message = match &c.change {
                Change::Switch(cc) if !cc.params.is_object() => "parameters must be a struct",
                Change::Set(v) if !v.is_object() => "Set takes a struct like (k_p: 40.0)",
                _ => continue,
            };
            return Err(ConfigError::invalid(
                file,
                &format!("schedule[{i}].change"),
                message,
            ));
        }
        Ok(())
    }
}
