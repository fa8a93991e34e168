//! Fault injection with real processes: SIGKILL and SIGSTOP of the plant, the scheduler and the
//! recorder of running benches. Each fault must be detected, reported by name (with the signal)
//! and handled by the policy (a dead plant is restarted and served again), and nothing may
//! hang. Timing is checked on the processes' own reports (cycles, periods, measured delays),
//! never on the test's wall clock except as a generous "nothing hangs" bound.

mod fault_kit;

use backdrive_e2e::{Output, Reaped, config, instance, scratch};
use fault_kit::*;
use serde_json::Value;
use std::time::Duration;

#[test]
fn plant_killed_at_seeded_random_times_is_lost_restarted_and_served() {
    let _one = serial();
    // The 20 seeded kills, in one run (20 runs would cost minutes of CI). The run is
    // far longer than the kills take and is stopped once they are done; each kill lands a
    // seeded 200-600 cycles after the current plant came up, by the scheduler's progress,
    // which stands still while the driver is lost: reaching it means that plant is served.
    let kills = 20;
    let (run, launcher) = start("kill-plant", "600", &["--set", "watchdog.restart_limit=25"]);
    let mut plant = wait_child(launcher, "backdrive-plant-sim", None);
    let mut served = 0;
    for d in delays(0x5eed, kills) {
        wait_cycles(launcher, served + d.as_millis() as u64);
        kill(plant, libc::SIGKILL);
        plant = wait_child(launcher, "backdrive-plant-sim", Some(plant));
        served = scheduler_cycle(launcher);
    }
    // The last plant is served too, then the run is stopped.
    let last = served + 500;
    wait_cycles(launcher, last);
    run.signal(libc::SIGTERM);
    let out = finish(run);
    assert_eq!(out.status.code(), Some(130), "{}", out.stderr);
    let v = json(&out);
    let died = incidents(&v, "process_died");
    assert_eq!(died.len(), kills, "{died:?}");
    for d in &died {
        let t = d["detail"].as_str().unwrap();
        assert!(t.contains("plant-sim died (killed by SIGKILL)"), "{t}");
    }
    assert_eq!(incidents(&v, "process_restarted").len(), kills);
    assert_eq!(v["result"]["driver_restarts"], kills as u64);
    // Every death is followed by the scheduler losing the driver within 2 periods (plus the
    // wake-up of a loaded machine) and by the new driver being served.
    let all = v["result"]["incidents"].as_array().unwrap();
    for d in &died {
        let at = d["cycle"].as_u64().unwrap();
        let lost = all
            .iter()
            .find(|i| {
                i["kind"] == "driver_lost" && i["cycle"].as_u64().unwrap() >= at.saturating_sub(1)
            })
            .unwrap_or_else(|| panic!("no driver_lost after cycle {at}: {all:?}"));
        // 2 periods by design, never earlier (the exact slice is unit-tested in liveness.rs);
        // 2.0-2.2 measured here. The upper bound is not a timing claim: the scheduler's own
        // wake-up on this VM was once 12 periods (12 ms) late while the new plant started, so
        // it only catches a loss that is never declared in any reasonable time.
        let periods = number_after(lost["detail"].as_str().unwrap(), "declared ");
        assert!((2.0..100.0).contains(&periods), "{lost}");
        assert!(
            all.iter().any(|i| i["kind"] == "driver_back"
                && i["cycle"].as_u64() > lost["cycle"].as_u64()
                && i["detail"].as_str().unwrap().contains("new driver")),
            "no driver_back after {lost}"
        );
    }
    // The last plant was served until the stop: it ran from its first cycle in the run's
    // numbering past the cycle waited for, so did the loop (each cycle answered or missed),
    // and the run ended by the signal, not by a failure.
    let r = &v["result"];
    let (from, p) = (r["plant_from_cycle"].as_u64().unwrap(), &r["plant"]);
    assert!(from + p["cycles"].as_u64().unwrap() >= last, "{from} {p}");
    assert_eq!(p["interrupted"], true, "{p}");
    let s = &r["scheduler"];
    let (n, missed) = (
        s["cycles"].as_u64().unwrap(),
        s["missed_deadlines"].as_u64().unwrap(),
    );
    assert!(n + missed >= last, "{last}: {s}");
    assert_eq!(s["interrupted"], true, "{s}");
}

