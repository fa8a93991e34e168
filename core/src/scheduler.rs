//! The scheduler: owns the control loop, runs the active controller plug-in every cycle, and
//! swaps controllers or parameters at cycle boundaries without missing one.
//!
//! Each cycle the real-time thread takes the newest sensor sample, lets the controller compute
//! the command, and publishes it. The loop is triggered by the driver's samples (the driver's
//! clock is the bench's clock, as with a fieldbus master); in real-time mode the scheduler keeps
//! an ideal time grid anchored at the first sample and measures lateness and deadlines against it.
//!
//! A control thread ([`crate::control`]) serves requests, loads and creates controllers, and
//! hands ready objects to the real-time thread through lock-free queues. A swap is bumpless: the
//! new controller is started from the last sample and command (each plug-in primes its filters
//! from them), and for `blend_cycles` cycles the command moves linearly from the old
//! controller's output to the new one's.
//!
//! ```no_run
//! use backdrive_core::{config::Experiment, scheduler};
//! let exp = Experiment::load("configs/paper/proposed.ron".as_ref())?;
//! let dirs = backdrive_core::config::plugin_search_dirs(&exp, None);
//! let summary = scheduler::run_scheduler(&exp, "demo", &dirs)?;
//! println!("{} cycles, {} missed", summary.cycles, summary.missed_deadlines);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::abi::{CreateInfo, HISTORY};
use crate::clock;
use crate::config::{Change, ControllerConfig, Experiment, Mode};
use crate::control::{
    ControlEvent, ControlServer, Handoff, LiveStatus, Request, Retired, RtChange, RtDone,
    RtRefusal, event_kind, respond,
};
use crate::loader::{ControllerInstance, Plugin, PluginError, StepFault, resolve};
use crate::sample::{
    ActuatorCommand, COMMAND_FAULT, COMMAND_LAST, LoopStats, MAX_JOINTS, RecorderProgress,
    SENSOR_LAST, STATS_CHANGE, STATS_FAULT, STATS_MISSED, SensorSample,
};
use crate::stats::{Histogram, SchedulerSummary};
use crate::transport::{Names, Received, SchedulerPorts, TransportError, node, publisher};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Errors of a scheduler run.
#[derive(Debug, thiserror::Error)]
pub enum SchedulerError {
    /// Finding, loading or creating the controller failed.
    #[error(transparent)]
    Plugin(#[from] PluginError),
    /// Transport problem (names the service).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// No driver published a first sample.
    #[error(
        "no driver appeared on `{service}` within {timeout_s:.1} s (is the plant simulator or a hardware driver running with instance `{instance}`?)"
    )]
    NoDriver {
        /// Sensor service.
        service: String,
        /// Instance.
        instance: String,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// The driver stopped publishing mid-run.
    #[error(
        "driver stopped publishing on `{service}` after cycle {last_cycle} (waited {timeout_s:.1} s)"
    )]
    DriverLost {
        /// Sensor service.
        service: String,
        /// Last cycle received.
        last_cycle: u64,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// A scheduled change could not be prepared.
    #[error("schedule[{index}] (cycle {cycle}): {source}")]
    Schedule {
        /// Index in the schedule.
        index: usize,
        /// Its cycle.
        cycle: u64,
        /// Why.
        source: PluginError,
    },
}

/// Inode, size and modification time of a plug-in file.
type FileStamp = (u64, u64, std::time::SystemTime);

/// Loads plug-in files, each from its own copy, so that a rebuilt file at the same path is
/// really loaded again (dlopen of a path it already holds returns the old code).
pub struct PluginCache {
    dirs: Vec<PathBuf>,
    copies: PathBuf,
    n: u64,
    // Loaded files by (path, size, mtime): an unchanged file is not loaded again.
    loaded: HashMap<PathBuf, (FileStamp, std::sync::Weak<Plugin>)>,
}

impl PluginCache {
    /// A cache searching `dirs`.
    pub fn new(dirs: &[PathBuf]) -> Self {
        Self {
            dirs: dirs.to_vec(),
            copies: std::env::temp_dir().join(format!("backdrive-plugins-{}", std::process::id())),
            n: 0,
            loaded: HashMap::new(),
        }
    }

    /// The search directories.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }

    /// Resolves `name` and loads a private copy of its current file.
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
        self.n += 1;
        let file = path
            .file_name()
            .map_or("plugin.so".into(), |f| f.to_string_lossy().into_owned());
        let copy = self.copies.join(format!("{}-{file}", self.n));
        let copied =
            std::fs::create_dir_all(&self.copies).and_then(|_| std::fs::copy(&path, &copy));
        let plugin = match copied {
            // Once mapped, the copy can go: the mapping stays valid after unlink.
            Ok(_) => {
                let r = Plugin::load(&copy);
                let _ = std::fs::remove_file(&copy);
                r.map_err(|e| e.at(&path))?
            }
            // A read-only temp dir should not stop a bench: fall back to the original path.
            Err(_) => Plugin::load(&path)?,
        };
        if let Some(st) = stamp {
            self.loaded
                .insert(path.clone(), (st, Arc::downgrade(&plugin)));
        }
        Ok((plugin, path))
    }
}

