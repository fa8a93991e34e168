//! The simulator's own sections of an experiment: `plant:` and `disturbance:` (one axis), or
//! `axes:` (several, see [`crate::axes`]).
//!
//! Core keeps them as opaque driver sections. [`SimConfig::from_ron`] reads them typed from the
//! same file text (so a typo names the file, `line:column` and the field), and
//! [`SimConfig::store`] writes them back resolved, defaults filled in, so the experiment handed
//! to child processes and recorded in MCAP carries the whole plant.

use crate::axes::AxisConfig;
use crate::table1;
use backdrive_core::config::{
    ConfigError, Experiment, finite, non_negative, positive, ron_error, show,
};
use serde::de::{self, IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

/// Two-inertia plant with backlash (Table I by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Motor-side inertia J_M [kg m²].
    pub j_m: f64,
    /// Motor-side viscous friction D_M [Nms/rad].
    pub d_m: f64,
    /// Torsional stiffness K [Nm/rad].
    pub k: f64,
    /// Load-side inertia J_L [kg m²].
    pub j_l: f64,
    /// Load-side viscous friction D_L [Nms/rad].
    pub d_l: f64,
    /// Backlash half-width ε [rad]; 0 removes the dead zone.
    pub backlash_eps: f64,
    /// Bandwidth of the current loop, a first-order lag from T_M* to T_M [Hz].
    pub current_loop_hz: f64,
    /// Encoder resolution in bits per revolution; `None` = no quantisation.
    pub encoder_bits: Option<u32>,
    /// Largest substep [s]; each control period is split into equal substeps no longer. The
    /// exact integrator checks the dead-zone side at every substep end (a contact that starts
    /// and ends within one substep is not seen); the RK4 reference steps this long.
    pub max_substep_s: f64,
    /// Force-sensor channel options.
    pub force_sensor: ForceSensorConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            j_m: table1::J_M,
            d_m: table1::D_M,
            k: table1::K,
            j_l: table1::J_L,
            d_l: table1::D_L,
            backlash_eps: table1::BACKLASH_EPS,
            current_loop_hz: 1000.0,
            encoder_bits: Some(20),
            max_substep_s: 1.0e-5,
            force_sensor: ForceSensorConfig::default(),
        }
    }
}

/// Force-sensor channel (measures d_L).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForceSensorConfig {
    /// Standard deviation of additive Gaussian noise [Nm].
    pub noise_std: f64,
    /// Delay in samples.
    pub delay_samples: u32,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// A step of the external load torque.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepProfile {
    /// Amplitude [Nm].
    pub amplitude: f64,
    /// Start time [s].
    pub start_s: f64,
    /// End time [s] (exclusive).
    pub end_s: f64,
}

/// A sine component of the external load torque.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineProfile {
    /// Amplitude [Nm].
    pub amplitude: f64,
    /// Frequency [Hz].
    pub frequency_hz: f64,
    /// Phase [rad].
    pub phase_rad: f64,
}

/// External load torque d_L: the sum of the components, through an optional low-pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceConfig {
    /// Step component.
    pub step: Option<StepProfile>,
    /// Constant offset [Nm].
    pub constant: f64,
    /// Sine component.
    pub sine: Option<SineProfile>,
    /// Cutoff of the first-order low-pass the raw profile goes through [Hz]; `None` = none.
    pub lowpass_hz: Option<f64>,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            step: None,
            constant: 0.0,
            sine: None,
            lowpass_hz: Some(500.0),
        }
    }
}

impl DisturbanceConfig {
    /// The paper's load (Section IV): a 0.02 Nm step on [0.05 s, 0.25 s) through the default
    /// 500 Hz low-pass, as in configs/paper/*.ron.
    pub fn paper() -> Self {
        Self {
            step: Some(StepProfile {
                amplitude: 0.02,
                start_s: 0.05,
                end_s: 0.25,
            }),
            ..Default::default()
        }
    }
}

/// The simulator's sections of an experiment, typed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimConfig {
    /// Plant model (of axis 0).
    pub plant: PlantConfig,
    /// External load torque (of axis 0).
    pub disturbance: DisturbanceConfig,
    /// Axes 1, 2, … of a multi-axis bench (`axes:`); empty for one axis.
    pub extra_axes: Vec<AxisConfig>,
}

