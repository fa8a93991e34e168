//! `switch`/`set` addressed to one task of a running graph: the swapped task starts
//! bumplessly from the bench's state while the other keeps its own, no cycle is missed and
//! the loop allocates nothing. Swapping the impedance law of conv1_chained for an identical
//! one, and setting the observer's parameters to their values, changes no number of the
//! trace: the run stays bit-identical to conv1's.

use backdrive_core::control::{ChangeOp, Request};
use backdrive_e2e::*;
use serde_json::json;

fn law_params() -> serde_json::Value {
    json!({"k_p": 3.0, "j_model": 0.870e-3, "d_model": 1.71e-3})
}

fn swap_law() -> Request {
    Request::SwitchTask {
        task: "law".into(),
        plugin: "impedance_law".into(),
        params: law_params(),
    }
}

#[test]
fn per_task_swaps_and_sets_on_a_running_graph_are_bumpless_and_miss_no_cycle() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let bench = Bench::start(
        "paper/conv1_chained.ron",
        &["--duration", "36000", "--trace", trace.to_str().unwrap()],
    );
    // Not addressed to a task, or to one that does not exist or does not fit: refused.
    let e = bench.refusal(set(json!({"k_p": 3.0})));
    assert!(
        e.contains("2 tasks (`observer`, `law`): name one with --task"),
        "{e}"
    );
    let e = bench.refusal(Request::SetTask {
        task: "lw".into(),
        params: json!({"k_p": 3.0}),
    });
    assert!(
        e.contains("no task `lw`; the graph has `observer`, `law`"),
        "{e}"
    );
    let e = bench.refusal(Request::SwitchTask {
        task: "law".into(),
        plugin: "dob".into(),
        params: json!({"q_cutoff_hz": 30.0}),
    });
    assert!(e.contains("task `law` (dob) has no"), "{e}");
    let mut last = 0;
    for i in 0..20 {
        let a = bench.change(swap_law());
        assert_eq!(
            (a.op, a.plugin.as_str()),
            (ChangeOp::Switch, "impedance_law"),
            "{i}"
        );
        let b = bench.change(Request::SetTask {
            task: "observer".into(),
            params: json!({"q_cutoff_hz": 30.0}),
        });
        assert_eq!((b.op, b.plugin.as_str()), (ChangeOp::Set, "dob"), "{i}");
        assert_eq!(b.params["q_cutoff_hz"], 30.0);
        assert_eq!(
            b.params["observer"], "two_inertia",
            "merged onto the task's own"
        );
        last = b.active_cycle;
    }
    // Let the bench run on past the last change before stopping it.
    wait_for_cycle(&bench.instance, last + 200, TIMEOUT);
    let v = bench.stop();
    let s = &v["result"]["scheduler"];
    assert_eq!(
        (s["swaps"].as_u64(), s["param_changes"].as_u64()),
        (Some(20), Some(20)),
        "{s}"
    );
    assert_eq!(s["refused_changes"], 3, "{s}");
    assert_eq!(s["faults"], 0, "{s}");
    let allocs = s["rt_allocations"].as_u64().unwrap();
    assert!(allocs <= 16, "{allocs}: {s}");

    // Every cycle has its command, and up to past the last change the trace is conv1's.
    let rows = std::fs::read_to_string(&trace).unwrap();
    let rows: Vec<&str> = rows.lines().collect();
    let n = last as usize + 100;
    assert!(rows.len() > n, "{} rows, last change at {last}", rows.len());
    let reference = dir.path().join("ref.csv");
    let duration = format!("{}", n as f64 / 1e4);
    let expected = traced_run("paper/conv1.ron", &duration, &reference);
    assert!(expected.len() >= n);
    for (k, (a, b)) in rows.iter().zip(&expected).enumerate().take(n) {
        assert_eq!(a, b, "row {k} differs (changes up to cycle {last})");
    }
}
