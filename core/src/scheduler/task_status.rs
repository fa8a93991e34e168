//! What `status` and `list` say about the tasks of the running controller graph: every task
//! with its plug-in, current parameters, rate and signals; a plain `controller:` is the one
//! task [`SINGLE_TASK`] (or the name a one-task `graph:` gives it). Off the real-time path.

use super::control_thread::ControlThread;
use crate::config::TaskConfig;
use crate::config::graph::SINGLE_TASK;
use crate::control::{ControllerState, LoadedPlugin, TaskStatus};
use crate::loader::Plugin;

/// The status of task `cfg` running `plugin`; `torque` is the graph's torque (a task or a
/// signal name).
fn of(plugin: &Plugin, cfg: &TaskConfig, torque: &str) -> TaskStatus {
    TaskStatus {
        name: cfg.name.clone(),
        plugin: plugin.name().to_string(),
        file: plugin.path().to_path_buf(),
        params: cfg.params.clone(),
        every: cfg.every,
        phase: cfg.phase,
        inputs: cfg.inputs.clone(),
        outputs: cfg.outputs.clone(),
        torque: cfg.name == torque || cfg.outputs.values().any(|s| s == torque),
        state: ControllerState::Active,
    }
}

impl ControlThread {
    /// Every task of the running graph, in config order.
    pub(super) fn task_statuses(&self) -> Vec<TaskStatus> {
        if let Some(book) = &self.tasks {
            let torque = &book.graph.torque;
            return book.active.iter().map(|(p, c)| of(p, c, torque)).collect();
        }
        vec![self.single_status()]
    }

    /// The one task of a plain controller (or of whatever replaced a faulted graph).
    fn single_status(&self) -> TaskStatus {
        let a = &self.setup.plan.active;
        let mut t = TaskStatus {
            name: self.single_task_name().to_string(),
            plugin: a.name.clone(),
            file: a.file.clone(),
            params: a.params.clone(),
            every: 1,
            phase: 0,
            inputs: Default::default(),
            outputs: Default::default(),
            torque: true,
            state: self.setup.plan.active_status().state,
        };
        // A configured one-task graph runs as configured until something replaces it (a
        // switch or the fallback runs every cycle, without signals).
        if let Some(g) = &self.setup.exp.graph
            && let [cfg] = g.tasks.as_slice()
            && a.since == 0
            && self.report.swaps == 0
        {
            (t.every, t.phase) = (cfg.every, cfg.phase);
            (t.inputs, t.outputs) = (cfg.inputs.clone(), cfg.outputs.clone());
        }
        t
    }

    /// The name `--task` addresses a single controller by.
    fn single_task_name(&self) -> &str {
        match &self.setup.exp.graph {
            Some(g) if g.tasks.len() == 1 => &g.tasks[0].name,
            _ => SINGLE_TASK,
        }
    }

    /// Controllers held, for `list`: every task of the graph (named), then the fallback.
    pub(super) fn loaded(&self) -> Vec<LoadedPlugin> {
        let mut loaded = self.setup.plan.loaded();
        match &self.tasks {
            Some(book) => {
                let tasks = book.active.iter().map(|(p, c)| LoadedPlugin {
                    plugin: p.name().to_string(),
                    file: p.path().to_path_buf(),
                    state: ControllerState::Active,
                    task: Some(c.name.clone()),
                });
                loaded.splice(..1, tasks);
            }
            None => loaded[0].task = Some(self.single_task_name().to_string()),
        }
        loaded
    }
}
