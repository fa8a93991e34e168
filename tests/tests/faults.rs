//! Controller faults through real processes and the `test_panic` plug-in: every fault type,
//! with and without a fallback, twice in a row; the same cycle gets a safe output (read back
//! from the plant's trace), every fault is an incident in `--json`, and a run that ends with
//! no controller exits 4.

use backdrive_e2e::*;
use serde_json::{Value, json};

/// The plug-in's torque before and after its faults, and the fallback's (`test_const_a`).
const OWN: f64 = 0.002;
const FALLBACK: f64 = 0.001;

/// A fault of `test_panic` at cycles 100.. (`count` of them) and the `--set`s it needs.
fn faulty(fault: &str, count: u32) -> Vec<String> {
    // A slow step sleeps 500 ms against a 150 ms budget: on a loaded machine an ordinary
    // step preempted for a scheduler time slice (ms) or a host stall (tens of ms) must not
    // count as slow too (a 1 ms budget did, once, in a fresh clone's test run).
    let slow = if fault == "slow" {
        ", slow_us: 500000"
    } else {
        ""
    };
    let mut sets = vec![
        "controller.plugin=test_panic".to_string(),
        format!(
            "controller.params=(panic_at: 100, torque: {OWN}, fault: \"{fault}\", count: {count}{slow})"
        ),
    ];
    match fault {
        "huge" => sets.push("faults.torque_limit=1.0".into()),
        "slow" => sets.push("faults.step_budget_us=150000".into()),
        _ => {}
    }
    sets
}

/// Runs `paper/none.ron` (lockstep, 5000 cycles) with `sets`; returns the exit code, the JSON
/// and the commanded torque of every cycle.
fn run(sets: &[String]) -> (Option<i32>, Value, Vec<f64>) {
    let dir = scratch("fault");
    let trace = dir.join("t.csv");
    let cfg = config("paper/none.ron");
    let inst = instance("fault");
    let mut args = vec![
        "run",
        cfg.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    let v: Value = serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("{sets:?}: bad JSON ({e}): {}\n{}", out.stdout, out.stderr));
    let torque = column(&trace, "torque_ref");
    (out.status.code(), v, torque)
}

/// `(cycle, kind)` of each incident.
fn incidents(v: &Value) -> Vec<(u64, String)> {
    v.as_array()
        .unwrap_or_else(|| panic!("no incidents list: {v}"))
        .iter()
        .map(|i| {
            (
                i["cycle"].as_u64().unwrap(),
                i["kind"].as_str().unwrap().into(),
            )
        })
        .collect()
}

fn at(cycles: &[(u64, &str)]) -> Vec<(u64, String)> {
    cycles.iter().map(|(c, k)| (*c, k.to_string())).collect()
}

#[test]
fn each_host_detected_fault_without_a_fallback_gets_zero_torque_in_its_own_cycles() {
    for fault in ["nan", "inf", "huge", "slow"] {
        // Twice in a row: cycles 100 and 101; the controller stays (2 < retire_after 3).
        let (code, v, u) = run(&faulty(fault, 2));
        let s = &v["result"]["scheduler"];
        assert_eq!(code, Some(0), "{fault}: {s}");
        assert_eq!(s["cycles"], 5000, "{fault}");
        assert!(u[..100].iter().all(|&x| x == OWN), "{fault}");
        assert_eq!(
            (u[100], u[101]),
            (0.0, 0.0),
            "{fault}: safe in the same cycles"
        );
        assert!(
            u[102..].iter().all(|&x| x == OWN),
            "{fault}: the controller goes on"
        );
        assert_eq!(s["faults"], 2, "{fault}: faults, not cycles");
        assert_eq!(s["final_controller"], "test_panic", "{fault}");
        let expect = at(&[(100, "controller_fault"), (101, "controller_fault")]);
        assert_eq!(incidents(&s["incidents"]), expect, "{fault}");
        assert_eq!(incidents(&v["incidents"]), expect, "{fault}: top level");
        let detail = v["incidents"][0]["detail"].as_str().unwrap();
        assert!(detail.contains("'test_panic'"), "{fault}: {detail}");
    }
}

#[test]
fn a_panic_or_an_error_retires_the_controller_and_the_run_exits_4() {
    for (fault, says) in [
        ("panic", "deliberate panic at cycle 100"),
        ("error", "deliberate error at cycle 100"),
    ] {
        let (code, v, u) = run(&faulty(fault, 1));
        let s = &v["result"]["scheduler"];
        assert_eq!(code, Some(4), "{fault}: ended faulted");
        assert!(u[..100].iter().all(|&x| x == OWN), "{fault}");
        assert!(u[100..].iter().all(|&x| x == 0.0), "{fault}");
        assert_eq!(s["faults"], 1, "{fault}");
        assert_eq!(s["final_faulted"], true);
        assert_eq!(s["final_controller"], "none (zero torque after fault)");
        assert_eq!(incidents(&v["incidents"]), at(&[(100, "controller_fault")]));
        let detail = v["incidents"][0]["detail"].as_str().unwrap();
        assert!(
            detail.contains(says) && detail.contains("retired"),
            "{detail}"
        );
    }
}

