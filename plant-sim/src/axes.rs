//! Several axes on one simulated bench: the `axes:` section, one independent two-inertia
//! backlash axis per entry (its own plant, backlash and disturbance), joint j of the sample.
//!
//! The one-axis form (`plant:` and `disturbance:` at the top level) stays as it is; `axes:`
//! replaces both, and giving both is an error. Up to [`MAX_JOINTS`] axes:
//!
//! ```ron
//! axes: [
//!     (plant: (backlash_eps: 0.006), disturbance: (step: Some((amplitude: 0.02, start_s: 0.05, end_s: 0.25)))),
//!     (plant: (backlash_eps: 0.003)),
//! ],
//! ```
//!
//! Each entry's `plant` and `disturbance` default as the top-level sections do (Table I, no
//! load). Errors of axis i name `axes[i].<field>`.

use crate::config::{DisturbanceConfig, PlantConfig, SimConfig};
use backdrive_core::config::ConfigError;
use backdrive_core::sample::MAX_JOINTS;
use serde::{Deserialize, Serialize};

/// One axis of a multi-axis bench.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AxisConfig {
    /// Plant model of this axis.
    pub plant: PlantConfig,
    /// External load torque of this axis.
    pub disturbance: DisturbanceConfig,
}

impl SimConfig {
    /// The sections of a bench of `axes` (1 ≤ n ≤ [`MAX_JOINTS`]); errors name `origin`.
    pub fn with_axes(axes: Vec<AxisConfig>, origin: &str) -> Result<Self, ConfigError> {
        if axes.is_empty() || axes.len() > MAX_JOINTS {
            return Err(ConfigError::invalid(
                origin,
                "axes",
                format!(
                    "must list 1 to {MAX_JOINTS} axes (the sample's joints), got {}",
                    axes.len()
                ),
            ));
        }
        let mut axes = axes.into_iter();
        let first = axes.next().unwrap_or_default();
        Ok(SimConfig {
            plant: first.plant,
            disturbance: first.disturbance,
            extra_axes: axes.collect(),
        })
    }

    /// Number of axes (joints) of the bench.
    pub fn axis_count(&self) -> usize {
        1 + self.extra_axes.len()
    }

    /// Every axis in joint order (axis 0 is `plant` and `disturbance`).
    pub fn axes(&self) -> Vec<AxisConfig> {
        let first = AxisConfig {
            plant: self.plant.clone(),
            disturbance: self.disturbance.clone(),
        };
        std::iter::once(first)
            .chain(self.extra_axes.iter().cloned())
            .collect()
    }

    /// Runs the one-axis check `check` on every axis; with several axes an error's field is
    /// prefixed with `axes[i].`.
    pub(crate) fn each_axis(
        &self,
        check: impl Fn(&SimConfig) -> Result<(), ConfigError>,
    ) -> Result<(), ConfigError> {
        if self.extra_axes.is_empty() {
            return check(self);
        }
        for (i, a) in self.axes().into_iter().enumerate() {
            let one = SimConfig {
                plant: a.plant,
                disturbance: a.disturbance,
                extra_axes: Vec::new(),
            };
            check(&one).map_err(|e| match e {
                ConfigError::Invalid {
                    file,
                    field,
                    message,
                } => ConfigError::Invalid {
                    file,
                    field: format!("axes[{i}].{field}"),
                    message,
                },
                other => other,
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
        axes: [(plant: (backlash_eps: 0.006)), (plant: (backlash_eps: 0.003, j_l: 2e-3),
               disturbance: (constant: 0.01))],
        controller: (plugin: \"none\"))";

    #[test]
    fn axes_are_read_in_joint_order_with_defaults() {
        let sim = SimConfig::from_ron(TWO, "two.ron").unwrap();
        assert_eq!(sim.axis_count(), 2);
        let axes = sim.axes();
        assert_eq!(axes[0].plant.backlash_eps, 0.006);
        assert_eq!(axes[1].plant.j_l, 2e-3);
        assert_eq!(
            axes[1].plant.j_m,
            crate::table1::J_M,
            "unset fields keep Table I"
        );
        assert_eq!(axes[1].disturbance.constant, 0.01);
        assert_eq!(axes[0].disturbance, DisturbanceConfig::default());
    }

    #[test]
    fn errors_name_the_axis_and_the_field() {
        let text = TWO.replace("j_l: 2e-3", "j_l: -2e-3");
        let err = SimConfig::from_ron(&text, "neg.ron")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("neg.ron") && err.contains("`axes[1].plant.j_l`"),
            "{err}"
        );
        let text = TWO.replace("j_l: 2e-3", "j_ll: 2e-3");
        let err = SimConfig::from_ron(&text, "typo.ron")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("typo.ron:2:") && err.contains("j_ll"),
            "{err}"
        );
        let both = TWO.replace("axes:", "plant: (), axes:");
        let err = SimConfig::from_ron(&both, "both.ron")
            .unwrap_err()
            .to_string();
        assert!(err.contains("both.ron") && err.contains("axes"), "{err}");
        let five = format!("axes: [{}],", ["()"; 5].join(", "));
        let text = TWO.replace(TWO.lines().nth(1).unwrap(), &five);
        let text = text.replace(TWO.lines().nth(2).unwrap(), "");
        let err = SimConfig::from_ron(&text, "five.ron")
            .unwrap_err()
            .to_string();
        assert!(err.contains("`axes`") && err.contains("got 5"), "{err}");
    }

    #[test]
    fn axes_survive_the_resolved_experiment() {
        let exp = crate::load_experiment_str(TWO, "two.ron").unwrap();
        let back = SimConfig::from_experiment(&exp, "json").unwrap();
        assert_eq!(back, SimConfig::from_ron(TWO, "two.ron").unwrap());
        let json = serde_json::to_string(&exp).unwrap();
        let again = crate::load_experiment_str(&json, "json").unwrap();
        assert_eq!(SimConfig::from_experiment(&again, "j").unwrap(), back);
    }
}
