//! The paper's Section IV output: the trace metrics, the metrics table and the figures
//! (Fig. 12, 14, 15, 16), shared by `backdrive run --out` and `backdrive compare`.

pub mod analysis;
pub mod axes;
pub mod figures;
pub mod metrics;
pub mod plots;
pub mod references;

use backdrive_core::config::Experiment;
use std::path::PathBuf;

pub use figures::write_figures;
pub use metrics::write_metrics;

/// What a method is called in figures: the paper's name for the shipped controllers
/// (`proposed`, `conv1 (two-inertia DOB)`, …), else the plug-in's name.
pub fn method_label(exp: &Experiment) -> String {
    let c = &exp.controller;
    match (c.plugin.as_str(), c.params["observer"].as_str()) {
        ("none", _) => "no control".into(),
        ("pd_torsional", _) => "proposed".into(),
        ("impedance_dob", Some("rigid")) => "conv1 (rigid-body DOB)".into(),
        ("impedance_dob", _) => "conv1 (two-inertia DOB)".into(),
        ("impedance_force", _) => "conv2 (force sensor)".into(),
        (other, _) => other.to_string(),
    }
}

/// Figure labels of `methods`: [`method_label`], with the file's name added where two methods
/// would otherwise share a label.
pub fn labels(methods: &[Method]) -> Vec<String> {
    let base: Vec<String> = methods.iter().map(|m| method_label(&m.exp)).collect();
    base.iter()
        .zip(methods)
        .map(|(b, m)| {
            if base.iter().filter(|x| *x == b).count() > 1 {
                format!("{b} [{}]", m.name)
            } else {
                b.clone()
            }
        })
        .collect()
}

/// One experiment of a comparison.
#[derive(Debug, Clone)]
pub struct Method {
    /// Name (file stem, made unique).
    pub name: String,
    /// Its config file.
    pub config: PathBuf,
    /// Resolved experiment.
    pub exp: Experiment,
}