#[test]
fn plant_killed_without_restart_ends_the_run_naming_it_and_the_signal() {
    let _one = serial();
    let (run, launcher) = start(
        "kill-norestart",
        "30",
        &["--set", "watchdog.restart_driver=false"],
    );
    let plant = wait_child(launcher, "backdrive-plant-sim", None);
    wait_cycles(launcher, 800);
    kill(plant, libc::SIGKILL);
    let out = finish(run);
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(
        out.stderr
            .contains("plant-sim died (killed by SIGKILL); last cycles seen: scheduler "),
        "{}",
        out.stderr
    );
    assert!(!out.stderr.contains("restarted"), "{}", out.stderr);
}

#[test]
fn scheduler_killed_without_restart_the_plant_zeroes_torque_within_its_watchdog_periods() {
    let _one = serial();
    let dir = scratch("kill-sched");
    let trace = dir.join("t.csv");
    let t = trace.to_str().unwrap();
    let no_restart = ["--set", "watchdog.restart_scheduler=false"];
    let (run, launcher) = start(
        "kill-sched",
        "30",
        &[&no_restart[..], &["--trace", t]].concat(),
    );
    let sched = wait_child(launcher, "backdrive-scheduler", None);
    wait_cycles(launcher, 1200);
    kill(sched, libc::SIGKILL);
    let out = finish(run);
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(
        out.stderr.contains("scheduler died (killed by SIGKILL)"),
        "{}",
        out.stderr
    );
    assert!(
        !out.stderr.contains("launcher"),
        "blames itself: {}",
        out.stderr
    );
    // The plant's own report: zero torque from its watchdog...
    let line = out
        .stderr
        .lines()
        .rfind(|l| l.contains("zero torque: no fresh command for 10 periods"))
        .unwrap_or_else(|| panic!("no safe_torque from the plant: {}", out.stderr));
    let zero_at = number_after(line, "at cycle ") as usize;
    // ...and its trace: from that cycle on every command applied is zero, and the last
    // command the scheduler answered lies at most 10 periods (+1 for the period boundary)
    // before it.
    let torque = backdrive_e2e::column(&trace, "torque_ref");
    assert!(
        torque.len() > zero_at + 1,
        "trace too short: {}",
        torque.len()
    );
    // (The last row was sensed but never actuated: NaN.)
    let applied = &torque[zero_at..torque.len() - 1];
    assert!(applied.iter().all(|t| *t == 0.0), "{applied:?}");
    let last_live = torque[..zero_at]
        .iter()
        .rposition(|t| *t != 0.0)
        .expect("some torque before the kill");
    assert!(
        zero_at - last_live <= 11,
        "zero torque {zero_at}, last command {last_live}"
    );
}

/// Sends `sig` to `name` of a real-time run (with a recording and `extra` arguments) and
/// returns the run's output.
fn fault_one(tag: &str, name: &str, duration: &str, sig: i32, extra: &[&str]) -> Output {
    let _one = serial();
    let dir = scratch(tag);
    let rec = dir.join("r.mcap");
    let args = [&["--record", rec.to_str().unwrap()], extra].concat();
    let (run, launcher) = start(tag, duration, &args);
    let pid = wait_child(launcher, name, None);
    wait_child(launcher, "backdrive-plant-sim", None);
    wait_cycles(launcher, 800);
    kill(pid, sig);
    finish(run)
}

fn stop_one(tag: &str, name: &str, duration: &str) -> Output {
    fault_one(tag, name, duration, libc::SIGSTOP, &STALL_ARGS)
}

#[test]
fn stopped_plant_is_detected_restarted_and_the_run_completes() {
    let out = stop_one("stop-plant", "backdrive-plant-sim", "5");
    assert_stall_reported(&out, "plant-sim");
    assert!(out.status.success(), "{}", out.stderr);
    let v = json(&out);
    assert_eq!(incidents(&v, "process_stalled").len(), 1);
    assert_eq!(v["result"]["driver_restarts"], 1);
    assert!(!incidents(&v, "driver_back").is_empty());
}

