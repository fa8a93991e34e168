//! The `realtime:` section: plain and `Some(..)` values, auto resolution by mode, validation
//! errors that name the field, and `--set` overrides.

use super::*;
use crate::config::Override;

fn exp(extra: &str, mode: &str) -> Result<Experiment, ConfigError> {
    Experiment::from_ron_str(
        &format!(
            "(rate_hz: 1000.0, mode: {mode}, duration_s: 0.1, {extra}\n controller: (plugin: \"none\"))"
        ),
        "rt.ron",
    )
}

#[test]
fn the_section_reads_plain_values_some_and_none_alike() {
    let e = exp(
        "realtime: (scheduler: (priority: 80, cpus: [1], lock_memory: true, timer_slack_ns: 1), \
         driver: (priority: Some(79), cpus: [0], lock_memory: Some(false), timer_slack_ns: None)),",
        "Realtime",
    )
    .unwrap();
    let s = &e.realtime.scheduler;
    assert_eq!(
        (
            s.priority,
            s.cpus.as_slice(),
            s.lock_memory,
            s.timer_slack_ns
        ),
        (Some(80), &[1][..], Some(true), Some(1))
    );
    let d = &e.realtime.driver;
    assert_eq!(
        (d.priority, d.lock_memory, d.timer_slack_ns),
        (Some(79), Some(false), None)
    );
    let back = Experiment::from_json_str(&e.to_json().unwrap(), "j").unwrap();
    assert_eq!(back.realtime, e.realtime);
    let ron_back = Experiment::from_ron_str(&e.to_ron().unwrap(), "r").unwrap();
    assert_eq!(ron_back.realtime, e.realtime);
}

#[test]
fn auto_is_fifo_locked_and_tight_in_real_time_and_nothing_in_lockstep() {
    let rt = exp("", "Realtime").unwrap();
    let s = rt.realtime_for(RtRole::Scheduler);
    let d = rt.realtime_for(RtRole::Driver);
    assert_eq!(
        (s.priority, d.priority),
        (Some(AUTO_SCHEDULER_PRIORITY), Some(AUTO_DRIVER_PRIORITY))
    );
    assert_eq!((s.lock_memory, s.timer_slack_ns), (Some(true), Some(1)));
    assert_eq!((s.idle_poll, d.idle_poll), (Some(true), Some(true)));
    assert!(s.cpus.is_empty());
    let ls = exp("", "Lockstep").unwrap();
    for role in [RtRole::Scheduler, RtRole::Driver] {
        let p = ls.realtime_for(role);
        assert_eq!(
            (p.priority, p.lock_memory, p.timer_slack_ns, p.idle_poll),
            (Some(0), Some(false), Some(0), Some(false))
        );
    }
    // An explicit value applies in lockstep too.
    let e = exp("realtime: (driver: (priority: 10)),", "Lockstep").unwrap();
    assert_eq!(e.realtime_for(RtRole::Driver).priority, Some(10));
    assert_eq!(e.realtime_for(RtRole::Scheduler).priority, Some(0));
}

#[test]
fn out_of_range_options_are_refused_naming_the_field() {
    for (extra, field, text) in [
        (
            "realtime: (scheduler: (priority: 100)),",
            "realtime.scheduler.priority",
            "1 to 99",
        ),
        (
            "realtime: (driver: (cpus: [1024])),",
            "realtime.driver.cpus",
            "CPU 1024",
        ),
        (
            "realtime: (driver: (cpus: [0, 1, 0])),",
            "realtime.driver.cpus[2]",
            "twice",
        ),
    ] {
        let err = exp(extra, "Realtime").unwrap_err().to_string();
        assert!(
            err.contains("rt.ron") && err.contains(&format!("`{field}`")) && err.contains(text),
            "{extra}: {err}"
        );
    }
    let err = exp("realtime: (scheduler: (priority: -1)),", "Realtime")
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("rt.ron:1:") && err.contains("-1"), "{err}");
    let err = exp("realtime: (scheduler: (prio: 1)),", "Realtime")
        .unwrap_err()
        .to_string();
    assert!(err.contains("prio"), "{err}");
}

#[test]
fn overrides_set_single_options_and_are_validated() {
    let e = exp("", "Realtime").unwrap();
    let o = |s: &str| -> Override { s.parse().unwrap() };
    let e2 = e
        .with_overrides(&[
            o("realtime.scheduler.priority=0"),
            o("realtime.driver.cpus=[1]"),
            o("realtime.driver.lock_memory=false"),
        ])
        .unwrap();
    assert_eq!(e2.realtime.scheduler.priority, Some(0));
    assert_eq!(e2.realtime_for(RtRole::Scheduler).priority, Some(0));
    assert_eq!(e2.realtime.driver.cpus, [1]);
    assert_eq!(e2.realtime_for(RtRole::Driver).lock_memory, Some(false));
    let err = e
        .with_overrides(&[o("realtime.driver.priority=120")])
        .unwrap_err()
        .to_string();
    assert!(err.contains("`realtime.driver.priority`"), "{err}");
    let off = e.with_overrides(&[]).unwrap();
    let mut off = off;
    off.realtime = RealtimeConfig::off();
    for role in [RtRole::Scheduler, RtRole::Driver] {
        let p = off.realtime_for(role);
        assert_eq!((p.priority, p.lock_memory), (Some(0), Some(false)));
    }
}

#[test]
fn the_example_config_spells_out_what_auto_gives_in_real_time() {
    let text = include_str!("../../../configs/examples/realtime.ron");
    let e = Experiment::from_ron_str(text, "realtime.ron").unwrap();
    let mut auto = e.clone();
    auto.realtime = RealtimeConfig::default();
    for role in [RtRole::Scheduler, RtRole::Driver] {
        assert_eq!(e.realtime_for(role), auto.realtime_for(role), "{role:?}");
    }
}
