//! Helpers of the fault-injection tests (`watchdog.rs`, `restart.rs`): real-time benches
//! started through `backdrive run`, their children found by name and signalled, their JSON
//! summaries and incidents read. Each test file uses a part of them.
#![allow(dead_code)]

use backdrive_e2e::{Output, Reaped, TIMEOUT, backdrive, child_process, config, instance};
use serde_json::Value;
use std::time::{Duration, Instant};

/// Nothing may take longer than this: the suite's [`TIMEOUT`], a hang guard for start-up on
/// a loaded machine plus a whole real-time run, never a claim about speed.
pub const HANG: Duration = TIMEOUT;

/// The launcher's `watchdog.stall_s` of the stall tests, set explicitly (`STALL_ARGS`): a
/// stopped process is ended no earlier than this after it was first seen stopped.
pub const STALL_S: f64 = 0.5;

/// The `--set` giving a run [`STALL_S`].
pub const STALL_ARGS: [&str; 2] = ["--set", "watchdog.stall_s=0.5"];

/// One bench at a time: real-time runs of this file share 2 cores with the rest of the suite.
pub static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Waits until `parent` has a child `name` other than `not`, and returns its pid.
pub fn wait_child(parent: u32, name: &str, not: Option<i32>) -> i32 {
    let t = Instant::now();
    loop {
        if let Some(p) = child_process(parent, name)
            && Some(p) != not
        {
            return p;
        }
        assert!(t.elapsed() < TIMEOUT, "{name} never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn kill(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process of the bench this test started.
    unsafe { libc::kill(pid, sig) };
}

/// Starts a real-time 1 kHz run of the proposed controller for `duration` s.
pub fn start(tag: &str, duration: &str, extra: &[&str]) -> (Reaped, u32) {
    let mut args = vec!["--mode", "realtime", "--set", "rate_hz=1000"];
    args.extend_from_slice(extra);
    start_run(tag, duration, &args)
}

/// Starts `backdrive run proposed.ron --json` with a unique instance, `duration` and `extra`;
/// returns it and the launcher's pid.
pub fn start_run(tag: &str, duration: &str, extra: &[&str]) -> (Reaped, u32) {
    let cfg = config("paper/proposed.ron");
    let inst = instance(tag);
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--instance", &inst];
    args.extend_from_slice(&["--duration", duration]);
    args.extend_from_slice(extra);
    let r = Reaped::spawn(backdrive(&args));
    let pid = r.0.as_ref().unwrap().id();
    (r, pid)
}

/// The command line of process `pid` (empty once it is gone).
fn cmdline(pid: u32) -> Vec<String> {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    (cmd.split(|b| *b == 0))
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect()
}

/// The instance the launcher `launcher` was started for (its `--instance` argument).
pub fn instance_of(launcher: u32) -> String {
    let args = cmdline(launcher);
    let at = args.iter().position(|a| a == "--instance");
    let inst = at.and_then(|i| args.get(i + 1));
    inst.unwrap_or_else(|| panic!("launcher {launcher} has no --instance: {args:?}"))
        .clone()
}

/// Waits until the run of `launcher` has done `cycles` cycles (its scheduler's status): a
/// fault is injected by progress, never after a fixed sleep, which a lockstep run of any
/// length may outlast on a fast machine and a real-time one may not reach on a slow one.
/// A status request left unanswered (a starved scheduler on a loaded machine: cycles of
/// several seconds were seen with two CPU hogs) is asked again, until [`TIMEOUT`].
pub fn wait_cycles(launcher: u32, cycles: u64) {
    backdrive_e2e::wait_for_cycle(&instance_of(launcher), cycles, TIMEOUT);
}

/// The cycle the scheduler of the run of `launcher` has reached (its status). While its
/// driver is lost it stands still: the next cycles need a driver that is served.
pub fn scheduler_cycle(launcher: u32) -> u64 {
    use backdrive_core::control::{Answer, Request};
    let inst = instance_of(launcher);
    let client = backdrive_e2e::serving_client(&inst, TIMEOUT);
    match client.call(&Request::Status, Duration::from_secs(60)) {
        Ok(Answer::Status(s)) => s.cycle,
        other => panic!("status of {inst} was answered {other:?}"),
    }
}

/// The stall report of `name` (`plant-sim`, `scheduler` or `recorder`) in the launcher's
/// stderr, in its wording (tools/src/launch/supervise.rs). A stalled peer's report names how
/// long it was seen stopped: at least [`STALL_S`] (never ended earlier), and below the hang
/// guard only (how soon it is noticed is no speed claim). The recorder's names no time.
pub fn assert_stall_reported(out: &Output, name: &str) {
    let line = out
        .stderr
        .lines()
        .find(|l| l.contains(&format!("{name} stopped responding")))
        .unwrap_or_else(|| panic!("{name}'s stall not reported: {}", out.stderr));
    assert_stall_detail(line, name);
    assert!(
        !out.stderr.contains("SIGKILL"),
        "blames a SIGKILL: {}",
        out.stderr
    );
}

/// [`assert_stall_reported`] on one incident's text.
pub fn assert_stall_detail(text: &str, name: &str) {
    if name == "recorder" {
        let says = "recorder stopped responding (process stopped, e.g. SIGSTOP); the launcher asked it to finalise the file";
        assert!(text.contains(says), "{text}");
        return;
    }
    let says = format!("{name} stopped responding (process stopped, e.g. SIGSTOP, for ");
    assert!(text.contains(&says), "{text}");
    let s = number_after(text, "SIGSTOP, for ");
    assert!(s >= STALL_S && s < HANG.as_secs_f64(), "{text}");
    assert!(text.contains("the launcher ends it"), "{text}");
}

/// Waits for the run to end within [`HANG`] (the wait itself fails the test otherwise).
pub fn finish(r: Reaped) -> Output {
    let t = Instant::now();
    let out = r.wait(HANG);
    assert!(t.elapsed() < HANG);
    out
}

pub fn json(out: &Output) -> Value {
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}\n{}", out.stdout, out.stderr))
}

pub fn incidents<'a>(v: &'a Value, kind: &str) -> Vec<&'a Value> {
    v["result"]["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["kind"] == kind)
        .collect()
}

/// The number after `key` in `text`, e.g. `declared 2.10 periods` → 2.10 for key `declared `.
pub fn number_after(text: &str, key: &str) -> f64 {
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
pub fn delays(seed: u64, n: usize) -> Vec<Duration> {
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
