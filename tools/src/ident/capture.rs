//! One run of an experiment through the real processes, recorded, and its sensor and command
//! channels read back: the raw data every identification tool works from.

use crate::experiment::preflight;
use crate::launch::{LaunchOptions, launch, stop_flag};
use crate::recording::reader::Recording;
use anyhow::{Context, bail};
use backdrive_core::config::{Experiment, plugin_search_dirs};
use backdrive_core::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};

/// Per-cycle data of one run through the real loop, read back from its recording.
#[derive(Debug, Clone)]
pub struct Capture {
    /// Control period [s].
    pub period_s: f64,
    /// Sensor samples in cycle order.
    pub sensor: Vec<SensorSample>,
    /// Commands in cycle order.
    pub command: Vec<ActuatorCommand>,
}

impl Capture {
    /// Joints of the bench, as its first sensor sample reports them.
    pub fn joint_count(&self) -> usize {
        self.sensor.first().map_or(0, |s| s.joint_count as usize)
    }

    /// Checks that the bench has joint `joint` (the tools' `--joint`); the error names the
    /// joint count.
    pub fn check_joint(&self, joint: usize) -> anyhow::Result<()> {
        let n = self.joint_count();
        if joint >= n.min(MAX_JOINTS) {
            let range = match n {
                0 => "none".to_string(),
                1 => "only joint 0".to_string(),
                n => format!("joints 0 to {}", n - 1),
            };
            bail!("--joint {joint}: the bench has {n} joint(s) ({range})");
        }
        Ok(())
    }
}

/// Runs `exp` (already loaded with overrides) through the real processes with a recorder into
/// a tempfile, reads the sensor and command channels back. Driver-agnostic: only what the
/// scheduler sees (encoders, commands), never the simulator's trace.
///
/// `what` names the run in messages (for example "the frequency-response excitation").
pub fn capture(exp: &Experiment, config_path: &Path, what: &str) -> anyhow::Result<Capture> {
    let dirs = plugin_search_dirs(exp, config_path.parent());
    preflight(exp, &dirs, &config_path.display().to_string())?;
    // Owner-only: tempfile's directories otherwise follow the umask.
    let dir = tempfile::Builder::new()
        .prefix("backdrive-capture-")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o700))
        .tempdir()
        .context("cannot create a temporary directory for the capture")?;
    let file = dir.path().join("capture.mcap");
    let opts = LaunchOptions {
        plugin_dirs: dirs,
        record: Some(file.clone()),
        ..Default::default()
    };
    let instance = unique_instance(exp);
    let stop = stop_flag();
    let r = launch(exp, &instance, &opts, &stop)
        .with_context(|| format!("running {what} ({})", config_path.display()))?;
    if r.scheduler.interrupted || r.driver_interrupted() {
        bail!("{what} was interrupted before it finished");
    }
    if r.scheduler.final_faulted {
        bail!(
            "{what} ended faulted: controller `{}` was retired (see `backdrive run {}`)",
            r.scheduler.final_controller,
            config_path.display()
        );
    }
    if let Some(p) = r.recording.as_ref().and_then(|rec| rec.problem.as_ref()) {
        bail!("{what}: the recording failed: {p}");
    }
    let rec = Recording::read(&file)?;
    if let Some(e) = &rec.error {
        bail!(
            "{what}: the recording {} is incomplete: {e}",
            file.display()
        );
    }
    if rec.sensor.is_empty() || rec.command.is_empty() {
        bail!("{what}: the recording has no sensor samples or no commands");
    }
    let (mut sensor, mut command) = (rec.sensor, rec.command);
    // Messages are written as they arrive; the tools index by cycle.
    sensor.sort_by_key(|s| s.cycle);
    command.sort_by_key(|c| c.cycle);
    Ok(Capture {
        period_s: exp.period_s(),
        sensor,
        command,
    })
}

/// The config's instance name, else one unique to this process and call (tests and tools may
/// capture several runs, one after another or at once).
fn unique_instance(exp: &Experiment) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    exp.instance.clone().unwrap_or_else(|| {
        format!(
            "id{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        )
    })
}
