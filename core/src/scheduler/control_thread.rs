//! The scheduler's control thread: serves requests, prepares the schedule, and hands ready
//! changes to the real-time thread. Everything that allocates, loads or parses happens here.

use super::SchedulerError;
use super::cache::{PluginCache, create};
use super::control_start::ControlPorts;
use super::graph::{Graph, GraphChange};
use super::handoff::{Handoff, LiveStatus, RtChange};
use super::plan::{ActiveMeta, Plan};
use super::set_check::check_set;
use crate::config::{Change, ControllerConfig, Experiment};
use crate::control::{
    ActiveRequest, Answer, AvailablePlugin, ControlEvent, ControlServer, Event, Listing, Request,
    Status, respond,
};
use crate::incident::{Incident, IncidentKind};
use crate::loader::{Plugin, PluginError};
use crate::transport::{Ipc, Optional, PROGRESS_PERIOD, Progress};
use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Who asked for a change.
pub(super) enum Origin {
    /// A client, at the given cycle; answered when the change applied or was refused.
    Client(ActiveRequest, u64),
    /// The experiment's schedule.
    Schedule,
}

/// Poll period of the control thread while it has work in flight.
const POLL_BUSY: Duration = Duration::from_micros(100);
/// Poll period of an idle control thread: a client's request waits at most this long.
const POLL_IDLE: Duration = Duration::from_millis(1);

/// A change handed to the real-time thread, waiting for its outcome.
pub(super) struct PendingChange {
    pub(super) origin: Origin,
    /// The controller a switch brings in (none for a set).
    pub(super) switch_to: Option<ActiveMeta>,
    /// The full parameters a set brings in.
    pub(super) set: Option<serde_json::Value>,
    /// A change of one task of a graph (switch or set `--task`).
    pub(super) task: Option<super::tasks::TaskUpdate>,
}

/// The process name in the scheduler's incidents.
pub(super) const SCHEDULER: &str = "backdrive-scheduler";

/// Counters the control thread reports at the end.
#[derive(Debug, Default)]
pub(super) struct ControlReport {
    pub(super) first_fault: Option<(u64, String)>,
    /// Every fault, take-over and refusal, in the order they happened.
    pub(super) incidents: Vec<Incident>,
    /// The active controller at the end, and whether none was (zero torque after a fault).
    pub(super) final_controller: String,
    pub(super) final_faulted: bool,
    pub(super) swaps: u64,
    pub(super) param_changes: u64,
    pub(super) refused: u64,
    pub(super) latency_cycles: Vec<u64>,
}

/// The publisher of control events.
pub(super) type Events = iceoryx2::port::publisher::Publisher<Ipc, ControlEvent, ()>;

/// What the control thread starts from; sent to its thread (the thread's own state is not
/// `Send`: it holds iceoryx2 requests).
pub(super) struct ControlParts {
    pub(super) exp: Experiment,
    pub(super) instance: String,
    pub(super) cache: PluginCache,
    pub(super) handoff: Arc<Handoff>,
    pub(super) live: Arc<LiveStatus>,
    pub(super) plan: Plan,
    /// The tasks of a graph of several (none for a single controller).
    pub(super) tasks: Option<super::tasks::TaskBook>,
}

/// State of the control thread.
pub(super) struct ControlThread {
    pub(super) setup: ControlParts,
    pub(super) pending: HashMap<u64, PendingChange>,
    pub(super) schedule: VecDeque<(u64, RtChange)>,
    pub(super) next_id: u64,
    pub(super) report: ControlReport,
    /// Cycle of a panic in `swap_params`: the fault that follows has no step message.
    pub(super) params_panic: Option<u64>,
    /// Refusals made here, to publish on `events` (the publisher lives in `run`).
    refused_out: Vec<(u64, String)>,
    /// The tasks of a graph of several, while that graph runs.
    pub(super) tasks: Option<super::tasks::TaskBook>,
}

