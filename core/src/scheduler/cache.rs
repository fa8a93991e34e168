//! Plug-in loading for the scheduler, off the real-time thread: every file is checked and
//! loaded from its own private image ([`Plugin::load`]), and controllers are created from their
//! config.

use super::SchedulerError;
use super::graph::{Graph, Task};
use super::handoff::RtController;
use crate::abi::CreateInfo;
use crate::config::{ControllerConfig, Experiment, GraphConfig, TaskConfig, TaskPorts};
use crate::loader::{ControllerInstance, Plugin, PluginError, resolve};
use crate::sample::{MAX_JOINTS, SensorSample};
use crate::transport::{Inbox, Ipc, Received};
use iceoryx2::sample::Sample;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Inode, size and modification time of a plug-in file.
type FileStamp = (u64, u64, std::time::SystemTime);

/// Loads plug-in files; each load maps its own in-memory image of the file (see
/// [`Plugin::load`]), so a rebuilt file at the same path is really loaded again (dlopen of a
/// path it already holds would return the old code) and nothing is written to disk.
pub struct PluginCache {
    dirs: Vec<PathBuf>,
    // Loaded files by (path, size, mtime): an unchanged file is not loaded again.
    loaded: HashMap<PathBuf, (FileStamp, std::sync::Weak<Plugin>)>,
    /// Joints of the bench, for every controller created through this cache.
    joint_count: u32,
}

impl PluginCache {
    /// A cache searching `dirs`.
    pub fn new(dirs: &[PathBuf]) -> Self {
        Self {
            dirs: dirs.to_vec(),
            loaded: HashMap::new(),
            joint_count: 1,
        }
    }

    /// Controllers created from now on drive `joints` joints (clamped to 1..=`MAX_JOINTS`;
    /// 1 until set).
    pub fn set_joint_count(&mut self, joints: u32) {
        self.joint_count = joints.clamp(1, MAX_JOINTS as u32);
    }

    /// The joint count controllers are created with.
    pub fn joint_count(&self) -> u32 {
        self.joint_count
    }

    /// The search directories.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }

    /// Resolves `name` and loads a private image of its current file.
    pub fn load(&mut self, name: &str) -> Result<(Arc<Plugin>, PathBuf), PluginError> {
        let path = resolve(name, &self.dirs)?;
        let stamp = std::fs::metadata(&path).ok().and_then(|m| {
            use std::os::unix::fs::MetadataExt;
            Some((m.ino(), m.len(), m.modified().ok()?))
        });
        if let (Some(st), Some((seen, weak))) = (stamp, self.loaded.get(&path))
            && st == *seen
            && let Some(p) = weak.upgrade()
        {
            return Ok((p, path));
        }
        let plugin = Plugin::load(&path)?;
        if let Some(st) = stamp {
            self.loaded
                .insert(path.clone(), (st, Arc::downgrade(&plugin)));
        }
        Ok((plugin, path))
    }
}

/// What a controller of a bench of `joint_count` joints is created with.
pub fn create_info(exp: &Experiment, joint_count: u32) -> CreateInfo {
    CreateInfo {
        period_s: exp.period_s(),
        joint_count,
        reserved: 0,
    }
}

