//! The multi-axis bench: every axis of configs/examples/three_axes.ron, run in lockstep, gives
//! bit for bit the trace columns of a one-axis lockstep run with that axis's plant and load
//! (the axes are independent, and the controller runs each joint with its own state), and the
//! run's per-axis summary equals each one-axis run's.

use backdrive_e2e::*;
use backdrive_plant_sim::{AxisConfig, SimConfig, TRACE_COLUMNS, load_experiment};
use std::collections::HashMap;
use std::path::Path;

/// A lockstep `backdrive run` of `cfg` with its trace at `trace`; the summary JSON.
fn run(cfg: &Path, trace: &Path) -> serde_json::Value {
    // `config` of an absolute path is that path.
    let args = ["--mode", "lockstep", "--trace", trace.to_str().unwrap()];
    run_json(cfg.to_str().unwrap(), &args)
}

/// The trace's columns as text, by name (text, so the comparison is bit for bit).
fn columns(csv: &Path) -> HashMap<String, Vec<String>> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: Vec<Vec<String>> = vec![Vec::new(); names.len()];
    for l in lines {
        let fields: Vec<&str> = l.split(',').collect();
        assert_eq!(fields.len(), names.len(), "{}: {l}", csv.display());
        for (c, f) in cols.iter_mut().zip(fields) {
            c.push(f.to_string());
        }
    }
    names.into_iter().zip(cols).collect()
}

/// Axis `i`'s columns of a several-axis trace equal the one-axis trace's, bit for bit.
fn assert_axis_is(
    three_cols: &HashMap<String, Vec<String>>,
    i: usize,
    single_cols: &HashMap<String, Vec<String>>,
) {
    for name in TRACE_COLUMNS.split(',') {
        let in_three = match (name, i) {
            ("t", _) | (_, 0) => name.to_string(),
            _ => format!("{name}_{i}"),
        };
        let (a, b) = (&three_cols[&in_three], &single_cols[name]);
        assert_eq!(a.len(), b.len(), "axis {i} `{name}`: rows");
        if let Some(k) = (0..a.len()).find(|&k| a[k] != b[k]) {
            panic!(
                "axis {i} `{in_three}` differs from the one-axis run's `{name}` at row {k}: \
                 {} vs {}",
                a[k], b[k]
            );
        }
    }
}

#[test]
fn every_axis_of_three_matches_its_one_axis_run_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let three_cfg = config("examples/three_axes.ron");
    let exp = load_experiment(&three_cfg).unwrap();
    let axes: Vec<AxisConfig> = SimConfig::from_experiment(&exp, "three_axes.ron")
        .unwrap()
        .axes();
    assert_eq!(axes.len(), 3);
    // The axes differ in backlash and load, so a mix-up of joints cannot pass.
    let eps: Vec<f64> = axes.iter().map(|a| a.plant.backlash_eps).collect();
    assert!(
        eps[0] != eps[1] && eps[1] != eps[2] && eps[0] != eps[2],
        "{eps:?}"
    );
    assert_ne!(axes[0].disturbance, axes[1].disturbance);
    assert_ne!(axes[1].disturbance, axes[2].disturbance);

    let three_trace = dir.path().join("three.csv");
    let three = run(&three_cfg, &three_trace);
    let three_cols = columns(&three_trace);
    assert_eq!(
        three_cols.len(),
        1 + 3 * (TRACE_COLUMNS.split(',').count() - 1)
    );
    let per_axis = three["result"]["plant"]["axes"].as_array().unwrap().clone();
    assert_eq!(per_axis.len(), 3);

    for (i, axis) in axes.into_iter().enumerate() {
        let mut one = exp.clone();
        SimConfig::with_axes(vec![axis], "test")
            .unwrap()
            .store(&mut one)
            .unwrap();
        let cfg = dir.path().join(format!("axis{i}.ron"));
        std::fs::write(&cfg, one.to_ron().unwrap()).unwrap();
        let trace = dir.path().join(format!("axis{i}.csv"));
        let single = run(&cfg, &trace);
        let single_cols = columns(&trace);
        assert_eq!(single_cols.len(), TRACE_COLUMNS.split(',').count());
        assert_axis_is(&three_cols, i, &single_cols);
        // The three-axis summary's entry for this axis is the one-axis run's summary.
        let plant = &single["result"]["plant"];
        for key in [
            "backlash_eps",
            "max_abs_dtheta",
            "omega_l_rms_error",
            "omega_l_peak",
        ] {
            assert_eq!(per_axis[i][key], plant[key], "axis {i} `{key}`");
        }
        assert!(
            plant.get("axes").is_none(),
            "a one-axis summary lists no axes"
        );
    }
    // The load moved each axis, so the columns compared are not all zero.
    for suffix in ["", "_1", "_2"] {
        let col = &three_cols[&format!("theta_l{suffix}")];
        assert!(
            col.iter().any(|v| v.parse::<f64>().unwrap() != 0.0),
            "theta_l{suffix}"
        );
    }
}

