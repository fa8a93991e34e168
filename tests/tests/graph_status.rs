//! `status` and `list` of a running controller graph: every task with its plug-in, current
//! parameters, rate and signals, in the typed answer, in `backdrive status`/`list` and in
//! their `--json` (which keeps every field a single controller's status has). A plain
//! controller is the one task `controller` and prints as it always did.

use backdrive_core::control::{ControllerState, Request, TaskStatus};
use backdrive_e2e::*;
use serde_json::json;

/// `backdrive <cmd> --instance <instance> [extra]`, which must succeed; its stdout.
fn cli(cmd: &str, instance: &str, extra: &[&str]) -> String {
    let mut args = vec![cmd, "--instance", instance];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "backdrive {cmd}: {}", out.stderr);
    out.stdout
}

fn task<'a>(tasks: &'a [TaskStatus], name: &str) -> &'a TaskStatus {
    tasks
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no task `{name}` in {tasks:?}"))
}

#[test]
fn status_and_list_show_every_task_of_a_running_cascade() {
    let bench = Bench::start("examples/cascade.ron", &["--duration", "36000"]);
    let st = bench.status();
    let names: Vec<&str> = st.tasks.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["observer", "outer", "velocity"]);
    let outer = task(&st.tasks, "outer");
    assert_eq!(outer.plugin, "impedance_law");
    assert_eq!((outer.every, outer.phase), (10, 0));
    assert_eq!(outer.inputs["d_hat"], "d_hat_l");
    assert_eq!(outer.outputs["omega_l_ref"], "omega_l_ref");
    assert_eq!(outer.params["k_p"], 3.0);
    assert!(outer.file.ends_with("libimpedance_law.so"), "{outer:?}");
    let velocity = task(&st.tasks, "velocity");
    assert_eq!(velocity.inputs["omega_ref"], "omega_l_ref");
    assert!(velocity.torque && !outer.torque && !task(&st.tasks, "observer").torque);
    assert!(st.tasks.iter().all(|t| t.state == ControllerState::Active));
    assert_eq!(st.active.plugin, "velocity_loop", "the old field stays");

    // A set of one task shows in its parameters, merged; the others are unchanged.
    bench.change(Request::SetTask {
        task: "outer".into(),
        params: json!({"k_p": 2.0}),
    });
    let st = bench.status();
    let outer = task(&st.tasks, "outer");
    assert_eq!(
        (
            outer.params["k_p"].as_f64(),
            outer.params["j_model"].as_f64()
        ),
        (Some(2.0), Some(0.870e-3))
    );
    assert_eq!(task(&st.tasks, "velocity").params["k_p"], 3.0);

    let text = cli("status", &bench.instance, &[]);
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("task ")).collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert!(
        lines[1].contains("outer (active): impedance_law")
            && lines[1].contains("\"k_p\":2.0")
            && lines[1].contains("every 10 phase 0")
            && lines[1].contains("in d_hat=d_hat_l, out omega_l_ref=omega_l_ref"),
        "{text}"
    );
    assert!(
        lines[2].contains("velocity (active, torque): velocity_loop"),
        "{text}"
    );
    let json: serde_json::Value =
        serde_json::from_str(cli("status", &bench.instance, &["--json"]).trim()).unwrap();
    assert_eq!(json["tasks"][1]["params"]["k_p"], 2.0);
    assert_eq!(json["tasks"][2]["inputs"]["omega_ref"], "omega_l_ref");
    for key in [
        "active",
        "joints",
        "cycle",
        "missed_deadlines",
        "faults",
        "driver",
    ] {
        assert!(json.get(key).is_some(), "`{key}` kept: {json}");
    }

    let text = cli("list", &bench.instance, &[]);
    let loaded: Vec<&str> = text.lines().filter(|l| l.starts_with("loaded")).collect();
    assert_eq!(loaded.len(), 3, "{text}");
    assert!(
        loaded[0].contains("dob") && loaded[0].ends_with("task `observer`"),
        "{text}"
    );
    assert!(loaded[2].contains("velocity_loop") && loaded[2].ends_with("task `velocity`"));
    let json: serde_json::Value =
        serde_json::from_str(cli("list", &bench.instance, &["--json"]).trim()).unwrap();
    assert_eq!(json["loaded"][1]["task"], "outer");
    assert_eq!(json["loaded"][1]["plugin"], "impedance_law");
    bench.stop();
}

#[test]
fn a_single_controller_is_one_task_and_prints_as_before() {
    let bench = Bench::start("paper/proposed.ron", &["--duration", "36000"]);
    let st = bench.status();
    assert_eq!(st.tasks.len(), 1, "{:?}", st.tasks);
    let t = &st.tasks[0];
    assert_eq!(
        (t.name.as_str(), t.plugin.as_str()),
        ("controller", "pd_torsional")
    );
    assert_eq!((t.every, t.phase, t.torque), (1, 0, true));
    assert!(t.inputs.is_empty() && t.outputs.is_empty());
    assert_eq!(t.params, st.active.params);
    bench.change(set(json!({"k_p": 30.0})));
    assert_eq!(bench.status().tasks[0].params["k_p"], 30.0);
    let text = cli("status", &bench.instance, &[]);
    assert!(!text.lines().any(|l| l.starts_with("task ")), "{text}");
    assert!(text.contains("active        pd_torsional"), "{text}");
    let text = cli("list", &bench.instance, &[]);
    assert!(!text.contains("task `"), "{text}");
    bench.stop();
}
