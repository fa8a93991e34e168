//! The control thread's side of a controller graph of several tasks: what each task runs, and
//! `switch`/`set` addressed to one task (`--task <name>`). A new task must fit the graph's
//! connections exactly as the one it replaces (same slots, units and kinds); it is created,
//! checked and parsed here, and the real-time thread only swaps it in ([`GraphChange`]).

use super::cache::create_task;
use super::control_thread::{ControlThread, Origin, PendingChange};
use super::graph::GraphChange;
use super::handoff::{RtChange, RtController};
use super::set_check::check_set;
use crate::config::{GraphConfig, GraphPlan, TaskConfig, TaskPorts, TaskSlots, merge_params};
use crate::control::ActiveRequest;
use crate::loader::Plugin;
use std::sync::Arc;

/// What a graph of several tasks runs, as the control thread knows it.
pub(super) struct TaskBook {
    pub(super) graph: GraphConfig,
    plan: GraphPlan,
    /// Per task: active plug-in, and what will run once every queued change applied.
    pub(super) active: Vec<(Arc<Plugin>, TaskConfig)>,
    queued: Vec<(Arc<Plugin>, TaskConfig)>,
    slots: Vec<TaskSlots>,
}

/// A change of one task as the real-time thread applies it.
pub(super) type TaskChange = GraphChange<crate::loader::ControllerInstance>;

/// A change of one task waiting to apply: what the task runs afterwards.
pub(super) struct TaskUpdate {
    pub(super) index: usize,
    pub(super) plugin: Arc<Plugin>,
    pub(super) cfg: TaskConfig,
    /// A swap of the task's controller (else new parameters).
    pub(super) swap: bool,
}

impl TaskBook {
    /// The book of `ctrl` built from `graph`; `None` for a graph of one task (a `switch`
    /// without `--task` then replaces the whole controller, as it always did).
    pub(super) fn of(graph: &GraphConfig, ctrl: &RtController) -> Option<Self> {
        if graph.tasks.len() < 2 {
            return None;
        }
        let active: Vec<_> = ctrl
            .tasks()
            .iter()
            .zip(&graph.tasks)
            .map(|(t, c)| (Arc::clone(t.ctrl.plugin()), c.clone()))
            .collect();
        Some(Self {
            graph: graph.clone(),
            plan: graph.plan().ok()?,
            queued: active.clone(),
            active,
            slots: ctrl.tasks().iter().map(|t| *t.slots()).collect(),
        })
    }

    fn index(&self, task: &str) -> Result<usize, String> {
        self.graph
            .task_index(task)
            .ok_or_else(|| format!("no task `{task}`; the graph has {}", self.task_names()))
    }

    /// The refusal of a `switch`/`set` that names no task.
    pub(super) fn name_one(&self) -> String {
        format!(
            "the controller graph has {} tasks ({}): name one with --task",
            self.graph.tasks.len(),
            self.task_names()
        )
    }

    /// The graph's task names, quoted, for refusals: "`a`, `b`".
    fn task_names(&self) -> String {
        let names: Vec<String> = (self.graph.tasks.iter())
            .map(|t| format!("`{}`", t.name))
            .collect();
        names.join(", ")
    }

    /// Checks that `plugin` fits task `t`'s connections exactly as the current one does.
    fn check_fit(&self, t: usize, plugin: &Plugin) -> Result<(), String> {
        let ports: Vec<TaskPorts<'_>> = self
            .queued
            .iter()
            .enumerate()
            .map(|(i, (p, _))| {
                let p = if i == t { plugin } else { p };
                TaskPorts {
                    plugin: p.name(),
                    inputs: &p.ports().inputs,
                    outputs: &p.ports().outputs,
                }
            })
            .collect();
        let slots = self
            .plan
            .bind(&self.graph, &ports)
            .map_err(|e| e.to_string())?;
        if slots[t] != self.slots[t] {
            return Err(format!(
                "`{}` does not fit task `{}`: its ports are not those the graph connects",
                plugin.name(),
                self.graph.tasks[t].name
            ));
        }
        Ok(())
    }

    /// A change of task `index` applied.
    pub(super) fn applied(&mut self, u: TaskUpdate) {
        self.active[u.index] = (u.plugin, u.cfg);
    }

    /// The real-time thread refused a change: what was queued after it no longer holds.
    pub(super) fn refused(&mut self) {
        self.queued = self.active.clone();
    }
}