impl ControlThread {
    /// A control thread from its parts, with nothing pending.
    pub(super) fn new(mut setup: ControlParts) -> Self {
        let tasks = setup.tasks.take();
        Self {
            tasks,
            setup,
            pending: HashMap::new(),
            schedule: VecDeque::new(),
            next_id: 0,
            report: ControlReport::default(),
            params_panic: None,
            refused_out: Vec::new(),
        }
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// A new change id.
    pub(super) fn next_change_id(&mut self) -> u64 {
        self.id()
    }

    /// Prepares every scheduled change up front, tracking which plug-in will be active.
    pub(super) fn prepare_schedule(&mut self) -> Result<(), SchedulerError> {
        let mut planned = self.setup.plan.active.clone();
        let schedule = self.setup.exp.schedule.clone();
        for (index, sc) in schedule.iter().enumerate() {
            if self.schedule_task_change(index, sc)? {
                continue;
            }
            let id = self.id();
            let err = |source| SchedulerError::Schedule {
                index,
                cycle: sc.cycle,
                source,
            };
            let (change, pending) = match &sc.change {
                Change::Switch(cc) => {
                    let (inst, file) =
                        create(&mut self.setup.cache, cc, &self.setup.exp).map_err(err)?;
                    let inst = Graph::single(inst);
                    let meta = ActiveMeta {
                        since: sc.cycle,
                        ..ActiveMeta::of(&inst, file, cc.params.clone())
                    };
                    planned = meta.clone();
                    (RtChange::Switch { id, inst }, (Some(meta), None))
                }
                Change::Set(changes) => {
                    let merged = crate::config::merge_params(&planned.params, changes);
                    let plugin = planned.plugin.clone().ok_or_else(|| {
                        err(PluginError::Call {
                            plugin: planned.name.clone(),
                            op: "set",
                            message: "no active controller".into(),
                        })
                    })?;
                    let params = plugin.parse_params(&merged.to_string()).map_err(err)?;
                    let exp = &self.setup.exp;
                    check_set(&self.setup.cache, exp, &plugin, &merged, 1).map_err(err)?;
                    let params = GraphChange::Params { task: 0, params };
                    planned.params = merged.clone();
                    (RtChange::Params { id, params }, (None, Some(merged)))
                }
            };
            self.pending.insert(
                id,
                PendingChange {
                    origin: Origin::Schedule,
                    switch_to: pending.0,
                    set: pending.1,
                    task: None,
                },
            );
            self.schedule.push_back((sc.cycle, change));
        }
        // Before the loop starts: a change due at an early cycle must not wait for this
        // thread's node and server to be created (a lockstep run is there in milliseconds).
        self.feed_schedule();
        Ok(())
    }

    /// Moves prepared scheduled changes into the hand-off queue as far as it takes them.
    fn feed_schedule(&mut self) {
        while let Some(item) = self.schedule.pop_front() {
            if let Err(item) = self.setup.handoff.scheduled.push(item) {
                self.schedule.push_front(item);
                break;
            }
        }
    }

    fn status(&self) -> Answer {
        let l = &self.setup.live;
        let us = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed) as f64 / 1e3;
        Answer::Status(Box::new(Status {
            instance: self.setup.instance.clone(),
            rate_hz: self.setup.exp.rate_hz,
            mode: format!("{:?}", self.setup.exp.mode),
            joints: self.setup.cache.joint_count(),
            cycle: l.cycle.load(Ordering::Relaxed),
            cycles: l.cycles.load(Ordering::Relaxed),
            missed_deadlines: l.missed.load(Ordering::Relaxed),
            faults: l.faults.load(Ordering::Relaxed),
            first_fault: self.report.first_fault.clone(),
            max_compute_us: us(&l.max_compute_ns),
            max_change_compute_us: us(&l.max_change_compute_ns),
            swaps: self.report.swaps,
            param_changes: self.report.param_changes,
            refused: self.report.refused,
            active: self.setup.plan.active_status(),
            fallback: self.setup.plan.fallback_status(),
            tasks: self.task_statuses(),
            driver: self.setup.exp.driver.clone(),
        }))
    }

    fn list(&self) -> Answer {
        let dirs = self.setup.cache.dirs();
        Answer::List(Listing {
            loaded: self.loaded(),
            available: dirs.iter().flat_map(|d| available_in(d)).collect(),
            dirs: dirs.to_vec(),
        })
    }

