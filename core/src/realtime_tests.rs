//! `apply` on threads of the test process: what is reported as applied is in force, and a
//! refusal names the option with the OS's reason. (SCHED_FIFO and `mlockall` on a running
//! scheduler and driver are checked end to end in tests/tests/rt_options.rs.)

use super::*;
use crate::config::{AUTO_SCHEDULER_PRIORITY, Experiment, ProcessRt, RealtimeConfig, RtRole};

/// Runs `f` on a thread of its own, so thread settings do not leak into other tests.
fn on_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::spawn(f).join().expect("test thread")
}

fn timer_slack() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK takes no arguments and returns this thread's slack.
    unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) as u64 }
}

#[test]
fn nothing_requested_applies_and_reports_nothing() {
    let r = on_thread(|| apply(&ProcessRt::default(), "scheduler"));
    assert_eq!(r.process, "scheduler");
    assert!(!r.used(), "{r:?}");
    assert!(r.applied.is_empty() && r.refused.is_empty(), "{r:?}");
    let off = RealtimeConfig::off();
    let r = on_thread(move || apply(&off.driver, "driver"));
    assert!(!r.used(), "off() applies nothing: {r:?}");
}

#[test]
fn an_applied_timer_slack_is_in_force_on_the_thread() {
    let rt = ProcessRt {
        timer_slack_ns: Some(1234),
        ..Default::default()
    };
    let (r, slack) = on_thread(move || (apply(&rt, "driver"), timer_slack()));
    assert_eq!(r.applied.timer_slack_ns, 1234, "{r:?}");
    assert_eq!(slack, 1234);
    assert!(r.refused.is_empty(), "{r:?}");
}

#[test]
fn an_impossible_cpu_is_refused_with_the_os_reason_and_the_rest_still_applies() {
    let rt = ProcessRt {
        cpus: vec![1000],
        timer_slack_ns: Some(777),
        ..Default::default()
    };
    let (r, slack) = on_thread(move || (apply(&rt, "scheduler"), timer_slack()));
    assert_eq!(r.requested.cpus, [1000]);
    assert!(r.applied.cpus.is_empty(), "{r:?}");
    assert_eq!(r.refused.len(), 1, "{r:?}");
    let why = &r.refused[0];
    assert_eq!(why.option, "cpus");
    assert!(
        why.reason.contains("Invalid argument") && why.reason.contains("may run on CPUs"),
        "{why:?}"
    );
    assert_eq!((r.applied.timer_slack_ns, slack), (777, 777));
}

#[test]
fn the_allowed_cpu_set_is_written_as_a_range_or_a_list() {
    let text = on_thread(os_allowed);
    assert!(!text.is_empty() && text != "unknown", "{text}");
    assert!(
        text.chars()
            .all(|c| c.is_ascii_digit() || c == '-' || c == ','),
        "{text}"
    );
}

fn os_allowed() -> String {
    // A refusal's text carries the allowed set after "may run on CPUs ".
    let err = os::set_affinity(&[1001]).unwrap_err();
    let tail = err.rsplit("may run on CPUs ").next().unwrap_or_default();
    tail.trim_end_matches(')').to_string()
}

fn exp_with(mode: &str, wait: &str, rate_hz: f64) -> Experiment {
    let text = format!(
        "(rate_hz: {rate_hz:?}, mode: {mode}, duration_s: 1.0, wait: {wait}, \
         controller: (plugin: \"none\"))"
    );
    Experiment::from_ron_str(&text, "t.ron").unwrap()
}

#[test]
fn only_waits_that_sleep_may_take_sched_fifo() {
    let stw = "SpinThenWait(spin_us: 20)";
    for (mode, wait, rate, role, refused) in [
        ("Realtime", stw, 10_000.0, RtRole::Scheduler, false),
        ("Realtime", "Event", 10_000.0, RtRole::Scheduler, false),
        ("Realtime", "Spin", 1_000.0, RtRole::Scheduler, true),
        (
            "Realtime",
            "SpinThenWait(spin_us: 100)",
            10_000.0,
            RtRole::Scheduler,
            true,
        ),
        ("Lockstep", stw, 10_000.0, RtRole::Scheduler, true),
        ("Lockstep", stw, 10_000.0, RtRole::Driver, true),
        ("Lockstep", "Event", 10_000.0, RtRole::Driver, false),
        // The real-time driver sleeps on its clock whatever the wait, up to 10 kHz...
        ("Realtime", "Spin", 10_000.0, RtRole::Driver, false),
        // ...above which its 50 µs clock spin is the whole period.
        ("Realtime", stw, 20_000.0, RtRole::Driver, true),
        // So is the scheduler's timed wait (spin-then-wait in real time) there.
        ("Realtime", stw, 20_000.0, RtRole::Scheduler, true),
        ("Realtime", "Event", 20_000.0, RtRole::Scheduler, false),
    ] {
        let why = never_sleeps(&exp_with(mode, wait, rate), role);
        assert_eq!(
            why.is_some(),
            refused,
            "{mode} {wait} {rate} {role:?}: {why:?}"
        );
    }
}