/// The three-axis recording exports to the run's own extended trace, byte for byte: every
/// axis's columns (observer columns included) come back from the recorded messages.
#[test]
fn a_three_axis_recording_exports_to_the_runs_trace() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let args = ["--mode", "lockstep", "--duration", "0.05", "--out"];
    let mut args = args.to_vec();
    args.push(out.to_str().unwrap());
    run_json("examples/three_axes.ron", &args);
    let csv = dir.path().join("exported.csv");
    let ex = export(&out.join("three_axes.mcap"), &csv);
    assert!(ex.status.success(), "{}", ex.stderr);
    let exported = std::fs::read_to_string(&csv).unwrap();
    let traced = std::fs::read_to_string(out.join("three_axes.csv")).unwrap();
    let header = exported.lines().next().unwrap();
    // Written out, not taken from the code under test: axis 0's columns, then each further
    // axis's with its index.
    let want = concat!(
        "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model,d_hat,omega_l_ref,",
        "theta_m_1,theta_l_1,omega_m_1,omega_l_1,dtheta_1,torque_ref_1,torque_motor_1,shaft_torque_1,d_l_1,omega_model_1,d_hat_1,omega_l_ref_1,",
        "theta_m_2,theta_l_2,omega_m_2,omega_l_2,dtheta_2,torque_ref_2,torque_motor_2,shaft_torque_2,d_l_2,omega_model_2,d_hat_2,omega_l_ref_2"
    );
    assert_eq!(header, want);
    assert_eq!(exported.lines().count(), 1 + 500);
    assert_eq!(exported, traced);
}

/// A running three-axis bench: `status` reports its joints, a controller switched in is
/// created for them (per-joint gains accepted, a list of the wrong length refused by name),
/// and the loop keeps running.
#[test]
fn a_running_three_axis_bench_creates_controllers_for_its_joints() {
    let bench = Bench::start("examples/three_axes.ron", &["--duration", "36000"]);
    assert_eq!(bench.status().joints, 3);
    let e = bench.refusal(switch("damper", serde_json::json!({"b": [0.001, 0.002]})));
    assert!(e.contains("`b`") && e.contains("3 joints"), "{e}");
    assert_eq!(bench.status().active.plugin, "pd_torsional");
    let done = bench.change(switch(
        "damper",
        serde_json::json!({"b": [0.001, 0.002, 0.003]}),
    ));
    assert_eq!(done.plugin, "damper");
    let st = bench.status();
    assert_eq!((st.active.plugin.as_str(), st.joints), ("damper", 3));
    let v = bench.stop();
    assert_eq!(v["result"]["plant"]["axes"].as_array().unwrap().len(), 3);
}

/// The chained conventional method 1 on three axes with per-joint gains
/// (configs/examples/three_axes_chained.ron): every axis equals, bit for bit, a one-axis run
/// of the single `impedance_dob` (configs/paper/conv1.ron) with that axis's plant, load and
/// the scalar gains of its entry in each list.
#[test]
fn every_axis_of_the_chained_graph_matches_a_one_axis_conv1_run_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let three_cfg = config("examples/three_axes_chained.ron");
    let exp = load_experiment(&three_cfg).unwrap();
    let axes = SimConfig::from_experiment(&exp, "three_axes_chained.ron")
        .unwrap()
        .axes();
    assert_eq!(axes.len(), 3);
    let graph = exp.graph.clone().unwrap();
    let gains = |task: usize, key: &str| -> Vec<f64> {
        let v = graph.tasks[task].params[key].as_array().unwrap();
        v.iter().map(|x| x.as_f64().unwrap()).collect()
    };
    let (q, k_p) = (gains(0, "q_cutoff_hz"), gains(1, "k_p"));
    assert!(
        q[0] != q[1] && k_p[0] != k_p[1] && k_p[1] != k_p[2],
        "{q:?} {k_p:?}"
    );

    let three_trace = dir.path().join("three.csv");
    run(&three_cfg, &three_trace);
    let three_cols = columns(&three_trace);
    let conv1 = load_experiment(&config("paper/conv1.ron")).unwrap();
    for (i, axis) in axes.into_iter().enumerate() {
        let mut one = conv1.clone();
        one.duration_s = exp.duration_s;
        SimConfig::with_axes(vec![axis], "test")
            .unwrap()
            .store(&mut one)
            .unwrap();
        one.controller.params["q_cutoff_hz"] = q[i].into();
        one.controller.params["k_p"] = k_p[i].into();
        let cfg = dir.path().join(format!("conv1_axis{i}.ron"));
        std::fs::write(&cfg, one.to_ron().unwrap()).unwrap();
        let trace = dir.path().join(format!("conv1_axis{i}.csv"));
        run(&cfg, &trace);
        assert_axis_is(&three_cols, i, &columns(&trace));
    }
}