impl Drop for PluginCache {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.copies);
    }
}

fn create_info(exp: &Experiment) -> CreateInfo {
    CreateInfo {
        period_s: exp.period_s(),
        joint_count: 1,
        reserved: 0,
    }
}

/// Loads the configured plug-in and creates the controller (off the real-time path).
pub fn load_controller(
    exp: &Experiment,
    plugin_dirs: &[PathBuf],
) -> Result<ControllerInstance, PluginError> {
    let mut cache = PluginCache::new(plugin_dirs);
    create(&mut cache, &exp.controller, exp).map(|(c, _)| c)
}

fn create(
    cache: &mut PluginCache,
    cc: &ControllerConfig,
    exp: &Experiment,
) -> Result<(ControllerInstance, PathBuf), PluginError> {
    let (plugin, path) = cache.load(&cc.plugin)?;
    let ctrl = plugin.create(&create_info(exp), &cc.params.to_string())?;
    Ok((ctrl, path))
}

/// What the control thread knows about the active controller.
#[derive(Debug, Clone)]
struct ActiveMeta {
    plugin: Option<Arc<Plugin>>,
    name: String,
    file: PathBuf,
    params: serde_json::Value,
    since: u64,
}

/// Merges `changes` (an object) into `params` (an object).
fn merge(params: &serde_json::Value, changes: &serde_json::Value) -> serde_json::Value {
    let mut p = params.clone();
    if let (Some(m), Some(c)) = (p.as_object_mut(), changes.as_object()) {
        for (k, v) in c {
            m.insert(k.clone(), v.clone());
        }
    }
    p
}

enum Origin {
    Client(crate::control::ActiveRequest, u64),
    Schedule,
}

struct PendingChange {
    origin: Origin,
    switch_to: Option<ActiveMeta>,
    set: Option<serde_json::Value>,
}

/// Counters the control thread reports at the end.
#[derive(Debug, Default)]
struct ControlReport {
    first_fault: Option<(u64, String)>,
    swaps: u64,
    param_changes: u64,
    refused: u64,
    latency_cycles: Vec<u64>,
}

struct ControlThread {
    exp: Experiment,
    instance: String,
    cache: PluginCache,
    handoff: Arc<Handoff>,
    live: Arc<LiveStatus>,
    active: ActiveMeta,
    // The active controller as it will be once every queued change has applied: a `set` merges
    // onto this, so two quick sets do not undo each other.
    queued: ActiveMeta,
    fallback: Option<ActiveMeta>,
    pending: HashMap<u64, PendingChange>,
    schedule: VecDeque<(u64, u64, RtChange)>,
    next_id: u64,
    report: ControlReport,
}

impl ControlThread {
    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// Prepares every scheduled change up front, tracking which plug-in will be active.
    fn prepare_schedule(&mut self) -> Result<(), SchedulerError> {
        let mut planned = self.active.clone();
        let schedule = self.exp.schedule.clone();
        for (index, sc) in schedule.iter().enumerate() {
            let id = self.id();
            let err = |source| SchedulerError::Schedule {
                index,
                cycle: sc.cycle,
                source,
            };
            match &sc.change {
                Change::Switch(cc) => {
                    let (inst, file) = create(&mut self.cache, cc, &self.exp).map_err(err)?;
                    let meta = ActiveMeta {
                        plugin: Some(Arc::clone(inst.plugin())),
                        name: inst.plugin().name().to_string(),
                        file,
                        params: cc.params.clone(),
                        since: sc.cycle,
                    };
                    planned = meta.clone();
                    self.pending.insert(
                        id,
                        PendingChange {
                            origin: Origin::Schedule,
                            switch_to: Some(meta),
                            set: None,
                        },
                    );
                    self.schedule
                        .push_back((sc.cycle, id, RtChange::Switch { id, inst }));
                }
                Change::Set(changes) => {
                    let merged = merge(&planned.params, changes);
                    let plugin = planned.plugin.clone().ok_or_else(|| {
                        err(PluginError::Call {
                            plugin: planned.name.clone(),
                            op: "set",
                            message: "no active controller".into(),
                        })
                    })?;
                    let params = plugin.parse_params(&merged.to_string()).map_err(err)?;
                    planned.params = merged.clone();
                    self.pending.insert(
                        id,
                        PendingChange {
                            origin: Origin::Schedule,
                            switch_to: None,
                            set: Some(merged),
                        },
                    );
                    self.schedule
                        .push_back((sc.cycle, id, RtChange::Params { id, params }));
                }
            }
        }
        Ok(())
    }