#[test]
fn stopped_scheduler_without_restart_is_detected_and_the_run_ends() {
    let no_restart = ["--set", "watchdog.restart_scheduler=false"];
    let out = fault_one(
        "stop-sched",
        "backdrive-scheduler",
        "600",
        libc::SIGSTOP,
        &[&no_restart[..], &STALL_ARGS].concat(),
    );
    assert_stall_reported(&out, "scheduler");
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(out.stderr.contains("zero torque"), "{}", out.stderr);
}

#[test]
fn stopped_recorder_is_detected_and_the_recording_finalised() {
    let out = stop_one("stop-rec", "backdrive-recorder", "5");
    assert_stall_reported(&out, "recorder");
    // Exit 3: the run finished, the recording is flagged; the bench itself completed.
    assert_eq!(out.status.code(), Some(3), "{}", out.stderr);
    let v = json(&out);
    assert_eq!(incidents(&v, "recorder_lost").len(), 1);
    // Every one of the 5 000 cycles ran, answered or counted as skipped (a count of answered
    // ones alone hangs on the host's stalls).
    let s = &v["result"]["scheduler"];
    let answered = s["cycles"].as_u64().unwrap();
    assert!(answered > 0, "{s}");
    assert_eq!(answered + s["stale_samples"].as_u64().unwrap(), 5000, "{s}");
}

#[test]
fn killed_recorder_is_reported_by_signal_and_the_bench_completes() {
    let out = fault_one("kill-rec", "backdrive-recorder", "4", libc::SIGKILL, &[]);
    assert_eq!(out.status.code(), Some(3), "{}", out.stderr);
    assert!(
        out.stderr.contains("recorder died (killed by SIGKILL)"),
        "{}",
        out.stderr
    );
}

#[test]
fn lockstep_dead_driver_is_found_by_liveness_not_a_timeout() {
    let _one = serial();
    // Killed at a sixth of its 600 000 cycles (60 s of lockstep take about 2 s): by progress,
    // so the kill lands mid-run on a machine of any speed.
    let (run, launcher) = start_run("ls-kill", "60", &[]);
    let plant = wait_child(launcher, "backdrive-plant-sim", None);
    wait_cycles(launcher, 100_000);
    kill(plant, libc::SIGKILL);
    let out = finish(run);
    assert!(out.status.success(), "{}", out.stderr);
    let v = json(&out);
    let lost = incidents(&v, "driver_lost");
    assert_eq!(lost.len(), 1, "{lost:?}");
    // Found by the liveness check (about 100 ms after the last sample by the scheduler's own
    // measurement), not by the 20 s start-up timeout: the bound only tells the two apart and
    // is no speed claim.
    let ms = number_after(lost[0]["detail"].as_str().unwrap(), "declared ");
    assert!(ms < 5000.0, "{}", lost[0]);
    assert_eq!(incidents(&v, "driver_back").len(), 1);
    assert_eq!(v["result"]["scheduler"]["cycles"], 600_000);
}

/// Rows (lines past the header) of a trace the plant is still writing.
fn rows_written(trace: &std::path::Path) -> usize {
    let text = std::fs::read(trace).unwrap_or_default();
    text.iter()
        .filter(|b| **b == b'\n')
        .count()
        .saturating_sub(1)
}

