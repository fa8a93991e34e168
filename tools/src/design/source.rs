//! Where the design's plant and controller come from: an experiment's `plant` section and
//! `controller`, or a `backdrive freqresp --json` fit for the plant.

use super::DesignError;
use super::controller::DobParams;
use super::plant::PlantParams;
use backdrive_core::blocks::{NominalPlant, ObserverModel};
use backdrive_core::config::ControllerConfig;
use backdrive_plant_sim::config::PlantConfig;
use serde_json::Value;

/// The controllers the design can model, with their parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum LinearController {
    /// `pd_torsional`.
    PdTorsional {
        /// K'.
        k_p: f64,
        /// K_d.
        k_d: f64,
        /// Derivative low-pass cutoff [Hz].
        derivative_cutoff_hz: f64,
    },
    /// `impedance_force` (its K_p; the model impedance is outside the loop).
    ImpedanceForce {
        /// K_p.
        k_p: f64,
    },
    /// `impedance_dob`.
    ImpedanceDob(DobParams),
}

impl LinearController {
    /// The plug-in's name.
    pub fn plugin(&self) -> &'static str {
        match self {
            LinearController::PdTorsional { .. } => "pd_torsional",
            LinearController::ImpedanceForce { .. } => "impedance_force",
            LinearController::ImpedanceDob(_) => "impedance_dob",
        }
    }
}

/// The plant of an experiment's simulator section.
pub fn plant_of(c: &PlantConfig) -> PlantParams {
    PlantParams {
        j_m: c.j_m,
        d_m: c.d_m,
        k: c.k,
        j_l: c.j_l,
        d_l: c.d_l,
        current_loop_hz: c.current_loop_hz,
    }
}

/// Reads the controller section; a plug-in without a linear model is an error.
pub fn controller_of(cc: &ControllerConfig, origin: &str) -> Result<LinearController, DesignError> {
    let p = &cc.params;
    let num = |field: &str, default: Option<f64>| -> Result<f64, DesignError> {
        match (p.get(field), default) {
            (Some(v), _) => v.as_f64().ok_or_else(|| DesignError::Params {
                origin: origin.into(),
                field: field.into(),
                message: format!("expected a number, found {v}"),
            }),
            (None, Some(d)) => Ok(d),
            (None, None) => Err(DesignError::Params {
                origin: origin.into(),
                field: field.into(),
                message: "missing".into(),
            }),
        }
    };
    let name = std::path::Path::new(&cc.plugin)
        .file_stem()
        .and_then(|s| s.to_str())
        .map(|s| s.trim_start_matches("lib"))
        .unwrap_or(&cc.plugin);
    let t1 = NominalPlant::default();
    Ok(match name {
        "pd_torsional" => LinearController::PdTorsional {
            k_p: num("k_p", None)?,
            k_d: num("k_d", None)?,
            derivative_cutoff_hz: num("derivative_cutoff_hz", None)?,
        },
        "impedance_force" => LinearController::ImpedanceForce {
            k_p: num("k_p", None)?,
        },
        "impedance_dob" => {
            fn parse<T: serde::de::DeserializeOwned>(
                origin: &str,
                field: &str,
                v: Option<&Value>,
            ) -> Result<T, DesignError> {
                serde_json::from_value(v.cloned().unwrap_or(Value::Null)).map_err(|e| {
                    DesignError::Params {
                        origin: origin.into(),
                        field: field.into(),
                        message: e.to_string(),
                    }
                })
            }
            let observer: ObserverModel = parse(origin, "observer", p.get("observer"))?;
            let nominal: NominalPlant = match p.get("nominal") {
                Some(v) => parse(origin, "nominal", Some(v))?,
                None => t1,
            };
            LinearController::ImpedanceDob(DobParams {
                k_p: num("k_p", None)?,
                observer,
                q_cutoff_hz: num("q_cutoff_hz", None)?,
                j_model: num("j_model", Some(t1.j_l))?,
                d_model: num("d_model", Some(t1.d_l))?,
                nominal,
            })
        }
        _ => {
            return Err(DesignError::NoLinearModel {
                origin: origin.into(),
                plugin: cc.plugin.clone(),
            });
        }
    })
}

/// The plant of a `freqresp --json` result (`{fit: {j_m, j_l, k, d_m, d_l}, …}`, or those
/// fields at the top level), with the current loop of `current_loop_hz`.
pub fn plant_of_fit(
    text: &str,
    file: &str,
    current_loop_hz: f64,
) -> Result<PlantParams, DesignError> {
    let err = |message: String| DesignError::Fit {
        file: file.into(),
        message,
    };
    let v: Value = serde_json::from_str(text).map_err(|e| err(format!("not JSON: {e}")))?;
    let fit = v.get("fit").unwrap_or(&v);
    let get = |f: &str| {
        fit.get(f)
            .and_then(Value::as_f64)
            .ok_or_else(|| err(format!("`fit.{f}` missing or not a number")))
    };
    let p = PlantParams {
        j_m: get("j_m")?,
        d_m: get("d_m")?,
        k: get("k")?,
        j_l: get("j_l")?,
        d_l: get("d_l")?,
        current_loop_hz,
    };
    p.validate(file)?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cc(plugin: &str, params: Value) -> ControllerConfig {
        serde_json::from_value(serde_json::json!({"plugin": plugin, "params": params})).unwrap()
    }

    #[test]
    fn controllers_without_a_linear_model_are_named() {
        let e = controller_of(&cc("damper", serde_json::json!({"b": 0.005})), "x.ron").unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains("x.ron") && s.contains("`damper`") && s.contains("no linear model"),
            "{s}"
        );
    }

    #[test]
    fn dob_params_take_the_plugin_defaults() {
        let c = controller_of(
            &cc(
                "impedance_dob",
                serde_json::json!({"k_p": 3.0, "observer": "rigid", "q_cutoff_hz": 30.0}),
            ),
            "x",
        )
        .unwrap();
        let LinearController::ImpedanceDob(p) = c else {
            panic!("{c:?}")
        };
        assert_eq!(p.observer, ObserverModel::Rigid);
        assert_eq!(p.nominal, NominalPlant::default());
        assert_eq!(p.j_model, NominalPlant::default().j_l);
        let e =
            controller_of(&cc("pd_torsional", serde_json::json!({"k_p": 1.0})), "x").unwrap_err();
        assert!(e.to_string().contains("controller.params.k_d"), "{e}");
    }

    #[test]
    fn fit_files_are_read_and_checked() {
        let ok = r#"{"resonance_hz": 71.0, "fit": {"j_m": 1e-3, "j_l": 9e-4, "k": 99, "d_m": 0.008, "d_l": 0.0017}}"#;
        let p = plant_of_fit(ok, "f.json", 1000.0).unwrap();
        assert_eq!(p.k, 99.0);
        let e = plant_of_fit(r#"{"fit": {"j_m": 1e-3}}"#, "f.json", 1000.0).unwrap_err();
        assert!(
            e.to_string().contains("f.json") && e.to_string().contains("fit.d_m"),
            "{e}"
        );
        let bad = ok.replace("\"k\": 99", "\"k\": -1");
        assert!(
            plant_of_fit(&bad, "f.json", 1000.0)
                .unwrap_err()
                .to_string()
                .contains("`k`")
        );
    }
}
