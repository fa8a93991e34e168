//! Real-time options with real processes: applied where permitted (the scheduling policy of
//! the running loop threads read from /proc while the bench runs) and reported, with the OS's
//! reason, where refused, the run completing either way. These machines run the tests as
//! root, where SCHED_FIFO and mlockall are permitted: a run that did not get them fails here
//! loudly rather than skipping.

use backdrive_core::config::{AUTO_DRIVER_PRIORITY, AUTO_SCHEDULER_PRIORITY};
use backdrive_e2e::{Reaped, TIMEOUT, backdrive, config, instance, realtime_1khz, wait_for_cycle};
use serde_json::Value;
use std::time::{Duration, Instant};

mod proc_tasks;
use proc_tasks::*;

/// One bench at a time: the runs of this file hold both cores at SCHED_FIFO.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What the test saw of one process while the bench ran.
#[derive(Debug, Default)]
struct Seen {
    fifo: Option<Task>,
    others: Vec<Task>,
    locked_kb: u64,
}

/// Watches `program` of `inst` until one of its threads runs at SCHED_FIFO (or the process
/// has come and gone, or `limit` passed).
fn watch(program: &str, inst: &str, limit: Duration) -> Seen {
    let t = Instant::now();
    let mut seen = Seen::default();
    let mut appeared = false;
    while t.elapsed() < limit {
        let pids = pids_of(program, inst);
        if appeared && pids.is_empty() {
            break; // it ran and exited without a SCHED_FIFO thread
        }
        appeared |= !pids.is_empty();
        for pid in pids {
            let all = tasks(pid);
            if let Some(f) = all.iter().find(|t| t.policy == SCHED_FIFO) {
                seen.fifo = Some(f.clone());
                seen.others = all.into_iter().filter(|t| t.policy != SCHED_FIFO).collect();
                seen.locked_kb = locked_kb(pid);
                return seen;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

/// Starts `backdrive run proposed.ron` at 1 kHz in real time with `extra` options.
fn start(inst: &str, extra: &[&str]) -> Reaped {
    let cfg = config("paper/proposed.ron");
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--instance", inst];
    args.extend(realtime_1khz(extra));
    Reaped::spawn(backdrive(&args))
}

/// The run's result, after checking it completed.
fn finish(run: Reaped) -> Value {
    let out = run.wait(TIMEOUT);
    assert!(
        out.status.success(),
        "run failed: {}\n{}",
        out.status,
        out.stderr
    );
    let v: Value = serde_json::from_str(out.stdout.trim()).expect("run JSON");
    v["result"].clone()
}

#[test]
fn fifo_priority_and_locked_memory_are_in_force_on_the_running_loop_threads() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = instance("rtfifo");
    // The scheduler's priority is set explicitly (42: no default), the driver's is auto.
    // Runs until stopped: /proc and the device below are read while it surely runs.
    let run = start(
        &inst,
        &[
            "--duration",
            "36000",
            "--set",
            "realtime.scheduler.priority=42",
        ],
    );
    let limit = Duration::from_secs(120);
    let sched = watch("backdrive-scheduler", &inst, limit);
    let driver = watch("backdrive-plant-sim", &inst, limit);
    // While the bench runs, the system's CPU wake-up latency target is 0 µs (its idle-poll
    // request, PM QoS, taken before the FIFO priority seen above; the device reads as a
    // native i32).
    let target = std::fs::read("/dev/cpu_dma_latency").expect("/dev/cpu_dma_latency");
    assert_eq!(target.get(..4), Some(&0i32.to_ne_bytes()[..]), "{target:?}");
    let r = stop(run);
    let fifo_priority = |seen: &Seen, report: &Value| {
        let t = seen.fifo.as_ref().unwrap_or_else(|| {
            panic!("no thread ran at SCHED_FIFO (not permitted here?): {seen:?}; report: {report}")
        });
        t.rt_priority
    };
    assert_eq!(fifo_priority(&sched, &r["scheduler"]["realtime"]), 42);
    assert_eq!(
        fifo_priority(&driver, &r["plant"]["realtime"]),
        u32::from(AUTO_DRIVER_PRIORITY)
    );
    // Only the loop thread: the control thread keeps normal scheduling.
    assert!(
        sched.others.iter().any(|t| t.policy == 0),
        "the control thread should stay SCHED_OTHER: {sched:?}"
    );
    assert!(
        sched.locked_kb > 0 && driver.locked_kb > 0,
        "{sched:?} {driver:?}"
    );
    // The summaries say the same.
    let s = &r["scheduler"]["realtime"];
    assert_eq!(s["applied"]["priority"], 42, "{s}");
    assert_eq!(s["applied"]["lock_memory"], true, "{s}");
    assert_eq!(s["applied"]["idle_poll"], true, "{s}");
    assert_eq!(s["refused"], serde_json::json!([]), "{s}");
    let d = &r["plant"]["realtime"];
    assert_eq!(d["applied"]["priority"], AUTO_DRIVER_PRIORITY, "{d}");
    assert_eq!(d["process"], "driver", "{d}");
    assert_eq!(d["applied"]["idle_poll"], true, "{d}");
    stopped(&r);
}

/// Stops `run` with SIGTERM and returns its result (it must exit 130, interrupted).
fn stop(run: Reaped) -> Value {
    run.signal(libc::SIGTERM);
    let out = run.wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(130), "run: {}", out.stderr);
    let v: Value = serde_json::from_str(out.stdout.trim()).expect("run JSON");
    v["result"].clone()
}

/// A run stopped by SIGTERM: both processes say so, and the driver timed every tick but the
/// one the stop interrupted.
fn stopped(r: &Value) {
    let cycles = r["plant"]["cycles"].as_u64().unwrap();
    assert!(cycles > 0, "{}", r["plant"]);
    let timed = r["plant"]["tick_lateness"]["count"].as_u64().unwrap();
    assert!(
        (cycles - 1..=cycles).contains(&timed),
        "{timed} ticks timed of {cycles}: {}",
        r["plant"]
    );
    assert_eq!(r["scheduler"]["interrupted"], true);
    assert_eq!(r["plant"]["interrupted"], true);
}

/// The driver ticked (and timed) all `cycles` and neither process was interrupted (the
/// scheduler may have skipped a few samples: real time on a shared VM).
fn completed(r: &Value, cycles: u64) {
    assert_eq!(r["plant"]["cycles"], cycles, "{}", r["plant"]);
    // The simulator timed every tick, however late.
    assert_eq!(
        r["plant"]["tick_lateness"]["count"], cycles,
        "{}",
        r["plant"]
    );
    assert_eq!(r["scheduler"]["interrupted"], false);
    assert_eq!(r["plant"]["interrupted"], false);
}

/// The refusal of `option` in report `r`.
fn refusal<'a>(r: &'a Value, option: &str) -> &'a str {
    r["refused"]
        .as_array()
        .and_then(|a| a.iter().find(|x| x["option"] == option))
        .and_then(|x| x["reason"].as_str())
        .unwrap_or_else(|| panic!("no refusal of `{option}` in {r}"))
}