/// Why `axes` and the one-axis sections cannot be given together.
const BOTH_FORMS: &str =
    "give either `plant`/`disturbance` (one axis) or `axes` (one entry per axis), not both";

impl SimConfig {
    /// The top-level keys the simulator owns.
    pub const SECTIONS: &'static [&'static str] = &["plant", "disturbance", "axes"];

    /// Reads the sections from a whole experiment file's RON `text` and validates them. Any
    /// top-level key that is neither core's nor the simulator's is an error at its position.
    pub fn from_ron(text: &str, file: &str) -> Result<Self, ConfigError> {
        let sim: SimConfig = ron::from_str(text).map_err(|e| ron_error(text, file, &e))?;
        sim.validate(file)?;
        Ok(sim)
    }

    /// Reads the sections from an experiment's driver sections (e.g. after `--set`, or from the
    /// launcher's JSON); `origin` names where they came from in errors.
    pub fn from_experiment(exp: &Experiment, origin: &str) -> Result<Self, ConfigError> {
        if let Some(k) = exp
            .driver
            .keys()
            .find(|k| !Self::SECTIONS.contains(&k.as_str()))
        {
            return Err(ConfigError::invalid(
                origin,
                k,
                format!(
                    "unknown section (the plant simulator has {:?})",
                    Self::SECTIONS
                ),
            ));
        }
        let sim = match exp.driver.get("axes") {
            None | Some(serde_json::Value::Null) => SimConfig {
                plant: section(exp, "plant", origin)?,
                disturbance: section(exp, "disturbance", origin)?,
                extra_axes: Vec::new(),
            },
            Some(_)
                if ["plant", "disturbance"]
                    .iter()
                    .any(|k| exp.driver.contains_key(*k)) =>
            {
                return Err(ConfigError::invalid(origin, "axes", BOTH_FORMS));
            }
            Some(_) => SimConfig::with_axes(section(exp, "axes", origin)?, origin)?,
        };
        sim.validate(origin)?;
        sim.check_resolution(exp, origin)?;
        Ok(sim)
    }

    /// Writes the sections into `exp` in full, defaults included: one axis as `plant` and
    /// `disturbance`, several as `axes`.
    pub fn store(&self, exp: &mut Experiment) -> Result<(), ConfigError> {
        let value = |v: Result<serde_json::Value, serde_json::Error>| {
            v.map_err(|e| ConfigError::Serialize(e.to_string()))
        };
        if !self.extra_axes.is_empty() {
            exp.driver.remove("plant");
            exp.driver.remove("disturbance");
            exp.driver
                .insert("axes".into(), value(serde_json::to_value(self.axes()))?);
            return Ok(());
        }
        exp.driver.remove("axes");
        exp.driver
            .insert("plant".into(), value(serde_json::to_value(&self.plant))?);
        exp.driver.insert(
            "disturbance".into(),
            value(serde_json::to_value(&self.disturbance))?,
        );
        Ok(())
    }

    /// Checks ranges of every axis; errors name `file` and the dotted field.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        self.each_axis(|one| one.validate_axis(file))
    }

    fn validate_axis(&self, file: &str) -> Result<(), ConfigError> {
        let p = &self.plant;
        positive(file, "plant.j_m", p.j_m)?;
        non_negative(file, "plant.d_m", p.d_m)?;
        non_negative(file, "plant.k", p.k)?;
        positive(file, "plant.j_l", p.j_l)?;
        non_negative(file, "plant.d_l", p.d_l)?;
        non_negative(file, "plant.backlash_eps", p.backlash_eps)?;
        positive(file, "plant.current_loop_hz", p.current_loop_hz)?;
        positive(file, "plant.max_substep_s", p.max_substep_s)?;
        if let Some(b) = p.encoder_bits
            && !(1..=40).contains(&b)
        {
            return Err(ConfigError::invalid(
                file,
                "plant.encoder_bits",
                format!("must be 1..=40 or None, got {b}"),
            ));
        }
        non_negative(
            file,
            "plant.force_sensor.noise_std",
            p.force_sensor.noise_std,
        )?;
        self.validate_disturbance(file)
    }

    fn validate_disturbance(&self, file: &str) -> Result<(), ConfigError> {
        let d = &self.disturbance;
        if let Some(s) = &d.step {
            torque(file, "disturbance.step.amplitude", s.amplitude)?;
            non_negative(file, "disturbance.step.start_s", s.start_s)?;
            if s.end_s <= s.start_s || s.end_s.is_nan() {
                return Err(ConfigError::invalid(
                    file,
                    "disturbance.step.end_s",
                    format!("must be after start_s ({}), got {}", s.start_s, s.end_s),
                ));
            }
        }
        torque(file, "disturbance.constant", d.constant)?;
        if let Some(s) = &d.sine {
            torque(file, "disturbance.sine.amplitude", s.amplitude)?;
            non_negative(file, "disturbance.sine.frequency_hz", s.frequency_hz)?;
            finite(file, "disturbance.sine.phase_rad", s.phase_rad)?;
        }
        if let Some(f) = d.lowpass_hz {
            positive(file, "disturbance.lowpass_hz", f)?;
        }
        Ok(())
    }
}