    fn feed_schedule(&mut self) {
        while let Some((cycle, id, ch)) = self.schedule.pop_front() {
            if let Err((c, ch)) = self.handoff.scheduled.push((cycle, ch)) {
                self.schedule.push_front((c, id, ch));
                break;
            }
        }
    }

    fn status(&self) -> serde_json::Value {
        let l = &self.live;
        serde_json::json!({
            "ok": true,
            "instance": self.instance,
            "rate_hz": self.exp.rate_hz,
            "mode": format!("{:?}", self.exp.mode),
            "cycle": l.cycle.load(Ordering::Relaxed),
            "cycles": l.cycles.load(Ordering::Relaxed),
            "missed_deadlines": l.missed.load(Ordering::Relaxed),
            "faults": l.faults.load(Ordering::Relaxed),
            "first_fault": self.report.first_fault,
            "max_compute_us": l.max_compute_ns.load(Ordering::Relaxed) as f64 / 1e3,
            "max_change_compute_us": l.max_change_compute_ns.load(Ordering::Relaxed) as f64 / 1e3,
            "swaps": self.report.swaps,
            "param_changes": self.report.param_changes,
            "refused": self.report.refused,
            "active": {
                "plugin": self.active.name,
                "file": self.active.file,
                "params": self.active.params,
                "since_cycle": self.active.since,
                "state": if self.active.plugin.is_some() { "active" } else { "faulted (zero torque)" },
            },
            "fallback": self.fallback.as_ref().map(|f| serde_json::json!({"plugin": f.name, "params": f.params, "state": "configured"})),
        })
    }

    fn list(&self) -> serde_json::Value {
        let mut available = Vec::new();
        for d in self.cache.dirs() {
            let Ok(rd) = std::fs::read_dir(d) else {
                continue;
            };
            let mut files: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
            files.sort();
            for f in files {
                let name = f
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let Some(stem) = name
                    .strip_prefix(std::env::consts::DLL_PREFIX)
                    .and_then(|n| n.strip_suffix(std::env::consts::DLL_SUFFIX))
                else {
                    continue;
                };
                // Checking the ABI means loading it; plug-in directories hold trusted code.
                let check = match Plugin::load(&f) {
                    Ok(p) => {
                        serde_json::json!({"name": stem, "file": f, "controller": p.name(), "version": p.version(), "abi": "ok"})
                    }
                    Err(e) => serde_json::json!({"name": stem, "file": f, "abi": e.to_string()}),
                };
                available.push(check);
            }
        }
        let mut loaded = vec![
            serde_json::json!({"plugin": self.active.name, "file": self.active.file, "state": "active"}),
        ];
        if let Some(f) = &self.fallback {
            loaded.push(serde_json::json!({"plugin": f.name, "file": f.file, "state": "configured (fallback)"}));
        }
        serde_json::json!({"ok": true, "loaded": loaded, "available": available, "dirs": self.cache.dirs()})
    }

    fn refuse(&mut self, req: crate::control::ActiveRequest, why: String) {
        self.report.refused += 1;
        respond(req, &serde_json::json!({"ok": false, "error": why}));
    }

    fn handle(&mut self, req: crate::control::ActiveRequest, body: Result<Request, String>) {
        let now = self.live.cycle.load(Ordering::Relaxed);
        let body = match body {
            Ok(b) => b,
            Err(e) => return self.refuse(req, e),
        };
        match body {
            Request::Status => respond(req, &self.status()),
            Request::List => respond(req, &self.list()),
            Request::Switch { plugin, params } => {
                let params = if params.is_null() {
                    serde_json::json!({})
                } else {
                    params
                };
                if !params.is_object() {
                    return self.refuse(req, "params must be a struct like (k_p: 1.0)".into());
                }
                let cc = ControllerConfig { plugin, params };
                match create(&mut self.cache, &cc, &self.exp) {
                    Err(e) => self.refuse(req, e.to_string()),
                    Ok((inst, file)) => {
                        let id = self.id();
                        let meta = ActiveMeta {
                            plugin: Some(Arc::clone(inst.plugin())),
                            name: inst.plugin().name().to_string(),
                            file,
                            params: cc.params.clone(),
                            since: 0,
                        };
                        if let Err(RtChange::Switch { inst, .. }) =
                            self.handoff.immediate.push(RtChange::Switch { id, inst })
                        {
                            drop(inst);
                            return self.refuse(req, "busy: too many changes in flight".into());
                        }
                        self.queued = meta.clone();
                        self.pending.insert(
                            id,
                            PendingChange {
                                origin: Origin::Client(req, now),
                                switch_to: Some(meta),
                                set: None,
                            },
                        );
                    }
                }
            }
            Request::Set { params } => {
                if !params.is_object() {
                    return self.refuse(req, "set takes name=value pairs".into());
                }
                let Some(plugin) = self.queued.plugin.clone() else {
                    return self.refuse(
                        req,
                        "no active controller (it faulted); switch to one first".into(),
                    );
                };
                let merged = merge(&self.queued.params, &params);
                match plugin.parse_params(&merged.to_string()) {
                    Err(e) => self.refuse(req, e.to_string()),
                    Ok(prepared) => {
                        let id = self.id();
                        if self
                            .handoff
                            .immediate
                            .push(RtChange::Params {
                                id,
                                params: prepared,
                            })
                            .is_err()
                        {
                            return self.refuse(req, "busy: too many changes in flight".into());
                        }
                        self.queued.params = merged.clone();
                        self.pending.insert(
                            id,
                            PendingChange {
                                origin: Origin::Client(req, now),
                                switch_to: None,
                                set: Some(merged),
                            },
                        );
                    }
                }
            }
        }
    }

