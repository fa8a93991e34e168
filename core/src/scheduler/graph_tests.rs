//! The graph on the real-time path with mock tasks: order, signal flow, held outputs of slow
//! tasks and their phase, the composed command, and a swap of one task keeping the others.

use super::graph::{Graph, GraphChange, Task};
use super::handoff::Step;
use crate::config::Experiment;
use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, SensorSample};
use crate::signals::Signal;

/// Output 0 = `gain` × (input 0, or 1 without inputs) + the number of its runs; torque = the
/// same value; diag slot `diag` = the cycle it last ran. Records the cycles it ran on.
struct Counter {
    gain: f64,
    runs: u64,
    diag: usize,
    ran: Vec<u64>,
    fail_at: Option<u64>,
}

fn counter(gain: f64, diag: usize) -> Counter {
    Counter {
        gain,
        runs: 0,
        diag,
        ran: Vec::new(),
        fail_at: None,
    }
}

impl Step for Counter {
    type Params = f64;
    fn step(&mut self, s: &SensorSample, out: &mut ActuatorCommand) -> Result<(), StepFault> {
        self.step_io(s, out, &[], &mut [])
    }
    fn step_io(
        &mut self,
        s: &SensorSample,
        out: &mut ActuatorCommand,
        inputs: &[Signal],
        outputs: &mut [Signal],
    ) -> Result<(), StepFault> {
        if self.fail_at == Some(s.cycle) {
            return Err(StepFault::Error);
        }
        self.runs += 1;
        self.ran.push(s.cycle);
        let x = inputs.first().map_or(1.0, |i| i[0]);
        let y = self.gain * x + self.runs as f64;
        if let Some(o) = outputs.first_mut() {
            o[0] = y;
        }
        out.torque_ref[0] = y;
        out.diag[0][self.diag] = s.cycle as f64;
        Ok(())
    }
    fn start_rt(&mut self, _h: &[SensorSample], _c: &ActuatorCommand) -> Result<(), StepFault> {
        Ok(())
    }
    fn swap_params(&mut self, gain: &mut f64) -> Result<(), StepFault> {
        std::mem::swap(&mut self.gain, gain);
        Ok(())
    }
}

/// The graph of `text` (its `graph:` section) with one counter per task, ports `i`/`o`.
fn build(text: &str, tasks: Vec<Counter>) -> Graph<Counter> {
    let t = format!("(rate_hz: 10000.0, mode: Lockstep, duration_s: 0.1, graph: {text})");
    let g = Experiment::from_ron_str(&t, "g.ron")
        .unwrap()
        .graph
        .unwrap();
    let plan = g.plan().unwrap();
    let port_i = [crate::signals::Port::per_joint("i", "N*m")];
    let port_o = [crate::signals::Port::per_joint("o", "N*m")];
    let ports: Vec<_> = g
        .tasks
        .iter()
        .map(|t| crate::config::TaskPorts {
            plugin: "counter",
            inputs: if t.inputs.is_empty() { &[] } else { &port_i },
            outputs: &port_o,
        })
        .collect();
    let slots = plan.bind(&g, &ports).unwrap();
    let tasks = tasks
        .into_iter()
        .zip(slots)
        .zip(&g.tasks)
        .map(|((c, s), t)| Task::new(c, s, t.every, t.phase))
        .collect();
    Graph::new(tasks, &plan.order, plan.torque)
}

fn sample(k: u64) -> SensorSample {
    SensorSample {
        cycle: k,
        joint_count: 1,
        ..Default::default()
    }
}

fn run(g: &mut Graph<Counter>, k: u64) -> ActuatorCommand {
    let s = sample(k);
    let mut out = ActuatorCommand::answering(&s);
    g.step(&s, &mut out).unwrap();
    out
}

const CHAIN: &str = r#"(tasks: [
    (name: "law", plugin: "c", inputs: {"i": "y"}),
    (name: "obs", plugin: "c", outputs: {"o": "y"}),
], torque: "law")"#;

#[test]
fn producers_run_first_and_their_output_reaches_the_reader_in_the_same_cycle() {
    let mut g = build(
        CHAIN,
        vec![counter(10.0, DIAG_OMEGA_L_REF), counter(2.0, DIAG_D_HAT)],
    );
    let out = run(&mut g, 0);
    // obs: 2·1 + 1 = 3; law: 10·3 + 1 = 31, the torque.
    assert_eq!(out.torque_ref[0], 31.0);
    let out = run(&mut g, 1);
    // obs: 2 + 2 = 4; law: 40 + 2.
    assert_eq!(out.torque_ref[0], 42.0);
    // Diagnostics: the law's own slot, and the observer's merged into the empty one.
    assert_eq!(
        (out.diag[0][DIAG_OMEGA_L_REF], out.diag[0][DIAG_D_HAT]),
        (1.0, 1.0)
    );
    assert!(out.diag[0][2].is_nan());
}