    /// Refuses `req`, and records the refusal as an incident and for `events`.
    pub(super) fn refuse(&mut self, req: ActiveRequest, why: impl Into<String>) {
        let why = why.into();
        let cycle = self.setup.live.cycle.load(Ordering::Relaxed);
        self.report.refused += 1;
        self.report
            .incidents
            .push(Incident::new(cycle, IncidentKind::Refused, SCHEDULER, &why));
        self.refused_out.push((cycle, why.clone()));
        respond(req, &Answer::refused(why));
    }

    /// Samples the loop's counters onto `progress` (nothing before the first cycle).
    fn publish_progress(&self, progress: &Optional<Progress>) {
        let l = &self.setup.live;
        let cycles = l.cycles.load(Ordering::Relaxed);
        if cycles > 0 {
            progress.publish(Progress {
                cycles,
                cycle: l.cycle.load(Ordering::Relaxed),
                driver_cycle: l.driver_cycle.load(Ordering::Relaxed),
            });
        }
    }

    /// Publishes the refusals made since the last call.
    fn publish_refusals(&mut self, events: &Events) {
        for (cycle, reason) in self.refused_out.drain(..) {
            super::outcomes::publish(events, cycle, &Event::Refused { reason });
        }
    }

    fn handle(&mut self, req: ActiveRequest, body: Result<Request, String>) {
        let now = self.setup.live.cycle.load(Ordering::Relaxed);
        let body = match body {
            Ok(b) => b,
            Err(e) => return self.refuse(req, e),
        };
        match body {
            Request::Status => respond(req, &self.status()),
            Request::List => respond(req, &self.list()),
            Request::Switch { plugin, params } => match &self.tasks {
                Some(book) => {
                    let why = book.name_one();
                    self.refuse(req, why)
                }
                None => self.switch(req, now, plugin, params),
            },
            Request::Set { params } => match &self.tasks {
                Some(book) => {
                    let why = book.name_one();
                    self.refuse(req, why)
                }
                None => self.set(req, now, &params),
            },
            Request::SwitchTask {
                task,
                plugin,
                params,
            } => self.switch_task(req, now, &task, plugin, params),
            Request::SetTask { task, params } => self.set_task(req, now, &task, &params),
        }
    }

    pub(super) fn switch(
        &mut self,
        req: ActiveRequest,
        now: u64,
        plugin: String,
        params: serde_json::Value,
    ) {
        let params = if params.is_null() {
            serde_json::json!({})
        } else {
            params
        };
        if !params.is_object() {
            return self.refuse(req, "params must be a struct like (k_p: 1.0)");
        }
        let cc = ControllerConfig { plugin, params };
        let (inst, file) = match create(&mut self.setup.cache, &cc, &self.setup.exp) {
            Ok(x) => x,
            Err(e) => return self.refuse(req, e.to_string()),
        };
        let id = self.id();
        let inst = Graph::single(inst);
        let meta = ActiveMeta::of(&inst, file, cc.params);
        if let Err(busy) = self.setup.handoff.offer(RtChange::Switch { id, inst }) {
            return self.refuse(req, busy);
        }
        self.setup.plan.queue_switch(meta.clone());
        self.pend(id, Origin::Client(req, now), Some(meta), None);
    }

    pub(super) fn set(&mut self, req: ActiveRequest, now: u64, changes: &serde_json::Value) {
        let merged = match self.setup.plan.merged_set(changes) {
            Ok(m) => m,
            Err(e) => return self.refuse(req, e),
        };
        let Some(plugin) = self.setup.plan.queued.plugin.clone() else {
            return self.refuse(
                req,
                "no active controller (it faulted); switch to one first",
            );
        };
        let params = match plugin.parse_params(&merged.to_string()) {
            Ok(p) => p,
            Err(e) => return self.refuse(req, e.to_string()),
        };
        let every = self.task_statuses()[0].every;
        let exp = &self.setup.exp;
        if let Err(e) = check_set(&self.setup.cache, exp, &plugin, &merged, every) {
            return self.refuse(req, e.to_string());
        }
        let id = self.id();
        let params = GraphChange::Params { task: 0, params };
        if let Err(busy) = self.setup.handoff.offer(RtChange::Params { id, params }) {
            return self.refuse(req, busy);
        }
        self.setup.plan.queue_set(merged.clone());
        self.pend(id, Origin::Client(req, now), None, Some(merged));
    }