    fn done(
        &mut self,
        d: RtDone,
        events: &iceoryx2::port::publisher::Publisher<crate::transport::Ipc, ControlEvent, ()>,
    ) {
        let publish = |cycle: u64, kind: u32, detail: serde_json::Value| {
            let _ = events.send_copy(ControlEvent::new(cycle, kind, &detail.to_string()));
        };
        match d {
            RtDone::Applied { id, cycle, retired } => {
                drop(retired); // freed here, off the real-time thread
                let Some(p) = self.pending.remove(&id) else {
                    return;
                };
                let answer;
                if let Some(mut meta) = p.switch_to {
                    meta.since = cycle;
                    self.report.swaps += 1;
                    answer = serde_json::json!({"ok": true, "op": "switch", "plugin": meta.name, "params": meta.params, "active_cycle": cycle});
                    publish(
                        cycle,
                        event_kind::SWITCH,
                        serde_json::json!({"plugin": meta.name, "params": meta.params}),
                    );
                    self.active = meta;
                } else {
                    let merged = p.set.unwrap_or_default();
                    self.report.param_changes += 1;
                    answer = serde_json::json!({"ok": true, "op": "set", "plugin": self.active.name, "params": merged, "active_cycle": cycle});
                    publish(
                        cycle,
                        event_kind::SET,
                        serde_json::json!({"plugin": self.active.name, "params": merged}),
                    );
                    self.active.params = merged;
                }
                if let Origin::Client(req, asked) = p.origin {
                    let mut a = answer;
                    a["requested_cycle"] = asked.into();
                    self.report.latency_cycles.push(cycle.saturating_sub(asked));
                    respond(req, &a);
                }
            }
            RtDone::Refused {
                id,
                cycle,
                reason,
                retired,
            } => {
                let why = match (&reason, &retired) {
                    (RtRefusal::StartFailed(_), Retired::Instance(i)) => {
                        format!(
                            "controller '{}' failed to start: {}",
                            i.plugin().name(),
                            i.start_error()
                        )
                    }
                    (RtRefusal::Panicked, _) => {
                        "the controller panicked while taking the parameters".into()
                    }
                    (RtRefusal::WrongPlugin, _) => {
                        "the active controller changed before the parameters could apply".into()
                    }
                    (RtRefusal::NoActive, _) => "no active controller".into(),
                    _ => format!("{reason:?}"),
                };
                drop(retired);
                // What was queued after the refused change no longer holds.
                self.queued = self.active.clone();
                self.report.refused += 1;
                publish(
                    cycle,
                    event_kind::REFUSED,
                    serde_json::json!({"reason": why}),
                );
                if let Some(PendingChange {
                    origin: Origin::Client(req, _),
                    ..
                }) = self.pending.remove(&id)
                {
                    respond(
                        req,
                        &serde_json::json!({"ok": false, "error": why, "cycle": cycle}),
                    );
                }
            }
            RtDone::Fault {
                cycle,
                kind,
                retired,
                fallback,
            } => {
                let (msg, name) = match &retired {
                    Retired::Instance(i) => (i.last_error(), i.plugin().name().to_string()),
                    _ => (String::new(), self.active.name.clone()),
                };
                let kind = match kind {
                    StepFault::Panic => "panic",
                    StepFault::Error => "error",
                };
                let text = format!("{kind} in controller '{name}': {msg}");
                if self.report.first_fault.is_none() {
                    self.report.first_fault = Some((cycle, text.clone()));
                }
                publish(
                    cycle,
                    event_kind::FAULT,
                    serde_json::json!({"error": text, "fallback": fallback}),
                );
                drop(retired);
                // A fallback that took over is used up.
                let fb = if fallback { self.fallback.take() } else { None };
                self.active = match fb {
                    Some(f) => ActiveMeta { since: cycle, ..f },
                    _ => ActiveMeta {
                        plugin: None,
                        name: "none (zero torque after fault)".into(),
                        file: PathBuf::new(),
                        params: serde_json::json!({}),
                        since: cycle,
                    },
                };
                self.queued = self.active.clone();
            }
        }
    }