#[test]
fn refused_options_are_reported_with_the_reason_and_the_run_completes() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = instance("rtrefuse");
    // A CPU this machine does not have (the OS refuses), and a scheduler that spins (its
    // FIFO is refused by the spin rule, never applied).
    let run = start(
        &inst,
        &[
            "--duration",
            "1",
            "--set",
            "realtime.driver.cpus=[1000]",
            "--set",
            "wait=Spin",
        ],
    );
    let r = finish(run);
    let d = &r["plant"]["realtime"];
    let why = refusal(d, "cpus");
    assert!(
        why.contains("Invalid argument") && why.contains("[1000]"),
        "{why}"
    );
    assert_eq!(d["applied"]["cpus"], serde_json::json!([]), "{d}");
    assert_eq!(
        d["applied"]["priority"], AUTO_DRIVER_PRIORITY,
        "the rest still applies: {d}"
    );
    let s = &r["scheduler"]["realtime"];
    let why = refusal(s, "priority");
    assert!(why.contains("Spin") && why.contains("throttling"), "{why}");
    assert_eq!(s["requested"]["priority"], AUTO_SCHEDULER_PRIORITY, "{s}");
    assert_eq!(s["applied"]["priority"], 0, "{s}");
    completed(&r, 1000);
}

#[test]
fn lockstep_keeps_scheduler_and_driver_on_cpus_apart_and_the_summary_says_so() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("paper/proposed.ron");
    let inst = instance("rtls");
    // Runs until stopped: /proc is read while it surely runs (a fixed 200 s took 5-10 s of
    // lockstep alone, and over 200 s on a loaded machine).
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        &inst,
        "--duration",
        "36000",
    ];
    let run = Reaped::spawn(backdrive(&args));
    let limit = Duration::from_secs(120);
    let one_cpu = |all: &[Task]| all.iter().any(|t| t.cpus.parse::<usize>().is_ok());
    // The control thread named itself too (it starts before the loop thread is placed).
    let sched_seen = |all: &[Task]| one_cpu(all) && control_thread(all).is_some();
    let sched = watch_until("backdrive-scheduler", &inst, limit, sched_seen);
    let driver = watch_until("backdrive-plant-sim", &inst, limit, one_cpu);
    // Stopped once the loop runs: both processes are past their set-up and report it.
    wait_for_cycle(&inst, 1000, TIMEOUT);
    run.signal(libc::SIGTERM);
    let out = run.wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(130), "{}", out.stderr);
    let line = |who: &str| {
        (out.stdout.lines())
            .find(|l| l.contains("real time") && l.contains(&format!("{who}:")))
            .map(str::to_string)
    };
    let cpus = own_cpus();
    if cpus.len() < 2 {
        // One CPU: nothing to keep apart, nothing applied, nothing reported.
        assert!(!out.stdout.contains("real time"), "{}", out.stdout);
        eprintln!(
            "SKIPPED the placement checks: this process may use only CPUs {cpus:?} (2 needed \
             to keep scheduler and driver apart)"
        );
        return;
    }
    let (hi, next) = (cpus[cpus.len() - 1], cpus[cpus.len() - 2]);
    assert_eq!(pinned_cpu(&sched, "scheduler"), Some(hi), "{sched:?}");
    assert_eq!(pinned_cpu(&driver, "driver"), Some(next), "{driver:?}");
    // The control thread is not the loop's: it keeps every CPU.
    let control = control_thread(&sched).unwrap_or_else(|| panic!("{sched:?}"));
    assert_eq!(cpu_list(&control.cpus), cpus, "{control:?}");
    for (who, cpu) in [("scheduler", hi), ("driver", next)] {
        let l = line(who).unwrap_or_else(|| panic!("no {who} line: {}", out.stdout));
        assert!(
            l.contains(&format!(
                "normal priority, CPUs [{cpu}] (scheduler and driver kept on CPUs apart)"
            )),
            "{l}"
        );
    }
}