/// Reaps `r` within [`HANG`] and returns its status; it stays reaped if the test fails.
fn reap(mut r: Reaped) -> std::process::ExitStatus {
    let t = std::time::Instant::now();
    loop {
        if let Some(st) = r.0.as_mut().unwrap().try_wait().unwrap() {
            r.0 = None;
            return st;
        }
        assert!(t.elapsed() < HANG, "never ended");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_running_driver_serves_a_new_scheduler_without_restart() {
    let _one = serial();
    let dir = scratch("new-sched");
    // 20 s of real time: the second scheduler must join the running plant before its end,
    // however long its start-up takes on a loaded machine.
    let total = 20_000;
    let text = std::fs::read_to_string(config("paper/proposed.ron"))
        .unwrap()
        .replace("rate_hz: 10000.0", "rate_hz: 1000.0")
        .replace("mode: Lockstep", "mode: Realtime")
        .replace("duration_s: 0.5", "duration_s: 20.0");
    let cfg = dir.join("rt.ron");
    std::fs::write(&cfg, text).unwrap();
    let inst = instance("new-sched");
    let bin = backdrive_e2e::bin_dir();
    let peer = |program: &str, summary: &str, extra: &[&std::path::Path]| {
        let mut c = std::process::Command::new(bin.join(program));
        c.arg("--config").arg(&cfg).arg("--instance").arg(&inst);
        c.arg("--summary").arg(dir.join(summary));
        c.args(extra);
        c.stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null());
        Reaped(Some(c.spawn().expect("spawn")))
    };
    // The plant's own trace shows its progress (it has no control service).
    let trace = dir.join("plant.csv");
    let plant = peer(
        "backdrive-plant-sim",
        "plant.json",
        &[std::path::Path::new("--trace"), &trace],
    );
    let first = peer("backdrive-scheduler", "first.json", &[]);
    // Killed by progress: at cycle 1000 or later (its status), right after the answer.
    backdrive_e2e::wait_for_cycle(&inst, 1000, backdrive_e2e::TIMEOUT);
    let killed_after = {
        use backdrive_core::control::{Answer, Request};
        let client = backdrive_e2e::serving_client(&inst, backdrive_e2e::TIMEOUT);
        match client.call(&Request::Status, Duration::from_secs(60)) {
            Ok(Answer::Status(s)) => s.cycle,
            other => panic!("status was answered {other:?}"),
        }
    };
    first.signal(libc::SIGKILL);
    reap(first);
    // The second starts once the plant has run 100 cycles past the last one the first
    // scheduler answered, 10 of which without a fresh command fire its watchdog.
    let t = std::time::Instant::now();
    while rows_written(&trace) < killed_after as usize + 100 {
        assert!(
            t.elapsed() < HANG,
            "the plant stopped at {}",
            rows_written(&trace)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let second = reap(peer("backdrive-scheduler", "second.json", &[]));
    assert!(second.success(), "{second}");
    let p = reap(plant);
    assert!(p.success(), "{p}");
    let read = |f: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(f)).unwrap()).unwrap()
    };
    let (plant, second) = (read("plant.json"), read("second.json"));
    let incidents = plant["incidents"].as_array().unwrap();
    let kinds: Vec<&str> = incidents
        .iter()
        .map(|i| i["kind"].as_str().unwrap())
        .collect();
    // The kill: the plant's watchdog zeroes the torque; the new scheduler: served again. The
    // first of each after the kill: a host stall of 10 ms while either scheduler runs also
    // fires the watchdog (a plant catching up on missed ticks outruns its scheduler), and
    // those losses come before the kill or after the return, one per loss.
    let cycle = |i: usize| incidents[i]["cycle"].as_u64().unwrap();
    let lost = (0..kinds.len())
        .find(|i| kinds[*i] == "safe_torque" && cycle(*i) > killed_after)
        .unwrap_or_else(|| panic!("no safe_torque after cycle {killed_after}: {incidents:?}"));
    let back = (lost..kinds.len())
        .find(|i| kinds[*i] == "scheduler_back")
        .unwrap_or_else(|| panic!("no scheduler_back after the safe torque: {kinds:?}"));
    assert_eq!(plant["cycles"], total);
    let back_at = cycle(back);
    // The second scheduler ran the rest of the bench, from its return to the end (by the
    // plant's numbering
    let n = second["cycles"].as_u64().unwrap();
    // (a few cycles of slack for its first and last ones; a late sample is a missed cycle).
    let missed = second["missed_deadlines"].as_u64().unwrap();
    assert!(
        n <= total - back_at + 2,
        "{n} cycles from {back_at}: {second}"
    );
    assert!(
        n + missed + 20 >= total - back_at,
        "{n} cycles ({missed} missed) from {back_at}: {second}"
    );
}
