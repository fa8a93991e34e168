//! `backdrive bench --quick` writes a well-formed `bench.json` (every figure with its fields,
//! every `ratio…` finite and positive) and `bench.md`, started from a folder that is not the
//! repository. No time is asserted: a benchmark is not a test.

use backdrive_e2e::*;
use serde_json::Value;

/// Every `ratio…` field anywhere below `v`, with its path.
fn ratios(v: &Value, path: &str, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = format!("{path}.{k}");
                if k.starts_with("ratio") {
                    out.push((p.clone(), x.clone()));
                }
                ratios(x, &p, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                ratios(x, &format!("{path}[{i}]"), out);
            }
        }
        _ => {}
    }
}

fn has(v: &Value, fields: &[&str], what: &str) {
    for f in fields {
        assert!(v.get(f).is_some(), "{what} has no `{f}`: {v}");
    }
}

fn dist(v: &Value, what: &str) {
    has(v, &["p50", "p99", "p999", "max"], what);
    for q in ["p50", "p99", "p999", "max"] {
        let x = v[q].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x >= 0.0, "{what}.{q} = {x}");
    }
    assert!(
        v["p50"].as_f64() <= v["max"].as_f64(),
        "{what}: p50 above max: {v}"
    );
}

#[test]
fn quick_bench_writes_every_figure() {
    let out = tempfile::tempdir().expect("tempdir");
    let cwd = tempfile::tempdir().expect("tempdir");
    let mut cmd = backdrive(&["bench", "--quick", "--out", out.path().to_str().unwrap()]);
    cmd.current_dir(cwd.path());
    let o = Reaped::spawn(cmd).wait(TIMEOUT);
    assert!(
        o.status.success(),
        "bench failed: {}\n{}",
        o.stderr,
        o.stdout
    );
    let text = std::fs::read_to_string(out.path().join("bench.json")).expect("bench.json");
    let b: Value = serde_json::from_str(&text).expect("bench.json is JSON");
    assert_eq!(b["quick"], true);

    let lt = &b["loop_vs_transport"]["rows"];
    let waits: Vec<&str> = lt
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["wait"].as_str().unwrap())
        .collect();
    assert_eq!(waits, ["spin", "spin-then-wait 20us", "event"]);
    // Interleaved runs pool every round trip and every cycle: `slices` runs of each side
    // of n cycles (a tenth with event wake-ups), n - 1 round trips timed in each.
    let f = &b["loop_vs_transport"];
    let (cycles, slices) = (f["cycles"].as_u64().unwrap(), f["slices"].as_u64().unwrap());
    assert!(
        slices >= 2,
        "loop_vs_transport: {slices} slices, not interleaved"
    );
    for r in lt.as_array().unwrap() {
        dist(&r["raw_us"], "raw_us");
        dist(&r["loop_us"], "loop_us");
        has(
            r,
            &["ratio_p50", "ratio_p99", "goal"],
            "loop_vs_transport row",
        );
        let per_side = if r["wait"] == "event" {
            cycles / 10
        } else {
            cycles
        };
        let n = per_side / slices;
        dist(&r["raw_loop_qos_us"], "raw_loop_qos_us");
        has(
            r,
            &["ratio_p50_qos", "ratio_p50_same_qos"],
            "loop_vs_transport row",
        );
        for side in ["raw_us", "raw_loop_qos_us"] {
            assert_eq!(
                r[side]["count"],
                slices * (n - 1),
                "{side} of {}",
                r["wait"]
            );
        }
        // The loop's first interval (the set-up after the handshake) is not a round trip.
        assert_eq!(
            r["loop_us"]["count"],
            slices * (n - 2),
            "loop of {}",
            r["wait"]
        );
    }
    let rt = &b["realtime"];
    has(
        rt,
        &[
            "rows",
            "proposed_under_hog",
            "goal_idle_ratio_p99",
            "goal_hog_missed_pct",
        ],
        "realtime",
    );
    let rows = rt["rows"].as_array().unwrap();
    for load in ["idle", "hog"] {
        for rate in [1000.0, 10000.0] {
            assert!(
                rows.iter()
                    .any(|r| r["load"] == load && r["rate_hz"].as_f64() == Some(rate)),
                "no {load} row at {rate} Hz"
            );
        }
    }
    // Whether this machine grants the idle-poll request, tried here apart from the bench.
    let grants_idle_poll = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    for r in rows {
        // The bare baseline polls idle CPUs in the RT rows exactly when the machine lets it,
        // as the loop's processes do, and never in the others.
        let rt_row = r["rt_options"].as_bool().expect("realtime row: rt_options");
        assert_eq!(
            r["bare_idle_poll"].as_bool(),
            Some(rt_row && grants_idle_poll),
            "{r}"
        );
        dist(&r["bare_lateness_us"], "bare_lateness_us");
        dist(&r["loop_lateness_us"], "loop_lateness_us");
        dist(&r["driver_tick_lateness_us"], "driver_tick_lateness_us");
        // The driver ticks every period; the scheduler runs a cycle for each sample it does not
        // skip as stale, so never more cycles than ticks.
        let ticks = r["driver_tick_lateness_us"]["count"].as_u64().unwrap();
        assert!(ticks >= r["cycles"].as_u64().unwrap(), "{r}");
        has(
            r,
            &[
                "loop_missed",
                "bare_missed",
                "bare_missed_pct",
                "ratio_p99",
                "ratio_p99_loop_to_driver",
                "excess_p99_us",
            ],
            "realtime row",
        );
        // The excess is the two p99s' difference as the row reports them.
        let p99 = |k: &str| r[k]["p99"].as_f64().unwrap_or_else(|| panic!("{k}.p99"));
        let excess = r["excess_p99_us"].as_f64().expect("excess_p99_us");
        let want = p99("loop_lateness_us") - p99("bare_lateness_us");
        assert!((excess - want).abs() <= 1e-9 * want.abs().max(1.0), "{r}");
        // Each side ran in alternating slices; their misses add up to the row's.
        let slices = r["slices"].as_u64().expect("realtime row: slices");
        assert!(
            slices >= 2,
            "realtime row: {slices} slices, not interleaved"
        );
        for side in ["bare", "loop"] {
            let per: Vec<u64> = r[format!("{side}_missed_per_slice")]
                .as_array()
                .unwrap_or_else(|| panic!("realtime row: {side}_missed_per_slice"))
                .iter()
                .map(|m| m.as_u64().unwrap())
                .collect();
            assert_eq!(per.len() as u64, slices, "{side} slices");
            assert_eq!(
                Some(per.iter().sum::<u64>()),
                r[format!("{side}_missed")].as_u64(),
                "{side}_missed is not the sum of its slices"
            );
        }
    }
    let p = &rt["proposed_under_hog"];
    has(
        p,
        &["within_backlash", "max_abs_dtheta_mrad", "missed_pct"],
        "proposed",
    );
    // The plant ticks on the wall clock for the whole run (2 s at 1 kHz in --quick), whatever
    // the loop missed; the scheduler's lateness has one value per cycle it ran.
    assert_eq!(p["plant_tick_lateness_us"]["count"], 2000, "{p}");
    assert_eq!(p["loop_lateness_us"]["count"], p["cycles"], "{p}");

    let plugins: Vec<&str> = b["plugin_overhead_ns"]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["plugin"].as_str().unwrap())
        .collect();
    assert_eq!(
        plugins,
        [
            "none",
            "pd_torsional",
            "impedance_dob",
            "impedance_force",
            "damper"
        ]
    );
    for r in b["plugin_overhead_ns"]["rows"].as_array().unwrap() {
        dist(&r["abi_ns"], "abi_ns");
        dist(&r["static_ns"], "static_ns");
        has(r, &["overhead_ns", "ratio_p50", "goal"], "plugin row");
    }
    let plant = b["plant_ns_per_period"]["rows"].as_array().unwrap();
    assert_eq!(plant.len(), 2);
    for r in plant {
        dist(&r["ns"], "plant ns");
    }
    let sc = &b["scenario"];
    dist(&sc["wall_ms"], "wall_ms");
    assert_eq!(sc["cycles"], 5000);
    has(sc, &["ratio_real_time", "goal"], "scenario");
    let sw = &b["swap"];
    dist(&sw["change_compute_us"], "change_compute_us");
    dist(&sw["compute_us"], "compute_us");
    assert_eq!(sw["swaps"], 100, "every swap applied: {sw}");
    assert_eq!(sw["sets"], 100, "every set applied: {sw}");
    assert_eq!(sw["refused"], 0);
    has(
        sw,
        &["missed_deadlines", "ratio_max", "goal_missed", "goal_ratio"],
        "swap",
    );
    for a in [&sw["attribution"], &sw["attribution_without_rt"]] {
        // Every swap's change window and quiet window counted some cycles.
        assert!(a["change_window_cycles"].as_u64() > Some(0), "{a}");
        assert!(a["quiet_window_cycles"].as_u64() > Some(0), "{a}");
    }
    has(
        &b["machine"],
        &[
            "cpu_model",
            "cores",
            "kernel",
            "preempt_rt",
            "preemption",
            "cpuidle_driver",
            "guest_halt_poll_ns",
            "sched_fifo_available",
            "mlockall_available",
            "rt_used",
        ],
        "machine",
    );
    assert!(b["machine"]["cores"].as_u64().unwrap() >= 1);

    let mut found = Vec::new();
    ratios(&b, "", &mut found);
    assert!(found.len() >= 20, "too few ratio fields: {found:?}");
    for (path, v) in &found {
        let x = v
            .as_f64()
            .unwrap_or_else(|| panic!("{path} is not a number: {v}"));
        assert!(x.is_finite() && x > 0.0, "{path} = {x}");
    }

    let md = std::fs::read_to_string(out.path().join("bench.md")).expect("bench.md");
    for h in [
        "loop_vs_transport",
        "realtime",
        "plugin_overhead_ns",
        "plant_ns_per_period",
        "scenario",
        "swap",
        "machine",
    ] {
        assert!(md.contains(h), "bench.md has no section {h}");
    }
    assert!(
        o.stdout.contains("plugin_overhead_ns"),
        "the table is printed"
    );
}