#[test]
fn a_spinning_scheduler_reports_its_fifo_refused_and_runs_at_normal_priority() {
    let mut e = exp_with("Realtime", "Spin", 1_000.0);
    // Only the priority is asked for, so the test thread changes nothing else.
    e.realtime.scheduler = ProcessRt {
        priority: Some(60),
        lock_memory: Some(false),
        timer_slack_ns: Some(0),
        idle_poll: Some(false),
        ..Default::default()
    };
    let r = on_thread(move || apply_for(&e, RtRole::Scheduler));
    assert_eq!((r.requested.priority, r.applied.priority), (60, 0), "{r:?}");
    assert_eq!(r.refused.len(), 1, "{r:?}");
    assert_eq!(r.refused[0].option, "priority");
    assert!(
        r.refused[0].reason.contains("wait: Spin never sleeps"),
        "{r:?}"
    );
    assert!(
        r.describe()
            .contains("normal priority; priority REFUSED: wait: Spin")
    );
}

/// Places a parked thread as the control thread beside a loop that got `loop_rt` in `exp`;
/// returns the description and that thread's policy, nice value and CPUs afterwards.
fn placed(exp: Experiment, loop_rt: RtReport) -> (String, (i32, i32), Vec<usize>) {
    let (tid_tx, tid_rx) = std::sync::mpsc::channel();
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let control = std::thread::spawn(move || {
        tid_tx.send(current_tid()).expect("tid");
        go_rx.recv().expect("placed");
        // SAFETY: 0 is the calling thread.
        let policy = unsafe { libc::sched_getscheduler(0) };
        ((policy, thread_nice()), os::allowed_cpu_list(0))
    });
    let tid = tid_rx.recv().expect("tid");
    let text = place_control_thread(&exp, &loop_rt, tid);
    go_tx.send(()).expect("go");
    let (policy, cpus) = control.join().expect("control thread");
    (text, policy, cpus)
}

/// The calling thread's nice value.
fn thread_nice() -> i32 {
    // SAFETY: gettid cannot fail; getpriority on a thread id reads that thread's nice value.
    unsafe { libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t) }
}

fn loop_got(priority: u8, cpus: Vec<usize>) -> RtReport {
    RtReport {
        applied: RtSettings {
            priority,
            cpus,
            ..Default::default()
        },
        ..Default::default()
    }
}

#[test]
fn the_control_thread_is_lowered_beside_a_loop_without_fifo_and_normal_beside_fifo() {
    let rt = exp_with("Realtime", "Event", 1000.0);
    let (text, policy, _) = placed(rt.clone(), loop_got(0, vec![]));
    assert_eq!(policy, (libc::SCHED_OTHER, CONTROL_THREAD_NICE), "{text}");
    assert!(text.starts_with("nice 10"), "{text}");
    let base = thread_nice();
    let (text, policy, _) = placed(rt, loop_got(80, vec![]));
    assert_eq!(policy, (libc::SCHED_OTHER, base), "{text}");
    assert!(text.starts_with("normal priority"), "{text}");
    let ls = exp_with("Lockstep", "Event", 1000.0);
    let (text, policy, _) = placed(ls, loop_got(0, vec![]));
    assert_eq!(
        (text.as_str(), policy),
        ("", (libc::SCHED_OTHER, base)),
        "lockstep: left alone"
    );
}

#[test]
fn the_control_thread_leaves_a_pinned_loops_cpus_to_it() {
    let all = on_thread(|| os::allowed_cpu_list(0));
    let rt = exp_with("Realtime", "Event", 1000.0);
    let loop_cpu = *all.last().expect("some CPU");
    let (text, _, cpus) = placed(rt, loop_got(80, vec![loop_cpu]));
    if all.len() > 1 {
        let others: Vec<usize> = all.iter().copied().filter(|&c| c != loop_cpu).collect();
        assert_eq!(cpus, others, "{text}");
        assert!(text.ends_with(&format!("CPUs {others:?}")), "{text}");
    } else {
        assert_eq!(cpus, all, "one CPU: nowhere else to go ({text})");
    }
}

#[test]
fn a_lockstep_pair_takes_the_two_highest_cpus_and_one_cpu_is_left_alone() {
    use RtRole::{Driver, Scheduler};
    assert_eq!(apart_cpu(&[0, 1], Scheduler), Some(1));
    assert_eq!(apart_cpu(&[0, 1], Driver), Some(0));
    assert_eq!(apart_cpu(&[0, 2, 5], Scheduler), Some(5));
    assert_eq!(apart_cpu(&[0, 2, 5], Driver), Some(2));
    assert_eq!(apart_cpu(&[3], Scheduler), None);
    assert_eq!(apart_cpu(&[], Driver), None);
}