/// Largest disturbance torque component [Nm]: far beyond any bench (Table I's step is
/// 0.02 Nm), and far enough from f64's range that the integrated states stay finite.
pub const MAX_DISTURBANCE_NM: f64 = 1e6;

/// A finite torque of at most [`MAX_DISTURBANCE_NM`] in magnitude.
fn torque(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    finite(file, field, v)?;
    if v.abs() > MAX_DISTURBANCE_NM {
        return Err(ConfigError::invalid(
            file,
            field,
            format!(
                "|{}| Nm is above the {MAX_DISTURBANCE_NM:e} Nm allowed",
                show(v)
            ),
        ));
    }
    Ok(())
}

/// Section `key` of `exp` typed; the default when the experiment has none.
fn section<T: Default + serde::de::DeserializeOwned>(
    exp: &Experiment,
    key: &str,
    origin: &str,
) -> Result<T, ConfigError> {
    match exp.driver.get(key) {
        None | Some(serde_json::Value::Null) => Ok(T::default()),
        Some(v) => serde_json::from_value(v.clone())
            .map_err(|e| ConfigError::invalid(origin, key, e.to_string())),
    }
}

/// Reads the simulator's sections out of a whole experiment struct, skipping core's keys.
impl<'de> Deserialize<'de> for SimConfig {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_struct("Experiment", Self::SECTIONS, SimVisitor)
    }
}

struct SimVisitor;

impl<'de> Visitor<'de> for SimVisitor {
    type Value = SimConfig;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("an experiment struct")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<SimConfig, A::Error> {
        let mut sim = SimConfig::default();
        let (mut one_axis, mut axes) = (false, None::<Vec<AxisConfig>>);
        while let Some(key) = m.next_key::<String>()? {
            if (key == "axes" && one_axis)
                || (axes.is_some() && ["plant", "disturbance"].contains(&key.as_str()))
            {
                return Err(de::Error::custom(format!("`{key}`: {BOTH_FORMS}")));
            }
            match key.as_str() {
                "plant" => (sim.plant, one_axis) = (m.next_value()?, true),
                "disturbance" => (sim.disturbance, one_axis) = (m.next_value()?, true),
                "axes" => axes = Some(m.next_value()?),
                k if Experiment::FIELDS.contains(&k) => {
                    m.next_value::<IgnoredAny>()?;
                }
                k => {
                    return Err(de::Error::custom(format!(
                        "unknown field `{k}`, expected one of {:?} or {:?}",
                        Experiment::FIELDS,
                        SimConfig::SECTIONS
                    )));
                }
            }
        }
        match axes {
            Some(a) => SimConfig::with_axes(a, "").map_err(|e| match e {
                ConfigError::Invalid { field, message, .. } => {
                    de::Error::custom(format!("field `{field}`: {message}"))
                }
                other => de::Error::custom(other),
            }),
            None => Ok(sim),
        }
    }
}

#[cfg(test)]
#[path = "config_tests.rs"]
mod tests;
