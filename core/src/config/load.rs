//! Reading experiments: one loader for JSON (written by the launcher) and RON (by hand), the
//! resolved forms, and positions in RON errors.

use super::error::ConfigError;
use super::schema::Experiment;
use std::path::{Path, PathBuf};

/// Reads a config file as text; the error names the file.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
        path: path.to_path_buf(),
        reason,
    })
}

/// Whether config text is JSON (the launcher's resolved form) rather than RON.
pub fn is_json(text: &str) -> bool {
    text.trim_start().starts_with("{")
}

/// A RON error of `text` as a [`ConfigError::Parse`] naming `file`, `line:column` and, when the
/// message does not already, the field written before the position.
pub fn ron_error(text: &str, file: &str, e: &ron::error::SpannedError) -> ConfigError {
    let (line, col) = (e.span.start.line, e.span.start.col);
    let mut message = e.code.to_string();
    if let Some(f) = field_at(text, line, col)
        && !message.contains(&format!("`{f}`"))
    {
        message = format!("field `{f}`: {message}");
    }
    ConfigError::Parse {
        file: file.to_string(),
        line,
        col,
        message,
    }
}

/// The field name written before `line:col` in RON text (`name:` on that line), if any.
fn field_at(text: &str, line: usize, col: usize) -> Option<String> {
    let l = text.lines().nth(line.checked_sub(1)?)?;
    let upto: String = l.chars().take(col.saturating_sub(1)).collect();
    let before = upto.rsplit_once(':')?.0.trim_end();
    let name: String = before
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    (!name.is_empty() && !name.chars().next()?.is_ascii_digit()).then_some(name)
}

impl Experiment {
    /// Reads, parses and validates a file: JSON (as the launcher writes it) or RON.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        Self::from_str_any(&text, &path.display().to_string())
    }

    /// Parses and validates JSON or RON text; `file` names it in errors.
    pub fn from_str_any(text: &str, file: &str) -> Result<Self, ConfigError> {
        if is_json(text) {
            Self::from_json_str(text, file)
        } else {
            Self::from_ron_str(text, file)
        }
    }

    /// Parses and validates RON text; `file` names it in errors.
    pub fn from_ron_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let mut exp: Experiment = ron::from_str(text).map_err(|e| ron_error(text, file, &e))?;
        exp.normalize();
        exp.validate(file)?;
        Ok(exp)
    }

    /// Parses the JSON form the launcher hands to child processes.
    pub fn from_json_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let exp: Experiment = serde_json::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            line: e.line(),
            col: e.column(),
            message: e.to_string(),
        })?;
        exp.validate(file)?;
        Ok(exp)
    }

    /// The JSON form for child processes.
    pub fn to_json(&self) -> Result<String, ConfigError> {
        serde_json::to_string_pretty(self).map_err(|e| ConfigError::Serialize(e.to_string()))
    }

    /// The resolved config as RON, e.g. for recordings and summaries. Written with RON's
    /// `implicit_some` (declared in the text), because driver sections are held as JSON values,
    /// which do not say which numbers were `Some(..)`.
    pub fn to_ron(&self) -> Result<String, ConfigError> {
        let pretty = ron::ser::PrettyConfig::default()
            .extensions(ron::extensions::Extensions::IMPLICIT_SOME);
        ron::ser::to_string_pretty(self, pretty).map_err(|e| ConfigError::Serialize(e.to_string()))
    }
}

/// Directories searched for plug-ins: the config's, then `$BACKDRIVE_PLUGIN_PATH`
/// (colon-separated), then the directory of the running executable (a build tree), then
/// `<exe dir>/../lib/backdrive/plugins` (an install made by `backdrive install --prefix`).
pub fn plugin_search_dirs(exp: &Experiment, config_dir: Option<&Path>) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = exp
        .plugin_dirs
        .iter()
        .map(|d| match config_dir {
            Some(base) if d.is_relative() => base.join(d),
            _ => d.clone(),
        })
        .collect();
    if let Ok(p) = std::env::var("BACKDRIVE_PLUGIN_PATH") {
        dirs.extend(std::env::split_paths(&p));
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        dirs.push(dir.to_path_buf());
        if let Some(prefix) = dir.parent() {
            dirs.push(prefix.join("lib/backdrive/plugins"));
        }
    }
    dirs
}