    fn run(mut self) -> Result<ControlReport, SchedulerError> {
        let node = node(&format!("backdrive-control-{}", self.instance))?;
        let server = ControlServer::create(&node, &self.instance)?;
        let events =
            publisher::<ControlEvent>(&node, &Names::new(&self.instance).service("events"))?;
        loop {
            self.feed_schedule();
            while let Some(d) = self.handoff.done.pop() {
                self.done(d, &events);
            }
            while let Some((req, body)) = server.receive() {
                self.handle(req, body);
            }
            if self.live.finished.load(Ordering::Acquire) {
                while let Some(d) = self.handoff.done.pop() {
                    self.done(d, &events);
                }
                break;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        // Changes that never reached the loop: answer them.
        for (_, p) in self.pending.drain() {
            if let Origin::Client(req, _) = p.origin {
                respond(
                    req,
                    &serde_json::json!({"ok": false, "error": "the run ended before the change could apply"}),
                );
            }
        }
        Ok(self.report)
    }
}

/// Bumpless blend: an offset added to the new controller's output that decays to zero.
struct Blend {
    offset: [f64; MAX_JOINTS],
    // The old controller's output at the swap cycle, sent exactly (new + (old − new) need not
    // round to old).
    start: [f64; MAX_JOINTS],
    left: u32,
    total: u32,
}

impl Blend {
    /// Adds the part of the offset that would still apply this cycle to `u`.
    fn add_remaining(&self, u: &mut [f64; MAX_JOINTS]) {
        if self.left > 0 {
            let w = self.left as f64 / self.total as f64;
            for (x, o) in u.iter_mut().zip(&self.offset) {
                *x += o * w;
            }
        }
    }

    fn apply(&mut self, cmd: &mut ActuatorCommand) {
        if self.left > 0 && self.left == self.total {
            cmd.torque_ref = self.start;
            self.left -= 1;
        } else if self.left > 0 {
            let w = self.left as f64 / self.total as f64;
            for j in 0..MAX_JOINTS {
                cmd.torque_ref[j] += self.offset[j] * w;
            }
            self.left -= 1;
        }
    }
}

/// Runs the loop of instance `instance` for the configured number of cycles.
pub fn run_scheduler(
    exp: &Experiment,
    instance: &str,
    plugin_dirs: &[PathBuf],
) -> Result<SchedulerSummary, SchedulerError> {
    let mut cache = PluginCache::new(plugin_dirs);
    let (mut ctrl, file) = create(&mut cache, &exp.controller, exp)?;
    ctrl.start(&[], None)?;
    let active_meta = ActiveMeta {
        plugin: Some(Arc::clone(ctrl.plugin())),
        name: ctrl.plugin().name().to_string(),
        file: file.clone(),
        params: exp.controller.params.clone(),
        since: 0,
    };
    let (fallback, fallback_meta) = match &exp.fallback {
        Some(f) => {
            let (inst, file) = create(&mut cache, f, exp)?;
            let meta = ActiveMeta {
                plugin: Some(Arc::clone(inst.plugin())),
                name: inst.plugin().name().to_string(),
                file,
                params: f.params.clone(),
                since: 0,
            };
            (Some(inst), Some(meta))
        }
        None => (None, None),
    };
    let handoff = Arc::new(Handoff::default());
    let live = Arc::new(LiveStatus::default());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (exp2, inst2, h2, l2) = (
        exp.clone(),
        instance.to_string(),
        Arc::clone(&handoff),
        Arc::clone(&live),
    );
    // The control thread's iceoryx2 ports are not Send, so it is built inside the thread.
    let control = std::thread::Builder::new()
        .name("backdrive-control".into())
        .spawn(move || {
            let mut control = ControlThread {
                exp: exp2,
                instance: inst2,
                cache,
                handoff: h2,
                live: l2,
                queued: active_meta.clone(),
                active: active_meta,
                fallback: fallback_meta,
                pending: HashMap::new(),
                schedule: VecDeque::new(),
                next_id: 0,
                report: ControlReport::default(),
            };
            match control.prepare_schedule() {
                Ok(()) => {
                    let _ = ready_tx.send(None);
                    control.run()
                }
                Err(e) => {
                    let _ = ready_tx.send(Some(e));
                    Ok(ControlReport::default())
                }
            }
        })
        .expect("spawn control thread");
    match ready_rx.recv() {
        Ok(None) => {}
        Ok(Some(e)) => {
            let _ = control.join();
            return Err(e);
        }
        Err(_) => {
            let _ = control.join();
            return Err(SchedulerError::Plugin(PluginError::Call {
                plugin: exp.controller.plugin.clone(),
                op: "prepare",
                message: "the control thread died while preparing the schedule".into(),
            }));
        }
    }

    let summary = rt_loop(exp, instance, ctrl, fallback, &handoff, &live, &file);
    live.finished.store(true, Ordering::Release);
    let report = control
        .join()
        .unwrap_or_else(|_| Ok(ControlReport::default()));
    let mut summary = summary?;
    let report = report?;
    summary.first_fault = report.first_fault;
    summary.swaps = report.swaps;
    summary.param_changes = report.param_changes;
    summary.refused_changes = report.refused;
    if !report.latency_cycles.is_empty() {
        let l = &report.latency_cycles;
        summary.change_latency_cycles_max = l.iter().copied().max().unwrap_or(0);
        summary.change_latency_cycles_mean = l.iter().sum::<u64>() as f64 / l.len() as f64;
    }
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn rt_loop(
    exp: &Experiment,
    instance: &str,
    ctrl: ControllerInstance,
    mut fallback: Option<ControllerInstance>,
    handoff: &Handoff,
    live: &LiveStatus,
    file: &Path,
) -> Result<SchedulerSummary, SchedulerError> {
    let names = Names::new(instance);
    let node = node(&format!("backdrive-scheduler-{instance}"))?;
    let ports = SchedulerPorts::open(&node, &names, exp.wait)?;
    let stats_out = publisher::<LoopStats>(&node, &names.service("loop_stats"))?;
    let progress_in = crate::transport::subscriber::<RecorderProgress>(
        &node,
        &names.service("recorder_progress"),
    )?;
    let n = exp.cycles();
    let period_ns = (exp.period_s() * 1e9).round() as u64;
    let timeout = Duration::from_secs_f64(exp.startup_timeout_s);
    let blend_cycles = exp.blend_cycles;
    // Lockstep waits for a recorder that falls this far behind, so the recording stays
    // complete at any speed (well inside the subscriber queue depth).
    let pace_lag = (crate::transport::SUBSCRIBER_BUFFER / 4) as u64;
    let mut recorded: Option<u64> = None;
    let mut recorder_alive = true;

    let mut summary = SchedulerSummary {
        rate_hz: exp.rate_hz,
        mode: format!("{:?}", exp.mode),
        controller: ctrl.plugin().name().to_string(),
        controller_path: file.display().to_string(),
        ..Default::default()
    };
    let mut compute = Histogram::new();
    let mut change_compute = Histogram::new();
    let mut lateness = Histogram::new();
    let mut cycle_time = Histogram::new();
    let mut active: Option<ControllerInstance> = Some(ctrl);
    let mut last_cycle: Option<u64> = None;
    // Recent samples, oldest first, for bumpless starts.
    let mut history = [SensorSample::default(); HISTORY];
    let mut hist_len = 0usize;
    let mut last_cmd = ActuatorCommand::default();
    let mut due: Option<(u64, RtChange)> = None;
    let mut blend = Blend {
        offset: [0.0; MAX_JOINTS],
        start: [0.0; MAX_JOINTS],
        left: 0,
        total: blend_cycles.max(1),
    };
    let (mut t_anchor, mut t_first, mut t_prev) = (0u64, 0u64, 0u64);
    clock::tighten_timer_slack();

    // ---- real-time path: no allocation, no locks, no logging until the loop ends ----
    loop {
        while let Ok(Some(p)) = progress_in.receive() {
            recorded = Some(p.cycles_recorded);
        }
        if let (Mode::Lockstep, Some(r), true, Some(l)) =
            (exp.mode, recorded, recorder_alive, last_cycle)
            && l + 1 > r + pace_lag
        {
            // Pace on the recorder; a recorder that stops progressing for 2 s is taken as dead
            // and the loop goes on without it. Lockstep only: sleeping here is the one wait
            // outside the transport, and real-time mode never reaches it.
            let since = clock::now_ns();
            let mut r = r;
            while l + 1 > r + pace_lag {
                std::thread::sleep(Duration::from_micros(50));
                while let Ok(Some(p)) = progress_in.receive() {
                    r = p.cycles_recorded;
                }
                if clock::now_ns() - since > 2_000_000_000 {
                    recorder_alive = false;
                    summary.recorder_lost = true;
                    break;
                }
            }
            recorded = Some(r);
            summary.recorder_waits += 1;
        }
        let sample = match ports
            .sensor
            .wait_for(timeout, |s| last_cycle.is_none_or(|l| s.cycle > l))
        {
            Received::Message(s) => s,
            Received::Interrupted => {
                summary.interrupted = true;
                break;
            }
            Received::Timeout => {
                return Err(match last_cycle {
                    None => SchedulerError::NoDriver {
                        service: ports.sensor.service().to_string(),
                        instance: instance.to_string(),
                        timeout_s: exp.startup_timeout_s,
                    },
                    Some(l) => SchedulerError::DriverLost {
                        service: ports.sensor.service().to_string(),
                        last_cycle: l,
                        timeout_s: exp.startup_timeout_s,
                    },
                });
            }
        };
        // In real time take the newest sample; older ones are counted as skipped cycles.
        let sample = match exp.mode {
            Mode::Realtime => ports.sensor.newest().unwrap_or(sample),
            Mode::Lockstep => sample,
        };
        let t_start = clock::now_ns();
        let s: &SensorSample = &sample;
        // The ideal grid is anchored at the earliest arrival seen (cycle 0 is the handshake and
        // arrives before the driver's clock starts, so it does not count).
        let ideal_zero = t_start.saturating_sub(s.cycle * period_ns);
        if s.cycle == 1 || (s.cycle > 1 && ideal_zero < t_anchor) || last_cycle.is_none() {
            t_anchor = ideal_zero;
        }
        if last_cycle.is_some() {
            cycle_time.record(t_start - t_prev);
        } else {
            t_first = t_start;
        }
        let skipped = last_cycle.map_or(0, |l| (s.cycle - l).saturating_sub(1));
        if exp.mode == Mode::Realtime {
            summary.stale_samples += skipped;
            summary.missed_deadlines += skipped;
        }
        t_prev = t_start;
        let k = s.cycle;
        let last = s.status & SENSOR_LAST != 0 || k + 1 >= n;

        // Cycle boundary: apply at most one due change (scheduled ones at their cycle first).
        if due.is_none() {
            due = handoff.scheduled.pop();
        }
        let change = if due.as_ref().is_some_and(|(c, _)| *c <= k) {
            due.take().map(|(_, ch)| ch)
        } else {
            handoff.immediate.pop()
        };
        let mut outgoing: Option<(u64, ControllerInstance)> = None;
        let changed = change.is_some();
        match change {
            Some(RtChange::Switch { id, mut inst }) => {
                match inst.start_rt(&history[HISTORY - hist_len..], &last_cmd) {
                    Ok(()) => {
                        if let Some(old) = active.replace(inst) {
                            outgoing = Some((id, old));
                        } else {
                            let _ = handoff.done.push(RtDone::Applied {
                                id,
                                cycle: k,
                                retired: Retired::Nothing,
                            });
                        }
                    }
                    Err(f) => {
                        let _ = handoff.done.push(RtDone::Refused {
                            id,
                            cycle: k,
                            reason: RtRefusal::StartFailed(f),
                            retired: Retired::Instance(inst),
                        });
                    }
                }
            }
            Some(RtChange::Params { id, mut params }) => {
                let r = match active.as_mut() {
                    Some(a) => a
                        .swap_params(&mut params)
                        .map_err(|_| RtRefusal::WrongPlugin),
                    None => Err(RtRefusal::NoActive),
                };
                let _ = handoff.done.push(match r {
                    Ok(()) => RtDone::Applied {
                        id,
                        cycle: k,
                        retired: Retired::Params(params),
                    },
                    Err(reason) => RtDone::Refused {
                        id,
                        cycle: k,
                        reason,
                        retired: Retired::Params(params),
                    },
                });
            }
            None => {}
        }

        let mut cmd = ActuatorCommand::answering(s);
        // The old controller's output of this cycle is the blend's starting point; if it fails,
        // the last command (which already includes any running blend) is.
        let mut u_old = last_cmd.torque_ref;
        let mut old_ok = false;
        let swapped = outgoing.is_some();
        if let Some((id, mut old)) = outgoing.take() {
            let mut tmp = ActuatorCommand::answering(s);
            if old.step(s, &mut tmp).is_ok() {
                u_old = tmp.torque_ref;
                old_ok = true;
            }
            // Reported before a possible fault of the new controller below, so the control
            // thread sees the swap first.
            let _ = handoff.done.push(RtDone::Applied {
                id,
                cycle: k,
                retired: Retired::Instance(old),
            });
        }
        let mut fault: Option<StepFault> = None;
        match active.as_mut() {
            Some(a) => {
                if let Err(f) = a.step(s, &mut cmd) {
                    fault = Some(f);
                }
            }
            None => {
                cmd.status |= COMMAND_FAULT;
                summary.faults += 1;
                blend.left = 0;
            }
        }
        if let Some(f) = fault {
            summary.faults += 1;
            let faulted = active.take();
            cmd = ActuatorCommand::answering(s);
            let mut took_over = false;
            if let Some(mut fb) = fallback.take() {
                if fb
                    .start_rt(&history[HISTORY - hist_len..], &last_cmd)
                    .is_ok()
                    && fb.step(s, &mut cmd).is_ok()
                {
                    active = Some(fb);
                    took_over = true;
                } else {
                    cmd = ActuatorCommand::answering(s);
                    // Freed on the control thread, like every retired instance.
                    let _ = handoff.done.push(RtDone::Refused {
                        id: 0,
                        cycle: k,
                        reason: RtRefusal::StartFailed(StepFault::Error),
                        retired: Retired::Instance(fb),
                    });
                }
            }
            if !took_over {
                // Safe fallback: zero torque, flagged, until a controller is switched in.
                cmd.status |= COMMAND_FAULT;
                blend.left = 0;
            }
            let _ = handoff.done.push(RtDone::Fault {
                cycle: k,
                kind: f,
                retired: faulted.map_or(Retired::Nothing, Retired::Instance),
                fallback: took_over,
            });
            u_old = last_cmd.torque_ref;
            outgoing_blend(&mut blend, &u_old, &cmd, blend_cycles, took_over);
        } else if swapped {
            // A swap during a running blend continues what was actually commanded.
            if old_ok {
                blend.add_remaining(&mut u_old);
            }
            outgoing_blend(&mut blend, &u_old, &cmd, blend_cycles, true);
        }
        blend.apply(&mut cmd);
        if last {
            cmd.status |= COMMAND_LAST;
        }
        ports.command.publish(cmd)?;

        let t_end = clock::now_ns();
        let dt = t_end - t_start;
        let mut flags = 0;
        if changed || fault.is_some() {
            change_compute.record(dt);
            live.max_change_compute_ns.fetch_max(dt, Ordering::Relaxed);
        } else {
            compute.record(dt);
            live.max_compute_ns.fetch_max(dt, Ordering::Relaxed);
        }
        let mut late = 0;
        match exp.mode {
            Mode::Lockstep => {
                if dt > period_ns {
                    summary.missed_deadlines += 1;
                    flags |= STATS_MISSED;
                }
            }
            Mode::Realtime => {
                let ideal = t_anchor + k * period_ns;
                late = t_start.saturating_sub(ideal);
                lateness.record(late);
                if t_end > ideal + period_ns {
                    summary.missed_deadlines += 1;
                    flags |= STATS_MISSED;
                }
            }
        }
        if changed {
            flags |= STATS_CHANGE;
        }
        if fault.is_some() {
            flags |= STATS_FAULT;
        }
        let _ = stats_out.send_copy(LoopStats {
            cycle: k,
            t_start_ns: t_start,
            compute_ns: dt,
            lateness_ns: late,
            flags,
            skipped: skipped as u32,
        });
        summary.cycles += 1;
        if last_cycle.is_none() {
            // From here on the loop is in steady state: count what it allocates.
            crate::rtcheck::enter();
        }
        last_cycle = Some(k);
        history.copy_within(1.., 0);
        history[HISTORY - 1] = *s;
        hist_len = (hist_len + 1).min(HISTORY);
        last_cmd = cmd;
        live.cycle.store(k, Ordering::Relaxed);
        live.cycles.store(summary.cycles, Ordering::Relaxed);
        live.missed
            .store(summary.missed_deadlines, Ordering::Relaxed);
        live.faults.store(summary.faults, Ordering::Relaxed);
        drop(sample);
        if last {
            break;
        }
    }
    // ---- end of real-time path ----
    crate::rtcheck::leave();
    summary.rt_allocations = crate::rtcheck::count();
    // A scheduled change that never came due is handed back to be freed here.
    drop(due);
    summary.wall_s = (clock::now_ns() - t_first) as f64 * 1e-9;
    summary.compute = compute.summary();
    summary.change_compute = change_compute.summary();
    summary.lateness = lateness.summary();
    summary.cycle_time = cycle_time.summary();
    if let Some(a) = &active {
        summary.final_controller = a.plugin().name().to_string();
    }
    Ok(summary)
}

fn outgoing_blend(
    blend: &mut Blend,
    u_old: &[f64; MAX_JOINTS],
    cmd: &ActuatorCommand,
    cycles: u32,
    on: bool,
) {
    if on && cycles > 0 {
        for ((o, old), new) in blend.offset.iter_mut().zip(u_old).zip(&cmd.torque_ref) {
            *o = old - new;
        }
        blend.start = *u_old;
        blend.left = cycles;
        blend.total = cycles;
    }
}
