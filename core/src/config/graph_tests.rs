//! Graph resolution and binding: slots, order, and every error naming tasks and signals.

use super::graph::{Driver, SINGLE_TASK};
use super::*;
use backdrive_sdk::signals::{KIND_SCALAR, Port};

fn exp(graph: &str) -> Result<Experiment, ConfigError> {
    let text = format!("(rate_hz: 10000.0, mode: Lockstep, duration_s: 0.1, graph: {graph})");
    Experiment::from_ron_str(&text, "g.ron")
}

fn err(graph: &str) -> String {
    exp(graph).unwrap_err().to_string()
}

const CHAIN: &str = r#"(tasks: [
    (name: "law", plugin: "impedance_law", inputs: {"d_hat": "dh"}),
    (name: "dob", plugin: "dob_two_inertia", inputs: {"torque": "last_torque"},
     outputs: {"d_hat": "dh"}),
], torque: "law")"#;

#[test]
fn a_chain_resolves_to_slots_and_runs_producers_first() {
    let e = exp(CHAIN).unwrap();
    let g = e.graph.as_ref().unwrap();
    let plan = g.plan().unwrap();
    assert_eq!(plan.signals, ["last_torque", "dh"]);
    assert_eq!(plan.drivers, [Driver::Host(0), Driver::Task(1)]);
    // Listed law first, but it reads dob's output: dob runs first.
    assert_eq!(plan.order, [1, 0]);
    assert_eq!(plan.torque, TorqueSource::Task(0));
    // The derived single controller is the torque task's plug-in.
    assert_eq!(e.controller.plugin, "impedance_law");
}

#[test]
fn a_single_controller_is_a_one_task_graph() {
    let text = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
        controller: (plugin: "damper", params: (b: 0.01)))"#;
    let e = Experiment::from_ron_str(text, "s.ron").unwrap();
    let g = e.tasks();
    assert_eq!(g.tasks.len(), 1);
    assert_eq!(g.tasks[0].name, SINGLE_TASK);
    assert_eq!(g.tasks[0].params["b"], 0.01);
    let plan = g.plan().unwrap();
    assert_eq!(plan.order, [0]);
    assert_eq!(plan.torque, TorqueSource::Task(0));
}

#[test]
fn graph_and_controller_together_or_neither_are_refused() {
    let both = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
        controller: (plugin: "none"), graph: (tasks: [(name: "a", plugin: "none")], torque: "a"))"#;
    let e = Experiment::from_ron_str(both, "b.ron")
        .unwrap_err()
        .to_string();
    assert!(e.contains("either `controller` or `graph`"), "{e}");
}

#[test]
fn json_round_trip_keeps_the_graph() {
    let e = exp(CHAIN).unwrap();
    let back = Experiment::from_json_str(&e.to_json().unwrap(), "j").unwrap();
    assert_eq!(back, e);
    let ron = Experiment::from_ron_str(&e.to_ron().unwrap(), "r").unwrap();
    assert_eq!(ron, e);
}

#[test]
fn unknown_signal_names_task_port_and_signal() {
    let e =
        err(r#"(tasks: [(name: "law", plugin: "x", inputs: {"d_hat": "dhat"})], torque: "law")"#);
    assert!(
        e.contains("g.ron: graph: task `law` input `d_hat` reads signal `dhat`"),
        "{e}"
    );
}

#[test]
fn doubly_driven_signal_names_both_tasks() {
    let e = err(r#"(tasks: [
        (name: "a", plugin: "x", outputs: {"y": "s"}),
        (name: "b", plugin: "x", outputs: {"z": "s"})], torque: "a")"#);
    assert!(
        e.contains("signal `s` is driven twice: by task `a` and by task `b`"),
        "{e}"
    );
    let e =
        err(r#"(tasks: [(name: "a", plugin: "x", outputs: {"y": "last_torque"})], torque: "a")"#);
    assert!(
        e.contains("`last_torque` is driven twice: by the host and by task `a`"),
        "{e}"
    );
}

#[test]
fn cycles_name_the_tasks_in_order() {
    let e = err(r#"(tasks: [
        (name: "a", plugin: "x", inputs: {"i": "sc"}, outputs: {"o": "sa"}),
        (name: "b", plugin: "x", inputs: {"i": "sa"}, outputs: {"o": "sb"}),
        (name: "c", plugin: "x", inputs: {"i": "sb"}, outputs: {"o": "sc"}),
        (name: "d", plugin: "x")], torque: "d")"#);
    assert!(e.contains("cycle through tasks"), "{e}");
    for t in ["`a`", "`b`", "`c`"] {
        assert!(e.contains(t), "{e}");
    }
    assert!(!e.contains("`d`"), "{e}");
    let own = err(
        r#"(tasks: [(name: "a", plugin: "x", inputs: {"i": "s"}, outputs: {"o": "s"})], torque: "a")"#,
    );
    assert!(own.contains("cycle through tasks `a` → `a`"), "{own}");
}