impl ControlThread {
    /// `switch --task`: creates the task's new controller, checks it fits, hands it over.
    pub(super) fn switch_task(
        &mut self,
        req: ActiveRequest,
        now: u64,
        task: &str,
        plugin: String,
        params: serde_json::Value,
    ) {
        if self.tasks.is_none() {
            return self.single_task(req, task, |me, req| me.switch(req, now, plugin, params));
        }
        match self.task_switch(task, plugin, params) {
            Ok((change, u)) => self.offer_task(req, now, change, u),
            Err(e) => self.refuse(req, e),
        }
    }

    /// `set --task`: merges onto the task's queued parameters, parses them with its plug-in.
    pub(super) fn set_task(
        &mut self,
        req: ActiveRequest,
        now: u64,
        task: &str,
        changes: &serde_json::Value,
    ) {
        if self.tasks.is_none() {
            return self.single_task(req, task, |me, req| me.set(req, now, changes));
        }
        match self.task_set(task, changes) {
            Ok((change, u)) => self.offer_task(req, now, change, u),
            Err(e) => self.refuse(req, e),
        }
    }

    /// The change a swap of task `task` to `plugin` with `params` makes (the controller
    /// created and checked to fit), or why there is none. Needs a graph of several tasks.
    pub(super) fn task_switch(
        &mut self,
        task: &str,
        plugin: String,
        params: serde_json::Value,
    ) -> Result<(TaskChange, TaskUpdate), String> {
        let book = self.tasks.as_ref().ok_or("not a graph of several tasks")?;
        let t = book.index(task)?;
        let params = if params.is_null() {
            serde_json::json!({})
        } else {
            params
        };
        let cfg = TaskConfig {
            plugin,
            params,
            ..book.graph.tasks[t].clone()
        };
        let made = create_task(&mut self.setup.cache, &cfg, &self.setup.exp);
        let (inst, _file) = made.map_err(|e| e.to_string())?;
        book.check_fit(t, inst.plugin())?;
        let plugin = Arc::clone(inst.plugin());
        let u = TaskUpdate {
            index: t,
            plugin,
            cfg,
            swap: true,
        };
        Ok((GraphChange::Swap { task: t, inst }, u))
    }

    /// The change `changes` (merged onto task `task`'s queued parameters) makes, or why there
    /// is none. Needs a graph of several tasks.
    pub(super) fn task_set(
        &self,
        task: &str,
        changes: &serde_json::Value,
    ) -> Result<(TaskChange, TaskUpdate), String> {
        let book = self.tasks.as_ref().ok_or("not a graph of several tasks")?;
        let t = book.index(task)?;
        if !changes.is_object() {
            return Err("set takes name=value pairs".into());
        }
        let (plugin, queued) = &book.queued[t];
        let cfg = TaskConfig {
            params: merge_params(&queued.params, changes),
            ..queued.clone()
        };
        let params = plugin
            .parse_params(&cfg.params.to_string())
            .map_err(|e| e.to_string())?;
        let exp = &self.setup.exp;
        check_set(&self.setup.cache, exp, plugin, &cfg.params, cfg.every)
            .map_err(|e| e.to_string())?;
        let u = TaskUpdate {
            index: t,
            plugin: Arc::clone(plugin),
            cfg,
            swap: false,
        };
        Ok((GraphChange::Params { task: t, params }, u))
    }

    /// Task `u.index` runs what `u` brings once the changes handed over so far applied.
    pub(super) fn queue_task(&mut self, u: &TaskUpdate) {
        if let Some(book) = &mut self.tasks {
            book.queued[u.index] = (Arc::clone(&u.plugin), u.cfg.clone());
        }
    }

    fn offer_task(&mut self, req: ActiveRequest, now: u64, change: TaskChange, u: TaskUpdate) {
        let id = self.next_change_id();
        if let Err(busy) = self
            .setup
            .handoff
            .offer(RtChange::Params { id, params: change })
        {
            return self.refuse(req, busy);
        }
        self.queue_task(&u);
        let p = PendingChange {
            origin: Origin::Client(req, now),
            switch_to: None,
            set: None,
            task: Some(u),
        };
        self.pending.insert(id, p);
    }

    /// A `--task` request to a one-task graph: its task is the whole controller.
    fn single_task(
        &mut self,
        req: ActiveRequest,
        task: &str,
        whole: impl FnOnce(&mut Self, ActiveRequest),
    ) {
        let only = &self.setup.exp.tasks().tasks[0].name;
        if task == only {
            whole(self, req)
        } else {
            let why = format!("no task `{task}`; the controller is the single task `{only}`");
            self.refuse(req, why)
        }
    }
}
