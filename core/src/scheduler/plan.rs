//! What the control thread knows about the controllers: the active one, the one that will be
//! active once every queued change applied, and the fallback.
//!
//! A `set` merges onto the *queued* parameters, not the active ones, so two quick sets sent
//! before the first applied do not undo each other; a refusal on the real-time thread drops
//! what was queued after it.

use super::handoff::FaultOutcome;
use super::handoff::RtController;
use crate::config::merge_params;
use crate::control::{ActiveStatus, ControllerState, FallbackStatus, LoadedPlugin};
use crate::loader::Plugin;
use std::path::PathBuf;
use std::sync::Arc;

/// One controller as the control thread describes it.
#[derive(Debug, Clone)]
pub struct ActiveMeta {
    /// Its plug-in (none: zero torque after a fault).
    pub plugin: Option<Arc<Plugin>>,
    /// Controller name.
    pub name: String,
    /// Plug-in file.
    pub file: PathBuf,
    /// Full parameters.
    pub params: serde_json::Value,
    /// Cycle it became active.
    pub since: u64,
}

impl ActiveMeta {
    /// Describes `inst`, created from `file` with `params`.
    pub fn of(inst: &RtController, file: PathBuf, params: serde_json::Value) -> Self {
        Self {
            plugin: Some(Arc::clone(inst.plugin())),
            name: inst.plugin().name().to_string(),
            file,
            params,
            since: 0,
        }
    }

    /// What is active after a fault without fallback.
    pub fn zero_torque(since: u64) -> Self {
        Self {
            plugin: None,
            name: "none (zero torque after fault)".into(),
            file: PathBuf::new(),
            params: serde_json::json!({}),
            since,
        }
    }
}

/// Active, queued and fallback controller.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Active now.
    pub active: ActiveMeta,
    /// Active once every queued change applied.
    pub queued: ActiveMeta,
    /// Configured fallback while it is armed (standing by or active).
    pub fallback: Option<ActiveMeta>,
}

impl Plan {
    /// `active` with nothing queued.
    pub fn new(active: ActiveMeta, fallback: Option<ActiveMeta>) -> Self {
        Self {
            queued: active.clone(),
            active,
            fallback,
        }
    }

    /// The full parameters a `set` of `changes` asks for, merged onto the queued ones.
    pub fn merged_set(&self, changes: &serde_json::Value) -> Result<serde_json::Value, String> {
        if !changes.is_object() {
            return Err("set takes name=value pairs".into());
        }
        Ok(merge_params(&self.queued.params, changes))
    }

    /// A set of `merged` parameters was handed to the real-time thread.
    pub fn queue_set(&mut self, merged: serde_json::Value) {
        self.queued.params = merged;
    }

    /// A switch to `meta` was handed to the real-time thread.
    pub fn queue_switch(&mut self, meta: ActiveMeta) {
        self.queued = meta;
    }

    /// A switch to `meta` took effect at `cycle`.
    pub fn switched(&mut self, mut meta: ActiveMeta, cycle: u64) {
        meta.since = cycle;
        self.active = meta;
    }

    /// A set of `merged` parameters took effect.
    pub fn set_applied(&mut self, merged: serde_json::Value) {
        self.active.params = merged;
    }

    /// The real-time thread refused a change: what was queued after it no longer holds.
    pub fn refused(&mut self) {
        self.queued = self.active.clone();
    }

    /// The active controller faulted at `cycle` with `outcome`; `fallback_armed` says whether
    /// the fallback is still armed after it.
    pub fn faulted(&mut self, outcome: FaultOutcome, fallback_armed: bool, cycle: u64) {
        match (outcome, &self.fallback) {
            (FaultOutcome::Kept, _) => {}
            (FaultOutcome::Fallback, Some(f)) => {
                self.active = ActiveMeta {
                    since: cycle,
                    ..f.clone()
                };
                self.queued = self.active.clone();
            }
            (FaultOutcome::Fallback | FaultOutcome::Retired, _) => {
                self.active = ActiveMeta::zero_torque(cycle);
                self.queued = self.active.clone();
            }
        }
        if !fallback_armed {
            self.fallback = None;
        }
    }

    /// Whether no controller is active (zero torque after a fault).
    pub fn faulted_now(&self) -> bool {
        self.active.plugin.is_none()
    }

    /// The active controller in a status answer.
    pub fn active_status(&self) -> ActiveStatus {
        let a = &self.active;
        ActiveStatus {
            plugin: a.name.clone(),
            file: a.file.clone(),
            params: a.params.clone(),
            since_cycle: a.since,
            state: if a.plugin.is_some() {
                ControllerState::Active
            } else {
                ControllerState::Faulted
            },
        }
    }

