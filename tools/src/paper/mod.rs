//! The paper's Section IV output: the trace metrics, the metrics table and the figures
//! (Fig. 12, 14, 15, 16), shared by `backdrive run --out` and `backdrive compare`.

pub mod analysis;
pub mod figures;
pub mod metrics;
pub mod plots;

use backdrive_core::config::Experiment;
use std::path::PathBuf;

pub use figures::write_figures;
pub use metrics::write_metrics;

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