#[test]
fn only_lockstep_without_cpus_of_its_own_is_placed() {
    let stw = "SpinThenWait(spin_us: 20)";
    let exp = exp_with("Realtime", stw, 1000.0);
    assert!(on_thread(move || place_lockstep(&exp, RtRole::Scheduler)).is_empty());
    let mut exp = exp_with("Lockstep", stw, 1000.0);
    exp.realtime.driver.cpus = vec![0];
    assert!(on_thread(move || place_lockstep(&exp, RtRole::Driver)).is_empty());
    // The placed case (and its CPUs) is checked on running processes in rt_options.rs.
}

#[test]
fn a_real_time_loop_at_normal_priority_shares_the_highest_cpu_up_to_2_khz_where_it_sleeps() {
    let allowed = os::allowed_cpu_list(0);
    let highest: Vec<usize> = allowed.last().copied().into_iter().collect();
    assert!(!highest.is_empty(), "no allowed CPU read for this process");
    let stw = "SpinThenWait(spin_us: 20)";
    // Everything off, as the bench's "without" rows and an unprivileged user's run get.
    let off = ProcessRt {
        priority: Some(0),
        lock_memory: Some(false),
        timer_slack_ns: Some(0),
        idle_poll: Some(false),
        ..Default::default()
    };
    for (mode, wait, rate, role, pinned) in [
        ("Realtime", stw, 1_000.0, RtRole::Scheduler, true),
        ("Realtime", stw, 1_000.0, RtRole::Driver, true),
        ("Realtime", "Event", 2_000.0, RtRole::Scheduler, true),
        // Faster loops are left as they were (floating at normal priority).
        ("Realtime", stw, 10_000.0, RtRole::Scheduler, false),
        ("Realtime", stw, 10_000.0, RtRole::Driver, false),
        // A scheduler that never sleeps would hold the CPU its driver needs; the driver
        // sleeps on its clock whatever the scheduler's wait.
        ("Realtime", "Spin", 1_000.0, RtRole::Scheduler, false),
        ("Realtime", "Spin", 1_000.0, RtRole::Driver, true),
        // Lockstep has its own placement (apart, before the ports open).
        ("Lockstep", stw, 1_000.0, RtRole::Scheduler, false),
    ] {
        let mut e = exp_with(mode, wait, rate);
        e.realtime.scheduler = off.clone();
        e.realtime.driver = off.clone();
        let (r, now) = on_thread(move || (apply_for(&e, role), os::allowed_cpu_list(0)));
        let want = if pinned { highest.clone() } else { Vec::new() };
        let case = format!("{mode} {wait} {rate} {role:?}: {r:?}");
        assert_eq!(r.applied.cpus, want, "{case}");
        // What is reported is in force on the thread.
        assert_eq!(
            now,
            if pinned {
                highest.clone()
            } else {
                allowed.clone()
            },
            "{case}"
        );
        // Not "apart": the scheduler's wait stays the one for a shared CPU.
        assert!(r.placement.is_empty(), "{case}");
    }
    // CPUs asked for win, and the peer's stay where they were given: nothing is placed.
    let mut e = exp_with("Realtime", stw, 1_000.0);
    e.realtime.scheduler = ProcessRt {
        cpus: allowed[..1].to_vec(),
        ..off.clone()
    };
    e.realtime.driver = off.clone();
    let (s, d) = (e.clone(), e);
    let r = on_thread(move || apply_for(&s, RtRole::Scheduler));
    assert_eq!(r.applied.cpus, allowed[..1].to_vec(), "{r:?}");
    let r = on_thread(move || apply_for(&d, RtRole::Driver));
    assert!(
        r.applied.cpus.is_empty(),
        "the scheduler was given CPUs: {r:?}"
    );
    // A driver without FIFO beside a scheduler that may get it (its timed wait would spin on
    // that CPU) keeps floating; where this process could not get the scheduler's priority
    // either, the scheduler will not be at FIFO and the driver shares.
    let mut e = exp_with("Realtime", stw, 1_000.0);
    e.realtime.scheduler = ProcessRt {
        priority: Some(AUTO_SCHEDULER_PRIORITY),
        ..off.clone()
    };
    e.realtime.driver = off.clone();
    let r = on_thread(move || apply_for(&e, RtRole::Driver));
    let want = if os::may_get_fifo(AUTO_SCHEDULER_PRIORITY) {
        Vec::new()
    } else {
        highest.clone()
    };
    assert_eq!(r.applied.cpus, want, "{r:?}");
}

