//! `backdrive design`: gains for the proposed method from the largest expected force and the
//! backlash width, and the linearised loop's stability limits, margins and root loci, the
//! paper's Section III as a tool.
//!
//! The loop is modelled exactly as it runs: the plant on one side of the dead zone
//! ([`plant`], free K = 0 or in contact), the current loop's first-order lag, the ZOH of the
//! command over the control period ([`discretize`], matrix exponential), and each plug-in's
//! arithmetic step for step ([`controller`]: backward differences, the derivative low-pass,
//! the disturbance observer). [`closed_loop`] closes it and judges its poles, [`limits`]
//! finds a gain's largest stable value, [`margins`] the phase, gain and modulus margins,
//! [`rule`] the design rule, [`locus`] and [`plot`] the root loci, [`source`] reads the plant
//! and controller from an experiment or a `freqresp` fit and [`report`] assembles and prints
//! the result. Depends on nalgebra, the SDK's blocks (for their exact coefficients) and the
//! simulator's config types; nothing here starts a process.

pub mod closed_loop;
pub mod controller;
pub mod discretize;
pub mod limits;
pub mod locus;
pub mod margins;
pub mod plant;
pub mod plot;
pub mod report;
pub mod rule;
pub mod source;

pub use plant::{PlantParams, Side};
pub use report::{Report, analyse};
pub use rule::{Gains, RuleSettings, design};

/// What can be wrong with a design request; each message names the argument, file or field.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    /// A command-line argument out of range.
    #[error("{0}")]
    Argument(String),
    /// Plant parameters that admit no design (or are out of range).
    #[error("plant: {0}")]
    Plant(String),
    /// The config's controller has no linear model here.
    #[error(
        "{origin}: controller `{plugin}` has no linear model in `backdrive design` \
         (supported: pd_torsional, impedance_dob, impedance_force)"
    )]
    NoLinearModel {
        /// Where the config came from.
        origin: String,
        /// The plug-in named.
        plugin: String,
    },
    /// A controller parameter missing or of the wrong type.
    #[error("{origin}: `controller.params.{field}`: {message}")]
    Params {
        /// Where the config came from.
        origin: String,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A `freqresp` fit file that cannot be used.
    #[error("{file}: {message}")]
    Fit {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
}