#[test]
fn torque_writer_must_be_exactly_one() {
    let e = err(r#"(tasks: [(name: "a", plugin: "x")], torque: "b")"#);
    assert!(e.contains("no torque writer: `torque: \"b\"`"), "{e}");
    let e = err(r#"(tasks: [(name: "a", plugin: "x", outputs: {"o": "a"})], torque: "a")"#);
    assert!(e.contains("two torque writers: `torque: \"a\"`"), "{e}");
    let sig = exp(r#"(tasks: [(name: "a", plugin: "x", outputs: {"o": "u"})], torque: "u")"#);
    assert_eq!(
        sig.unwrap().graph.unwrap().plan().unwrap().torque,
        TorqueSource::Signal(1)
    );
}

#[test]
fn task_fields_are_checked() {
    let e = err(r#"(tasks: [(name: "a", plugin: "x", every: 10, phase: 10)], torque: "a")"#);
    assert!(
        e.contains("task `a`: every must be >= 1 and phase below it"),
        "{e}"
    );
    let e = err(r#"(tasks: [(name: "a", plugin: "x"), (name: "a", plugin: "y")], torque: "a")"#);
    assert!(e.contains("two tasks are named `a`"), "{e}");
    let e = err(r#"(tasks: [], torque: "a")"#);
    assert!(e.contains("1 to 16 tasks, got 0"), "{e}");
    let e = err(r#"(tasks: [(name: "a b", plugin: "x")], torque: "a b")"#);
    assert!(e.contains("task `a b`: the name"), "{e}");
}

const OBS_OUT: &[Port] = &[Port::per_joint("d_hat", "N*m")];
const OBS_IN: &[Port] = &[Port::per_joint("torque", "N*m")];
const LAW_IN: &[Port] = &[Port::per_joint("d_hat", "N*m")];

fn bind(law_in: &[Port], obs_in: &[Port], obs_out: &[Port]) -> Result<Vec<TaskSlots>, String> {
    let g = exp(CHAIN).unwrap().graph.unwrap();
    let plan = g.plan().unwrap();
    let ports = [
        TaskPorts {
            plugin: "impedance_law",
            inputs: law_in,
            outputs: &[],
        },
        TaskPorts {
            plugin: "dob_two_inertia",
            inputs: obs_in,
            outputs: obs_out,
        },
    ];
    plan.bind(&g, &ports).map_err(|e| e.to_string())
}

#[test]
fn binding_maps_ports_to_slots_in_declared_order() {
    let s = bind(LAW_IN, OBS_IN, OBS_OUT).unwrap();
    assert_eq!((s[0].input_count, s[0].inputs[0]), (1, 1));
    assert_eq!((s[1].input_count, s[1].inputs[0]), (1, 0));
    assert_eq!((s[1].output_count, s[1].outputs[0]), (1, 1));
    // An extra, unconnected output goes to the sink.
    let two = [Port::per_joint("aux", "1"), OBS_OUT[0]];
    let s = bind(LAW_IN, OBS_IN, &two).unwrap();
    assert_eq!(&s[1].outputs[..2], &[SINK_SLOT, 1]);
}

#[test]
fn unit_and_kind_mismatches_name_signal_driver_and_reader() {
    let e = bind(&[Port::per_joint("d_hat", "rad/s")], OBS_IN, OBS_OUT).unwrap_err();
    assert_eq!(
        e,
        "signal `dh`: task `dob` writes N*m (per-joint) but task `law` input `d_hat` reads rad/s (per-joint)"
    );
    let e = bind(LAW_IN, &[Port::new("torque", "N*m", KIND_SCALAR)], OBS_OUT).unwrap_err();
    assert!(
        e.contains("signal `last_torque`: the host writes N*m (per-joint)")
            && e.contains("reads N*m (scalar)"),
        "{e}"
    );
}

#[test]
fn undeclared_and_unconnected_ports_are_errors() {
    let e = bind(&[], OBS_IN, OBS_OUT).unwrap_err();
    assert!(
        e.contains("task `law` (impedance_law) has no input port `d_hat`; it declares none"),
        "{e}"
    );
    let more = [LAW_IN[0], Port::per_joint("w_ref", "rad/s")];
    let e = bind(&more, OBS_IN, OBS_OUT).unwrap_err();
    assert!(
        e.contains("task `law` (impedance_law) input `w_ref` is not connected"),
        "{e}"
    );
    let e = bind(LAW_IN, OBS_IN, &[]).unwrap_err();
    assert!(e.contains("has no output port `d_hat`"), "{e}");
}