    /// The fallback in a status answer.
    pub fn fallback_status(&self) -> Option<FallbackStatus> {
        self.fallback.as_ref().map(|f| FallbackStatus {
            plugin: f.name.clone(),
            params: f.params.clone(),
            state: ControllerState::Configured,
        })
    }

    /// Active and fallback in a listing.
    pub fn loaded(&self) -> Vec<LoadedPlugin> {
        let mut loaded = vec![LoadedPlugin {
            plugin: self.active.name.clone(),
            file: self.active.file.clone(),
            state: ControllerState::Active,
            task: None,
        }];
        if let Some(f) = &self.fallback {
            loaded.push(LoadedPlugin {
                plugin: f.name.clone(),
                file: f.file.clone(),
                state: ControllerState::Fallback,
                task: None,
            });
        }
        loaded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn meta(name: &str, params: serde_json::Value) -> ActiveMeta {
        ActiveMeta {
            plugin: None,
            name: name.into(),
            file: PathBuf::from(format!("/p/lib{name}.so")),
            params,
            since: 0,
        }
    }

    #[test]
    fn two_quick_sets_are_merged() {
        let mut plan = Plan::new(meta("pd", json!({"k_p": 1.0, "k_d": 2.0})), None);
        let first = plan.merged_set(&json!({"k_p": 3.0})).unwrap();
        plan.queue_set(first.clone());
        // The second set arrives before the first applied: it keeps the first's k_p.
        let second = plan.merged_set(&json!({"k_d": 4.0})).unwrap();
        plan.queue_set(second.clone());
        assert_eq!(first, json!({"k_p": 3.0, "k_d": 2.0}));
        assert_eq!(second, json!({"k_p": 3.0, "k_d": 4.0}));
        plan.set_applied(first);
        assert_eq!(plan.active.params, json!({"k_p": 3.0, "k_d": 2.0}));
        plan.set_applied(second);
        assert_eq!(plan.active.params, json!({"k_p": 3.0, "k_d": 4.0}));
    }

    #[test]
    fn a_refusal_drops_what_was_queued_after_it() {
        let mut plan = Plan::new(meta("pd", json!({"k_p": 1.0})), None);
        plan.queue_switch(meta("imp", json!({"k": 5.0})));
        plan.queue_set(plan.merged_set(&json!({"k": 6.0})).unwrap());
        assert_eq!(plan.queued.name, "imp");
        plan.refused();
        assert_eq!(plan.queued.name, "pd");
        assert_eq!(
            plan.merged_set(&json!({"k_d": 1.0})).unwrap(),
            json!({"k_p": 1.0, "k_d": 1.0})
        );
        assert!(plan.merged_set(&json!(3.0)).is_err());
    }

    #[test]
    fn a_switch_takes_effect_at_its_cycle() {
        let mut plan = Plan::new(meta("pd", json!({})), None);
        plan.switched(meta("imp", json!({"k": 1.0})), 42);
        assert_eq!(plan.active_status().plugin, "imp");
        assert_eq!(plan.active_status().since_cycle, 42);
    }

    #[test]
    fn the_fallback_stays_armed_until_the_loop_says_it_is_not() {
        let mut plan = Plan::new(meta("pd", json!({})), Some(meta("safe", json!({"d": 1.0}))));
        assert_eq!(plan.fallback_status().unwrap().plugin, "safe");
        assert_eq!(plan.loaded().len(), 2);
        plan.faulted(FaultOutcome::Fallback, true, 10);
        assert_eq!(plan.active.name, "safe");
        assert_eq!(plan.active.since, 10);
        assert_eq!(plan.queued.name, "safe");
        assert!(plan.fallback.is_some(), "armed for the next fault");
        plan.switched(meta("imp", json!({})), 15);
        plan.faulted(FaultOutcome::Fallback, true, 18);
        assert_eq!((plan.active.name.as_str(), plan.active.since), ("safe", 18));
        // A fault the controller survives changes nothing.
        plan.faulted(FaultOutcome::Kept, true, 19);
        assert_eq!(plan.active.name, "safe");
        plan.faulted(FaultOutcome::Retired, false, 20);
        let st = plan.active_status();
        assert_eq!(st.state, ControllerState::Faulted);
        assert_eq!(st.since_cycle, 20);
        assert_eq!(plan.queued.name, st.plugin);
        assert!(plan.fallback.is_none() && plan.faulted_now());
    }
}