#[test]
fn a_single_task_graph_passes_its_command_through_unchanged() {
    let mut g = Graph::single(counter(1.0, DIAG_D_HAT));
    let s = sample(7);
    let mut via_graph = ActuatorCommand::answering(&s);
    g.step(&s, &mut via_graph).unwrap();
    let mut direct = ActuatorCommand::answering(&s);
    let mut c = counter(1.0, DIAG_D_HAT);
    c.step(&s, &mut direct).unwrap();
    assert_eq!(format!("{via_graph:?}"), format!("{direct:?}"));
}

#[test]
fn a_slow_task_runs_on_its_phase_and_its_output_is_held_between_runs() {
    let text = r#"(tasks: [
        (name: "outer", plugin: "c", outputs: {"o": "w"}, every: 10, phase: 3),
        (name: "inner", plugin: "c", inputs: {"i": "w"}),
    ], torque: "inner")"#;
    let mut g = build(
        text,
        vec![counter(1.0, DIAG_D_HAT), counter(0.0, DIAG_OMEGA_L_REF)],
    );
    let mut w = Vec::new();
    for k in 0..35 {
        run(&mut g, k);
        w.push(g.signal(1)[0]);
    }
    assert_eq!(g.tasks()[0].ctrl.ran, [3, 13, 23, 33]);
    assert_eq!(g.tasks()[1].ctrl.ran.len(), 35);
    // Zero before its first run, then each run's value held for ten cycles.
    assert!(w[..3].iter().all(|&v| v == 0.0));
    assert!(w[3..13].iter().all(|&v| v == 2.0), "{w:?}");
    assert!(w[13..23].iter().all(|&v| v == 3.0), "{w:?}");
    assert_eq!(w[33], 5.0);
    // Its held command's diagnostic still shows the cycle it last ran.
    let out = run(&mut g, 35);
    assert_eq!(out.diag[0][DIAG_D_HAT], 33.0);
}

#[test]
fn torque_from_a_signal_is_copied_into_the_command() {
    let text = r#"(tasks: [(name: "a", plugin: "c", outputs: {"o": "u"})], torque: "u")"#;
    let mut g = build(text, vec![counter(4.0, DIAG_D_HAT)]);
    assert_eq!(run(&mut g, 0).torque_ref[0], 5.0);
}

#[test]
fn last_torque_feeds_back_the_previous_command() {
    let text = r#"(tasks: [(name: "a", plugin: "c", inputs: {"i": "last_torque"})], torque: "a")"#;
    let mut g = build(text, vec![counter(2.0, DIAG_D_HAT)]);
    // u0 = 2·0 + 1, u1 = 2·u0 + 2, u2 = 2·u1 + 3.
    let u: Vec<f64> = (0..3).map(|k| run(&mut g, k).torque_ref[0]).collect();
    assert_eq!(u, [1.0, 4.0, 11.0]);
    // A start continues from the last command's torque.
    let mut last = ActuatorCommand::default();
    last.torque_ref[0] = 100.0;
    g.start_rt(&[], &last).unwrap();
    assert_eq!(run(&mut g, 3).torque_ref[0], 204.0);
}

#[test]
fn swapping_one_task_keeps_the_others_state() {
    let mut g = build(
        CHAIN,
        vec![counter(10.0, DIAG_OMEGA_L_REF), counter(2.0, DIAG_D_HAT)],
    );
    for k in 0..5 {
        run(&mut g, k);
    }
    let mut change = GraphChange::Swap {
        task: 0,
        inst: counter(100.0, DIAG_OMEGA_L_REF),
    };
    g.swap_params_at(&mut change, &[], &ActuatorCommand::default())
        .unwrap();
    let out = run(&mut g, 5);
    // obs continued (its 6th run: 2 + 6 = 8), the new law is on its first: 100·8 + 1.
    assert_eq!(out.torque_ref[0], 801.0);
    let GraphChange::Swap { inst: old, .. } = change else {
        unreachable!()
    };
    assert_eq!(
        old.runs, 5,
        "the old task comes back to be freed off the loop"
    );
    let mut p = GraphChange::Params {
        task: 1,
        params: 3.0,
    };
    g.swap_params(&mut p).unwrap();
    // obs now 3·1 + 7 = 10; the law 100·10 + 2.
    assert_eq!(run(&mut g, 6).torque_ref[0], 1002.0);
}

#[test]
fn a_failing_task_fails_the_graph_and_is_named() {
    let mut obs = counter(2.0, DIAG_D_HAT);
    obs.fail_at = Some(2);
    let mut g = build(CHAIN, vec![counter(10.0, DIAG_OMEGA_L_REF), obs]);
    run(&mut g, 0);
    run(&mut g, 1);
    let s = sample(2);
    let mut out = ActuatorCommand::answering(&s);
    assert_eq!(g.step(&s, &mut out), Err(StepFault::Error));
    assert_eq!(g.faulted_task(), 1);
}
