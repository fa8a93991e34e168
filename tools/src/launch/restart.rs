//! What a replacement scheduler is started with: the run's experiment, its controller the one
//! that was active when the previous scheduler died (from the launcher's last status answer,
//! see `monitor`), and only the scheduled changes still to come.
//!
//! A scheduled change due while no scheduler ran (after the last status answer) applies at the
//! replacement's first cycles. A change applied in the few cycles between the last status
//! answer and the death is not in that answer (status is asked every
//! [`super::monitor::STATUS_EVERY`]); a client's `switch`/`set` there is lost with the dead
//! scheduler, as its reply was.

use super::monitor::ActiveAt;
use backdrive_core::config::{ControllerConfig, Experiment};
use backdrive_core::control::ControllerState;

/// The experiment of a scheduler replacing a dead one; `active` is the last status answer
/// (none: the configured controller and the whole schedule).
pub(super) fn scheduler_experiment(exp: &Experiment, active: Option<&ActiveAt>) -> Experiment {
    let mut rest = exp.clone();
    let Some(at) = active else {
        return rest;
    };
    rest.controller = match at.active.state {
        // A fault had left no controller: the replacement keeps the torque at zero too.
        ControllerState::Faulted => ControllerConfig {
            plugin: "none".into(),
            params: serde_json::json!({}),
        },
        _ => ControllerConfig {
            // The very file that was loaded (the name could find a newer build).
            plugin: at.active.file.display().to_string(),
            params: at.active.params.clone(),
        },
    };
    // Changes up to the answer's cycle are in `active` already.
    rest.schedule.retain(|c| c.cycle > at.cycle);
    rest
}

#[cfg(test)]
mod tests {
    use super::*;
    use backdrive_core::control::ActiveStatus;

    fn exp() -> Experiment {
        let text = r#"(rate_hz: 1000.0, mode: Realtime, duration_s: 2.0,
            controller: (plugin: "pd_torsional", params: (k_p: 31.2)),
            schedule: [
                (cycle: 100, change: Switch((plugin: "damper"))),
                (cycle: 900, change: Set((b: 0.01))),
            ])"#;
        Experiment::from_ron_str(text, "t.ron").unwrap()
    }

    fn at(cycle: u64, state: ControllerState) -> ActiveAt {
        ActiveAt {
            cycle,
            active: ActiveStatus {
                plugin: "damper".into(),
                file: "/x/libdamper.so".into(),
                params: serde_json::json!({"b": 0.005}),
                since_cycle: 100,
                state,
            },
        }
    }

    #[test]
    fn the_active_controller_and_the_changes_still_to_come() {
        let rest = scheduler_experiment(&exp(), Some(&at(500, ControllerState::Active)));
        assert_eq!(rest.controller.plugin, "/x/libdamper.so");
        assert_eq!(rest.controller.params, serde_json::json!({"b": 0.005}));
        let cycles: Vec<u64> = rest.schedule.iter().map(|c| c.cycle).collect();
        assert_eq!(cycles, [900]);
        assert_eq!(rest.duration_s, 2.0);
    }

    #[test]
    fn without_a_status_answer_the_configured_run_and_after_a_fault_zero_torque() {
        let e = exp();
        assert_eq!(scheduler_experiment(&e, None), e);
        let faulted = scheduler_experiment(&e, Some(&at(500, ControllerState::Faulted)));
        assert_eq!(faulted.controller.plugin, "none");
    }
}
