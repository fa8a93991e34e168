//! A `set` checked against the bench before it reaches the loop.
//!
//! A plug-in parses parameters without knowing the bench (`parse_params` has no joint count),
//! so a per-joint list of the wrong length would pass it and reach the loop, where a
//! controller reads a list's last entry for the joints past its end. The merged parameters
//! therefore also create a throw-away controller of the same plug-in, with the `CreateInfo`
//! the running one got (the bench's joints, the task's period): whatever the plug-in refuses
//! at creation — a list of the wrong length, naming the parameter, the values given and the
//! joints — is refused here. Off the real-time path (the control thread, or start-up for the
//! schedule); the trial controller is destroyed at once and never started.

use super::cache::{PluginCache, task_info};
use crate::config::Experiment;
use crate::loader::{Plugin, PluginError};
use std::sync::Arc;

/// Whether `plugin` accepts `params` (JSON) for the bench `cache` creates controllers for,
/// in a task running every `every` base cycles; the error is the plug-in's creation error.
pub(super) fn check_set(
    cache: &PluginCache,
    exp: &Experiment,
    plugin: &Arc<Plugin>,
    params: &serde_json::Value,
    every: u32,
) -> Result<(), PluginError> {
    let info = task_info(exp, cache.joint_count(), every);
    plugin.create(&info, &params.to_string()).map(drop)
}