#[test]
fn the_text_summary_names_the_active_controller_and_lists_the_incidents() {
    let cfg = config("paper/none.ron");
    let inst = instance("text");
    let mut args = vec!["run", cfg.to_str().unwrap(), "--instance", &inst];
    let sets = faulty("panic", 1);
    for s in &sets {
        args.extend(["--set", s]);
    }
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(4), "{}", out.stderr);
    assert!(
        out.stdout
            .contains("active at end  none (zero torque after fault) (ENDED FAULTED)"),
        "{}",
        out.stdout
    );
    assert!(
        out.stdout.contains("incidents      1")
            && out.stdout.contains("cycle 100")
            && out.stdout.contains("controller_fault"),
        "{}",
        out.stdout
    );
}

#[test]
fn repeated_faults_retire_the_controller() {
    // Three NaN outputs within the default window of 1000 cycles.
    let (code, v, u) = run(&faulty("nan", 3));
    let s = &v["result"]["scheduler"];
    assert_eq!(code, Some(4), "{s}");
    assert!(u[100..].iter().all(|&x| x == 0.0));
    assert_eq!(s["faults"], 3);
    let last = v["incidents"][2]["detail"].as_str().unwrap();
    assert!(last.contains("retired"), "{last}");
}

#[test]
fn each_fault_with_a_fallback_gets_the_fallbacks_output_in_its_own_cycle() {
    for fault in ["panic", "error", "nan", "inf", "huge", "slow"] {
        let mut sets = faulty(fault, 1);
        sets.push("fallback=(plugin: \"test_const_a\")".into());
        let (code, v, u) = run(&sets);
        let s = &v["result"]["scheduler"];
        assert_eq!(code, Some(0), "{fault}: {s}");
        assert_eq!(u[99], OWN, "{fault}");
        // No blend from the faulted output: the fallback's torque from the fault's cycle on.
        assert!(u[100..].iter().all(|&x| x == FALLBACK), "{fault}");
        assert_eq!(s["final_controller"], "test_const", "{fault}");
        assert_eq!(
            incidents(&v["incidents"]),
            at(&[(100, "controller_fault"), (100, "fallback")]),
            "{fault}"
        );
    }
}

#[test]
fn the_fallback_takes_over_again_after_a_second_fault() {
    let mut sets = faulty("nan", 1);
    sets.extend([
        "fallback=(plugin: \"test_const_a\")".to_string(),
        "blend_cycles=0".to_string(),
        // A controller switched in later faults too.
        "schedule=[(cycle: 200, change: Switch((plugin: \"test_panic\", params: (panic_at: 300, torque: 0.003))))]".to_string(),
    ]);
    let (code, v, u) = run(&sets);
    let s = &v["result"]["scheduler"];
    assert_eq!(code, Some(0), "{s}");
    assert!(u[100..200].iter().all(|&x| x == FALLBACK));
    assert!(u[200..300].iter().all(|&x| x == 0.003));
    assert!(
        u[300..].iter().all(|&x| x == FALLBACK),
        "armed for the second fault"
    );
    assert_eq!(s["faults"], 2);
    assert_eq!(s["swaps"], 1);
    assert_eq!(
        incidents(&v["incidents"]),
        at(&[
            (100, "controller_fault"),
            (100, "fallback"),
            (300, "controller_fault"),
            (300, "fallback"),
        ])
    );
}

#[test]
fn refused_requests_are_incidents_and_recorded_events() {
    let dir = scratch("refused");
    let rec = dir.join("r.mcap");
    let bench = Bench::start(
        "paper/proposed.ron",
        &["--duration", "36000", "--record", rec.to_str().unwrap()],
    );
    let why = bench.refusal(set(json!(3.0)));
    assert!(why.contains("name=value"), "{why}");
    let why = bench.refusal(switch("no_such_controller", json!({})));
    assert!(why.contains("no_such_controller"), "{why}");
    let v = bench.stop();
    let refused: Vec<&Value> = v["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["kind"] == "refused")
        .collect();
    assert_eq!(refused.len(), 2, "{v}");
    assert!(
        refused[1]["detail"]
            .as_str()
            .unwrap()
            .contains("no_such_controller")
    );
    assert_eq!(v["result"]["scheduler"]["refused_changes"], 2);
    let out = Reaped::spawn(backdrive(&["info", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let info: Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(
        info["events"], 2,
        "the refusals are in the recording: {info}"
    );
}
