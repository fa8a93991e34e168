//! Two benches never cross-talk: a second bench (or a second scheduler or driver process) on
//! an instance in use is refused at once, naming the instance and the running process, and the
//! running bench's result is unchanged.

use backdrive_e2e::*;
use std::path::Path;
use std::process::Command;

/// Every way of joining `instance` a second time is refused with a message naming it.
fn assert_second_comers_refused(instance: &str, dir: &Path, extra: &[&str]) {
    let cfg = config("paper/proposed.ron");
    let rec = dir.join("second.mcap");
    let mut args = vec![
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        instance,
        "--record",
        rec.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "second bench: {}", out.stderr);
    let want = format!(
        "instance `{instance}` is in use: its bench is already running as `backdrive` (pid "
    );
    assert!(out.stderr.contains(&want), "{}", out.stderr);
    assert!(!rec.exists(), "the refused bench started its recorder");
    for (bin, role) in [
        ("backdrive-scheduler", "scheduler"),
        ("backdrive-plant-sim", "driver"),
    ] {
        let mut c = Command::new(bin_dir().join(bin));
        c.args(["--config", cfg.to_str().unwrap(), "--instance", instance]);
        let out = Reaped::spawn(c).wait(TIMEOUT);
        assert!(!out.status.success(), "{bin} joined a running bench");
        let want = format!("instance `{instance}` is in use: its {role} is already running as `");
        assert!(out.stderr.contains(&want), "{bin}: {}", out.stderr);
        assert!(out.stderr.contains("(pid "), "{bin}: {}", out.stderr);
    }
}

#[test]
fn same_instance_twice_in_lockstep_is_refused_and_the_first_trace_is_unchanged() {
    let dir = scratch("dup-lockstep");
    let (t1, t2) = (dir.join("first.csv"), dir.join("reference.csv"));
    // Runs until stopped: a lockstep run of any fixed length may end before the others have
    // been refused (20 s of simulated time is over in about a second).
    let bench = Bench::start(
        "paper/proposed.ron",
        &["--duration", "36000", "--trace", t1.to_str().unwrap()],
    );
    assert_second_comers_refused(&bench.instance, &dir, &["--duration", "1"]);
    let st = bench.status();
    assert!(st.cycle > 0, "the first run is not running: {st:?}");
    let cycles = bench.stop()["result"]["plant"]["cycles"].as_u64().unwrap();
    let first = std::fs::read_to_string(&t1).unwrap();
    let first: Vec<&str> = first.lines().collect();
    // A header, then one row per cycle.
    assert_eq!(
        first.len() as u64,
        cycles + 1,
        "trace lines vs the plant's cycles"
    );
    // Lockstep is deterministic: the same run alone gives the same trace, bit for bit.
    let duration = format!("{}", cycles as f64 / 1e4);
    let expected = traced_run("paper/proposed.ron", &duration, &t2);
    assert_eq!(expected.len(), first.len(), "reference rows");
    // The stopped run's last row has no command yet (`torque_ref` NaN): every other row must
    // be the reference's.
    let complete = first.len() - 1;
    for (k, (a, b)) in first.iter().zip(&expected).enumerate().take(complete) {
        assert_eq!(
            a, b,
            "row {k} of the first run's trace differs from the reference"
        );
    }
}

#[test]
fn same_instance_twice_in_real_time_is_refused_and_the_first_run_is_undisturbed() {
    let dir = scratch("dup-realtime");
    // Runs until stopped: a run of a fixed length may end while the second comers start on a
    // loaded machine.
    let bench = Bench::start(
        "paper/proposed.ron",
        &realtime_1khz(&["--duration", "36000"]),
    );
    let own = bench.instance.clone();
    let second = realtime_1khz(&["--duration", "2"]);
    assert_second_comers_refused(&own, &dir, &second);
    // Still running after every refusal; then at least the 6 s the run had before, so the
    // missed commands below are counted over as many cycles.
    let st = bench.status();
    assert!(st.cycle > 0, "the first run is not running: {st:?}");
    wait_for_cycle(&own, st.cycle.max(6000), TIMEOUT);
    let r = bench.stop();
    let (s, p) = (&r["result"]["scheduler"], &r["result"]["plant"]);
    assert_eq!(s["interrupted"], true, "stopped by SIGTERM: {s}");
    // Every cycle the loop went through is answered or counted as skipped.
    let ran = s["cycles"].as_u64().unwrap() + s["stale_samples"].as_u64().unwrap();
    assert!(
        ran >= st.cycle.max(6000),
        "the summary's cycles end before those the test saw ({st:?}): {s}"
    );
    let cycles = p["cycles"].as_u64().unwrap();
    assert!(cycles > 0, "{p}");
    // A second driver or scheduler on the services made the plant miss most commands (4 982
    // of 5 000); a loaded machine misses some (a quarter of a noisy 5 s round, BENCHMARKS), so
    // the bound is half. (Whether the torsion stays in the backlash is
    // not asserted: in real time a long host stall legitimately zeroes the torque and lets the
    // load hit the motor, which says nothing about cross-talk.)
    let missed = p["commands_missed"].as_u64().unwrap();
    assert!(missed < cycles / 2, "{missed} of {cycles} missed: {p}");
    // Every incident the plant reports is its own: no second comer's process reached it.
    let incidents = p["incidents"]
        .as_array()
        .unwrap_or_else(|| panic!("no incidents list in the plant's summary: {p}"));
    for i in incidents {
        let who = i["process"].as_str().unwrap_or("");
        assert!(who.ends_with(&own), "an incident from another process: {i}");
    }
}