/// The driver's next sample (the handshake's sample 0, which the driver republishes until it
/// is answered, or a running driver's next one) on the loop's own subscriber `sensor`, waited
/// for while another thread loads the controller: each controller is then created for the
/// bench's joints (the sample's `joint_count`), and the loop starts from that very sample, so
/// the process needs no node or subscriber of its own for it. Off the real-time path. `None`
/// when a signal came first (the loop then stops on the same signal) or when `give_up` was
/// raised (the loading failed: its error is the one reported); no driver within the start-up
/// timeout is [`SchedulerError::NoDriver`], as in the loop.
pub(super) fn first_sample(
    sensor: &Inbox<SensorSample>,
    exp: &Experiment,
    instance: &str,
    give_up: &AtomicBool,
) -> Result<Option<Sample<Ipc, SensorSample, ()>>, SchedulerError> {
    // Short slices (polled, no event: see `Inbox::wait_for`) so a failed load is noticed.
    const SLICE: Duration = Duration::from_millis(5);
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(exp.startup_timeout_s);
    loop {
        match sensor.wait_for(SLICE, |_| true) {
            Received::Message(s) => return Ok(Some(s)),
            Received::Interrupted => return Ok(None),
            Received::Timeout => {}
        }
        if give_up.load(Ordering::Relaxed) {
            return Ok(None);
        }
        if start.elapsed() > timeout {
            return Err(SchedulerError::NoDriver {
                service: sensor.service().to_string(),
                instance: instance.to_string(),
                timeout_s: exp.startup_timeout_s,
            });
        }
    }
}

/// What a graph task is created with: the bench's joints, the base period times its `every`.
pub(super) fn task_info(exp: &Experiment, joint_count: u32, every: u32) -> CreateInfo {
    let mut info = create_info(exp, joint_count);
    info.period_s = exp.period_s() * every.max(1) as f64;
    info
}

/// A graph task's controller, created from its config (for the graph, or to swap it in).
pub fn create_task(
    cache: &mut PluginCache,
    task: &TaskConfig,
    exp: &Experiment,
) -> Result<(ControllerInstance, PathBuf), PluginError> {
    let joints = cache.joint_count();
    let (plugin, path) = cache.load(&task.plugin)?;
    let mut ctrl = plugin.create(
        &task_info(exp, joints, task.every),
        &task.params.to_string(),
    )?;
    ctrl.set_every(task.every.into());
    Ok((ctrl, path))
}

/// Loads every task's plug-in, creates the controllers and binds their declared ports to the
/// graph's slots (off the real-time path). Returns the graph and each task's file.
pub fn create_graph(
    cache: &mut PluginCache,
    graph: &GraphConfig,
    exp: &Experiment,
) -> Result<(RtController, Vec<PathBuf>), SchedulerError> {
    let plan = graph.plan().map_err(SchedulerError::Graph)?;
    let mut made = Vec::with_capacity(graph.tasks.len());
    for t in &graph.tasks {
        made.push(create_task(cache, t, exp)?);
    }
    let ports: Vec<TaskPorts<'_>> = made
        .iter()
        .map(|(c, _)| {
            let p = c.plugin();
            TaskPorts {
                plugin: p.name(),
                inputs: &p.ports().inputs,
                outputs: &p.ports().outputs,
            }
        })
        .collect();
    let slots = plan.bind(graph, &ports).map_err(SchedulerError::Graph)?;
    drop(ports);
    let mut files = Vec::with_capacity(made.len());
    let tasks = made
        .into_iter()
        .zip(slots)
        .zip(&graph.tasks)
        .map(|(((ctrl, file), s), t)| {
            files.push(file);
            Task::new(ctrl, s, t.every, t.phase)
        })
        .collect();
    Ok((Graph::new(tasks, &plan.order, plan.torque), files))
}

/// Loads the configured plug-in and creates the controller (off the real-time path).
pub fn load_controller(
    exp: &Experiment,
    plugin_dirs: &[PathBuf],
) -> Result<ControllerInstance, PluginError> {
    let mut cache = PluginCache::new(plugin_dirs);
    create(&mut cache, &exp.controller, exp).map(|(c, _)| c)
}

/// Loads `cc.plugin` through `cache` and creates a controller with `cc.params`.
pub fn create(
    cache: &mut PluginCache,
    cc: &ControllerConfig,
    exp: &Experiment,
) -> Result<(ControllerInstance, PathBuf), PluginError> {
    let (plugin, path) = cache.load(&cc.plugin)?;
    let info = create_info(exp, cache.joint_count);
    let ctrl = plugin.create(&info, &cc.params.to_string())?;
    Ok((ctrl, path))
}