#[test]
fn lockstep_options_refused_are_named_in_the_text_summary() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("paper/proposed.ron");
    let inst = instance("rtlr");
    let set = "realtime.scheduler.cpus=[1000]";
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        &inst,
        "--set",
        set,
    ];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let line = (out.stdout.lines())
        .find(|l| l.contains("real time") && l.contains("scheduler:"))
        .unwrap_or_else(|| panic!("no real-time line: {}", out.stdout));
    // Asked for CPUs of its own: refused, and not placed instead.
    assert!(
        line.contains("normal priority; cpus REFUSED: Invalid argument"),
        "{line}"
    );
}

#[test]
fn the_control_thread_is_niced_beside_a_loop_without_fifo() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = instance("rtnice");
    let run = start(
        &inst,
        // Runs until stopped: /proc is read while it surely runs.
        &[
            "--duration",
            "36000",
            "--set",
            "realtime.scheduler.priority=0",
        ],
    );
    let seen = watch_until(
        "backdrive-scheduler",
        &inst,
        Duration::from_secs(120),
        |all| control_thread(all).is_some_and(|t| t.policy == 0 && t.nice == 10),
    );
    wait_for_cycle(&inst, 100, TIMEOUT);
    let r = stop(run);
    let s = &r["scheduler"]["realtime"];
    assert!(
        control_thread(&seen).is_some(),
        "no control thread at nice 10 seen; report: {s}"
    );
    assert_eq!(s["applied"]["priority"], 0, "{s}");
    let text = s["control_thread"].as_str().unwrap_or_default();
    assert!(text.starts_with("nice 10"), "{s}");
    stopped(&r);
}

