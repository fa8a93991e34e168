//! Chained controllers end to end: the paper's conventional method 1 split into an observer
//! task and an impedance-law task gives the same lockstep trace as the single plug-in, bit for
//! bit, diagnostic columns included; a graph whose connections do not fit the plug-ins' ports
//! is refused naming the task.

use backdrive_e2e::*;
use sha2::{Digest, Sha256};

fn sha(path: &std::path::Path) -> String {
    Sha256::digest(std::fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `run <config> --out <dir>` (the trace with the d_hat and omega_l_ref columns); the trace.
fn out_trace(config_rel: &str, dir: &std::path::Path) -> std::path::PathBuf {
    let cfg = config(config_rel);
    let inst = instance("graph");
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        &inst,
        "--out",
        dir.to_str().unwrap(),
    ];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(
        out.status.success(),
        "{config_rel}: {}\n{}",
        out.status,
        out.stderr
    );
    let stem = std::path::Path::new(config_rel).file_stem().unwrap();
    dir.join(stem).with_extension("csv")
}

#[test]
fn conv1_split_into_observer_and_law_is_bit_identical_to_conv1() {
    let dir = tempfile::tempdir().unwrap();
    let single = out_trace("paper/conv1.ron", &dir.path().join("single"));
    let chained = out_trace("paper/conv1_chained.ron", &dir.path().join("chained"));
    let header = std::fs::read_to_string(&chained).unwrap();
    let header = header.lines().next().unwrap();
    assert!(header.ends_with(",d_hat,omega_l_ref"), "{header}");
    // The observer's estimate really is in the chained trace (not NaN, not all zero).
    let d_hat = column(&chained, "d_hat");
    assert!(d_hat.iter().all(|v| v.is_finite()));
    assert!(d_hat.iter().any(|v| v.abs() > 1e-3), "d_hat stays at zero");
    assert_eq!(sha(&single), sha(&chained));
}

/// Runs `text` as a config and returns the failed run's stderr.
fn refused(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.ron");
    std::fs::write(&cfg, text).unwrap();
    let inst = instance("graphbad");
    let out = Reaped::spawn(backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--instance",
        &inst,
    ]))
    .wait(TIMEOUT);
    assert!(!out.status.success(), "{}", out.stdout);
    out.stderr
}

const HEAD: &str = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.01, plant: (), ";

#[test]
fn connections_that_do_not_fit_the_declared_ports_are_refused_naming_tasks() {
    let units = format!(
        r#"{HEAD} graph: (tasks: [
        (name: "obs", plugin: "dob", params: (q_cutoff_hz: 30.0),
         inputs: {{"torque": "last_torque"}}, outputs: {{"d_hat": "dh"}}),
        (name: "law", plugin: "impedance_law", params: (k_p: 3.0),
         inputs: {{"d_hat": "dh"}}, outputs: {{"omega_l_ref": "w"}}),
        (name: "law2", plugin: "impedance_law", params: (k_p: 3.0), inputs: {{"d_hat": "w"}}),
    ], torque: "law"))"#
    );
    let e = refused(&units);
    assert!(
        e.contains("signal `w`: task `law` writes rad/s (per-joint) but task `law2` input `d_hat` reads N*m (per-joint)"),
        "{e}"
    );
    // A plug-in with inputs as the single controller: its input is not connected.
    let e = refused(&format!(
        r#"{HEAD} controller: (plugin: "impedance_law", params: (k_p: 3.0)))"#
    ));
    assert!(
        e.contains("task `controller` (impedance_law) input `d_hat` is not connected"),
        "{e}"
    );
    let e = refused(&format!(
        r#"{HEAD} graph: (tasks: [(name: "obs", plugin: "dob", params: (q_cutoff_hz: 30.0),
         inputs: {{"torque": "last_torque", "speed": "last_torque"}})], torque: "obs"))"#
    ));
    assert!(
        e.contains("task `obs` (dob) has no input port `speed`; it declares `torque`"),
        "{e}"
    );
}

#[test]
fn the_cascade_holds_the_slow_outer_loops_reference_between_its_runs() {
    let dir = tempfile::tempdir().unwrap();
    let trace = out_trace("examples/cascade.ron", dir.path());
    // ω_L* comes from the 1 kHz outer loop (every 10th base cycle, phase 0) and is held by the
    // 10 kHz velocity loop in between; d̂_L comes from the 10 kHz observer.
    let w = column(&trace, "omega_l_ref");
    let d = column(&trace, "d_hat");
    let (mut held, mut moved_on_phase, mut d_moved_off_phase) = (0, 0, 0);
    for k in 1..w.len() {
        if k % 10 != 0 {
            assert_eq!(
                w[k],
                w[k - 1],
                "ω_L* changed at cycle {k}, off the outer loop's phase"
            );
            held += 1;
            if d[k] != d[k - 1] {
                d_moved_off_phase += 1;
            }
        } else if w[k] != w[k - 1] {
            moved_on_phase += 1;
        }
    }
    assert!(
        held > 4000 && moved_on_phase > 400,
        "{held} held, {moved_on_phase} moved"
    );
    assert!(
        d_moved_off_phase > 3000,
        "the observer runs every cycle: {d_moved_off_phase}"
    );
}
