//! Range and consistency checks of core's part of an experiment, and the checks drivers reuse
//! for their own sections.

use super::error::ConfigError;
use super::schema::{Change, Experiment};

/// Checks that `v` is finite and > 0; the error names `file` and `field`.
pub fn positive(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be a finite number > 0, got {v}"),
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
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

/// Checks that `v` is finite; the error names `file` and `field`.
pub fn finite(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(file, field, "must be finite"))
    }
}

impl Experiment {
    /// Checks ranges and consistency of core's fields; errors name `file` and the field.
    /// Driver sections are the driver's to check.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        self.validate_loop(file)?;
        self.validate_controllers(file)?;
        self.watchdog.validate(file)?;
        self.validate_schedule(file)
    }

    fn validate_loop(&self, file: &str) -> Result<(), ConfigError> {
        positive(file, "rate_hz", self.rate_hz)?;
        if self.rate_hz > 100_000.0 {
            return Err(ConfigError::invalid(
                file,
                "rate_hz",
                format!("{} Hz is above the supported 100 kHz", self.rate_hz),
            ));
        }
        positive(file, "duration_s", self.duration_s)?;
        if self.cycles() == 0 {
            return Err(ConfigError::invalid(
                file,
                "duration_s",
                "shorter than one control period",
            ));
        }
        positive(file, "startup_timeout_s", self.startup_timeout_s)?;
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

    fn validate_schedule(&self, file: &str) -> Result<(), ConfigError> {
        let mut last = 0;
        for (i, c) in self.schedule.iter().enumerate() {
            if c.cycle == 0 || c.cycle < last {
                return Err(ConfigError::invalid(
                    file,
                    &format!("schedule[{i}].cycle"),
                    format!("cycles must be >= 1 and ascending, got {}", c.cycle),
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
