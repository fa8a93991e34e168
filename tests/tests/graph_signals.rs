//! A controller graph's signals are recorded on their own channel and exported, and per-task
//! live changes replay on their task.
//!
//! conv1_chained runs in lockstep, recorded, while `set --task law` (a different k_p) and
//! `switch --task observer` (an observer with another cut-off) change it: both change the
//! torque, so a replay that applied them to the whole controller (as recordings before named
//! tasks did) would not reproduce it. The recording replays bit-identically with its own
//! controllers; its exported d̂_L and ω_L* signals equal, cycle by cycle, the `d_hat` and
//! `omega_l_ref` diagnostics the plug-ins put in their commands (the trace); and the replay's
//! own recording has them too. A single controller's recording has no signals channel.

use backdrive_core::control::{ChangeOp, Request};
use backdrive_e2e::*;
use serde_json::json;
use std::path::Path;

fn observer_params(q_cutoff_hz: f64) -> serde_json::Value {
    json!({
        "observer": "two_inertia",
        "q_cutoff_hz": q_cutoff_hz,
        "nominal": {"j_m": 1.03e-3, "d_m": 8.00e-3, "j_l": 0.870e-3, "d_l": 1.71e-3},
    })
}

/// `export <rec> --csv <trace> --signals <signals>`, which must succeed.
fn export_both(rec: &Path, trace: &Path, signals: &Path) {
    let out = Reaped::spawn(backdrive(&[
        "export",
        rec.to_str().unwrap(),
        "--csv",
        trace.to_str().unwrap(),
        "--signals",
        signals.to_str().unwrap(),
    ]))
    .wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
}

