//! Two benches never cross-talk: a second bench (or a second scheduler or driver process) on
//! an instance in use is refused at once, naming the instance and the running process, and the
//! running bench's result is unchanged.

use backdrive_e2e::*;
use sha2::{Digest, Sha256};
use std::path::Path;
use std::process::Command;

fn sha256(p: &Path) -> Vec<u8> {
    Sha256::digest(std::fs::read(p).unwrap()).to_vec()
}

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

/// Refuses every second comer while `bench` (of `cycles` cycles) still runs, then waits for
/// it to finish successfully.
fn refuse_second_comers_then_finish(
    bench: &mut Bench,
    cycles: u64,
    dir: &Path,
    extra: &[&str],
) -> Output {
    assert_second_comers_refused(&bench.instance, dir, extra);
    let st = bench.status();
    assert!(
        st.cycle < cycles,
        "the first run ended before the test: {st:?}"
    );
    let out = bench.child.take().unwrap().wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    out
}

#[test]
fn same_instance_twice_in_lockstep_is_refused_and_the_first_trace_is_unchanged() {
    let dir = scratch("dup-lockstep");
    let (t1, t2) = (dir.join("first.csv"), dir.join("reference.csv"));
    // Long enough (200 000 cycles) to still be running while the others are refused.
    let run = ["--duration", "20", "--trace"];
    let mut first_args = run.to_vec();
    first_args.push(t1.to_str().unwrap());
    let mut bench = Bench::start("paper/proposed.ron", &first_args);
    refuse_second_comers_then_finish(&mut bench, 200_000, &dir, &["--duration", "1"]);
    // Lockstep is deterministic: the same run alone gives the same trace, bit for bit.
    let cfg = config("paper/proposed.ron");
    let inst = instance("dup-reference");
    let mut args = vec!["run", cfg.to_str().unwrap(), "--instance", &inst];
    args.extend_from_slice(&run);
    args.push(t2.to_str().unwrap());
    let reference = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(reference.status.success(), "{}", reference.stderr);
    assert_eq!(sha256(&t1), sha256(&t2));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn same_instance_twice_in_real_time_is_refused_and_the_first_run_is_undisturbed() {
    let dir = scratch("dup-realtime");
    let mut bench = Bench::start("paper/proposed.ron", &realtime_1khz(&["--duration", "6"]));
    let own = bench.instance.clone();
    let second = realtime_1khz(&["--duration", "2"]);
    let out = refuse_second_comers_then_finish(&mut bench, 6000, &dir, &second);
    let r: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    let (s, p) = (&r["result"]["scheduler"], &r["result"]["plant"]);
    assert_eq!(s["interrupted"], false, "{s}");
    assert_eq!(p["cycles"], 6000, "{p}");
    // A second driver or scheduler on the services made the plant miss most commands (4 982
    // of 5 000); a loaded machine misses a few. (Whether the torsion stays in the backlash is
    // not asserted: in real time a long host stall legitimately zeroes the torque and lets the
    // load hit the motor, which says nothing about cross-talk.)
    assert!(p["commands_missed"].as_u64().unwrap() < 600, "{p}");
    // Every incident the plant reports is its own: no second comer's process reached it.
    for i in p["incidents"].as_array().into_iter().flatten() {
        let who = i["process"].as_str().unwrap_or("");
        assert!(who.ends_with(&own), "an incident from another process: {i}");
    }
    std::fs::remove_dir_all(dir).ok();
}