    fn pend(
        &mut self,
        id: u64,
        origin: Origin,
        switch_to: Option<ActiveMeta>,
        set: Option<serde_json::Value>,
    ) {
        let p = PendingChange {
            origin,
            switch_to,
            set,
            task: None,
        };
        self.pending.insert(id, p);
    }

    /// How long the thread sleeps between polls: short while changes are still to be fed or
    /// a client waits for an answer, long otherwise. Every wake-up of this thread takes a CPU
    /// from the loop or its driver for a moment (two cores, two busy processes), so an idle
    /// control thread wakes rarely.
    fn poll_period(&self) -> Duration {
        let busy = !self.schedule.is_empty()
            || self
                .pending
                .values()
                .any(|p| matches!(p.origin, Origin::Client(..)));
        if busy { POLL_BUSY } else { POLL_IDLE }
    }

    /// Serves on `ports` until the real-time loop has finished, then answers what never
    /// applied.
    pub(super) fn run(mut self, ports: ControlPorts) -> Result<ControlReport, SchedulerError> {
        let ControlPorts {
            events,
            progress,
            node,
        } = ports;
        // Only now may clients connect. Made with the other ports before the loop started, it
        // took requests that then applied in the loop's first cycles, and graph_signals failed
        // 3 runs in 4: its recording replayed one of its two live changes.
        let server = ControlServer::create(&node, &self.setup.instance)?;
        let mut sampled = std::time::Instant::now();
        loop {
            if sampled.elapsed() >= PROGRESS_PERIOD {
                sampled = std::time::Instant::now();
                self.publish_progress(&progress);
            }
            self.feed_schedule();
            while let Some(d) = self.setup.handoff.done.pop() {
                self.done(d, &events);
            }
            while let Some((req, body)) = server.receive() {
                self.handle(req, body);
            }
            self.publish_refusals(&events);
            if self.setup.live.finished.load(Ordering::Acquire) {
                while let Some(d) = self.setup.handoff.done.pop() {
                    self.done(d, &events);
                }
                self.publish_progress(&progress);
                break;
            }
            // Parked, not slept: the loop thread unparks it when the run is over.
            std::thread::park_timeout(self.poll_period());
        }
        for (_, p) in self.pending.drain() {
            if let Origin::Client(req, _) = p.origin {
                respond(
                    req,
                    &Answer::refused("the run ended before the change could apply"),
                );
            }
        }
        let lost = self.setup.handoff.lost.load(Ordering::Relaxed);
        if lost > 0 {
            let detail = format!(
                "{lost} outcomes of the real-time thread were lost (its queue to this thread was full); what they carried was leaked, not freed on the loop"
            );
            let cycle = self.setup.live.cycle.load(Ordering::Relaxed);
            self.report.incidents.push(Incident::new(
                cycle,
                IncidentKind::IncidentsDropped,
                SCHEDULER,
                detail,
            ));
        }
        // The ports before their node (the bindings above would drop the node first).
        drop((server, events, progress, node));
        let plan = &self.setup.plan;
        self.report.final_controller = plan.active.name.clone();
        self.report.final_faulted = plan.faulted_now();
        Ok(self.report)
    }
}

/// The plug-in files in `dir`, each loaded once to check its ABI (plug-in directories hold
/// trusted code).
fn available_in(dir: &std::path::Path) -> Vec<AvailablePlugin> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
    files.sort();
    let mut out = Vec::new();
    for file in files {
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some(stem) = name
            .strip_prefix(std::env::consts::DLL_PREFIX)
            .and_then(|n| n.strip_suffix(std::env::consts::DLL_SUFFIX))
        else {
            continue;
        };
        let (controller, version, abi) = match Plugin::load(&file) {
            Ok(p) => (
                Some(p.name().to_string()),
                Some(p.version().to_string()),
                "ok".to_string(),
            ),
            Err(e) => (None, None, e.to_string()),
        };
        out.push(AvailablePlugin {
            fixture: stem.starts_with(crate::control::FIXTURE_PREFIX),
            name: stem.to_string(),
            file,
            controller,
            version,
            abi,
        });
    }
    out
}
