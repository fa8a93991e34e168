//! Scheduled changes of one graph task (`ScheduledChange::task`, what `replay` makes of a
//! recorded `switch`/`set --task`): prepared up front like the whole-controller ones, by the
//! same code as a live `--task` request, so a replay applies each to the task it changed.

use super::SchedulerError;
use super::control_thread::{ControlThread, Origin, PendingChange};
use super::handoff::RtChange;
use crate::config::{Change, ScheduledChange};
use crate::loader::PluginError;

impl ControlThread {
    /// Prepares `sc` if it addresses a task of a graph of several; false if it is a change of
    /// the whole controller (no task, or the single task of a one-task graph).
    pub(super) fn schedule_task_change(
        &mut self,
        index: usize,
        sc: &ScheduledChange,
    ) -> Result<bool, SchedulerError> {
        let Some(task) = &sc.task else {
            return Ok(false);
        };
        let err = |message: String| SchedulerError::Schedule {
            index,
            cycle: sc.cycle,
            source: PluginError::Call {
                plugin: format!("task `{task}`"),
                op: "schedule",
                message,
            },
        };
        if self.tasks.is_none() {
            let only = &self.setup.exp.tasks().tasks[0].name;
            return if task == only {
                Ok(false)
            } else {
                Err(err(format!(
                    "no task `{task}`; the controller is the single task `{only}`"
                )))
            };
        }
        let (change, u) = match &sc.change {
            Change::Switch(cc) => self.task_switch(task, cc.plugin.clone(), cc.params.clone()),
            Change::Set(changes) => self.task_set(task, changes),
        }
        .map_err(err)?;
        // Later scheduled sets of this task merge onto what this one brings.
        self.queue_task(&u);
        let id = self.next_change_id();
        self.pending.insert(
            id,
            PendingChange {
                origin: Origin::Schedule,
                switch_to: None,
                set: None,
                task: Some(u),
            },
        );
        let params = change;
        self.schedule
            .push_back((sc.cycle, RtChange::Params { id, params }));
        Ok(true)
    }
}
