//! Fault injection with real processes: SIGKILL and SIGSTOP of the plant, the scheduler and the
//! recorder of running benches. Each fault must be detected, reported by name (with the signal)
//! and handled by the policy (a dead plant is restarted and served again), and nothing may
//! hang. Timing is checked on the processes' own reports (cycles, periods, measured delays),
//! never on the test's wall clock except as a generous "nothing hangs" bound.

use backdrive_e2e::{Output, Reaped, backdrive, config, instance, scratch};
use serde_json::Value;
use std::time::{Duration, Instant};

/// Nothing may take longer than this (runs are a few seconds long).
const HANG: Duration = Duration::from_secs(60);

/// One bench at a time: real-time runs of this file share 2 cores with the rest of the suite.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The pid of `parent`'s child whose command line contains `name`, if one is running.
fn child_pid(parent: u32, name: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if ppid == Some(parent) && String::from_utf8_lossy(&cmd).contains(name) {
            return Some(pid);
        }
    }
    None
}

/// Waits until `parent` has a child `name` other than `not`, and returns its pid.
fn wait_child(parent: u32, name: &str, not: Option<i32>) -> i32 {
    let t = Instant::now();
    loop {
        if let Some(p) = child_pid(parent, name)
            && Some(p) != not
        {
            return p;
        }
        assert!(t.elapsed() < HANG, "{name} never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process of the bench this test started.
    unsafe { libc::kill(pid, sig) };
}

/// Starts a real-time 1 kHz run of the proposed controller for `duration` s.
fn start(tag: &str, duration: &str, extra: &[&str]) -> (Reaped, u32) {
    let mut args = vec!["--mode", "realtime", "--set", "rate_hz=1000"];
    args.extend_from_slice(extra);
    start_run(tag, duration, &args)
}

/// Starts `backdrive run proposed.ron --json` with a unique instance, `duration` and `extra`;
/// returns it and the launcher's pid.
fn start_run(tag: &str, duration: &str, extra: &[&str]) -> (Reaped, u32) {
    let cfg = config("paper/proposed.ron");
    let inst = instance(tag);
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--instance", &inst];
    args.extend_from_slice(&["--duration", duration]);
    args.extend_from_slice(extra);
    let r = Reaped::spawn(backdrive(&args));
    let pid = r.0.as_ref().unwrap().id();
    (r, pid)
}

/// Waits for the run to end within [`HANG`] (the wait itself fails the test otherwise).
fn finish(r: Reaped) -> Output {
    let t = Instant::now();
    let out = r.wait(HANG);
    assert!(t.elapsed() < HANG);
    out
}

fn json(out: &Output) -> Value {
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}\n{}", out.stdout, out.stderr))
}

fn incidents<'a>(v: &'a Value, kind: &str) -> Vec<&'a Value> {
    v["result"]["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["kind"] == kind)
        .collect()
}

/// The number after `key` in `text`, e.g. `declared 2.10 periods` → 2.10 for key `declared `.
fn number_after(text: &str, key: &str) -> f64 {
    let rest = &text[text
        .find(key)
        .unwrap_or_else(|| panic!("no `{key}` in {text}"))
        + key.len()..];
    let n: String = rest
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    n.parse()
        .unwrap_or_else(|_| panic!("no number after `{key}` in {text}"))
}

/// Seeded xorshift: the same kill times on every run of the test.
fn delays(seed: u64, n: usize) -> Vec<Duration> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            Duration::from_millis(200 + s % 400)
        })
        .collect()
}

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
        // 2 periods by design, never earlier; 2.0-2.2 measured here, the margin is for the
        // scheduler's own wake-up on a loaded 2-core machine.
        let periods = number_after(lost["detail"].as_str().unwrap(), "declared ");
        assert!((2.0..6.0).contains(&periods), "{lost}");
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
    std::thread::sleep(Duration::from_millis(800));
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
fn scheduler_killed_the_plant_zeroes_torque_within_its_watchdog_periods() {
    let _one = serial();
    let dir = scratch("kill-sched");
    let trace = dir.join("t.csv");
    let (run, launcher) = start("kill-sched", "30", &["--trace", trace.to_str().unwrap()]);
    let sched = wait_child(launcher, "backdrive-scheduler", None);
    std::thread::sleep(Duration::from_millis(1200));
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
    let _ = std::fs::remove_dir_all(dir);
}

/// Sends `sig` to `name` of a real-time run (with a recording) and returns the run's output.
fn fault_one(tag: &str, name: &str, duration: &str, sig: i32) -> Output {
    let _one = serial();
    let dir = scratch(tag);
    let rec = dir.join("r.mcap");
    let (run, launcher) = start(tag, duration, &["--record", rec.to_str().unwrap()]);
    let pid = wait_child(launcher, name, None);
    wait_child(launcher, "backdrive-plant-sim", None);
    std::thread::sleep(Duration::from_millis(800));
    kill(pid, sig);
    let out = finish(run);
    let _ = std::fs::remove_dir_all(dir);
    out
}

fn stop_one(tag: &str, name: &str, duration: &str) -> Output {
    fault_one(tag, name, duration, libc::SIGSTOP)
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
fn stopped_scheduler_is_detected_and_the_run_ends() {
    let out = stop_one("stop-sched", "backdrive-scheduler", "600");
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
    let out = fault_one("kill-rec", "backdrive-recorder", "4", libc::SIGKILL);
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
    // 60 s of lockstep take a few seconds since the plant is integrated exactly (20 s were
    // over before the kill): long enough that the kill lands mid-run on any machine.
    let (run, launcher) = start_run("ls-kill", "60", &[]);
    let plant = wait_child(launcher, "backdrive-plant-sim", None);
    std::thread::sleep(Duration::from_millis(500));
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
    let _ = std::fs::remove_dir_all(dir);
}