/// A real-time run with `extra`, until stopped: where the FIFO loop threads run, what the
/// summary says, and that the control thread keeps off the scheduler's loop. `apart`: the
/// rate is one where the pair is placed on CPUs apart, else they share one.
fn fifo_placement(inst: &str, extra: &[&str], apart: bool) {
    let run = start(inst, &[extra, &["--duration", "36000"]].concat());
    let limit = Duration::from_secs(120);
    let fifo_on_one_cpu = |all: &[Task]| {
        all.iter()
            .any(|t| t.policy == SCHED_FIFO && t.cpus.parse::<usize>().is_ok())
    };
    let sched_seen = |all: &[Task]| fifo_on_one_cpu(all) && control_thread(all).is_some();
    let sched = watch_until("backdrive-scheduler", inst, limit, sched_seen);
    let driver = watch_until("backdrive-plant-sim", inst, limit, fifo_on_one_cpu);
    // Both loops are in their steady state before the stop (the summary's placement and
    // timer fields are set as they enter it).
    wait_for_cycle(inst, 100, TIMEOUT);
    let r = stop(run);
    stopped(&r);
    let fifo_cpu = |all: &[Task], who: &str| -> usize {
        let t = all.iter().find(|t| t.policy == SCHED_FIFO);
        t.and_then(|t| t.cpus.parse().ok())
            .unwrap_or_else(|| panic!("{who}: no SCHED_FIFO thread on one CPU seen: {all:?}; {r}"))
    };
    let (s_cpu, d_cpu) = (fifo_cpu(&sched, "scheduler"), fifo_cpu(&driver, "driver"));
    let cpus = own_cpus();
    let s = &r["scheduler"]["realtime"];
    assert_eq!(s["applied"]["cpus"], serde_json::json!([s_cpu]), "{s}");
    assert_eq!(
        r["plant"]["realtime"]["applied"]["cpus"],
        serde_json::json!([d_cpu])
    );
    let hi = *cpus.last().expect("a CPU");
    assert_eq!(s_cpu, hi, "{sched:?}");
    let apart = apart && cpus.len() >= 2;
    if apart {
        assert_eq!(d_cpu, cpus[cpus.len() - 2], "{driver:?}");
        assert_eq!(
            s["placement"], "scheduler and driver kept on CPUs apart",
            "{s}"
        );
    } else {
        assert_eq!(d_cpu, hi, "{driver:?}");
    }
    // The loop waits for each sample by the clock: on a CPU of its own, or, sharing one,
    // because the driver's auto priority is above the scheduler's (its spin cannot starve it).
    if !apart {
        let prio = |who: &Value| who["applied"]["priority"].as_u64().unwrap_or(0);
        assert!(prio(&r["plant"]["realtime"]) > prio(s), "{r}");
    }
    assert_eq!(r["scheduler"]["timed_wait"], true, "{r}");
    // Sharing a CPU, the driver hands it over after each tick by blocking on a periodic timer.
    assert_eq!(r["plant"]["periodic_timer"], !apart, "{r}");
    // Normal scheduling beside a FIFO loop, and on the other CPUs where there are any.
    let control = control_thread(&sched).unwrap_or_else(|| panic!("{sched:?}"));
    assert_eq!((control.policy, control.nice), (0, 0), "{control:?}");
    let text = s["control_thread"].as_str().unwrap_or_default();
    assert!(text.starts_with("normal priority"), "{s}");
    let others: Vec<usize> = cpus.into_iter().filter(|&c| c != s_cpu).collect();
    if !others.is_empty() {
        assert_eq!(cpu_list(&control.cpus), others, "{control:?}");
        assert!(text.ends_with(&format!("CPUs {others:?}")), "{s}");
    }
}

