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
    // The 20 seeded kills, in one run (20 runs would cost minutes of CI).
    let kills = 20;
    let (run, launcher) = start("kill-plant", "14", &["--set", "watchdog.restart_limit=25"]);
    let mut plant = wait_child(launcher, "backdrive-plant-sim", None);
    for d in delays(0x5eed, kills) {
        std::thread::sleep(d);
        kill(plant, libc::SIGKILL);
        plant = wait_child(launcher, "backdrive-plant-sim", Some(plant));
    }
    let out = finish(run);
    assert!(out.status.success(), "{}\n{}", out.status, out.stderr);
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
    // The run completed: the last plant ran to the end and the loop did most cycles.
    let s = &v["result"]["scheduler"];
    assert!(s["cycles"].as_u64().unwrap() > 14000 * 3 / 4, "{s}");
    assert_eq!(s["interrupted"], false);
    assert_eq!(v["result"]["plant"]["interrupted"], false);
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
    fault_one(tag, name, duration, libc::SIGSTOP, &[])
}

/// The stall's reported delay (the launcher's own measurement) is within 2 s.
fn assert_stall_reported(out: &Output, name: &str) {
    let line = out
        .stderr
        .lines()
        .find(|l| l.contains(&format!("{name} stopped responding")))
        .unwrap_or_else(|| panic!("{name}'s stall not reported: {}", out.stderr));
    if line.contains("for ") {
        assert!(number_after(line, "for ") <= 2.0, "{line}");
    }
    assert!(
        !out.stderr.contains("SIGKILL"),
        "blames a SIGKILL: {}",
        out.stderr
    );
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
        &no_restart,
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
    assert!(v["result"]["scheduler"]["cycles"].as_u64().unwrap() > 4000);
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
    // Found within 100 ms of the last sample (the scheduler's own measurement; margin for a
    // loaded machine), far from the 20 s start-up timeout.
    let ms = number_after(lost[0]["detail"].as_str().unwrap(), "declared ");
    assert!(ms < 150.0, "{}", lost[0]);
    assert_eq!(incidents(&v, "driver_back").len(), 1);
    assert_eq!(v["result"]["scheduler"]["cycles"], 600_000);
}

#[test]
fn a_running_driver_serves_a_new_scheduler_without_restart() {
    let _one = serial();
    let dir = scratch("new-sched");
    let text = std::fs::read_to_string(config("paper/proposed.ron"))
        .unwrap()
        .replace("rate_hz: 10000.0", "rate_hz: 1000.0")
        .replace("mode: Lockstep", "mode: Realtime")
        .replace("duration_s: 0.5", "duration_s: 5.0");
    let cfg = dir.join("rt.ron");
    std::fs::write(&cfg, text).unwrap();
    let inst = instance("new-sched");
    let bin = backdrive_e2e::bin_dir();
    let peer = |program: &str, summary: &str| {
        let mut c = std::process::Command::new(bin.join(program));
        c.arg("--config").arg(&cfg).arg("--instance").arg(&inst);
        c.arg("--summary").arg(dir.join(summary));
        Reaped::spawn(c)
    };
    let plant = peer("backdrive-plant-sim", "plant.json");
    let first = peer("backdrive-scheduler", "first.json");
    std::thread::sleep(Duration::from_millis(1500));
    first.signal(libc::SIGKILL);
    let _ = first.wait(HANG);
    std::thread::sleep(Duration::from_millis(300));
    let second = finish(peer("backdrive-scheduler", "second.json"));
    assert!(second.status.success(), "{}", second.stderr);
    let p = finish(plant);
    assert!(p.status.success(), "{}", p.stderr);
    let read = |f: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(f)).unwrap()).unwrap()
    };
    let (plant, second) = (read("plant.json"), read("second.json"));
    let kinds: Vec<&str> = plant["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["kind"].as_str().unwrap())
        .collect();
    // The kill: the plant's watchdog zeroes the torque; the new scheduler: served again.
    let lost = kinds
        .iter()
        .rposition(|k| *k == "safe_torque")
        .expect("no safe_torque");
    assert!(kinds[lost..].contains(&"scheduler_back"), "{kinds:?}");
    assert_eq!(plant["cycles"], 5000);
    // The second scheduler ran the rest of the bench (from about 1.8 s to the end).
    let n = second["cycles"].as_u64().unwrap();
    assert!((2000..4000).contains(&n), "{second}");
}
