//! `backdrive monitor` against real benches: its plain lines and its text snapshot show what
//! the bench says (controller, a parameter after a `set`, the set's event, ε of the bench's
//! own config), it notices the end of a run, and without a terminal or a bench it says what
//! to do.

use backdrive_e2e::*;
use serde_json::json;
use std::io::BufRead;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

/// The lines `r` writes to stdout, as they come.
fn follow(r: &mut Reaped) -> Receiver<String> {
    let out = r.0.as_mut().unwrap().stdout.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

/// The first line from `rx` that satisfies `want` (panics with the lines seen after a
/// generous timeout).
fn wait_for(rx: &Receiver<String>, what: &str, want: impl Fn(&str) -> bool) -> String {
    let t = Instant::now();
    let mut seen = Vec::new();
    while let Some(left) = Duration::from_secs(120).checked_sub(t.elapsed()) {
        match rx.recv_timeout(left) {
            Ok(l) if want(&l) => return l,
            Ok(l) => seen.push(l),
            Err(_) => break,
        }
    }
    panic!("no line with {what}; seen:\n{}", seen.join("\n"));
}

/// `backdrive monitor --plain` on `inst`, refreshing every 50 ms, and its lines.
fn plain(inst: &str) -> (Reaped, Receiver<String>) {
    let mut mon = Reaped::spawn(backdrive(&[
        "monitor",
        "--instance",
        inst,
        "--plain",
        "--refresh-ms",
        "50",
    ]));
    let lines = follow(&mut mon);
    (mon, lines)
}

/// Sends SIGTERM to `r` and waits for its exit status.
fn terminate(r: Reaped) -> std::process::ExitStatus {
    r.signal(libc::SIGTERM);
    exit_status(r, "monitor did not stop on SIGTERM")
}

/// Waits for `r` to exit and returns its status (kills it and panics with `hang` after
/// [`TIMEOUT`]).
fn exit_status(mut r: Reaped, hang: &str) -> std::process::ExitStatus {
    let mut child = r.0.take().unwrap();
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{hang}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn the_monitor_shows_a_real_time_bench_and_a_set_on_it() {
    let bench = Bench::start(
        "paper/proposed.ron",
        &realtime_1khz(&["--duration", "600", "--set", "plant.backlash_eps=0.0045"]),
    );
    let inst = bench.instance.clone();
    let (mon, lines) = plain(&inst);
    let first = wait_for(&lines, "a status line", |l| l.starts_with("cycle "));
    for want in ["Realtime 1000 Hz", "pd_torsional", "ε 4.500 mrad"] {
        assert!(first.contains(want), "no `{want}` in {first}");
    }
    // The monitor is subscribed once it prints; this set's event must reach it.
    let done = bench.change(set(json!({"k_p": 41.5})));
    let event = wait_for(&lines, "an event", |l| l.starts_with("event "));
    let expected = format!("event #1 cycle {}: set pd_torsional", done.active_cycle);
    assert!(event.starts_with(&expected), "{event} vs {expected}");
    wait_for(&lines, "k_p 41.5 in a status line", |l| {
        l.starts_with("cycle ") && l.contains(r#""k_p":41.5"#)
    });

    let snap = Reaped::spawn(backdrive(&[
        "monitor",
        "--instance",
        &inst,
        "--snapshot",
        "130x44",
        "--window-s",
        "0.5",
    ]))
    .wait(TIMEOUT);
    assert!(snap.status.success(), "{}", snap.stderr);
    let status = bench.status();
    assert_eq!(status.active.params["k_p"], 41.5);
    let nominal = format!("{} Hz nominal", status.rate_hz);
    for want in [
        "pd_torsional (active)",
        "k_p = 41.5",
        "±ε = ±4.500 mrad",
        nominal.as_str(),
        "running",
    ] {
        assert!(
            snap.stdout.contains(want),
            "no `{want}` in\n{}",
            snap.stdout
        );
    }

    assert!(
        terminate(mon).success(),
        "the monitor quits cleanly on SIGTERM"
    );
    let v = bench.stop();
    let s = &v["result"]["scheduler"];
    // Two monitors came and went: a few allocations when peers connect and disconnect, none
    // per cycle (that would be thousands).
    let allocs = s["rt_allocations"].as_u64().unwrap();
    assert!(allocs <= 64, "{allocs}: {s}");
    assert_eq!(s["param_changes"], 1, "{s}");
}

/// `monitor --plain --exit-on-end` on `instance`, with its stdout followed line by line.
fn exit_on_end_monitor(instance: &str) -> (Reaped, Receiver<String>) {
    let mut mon = Reaped::spawn(backdrive(&[
        "monitor",
        "--instance",
        instance,
        "--plain",
        "--exit-on-end",
    ]));
    let lines = follow(&mut mon);
    (mon, lines)
}

/// The lines still to come from an exited monitor, up to its end of output (the reader
/// thread may still be passing on the last ones).
fn rest_of(lines: &Receiver<String>) -> Vec<String> {
    let mut rest = Vec::new();
    let t = Instant::now();
    while let Some(left) = TIMEOUT.checked_sub(t.elapsed()) {
        match lines.recv_timeout(left) {
            Ok(l) => rest.push(l),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            Err(e) => panic!("the monitor's output did not end ({e}): {rest:?}"),
        }
    }
    rest
}

#[test]
fn the_monitor_says_when_the_bench_ends_and_exits_with_exit_on_end() {
    // Runs until stopped: the monitor must find it running however long it takes to start.
    let bench = Bench::start(
        "paper/proposed.ron",
        &realtime_1khz(&["--duration", "36000"]),
    );
    let (mon, lines) = exit_on_end_monitor(&bench.instance);
    let first = wait_for(&lines, "a status line", |l| l.starts_with("cycle "));
    // The bench ends while the monitor watches it (SIGTERM: interrupted, exit 130).
    let v = bench.stop();
    assert_eq!(v["result"]["scheduler"]["interrupted"], true, "{v}");
    let status = exit_status(mon, "the monitor did not exit when the bench ended");
    assert!(status.success(), "monitor: {status}");
    // Every line it wrote after the first status line, up to its end of output.
    let rest = rest_of(&lines);
    // A stopped bench sends no last sample: its scheduler stops answering.
    let last = rest.last().map(String::as_str).unwrap_or_default();
    assert!(
        last.starts_with("bench ended: the bench stopped answering ("),
        "{first}\n{}",
        rest.join("\n")
    );
}

/// A run that ends by itself: its last sample tells the monitor the run finished. The run is
/// long (20 s of real time) beside the monitor's start-up, and the test fails saying so if the
/// monitor found no running bench.
#[test]
fn a_run_that_finishes_is_reported_finished_by_its_last_sample() {
    let mut bench = Bench::start("paper/proposed.ron", &realtime_1khz(&["--duration", "20"]));
    let (mon, lines) = exit_on_end_monitor(&bench.instance);
    wait_for(&lines, "a status line (the run is 20 s)", |l| {
        l.starts_with("cycle ")
    });
    let run = bench.child.take().unwrap().wait(TIMEOUT);
    assert!(run.status.success(), "{}", run.stderr);
    let status = exit_status(mon, "the monitor did not exit when the run finished");
    assert!(status.success(), "monitor: {status}");
    let rest = rest_of(&lines);
    let last = rest.last().map(String::as_str).unwrap_or_default();
    assert!(
        last.starts_with("bench ended: the run finished (last sample, cycle"),
        "{}",
        rest.join("\n")
    );
}

#[test]
fn without_a_terminal_or_without_a_bench_it_says_what_to_do() {
    let out = Reaped::spawn(backdrive(&["monitor", "--instance", &instance("tty")])).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(
        out.stderr.contains("not a terminal") && out.stderr.contains("--plain"),
        "{}",
        out.stderr
    );
    let inst = instance("none");
    let out = Reaped::spawn(backdrive(&["monitor", "--instance", &inst, "--plain"])).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(
        out.stderr
            .contains(&format!("no bench is running as instance `{inst}`")),
        "{}",
        out.stderr
    );
}

#[test]
fn on_a_three_axis_bench_every_joint_is_shown_and_joint_2_plotted_with_its_eps() {
    let bench = Bench::start(
        "examples/three_axes.ron",
        &realtime_1khz(&["--duration", "600"]),
    );
    let inst = bench.instance.clone();
    let (mon, lines) = plain(&inst);
    let first = wait_for(&lines, "a status line with joint 2", |l| {
        l.starts_with("cycle ") && l.contains("joint 2:")
    });
    for want in [
        "joint 0: max|Δθ|",
        "ε 6.000 mrad",
        "ε 3.000 mrad",
        "ε 10.000 mrad",
    ] {
        assert!(first.contains(want), "no `{want}` in {first}");
    }
    assert!(!first.contains("joint 3:"), "{first}");
    let snapshot = |joint: &str| {
        Reaped::spawn(backdrive(&[
            "monitor",
            "--instance",
            &inst,
            "--snapshot",
            "130x50",
            "--window-s",
            "0.5",
            "--joint",
            joint,
        ]))
        .wait(TIMEOUT)
    };
    let snap = snapshot("2");
    assert!(snap.status.success(), "{}", snap.stderr);
    for want in [
        "joint 0   ε 6.000 mrad",
        "joint 1   ε 3.000 mrad",
        "▶ joint 2   ε 10.000 mrad",
        "joint 2: Δθ [mrad] against ±ε = ±10.000 mrad",
    ] {
        assert!(
            snap.stdout.contains(want),
            "no `{want}` in\n{}",
            snap.stdout
        );
    }
    let bad = snapshot("3");
    assert_eq!(bad.status.code(), Some(1), "{}", bad.stdout);
    assert!(
        bad.stderr.contains("--joint 3: bench") && bad.stderr.contains("has 3 joint(s) (0 to 2)"),
        "{}",
        bad.stderr
    );
    assert!(terminate(mon).success());
    bench.stop();
}
