//! `run --live`: the live view (`backdrive live`) started beside the bench, like the
//! recorder, and stopped and reaped with it (dropping its [`Proc`] does both).

use super::process::Proc;
use super::{LaunchOptions, sibling};
use anyhow::bail;
use backdrive_core::config::Experiment;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// With `opts.live`, starts `backdrive live` for `instance` on that address with the run's
/// experiment `cfg` (for ε) and waits until it subscribes and listens (before the bench
/// starts, like the recorder); logs the address Foxglove connects to.
pub(super) fn start(
    exp: &Experiment,
    cfg: &Path,
    instance: &str,
    opts: &LaunchOptions,
    stop: &AtomicBool,
) -> anyhow::Result<Option<Proc>> {
    let Some(addr) = opts.live else {
        return Ok(None);
    };
    let mut c = Command::new(sibling("backdrive")?);
    c.arg("live")
        .arg("--instance")
        .arg(instance)
        .arg("--addr")
        .arg(addr.to_string())
        .arg("--config")
        .arg(cfg)
        .stdout(Stdio::piped());
    let mut p = Proc::spawn_with("live", &mut c, opts.forward_stderr)?;
    let timeout = Duration::from_secs_f64(exp.startup_timeout_s);
    let line = p.first_line(timeout, stop, "the live view was starting")?;
    match line
        .as_deref()
        .and_then(|l| l.trim().strip_prefix(crate::live::READY_PREFIX))
    {
        Some(url) => {
            tracing::info!(
                "backdrive: live view on {url} (Foxglove: Open connection → Foxglove WebSocket)"
            );
            Ok(Some(p))
        }
        None => {
            p.stop(Duration::from_secs(2));
            bail!("the live view did not start: {}", p.message());
        }
    }
}