#[test]
fn at_1_khz_scheduler_and_driver_share_one_cpu_and_the_control_thread_keeps_off_it() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    fifo_placement(&instance("rtpin"), &[], false);
}

#[test]
fn at_10_khz_scheduler_and_driver_run_apart_and_the_scheduler_waits_by_the_clock() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let fast = ["--set", "rate_hz=10000"];
    fifo_placement(&instance("rtapart"), &fast, true);
}

#[test]
fn at_1_khz_at_normal_priority_scheduler_and_driver_share_the_highest_cpu() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = instance("rtnormpin");
    // Both priorities off, as for a user without the right to SCHED_FIFO; runs until stopped.
    let off = [
        "--set",
        "realtime.scheduler.priority=0",
        "--set",
        "realtime.driver.priority=0",
        "--duration",
        "36000",
    ];
    let run = start(&inst, &off);
    let cpus = own_cpus();
    let hi = *cpus.last().expect("a CPU");
    let limit = Duration::from_secs(120);
    let loop_pinned = |all: &[Task]| {
        all.iter()
            .any(|t| t.comm != CONTROL_COMM && t.cpus == hi.to_string())
    };
    let others: Vec<usize> = cpus.iter().copied().filter(|&c| c != hi).collect();
    // The control thread is niced, then moved off the loop's CPU, once the loop thread has
    // been placed.
    let placed = |c: &Task| c.nice == 10 && (others.is_empty() || cpu_list(&c.cpus) == others);
    let sched = watch_until("backdrive-scheduler", &inst, limit, |all| {
        loop_pinned(all) && control_thread(all).is_some_and(placed)
    });
    let driver = watch_until("backdrive-plant-sim", &inst, limit, loop_pinned);
    wait_for_cycle(&inst, 100, TIMEOUT);
    let r = stop(run);
    stopped(&r);
    assert!(
        sched.iter().chain(&driver).all(|t| t.policy == 0),
        "nothing at SCHED_FIFO: {sched:?} {driver:?}"
    );
    let loop_threads: Vec<Task> = (sched.iter())
        .filter(|t| t.comm != CONTROL_COMM)
        .cloned()
        .collect();
    assert_eq!(
        pinned_cpu(&loop_threads, "scheduler"),
        Some(hi),
        "{sched:?}"
    );
    assert_eq!(pinned_cpu(&driver, "driver"), Some(hi), "{driver:?}");
    // The summaries say the same; sharing, the waits are the shared CPU's.
    let (s, d) = (&r["scheduler"]["realtime"], &r["plant"]["realtime"]);
    assert_eq!(s["applied"]["priority"], 0, "{s}");
    assert_eq!(s["applied"]["cpus"], serde_json::json!([hi]), "{s}");
    assert_eq!(d["applied"]["cpus"], serde_json::json!([hi]), "{d}");
    assert_eq!(s["placement"], "", "{s}");
    assert_eq!(r["scheduler"]["timed_wait"], false, "{r}");
    assert_eq!(r["plant"]["periodic_timer"], false, "{r}");
    if !others.is_empty() {
        let control = control_thread(&sched).unwrap_or_else(|| panic!("{sched:?}"));
        assert_eq!(cpu_list(&control.cpus), others, "{control:?}");
    }
}
