//! The one error type of the config domain (core's schema and the drivers' sections).

use std::path::PathBuf;

/// Errors reading, overriding or validating an experiment config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// File could not be read.
    #[error("cannot read config {path}: {reason}")]
    Read {
        /// File.
        path: PathBuf,
        /// IO error (carried in the message, not as a source, so chains do not repeat it).
        reason: std::io::Error,
    },
    /// RON or JSON syntax or schema error at a position.
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        /// File.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// The parser's message (names the field).
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{file}: field `{field}`: {message}")]
    Invalid {
        /// File (or `--set` origin).
        file: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The controller graph is wrong (names the tasks and signals).
    #[error("{file}: graph: {source}")]
    Graph {
        /// File.
        file: String,
        /// What is wrong.
        source: Box<super::GraphError>,
    },
    /// A `--set` override could not be applied.
    #[error("override `{spec}`: {message}")]
    Override {
        /// The override as given.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// A RON value (a `--set` value, `--params`) is not valid RON; the caller names the value.
    #[error("{0}")]
    Syntax(String),
    /// A number is NaN or infinite: no physical or controller parameter takes one, and JSON
    /// (the form child processes and recordings carry) has none.
    #[error("`{0}` is not a finite number (NaN and inf are refused)")]
    NonFinite(String),
    /// The resolved config could not be serialised (a bug).
    #[error("cannot serialise config: {0}")]
    Serialize(String),
}

impl ConfigError {
    /// An [`ConfigError::Invalid`] for `field` of `file`.
    pub fn invalid(file: &str, field: &str, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            field: field.to_string(),
            message: message.into(),
        }
    }
}