#[test]
fn a_loop_is_apart_from_its_driver_when_placed_so_or_given_disjoint_cpus() {
    let report = |cpus: Vec<usize>, placement: &str| RtReport {
        applied: RtSettings {
            cpus,
            ..Default::default()
        },
        placement: placement.into(),
        ..Default::default()
    };
    let mut exp = exp_with("Realtime", "SpinThenWait(spin_us: 20)", 1000.0);
    assert!(loop_apart(&exp, &report(vec![1], APART)));
    assert!(
        !loop_apart(&exp, &report(vec![1], "")),
        "driver CPUs unknown"
    );
    assert!(!loop_apart(&exp, &report(vec![], "")));
    exp.realtime.driver.cpus = vec![0];
    assert!(loop_apart(&exp, &report(vec![1], "")));
    exp.realtime.driver.cpus = vec![1];
    assert!(!loop_apart(&exp, &report(vec![1], "")));
    assert!(
        !loop_apart(&exp, &report(vec![1], APART)),
        "the driver was put on ours"
    );
}

#[test]
fn the_driver_shares_a_cpu_unless_placed_or_given_cpus_apart() {
    let driver = |cpus: Vec<usize>, placement: &str, priority: u8| RtReport {
        applied: RtSettings {
            cpus,
            priority,
            ..Default::default()
        },
        placement: placement.into(),
        ..Default::default()
    };
    let mut exp = exp_with("Realtime", "SpinThenWait(spin_us: 20)", 1000.0);
    assert!(
        driver_shares_cpu(&exp, &driver(vec![1], "", 80)),
        "auto, shared"
    );
    assert!(
        !driver_shares_cpu(&exp, &driver(vec![0], APART, 80)),
        "placed apart"
    );
    assert!(!driver_shares_cpu(&exp, &driver(vec![], "", 0)), "not FIFO");
    exp.realtime.scheduler.cpus = vec![1];
    assert!(
        driver_shares_cpu(&exp, &driver(vec![1], "", 80)),
        "both given CPU 1"
    );
    assert!(
        !driver_shares_cpu(&exp, &driver(vec![0], "", 80)),
        "given CPUs apart"
    );
    assert!(driver_shares_cpu(&exp, &driver(vec![], "", 80)), "floating");
}

#[test]
fn the_loop_waits_by_the_clock_only_where_its_spin_cannot_starve_the_driver() {
    // The scheduler at FIFO `prio` sharing CPU 1 with the driver (no placement apart).
    let shared = |prio: u8| RtReport {
        applied: RtSettings {
            cpus: vec![1],
            priority: prio,
            ..Default::default()
        },
        ..Default::default()
    };
    let stw = "SpinThenWait(spin_us: 20)";
    let mut exp = exp_with("Realtime", stw, 1000.0);
    exp.realtime.driver.priority = Some(80);
    assert!(timed_wait(&exp, &shared(79)), "below the driver");
    assert!(
        !timed_wait(&exp, &shared(81)),
        "above the driver on its CPU"
    );
    assert!(!timed_wait(&exp, &shared(0)), "normal priority, floating");
    // The auto priorities put the driver above.
    exp.realtime.driver.priority = None;
    assert!(timed_wait(&exp, &shared(AUTO_SCHEDULER_PRIORITY)));
    // Apart, the priorities do not matter; lockstep and Spin never wait by the clock.
    let apart = RtReport {
        placement: APART.into(),
        ..shared(90)
    };
    assert!(timed_wait(&exp, &apart));
    for (mode, wait) in [("Lockstep", stw), ("Realtime", "Spin")] {
        let exp = exp_with(mode, wait, 1000.0);
        assert!(!timed_wait(&exp, &apart), "{mode} {wait}");
    }
}

/// The system's CPU wake-up latency target [µs] (PM QoS), if it can be read (root only).
fn cpu_latency_target() -> Option<i32> {
    let b = std::fs::read("/dev/cpu_dma_latency").ok()?;
    Some(i32::from_ne_bytes(b.get(..4)?.try_into().ok()?))
}

#[test]
fn an_idle_poll_request_holds_zero_latency_until_dropped_or_is_refused_naming_the_device() {
    let before = cpu_latency_target();
    match IdlePoll::hold() {
        Ok(held) => {
            assert_eq!(cpu_latency_target(), Some(0), "held");
            drop(held);
            // Back to what it was (0 only if another process holds a request too).
            assert_eq!(cpu_latency_target(), before, "released");
        }
        Err(why) => {
            // Not permitted here: the reason names the device.
            assert!(why.starts_with("/dev/cpu_dma_latency: "), "{why}");
            assert!(before.is_none(), "readable but not writable? {why}");
        }
    }
}