fn info_json(rec: &Path) -> serde_json::Value {
    let out = Reaped::spawn(backdrive(&["info", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    serde_json::from_str(out.stdout.trim()).unwrap()
}

/// Runs conv1_chained recorded to `rec` with two per-task changes; returns their cycles.
fn record_with_task_changes(rec: &Path) -> (u64, u64) {
    let bench = Bench::start(
        "paper/conv1_chained.ron",
        &["--duration", "36000", "--record", rec.to_str().unwrap()],
    );
    let a = bench.change(Request::SetTask {
        task: "law".into(),
        params: json!({"k_p": 4.5}),
    });
    assert_eq!((a.op, a.plugin.as_str()), (ChangeOp::Set, "impedance_law"));
    let b = bench.change(Request::SwitchTask {
        task: "observer".into(),
        plugin: "dob".into(),
        params: observer_params(20.0),
    });
    assert_eq!((b.op, b.plugin.as_str()), (ChangeOp::Switch, "dob"));
    assert!(b.active_cycle > a.active_cycle, "{a:?} {b:?}");
    wait_for_cycle(&bench.instance, b.active_cycle + 500, TIMEOUT);
    let v = bench.stop();
    let s = &v["result"]["scheduler"];
    assert_eq!(
        (s["swaps"].as_u64(), s["param_changes"].as_u64()),
        (Some(1), Some(1)),
        "{s}"
    );
    assert_eq!(s["faults"], 0, "{s}");
    let allocs = s["rt_allocations"].as_u64().unwrap();
    assert!(
        allocs <= 16,
        "publishing the signals allocates: {allocs}: {s}"
    );
    (a.active_cycle, b.active_cycle)
}

#[test]
fn graph_signals_are_recorded_exported_and_per_task_changes_replay_on_their_task() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("chained.mcap");
    let (set_at, switch_at) = record_with_task_changes(&rec);

    // The events name the task; `info` lists the signals channel with names and units.
    let info = info_json(&rec);
    let cycles = info["channels"]["command"].as_u64().unwrap();
    assert_eq!(info["channels"]["signals"].as_u64(), Some(cycles), "{info}");
    assert_eq!(info["topics"]["/backdrive/signals"].as_u64(), Some(cycles));
    assert_eq!(
        info["signals"],
        json!([
            {"name": "d_hat_l", "unit": "N*m", "task": "observer"},
            {"name": "omega_l_ref", "unit": "rad/s", "task": "law"},
        ])
    );
    let text = Reaped::spawn(backdrive(&["info", rec.to_str().unwrap()])).wait(TIMEOUT);
    assert!(
        text.stdout
            .contains("signals    on /backdrive/signals: d_hat_l [N*m] (task observer)"),
        "{}",
        text.stdout
    );

    // Exported signals are what the plug-ins produced: the diagnostics of their commands.
    let (trace, signals) = (dir.path().join("t.csv"), dir.path().join("s.csv"));
    export_both(&rec, &trace, &signals);
    let (d_hat, omega_ref) = (column(&trace, "d_hat"), column(&trace, "omega_l_ref"));
    let (d_hat_l, omega_l_ref) = (column(&signals, "d_hat_l"), column(&signals, "omega_l_ref"));
    let cycle = column(&signals, "cycle");
    assert_eq!(d_hat_l.len() as u64, cycles);
    // The trace has a row per ground-truth message: the stop may leave one without command.
    let n = d_hat_l.len().min(d_hat.len());
    assert!(
        n as u64 + 1 >= cycles,
        "{n} trace rows with signals of {cycles} cycles"
    );
    for k in 0..n {
        assert_eq!(cycle[k], k as f64);
        assert_eq!(d_hat_l[k].to_bits(), d_hat[k].to_bits(), "d̂_L at cycle {k}");
        assert_eq!(
            omega_l_ref[k].to_bits(),
            omega_ref[k].to_bits(),
            "ω_L* at {k}"
        );
    }
    let moving = d_hat_l[switch_at as usize..].iter().any(|v| *v != 0.0);
    assert!(
        moving,
        "d̂_L is all zero after the swap: nothing was checked"
    );
    // The ROS 2 ecosystem's readers decode the channel, with its layout, to the same values.
    let out = venv::run_script("check_recording.py", &[&rec, &trace]);
    assert!(out.status.success(), "{}\n{}", out.stdout, out.stderr);
    let py: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(
        py["counts"]["/backdrive/signals"].as_u64(),
        Some(cycles),
        "{py}"
    );
    assert_eq!(py["signals"], info["signals"], "{py}");

    // The replay applies each change to its task: every command bit for bit.
    let again = dir.path().join("replayed.mcap");
    let out = Reaped::spawn(backdrive(&[
        "replay",
        rec.to_str().unwrap(),
        "--json",
        "--out",
        again.to_str().unwrap(),
    ]))
    .wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(v["replayed_changes"], 2, "{v}");
    assert_eq!(v["identical"], true, "{v}");
    assert_eq!(v["bit_identical"], true, "{v}");
    let compared = v["cycles"].as_u64().unwrap();
    assert!(compared > switch_at + 400, "{v}");
    // Its own recording (of a replay driver: no ground truth, so no trace) has the signals
    // channel too, and both changes.
    let info = info_json(&again);
    assert_eq!(
        info["channels"]["signals"].as_u64(),
        Some(compared),
        "{info}"
    );
    assert_eq!(
        info["events"].as_u64(),
        Some(2),
        "set at {set_at}, switch at {switch_at}"
    );
}

#[test]
fn a_single_controller_records_no_signals_and_export_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("single.mcap");
    run_json(
        "paper/conv1.ron",
        &["--duration", "0.02", "--record", rec.to_str().unwrap()],
    );
    let info = info_json(&rec);
    assert!(info["channels"].get("signals").is_none(), "{info}");
    assert_eq!(info["signals"], json!([]));
    let out = Reaped::spawn(backdrive(&[
        "export",
        rec.to_str().unwrap(),
        "--csv",
        dir.path().join("t.csv").to_str().unwrap(),
        "--signals",
        dir.path().join("s.csv").to_str().unwrap(),
    ]))
    .wait(TIMEOUT);
    assert!(!out.status.success());
    assert!(
        out.stderr.contains("no `/backdrive/signals` channel"),
        "{}",
        out.stderr
    );
}
