//! The paper's Section IV scenario through real processes (plant simulator + scheduler +
//! plug-in), in lockstep so the numbers do not depend on the machine's load.

use backdrive_e2e::*;

fn f(v: &serde_json::Value, path: &str) -> f64 {
    let mut n = v;
    for p in path.split('.') {
        n = &n[p];
    }
    n.as_f64()
        .unwrap_or_else(|| panic!("{path} missing in {v}"))
}

fn check_proposed(v: &serde_json::Value, cycles: f64) {
    assert_eq!(f(v, "result.scheduler.cycles"), cycles);
    assert_eq!(f(v, "result.plant.cycles"), cycles);
    let eps = f(v, "result.plant.backlash_eps");
    let max_dtheta = f(v, "result.plant.max_abs_dtheta");
    assert!(max_dtheta < eps, "max |Δθ| {max_dtheta} >= ε {eps}");
    assert!(
        max_dtheta > 0.1 * eps,
        "the disturbance barely moved the load: {max_dtheta}"
    );
    let peak = f(v, "result.plant.omega_model_peak");
    let err = f(v, "result.plant.omega_l_max_error");
    assert!(peak > 1.0, "model peak {peak}");
    assert!(
        err < 0.01 * peak,
        "ω_L error {err} >= 1% of model peak {peak}"
    );
}

#[test]
fn proposed_keeps_backlash_and_follows_model_at_10khz() {
    let v = run_json("paper/proposed.ron", &[]);
    check_proposed(&v, 5000.0);
    assert_eq!(v["result"]["scheduler"]["controller"], "pd_torsional");
    assert_eq!(f(&v, "result.scheduler.faults"), 0.0);
    // The loop allocates nothing itself; iceoryx2 0.10 allocates one Rc per loan, served from
    // the real-time pool (unrecorded, the loop publishes only the command: one per cycle,
    // counted from the second cycle on); a few reach the allocator when a peer connects or
    // disconnects.
    let allocs = f(&v, "result.scheduler.rt_allocations");
    assert!(allocs <= 16.0, "{allocs}");
    let pooled = f(&v, "result.scheduler.rt_pooled_allocations");
    assert!((4999.0..=4999.0 + 8.0).contains(&pooled), "{pooled}");
}

#[test]
fn proposed_keeps_backlash_and_follows_model_at_1khz() {
    let v = run_json("paper/proposed.ron", &["--set", "rate_hz=1000"]);
    check_proposed(&v, 500.0);
    assert_eq!(v["overrides"][0], "rate_hz=1000");
}

#[test]
fn none_leaves_backlash_and_lags_the_model() {
    let v = run_json("paper/none.ron", &[]);
    assert_eq!(f(&v, "result.scheduler.cycles"), 5000.0);
    assert_eq!(v["result"]["scheduler"]["controller"], "none");
    let eps = f(&v, "result.plant.backlash_eps");
    assert!(f(&v, "result.plant.max_abs_dtheta") > eps);
    let peak = f(&v, "result.plant.omega_model_peak");
    let got = f(&v, "result.plant.omega_l_peak");
    assert!(
        got < 0.6 * peak,
        "uncontrolled ω_L peak {got} vs model {peak}"
    );
}

/// Halving the RK4 substep changes ω_L by less than 1e-5 rad/s over the closed-loop scenario.
#[test]
fn substep_halving_changes_omega_l_by_less_than_1e_5() {
    let dir = scratch("substep");
    let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
    run_json("paper/proposed.ron", &["--trace", a.to_str().unwrap()]);
    run_json(
        "paper/proposed.ron",
        &[
            "--trace",
            b.to_str().unwrap(),
            "--set",
            "plant.max_substep_s=0.5e-5",
        ],
    );
    let (wa, wb) = (column(&a, "omega_l"), column(&b, "omega_l"));
    assert_eq!(wa.len(), 5000);
    assert_eq!(wa.len(), wb.len());
    let worst = wa
        .iter()
        .zip(&wb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "max |Δω_L| {worst:e}");
}

#[test]
fn trace_has_the_documented_columns_and_one_row_per_cycle() {
    let dir = scratch("trace");
    let t = dir.join("t.csv");
    let v = run_json(
        "paper/proposed.ron",
        &["--trace", t.to_str().unwrap(), "--set", "rate_hz=1000"],
    );
    let text = std::fs::read_to_string(&t).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 500);
    for (k, r) in rows.iter().enumerate() {
        assert!((r[0] - k as f64 * 1e-3).abs() < 1e-12, "t at row {k}");
        assert!((r[5] - (r[1] - r[2])).abs() < 1e-15, "dtheta at row {k}");
        assert!(r.iter().all(|x| x.is_finite()), "row {k}: {r:?}");
    }
    // d_L rises after the step at 0.05 s, through the 500 Hz low-pass.
    assert_eq!(rows[50][9], 0.0);
    assert!(rows[60][9] > 0.019 && rows[60][9] <= 0.02);
    // The summary's max |Δθ| is the trace's.
    let max = rows.iter().map(|r| r[5].abs()).fold(0.0, f64::max);
    assert_eq!(
        max,
        v["result"]["plant"]["max_abs_dtheta"].as_f64().unwrap()
    );
}
