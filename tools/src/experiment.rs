//! Preparing an experiment for a command: the config with the command line's overrides, and
//! the check, before any process starts, that its controllers load.

use anyhow::Context;
use backdrive_core::config::{Experiment, Override};
use std::path::{Path, PathBuf};

/// Checks, before any process starts, that every controller the experiment names (active,
/// fallback, scheduled) loads and accepts its parameters; errors name the config field.
pub fn preflight(exp: &Experiment, dirs: &[PathBuf], origin: &str) -> anyhow::Result<()> {
    use backdrive_core::config::Change;
    let check =
        |field: &str, cc: &backdrive_core::config::ControllerConfig| -> anyhow::Result<()> {
            let path = backdrive_core::loader::resolve(&cc.plugin, dirs)
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.plugin`: {e}"))?;
            let plugin = backdrive_core::loader::Plugin::load(&path)
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.plugin`: {e}"))?;
            plugin
                .parse_params(&cc.params.to_string())
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.params`: {e}"))?;
            Ok(())
        };
    check("controller", &exp.controller)?;
    if let Some(f) = &exp.fallback {
        check("fallback", f)?;
    }
    for (i, c) in exp.schedule.iter().enumerate() {
        if let Change::Switch(cc) = &c.change {
            check(&format!("schedule[{i}].change"), cc)?;
        }
    }
    Ok(())
}

/// Loads a config and applies `--set`-style overrides (validated like the file).
pub fn load_experiment(
    path: &Path,
    set: &[String],
    mode: Option<&str>,
    duration: Option<f64>,
) -> anyhow::Result<(Experiment, Vec<Override>)> {
    let exp = backdrive_plant_sim::load_experiment(path)?;
    let mut overrides: Vec<Override> = set.iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
    if let Some(m) = mode {
        let v = if m == "realtime" {
            "Realtime"
        } else {
            "Lockstep"
        };
        overrides.push(format!("mode={v}").parse()?);
    }
    if let Some(d) = duration {
        overrides.push(format!("duration_s={d}").parse()?);
    }
    let exp = if overrides.is_empty() {
        exp
    } else {
        backdrive_plant_sim::with_overrides(&exp, &overrides)
            .with_context(|| format!("applying overrides to {}", path.display()))?
    };
    Ok((exp, overrides))
}