/// A `set` (of the whole controller or of one task) with a per-joint list of the wrong
/// length on a running three-axis bench is refused before it reaches the loop: the error
/// names the parameter, the values given and the joints, it is a refused incident and a
/// recorded event, and the controller keeps its parameters. A list of the right length
/// applies.
#[test]
fn a_set_with_a_list_of_the_wrong_length_is_refused_on_a_running_bench() {
    use backdrive_core::control::Request;
    use serde_json::json;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("r.mcap");
    let bench = Bench::start(
        "examples/three_axes_chained.ron",
        &["--duration", "36000", "--record", rec.to_str().unwrap()],
    );
    let set_task = |task: &str, params| Request::SetTask {
        task: task.into(),
        params,
    };
    let e = bench.refusal(set_task("law", json!({"k_p": [3.0, 2.5]})));
    assert!(
        e.contains("`k_p` lists 2 values but the bench has 3 joints"),
        "{e}"
    );
    let e = bench.refusal(set_task(
        "observer",
        json!({"q_cutoff_hz": [1.0, 2.0, 3.0, 4.0]}),
    ));
    assert!(
        e.contains("`q_cutoff_hz` lists 4 values but the bench has 3 joints"),
        "{e}"
    );
    let e = bench.refusal(Request::SwitchTask {
        task: "law".into(),
        plugin: "impedance_law".into(),
        params: json!({"k_p": 3.0, "d_model": [0.0, 0.0]}),
    });
    assert!(e.contains("`d_model` lists 2 values"), "{e}");
    let st = bench.status();
    assert_eq!(st.refused, 3);
    assert_eq!(
        st.tasks[1].params["k_p"],
        json!([3.0, 2.5, 3.5]),
        "unchanged"
    );
    let done = bench.change(set_task("law", json!({"k_p": [2.0, 2.5, 3.0]})));
    assert_eq!(done.params["k_p"], json!([2.0, 2.5, 3.0]));
    assert_eq!(
        bench.status().tasks[1].params["k_p"],
        json!([2.0, 2.5, 3.0])
    );
    let v = bench.stop();
    let refused: Vec<&str> = v["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["kind"] == "refused")
        .map(|i| i["detail"].as_str().unwrap())
        .collect();
    assert_eq!(refused.len(), 3, "{v}");
    assert!(refused[0].contains("`k_p` lists 2 values"), "{refused:?}");
    assert_eq!(v["result"]["scheduler"]["refused_changes"], 3);
    let out = Reaped::spawn(backdrive(&["info", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let info: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(info["events"], 4, "3 refusals and the set: {info}");
}

/// The same on a running three-axis bench of one controller: a whole-controller `set`.
#[test]
fn a_whole_controller_set_with_a_list_of_the_wrong_length_is_refused() {
    let bench = Bench::start("examples/three_axes.ron", &["--duration", "36000"]);
    let e = bench.refusal(set(serde_json::json!({"k_d": [0.2, 0.2]})));
    assert!(
        e.contains("`k_d` lists 2 values but the bench has 3 joints"),
        "{e}"
    );
    assert_eq!(bench.status().active.params["k_d"], 0.243, "unchanged");
    let done = bench.change(set(serde_json::json!({"k_d": [0.2, 0.25, 0.3]})));
    assert_eq!(done.params["k_d"], serde_json::json!([0.2, 0.25, 0.3]));
    let v = bench.stop();
    assert_eq!(v["result"]["scheduler"]["refused_changes"], 1);
}
