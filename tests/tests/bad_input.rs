//! Bad input through the real `backdrive` binary: physical values the simulation cannot
//! resolve, durations that do not fit, NaN and inf in files and in `--set`, schedule entries
//! past the run. Each is a clear error naming the field and the value, with a non-zero exit;
//! a long run streams its trace, so nothing simulated before an interruption is lost.

use backdrive_e2e::*;
use std::time::{Duration, Instant};

/// `backdrive run <config> <args>`: must fail; returns stderr.
fn refused(config_path: &str, args: &[&str]) -> String {
    let inst = instance("bad");
    let mut all = vec!["run", config_path, "--instance", &inst];
    all.extend_from_slice(args);
    let out = Reaped::spawn(backdrive(&all)).wait(TIMEOUT);
    assert!(
        !out.status.success(),
        "{args:?} was accepted: {}",
        out.stdout
    );
    assert_eq!(out.status.code(), Some(1), "{args:?}: {}", out.stderr);
    assert!(out.stderr.contains("error:"), "{}", out.stderr);
    out.stderr
}

fn proposed() -> String {
    config("paper/proposed.ron").to_str().unwrap().to_string()
}

fn has_all(text: &str, parts: &[&str]) {
    for p in parts {
        assert!(text.contains(p), "`{p}` missing from: {text}");
    }
}

#[test]
fn a_tiny_inertia_is_refused_with_the_stiffness_rule() {
    let e = refused(&proposed(), &["--set", "plant.j_m=1e-300"]);
    has_all(&e, &["plant.j_m", "J_M = 1e-300", "stiffest mode", "h·λ"]);
}

#[test]
fn a_huge_stiffness_is_refused_with_the_stiffness_rule() {
    let none = config("paper/none.ron").to_str().unwrap().to_string();
    let e = refused(&none, &["--set", "plant.k=1e30"]);
    has_all(&e, &["plant.k", "K = 1e30", "shaft resonance"]);
}

#[test]
fn a_disturbance_beyond_any_bench_is_refused() {
    let e = refused(&proposed(), &["--set", "disturbance.constant=1e308"]);
    has_all(&e, &["disturbance.constant", "1e308", "1e6 Nm"]);
}

#[test]
fn a_substep_that_would_stall_the_run_is_refused() {
    let e = refused(&proposed(), &["--set", "plant.max_substep_s=1e-300"]);
    has_all(&e, &["plant.max_substep_s", "1e-300", "at most 10000"]);
}

#[test]
fn a_duration_beyond_the_cycle_limit_is_refused() {
    let e = refused(&proposed(), &["--duration", "1e300"]);
    has_all(&e, &["duration_s", "1e300", "at most 1000000000"]);
}

#[test]
fn nan_and_inf_in_a_file_are_named_with_their_position() {
    let dir = scratch("nan");
    let text = std::fs::read_to_string(proposed()).unwrap();
    for (from, to, field, token) in [
        ("k_p: 31.2", "k_p: NaN", "k_p", "NaN"),
        ("j_m: 1.03e-3", "j_m: inf", "j_m", "inf"),
        ("amplitude: 0.02", "amplitude: -inf", "amplitude", "-inf"),
    ] {
        assert!(text.contains(from), "proposed.ron has no `{from}`");
        let p = dir.join(format!("{field}.ron"));
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
        let e = refused(p.to_str().unwrap(), &[]);
        let file = format!("{field}.ron:");
        let named = format!("`{token}` is not a finite number");
        has_all(&e, &[file.as_str(), field, named.as_str()]);
    }
}

#[test]
fn nan_and_inf_in_set_are_named() {
    for (spec, token) in [
        ("controller.params.k_p=NaN", "NaN"),
        ("plant.k=inf", "inf"),
        ("disturbance.constant=-inf", "-inf"),
    ] {
        let e = refused(&proposed(), &["--set", spec]);
        let named = format!("`{token}` is not a finite number");
        has_all(&e, &[spec, named.as_str()]);
    }
}

#[test]
fn a_schedule_entry_past_the_run_is_refused_naming_the_entry() {
    let e = refused(
        &proposed(),
        &[
            "--set",
            "schedule=[(cycle: 10, change: Set((k_p: 30.0))), (cycle: 6000, change: Set((k_p: 3.0)))]",
        ],
    );
    has_all(&e, &["schedule[1].cycle", "6000", "last cycle is 4999"]);
    // The same entry fits a longer run.
    let v = run_json(
        "paper/proposed.ron",
        &[
            "--duration",
            "0.7",
            "--set",
            "schedule=[(cycle: 6000, change: Set((k_p: 30.0)))]",
        ],
    );
    assert_eq!(v["result"]["plant"]["cycles"], 7000);
}

/// Ten hours of lockstep used to abort at start (the plant reserved a trace row per cycle).
/// Now it runs, streaming its trace; interrupted, every simulated cycle is in the trace and in
/// the summary.
#[test]
fn a_ten_hour_run_starts_and_keeps_every_simulated_row() {
    let dir = scratch("long");
    let trace = dir.join("t.csv");
    let inst = instance("long");
    let child = Reaped::spawn(backdrive(&[
        "run",
        &proposed(),
        "--duration",
        "36000",
        "--json",
        "--trace",
        trace.to_str().unwrap(),
        "--instance",
        &inst,
    ]));
    let t = Instant::now();
    // Streamed: the file grows while the run goes on (the old plant wrote it only at the end).
    while std::fs::metadata(&trace).map_or(0, |m| m.len()) < 200_000 {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the trace never grew"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.signal(libc::SIGTERM);
    let out = child.wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(130), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}\n{}", out.stdout, out.stderr));
    let plant = &v["result"]["plant"];
    assert_eq!(plant["interrupted"], true, "{plant}");
    let cycles = plant["cycles"].as_u64().unwrap();
    let rows = column(&trace, "t");
    assert_eq!(rows.len() as u64, cycles, "trace rows vs summary cycles");
    assert!(cycles > 1000, "{cycles}");
    // One row per cycle, in order, none missing: t_k = k·T (written exactly).
    for (k, t) in rows.iter().enumerate() {
        assert_eq!(*t, k as f64 * (1.0 / 10000.0), "row {k}");
    }
}
