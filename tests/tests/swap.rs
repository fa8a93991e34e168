//! Hot swap and parameter changes while the plant keeps running, through real processes.

use backdrive_core::abi::CreateInfo;
use backdrive_core::control::{Answer, ChangeOp, ControllerState, Request};
use backdrive_core::loader::Plugin;
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_e2e::*;
use serde_json::json;

fn pd() -> serde_json::Value {
    json!({"k_p": 31.2, "k_d": 0.243, "derivative_cutoff_hz": 1000.0})
}

#[test]
fn two_hundred_swaps_and_parameter_changes_at_10khz_lockstep() {
    let dir = scratch("swaps");
    let trace = dir.join("t.csv");
    let bench = Bench::start(
        "paper/proposed.ron",
        &[
            "--duration",
            "36000",
            "--set",
            SINE_LOAD,
            "--trace",
            trace.to_str().unwrap(),
        ],
    );
    let mut swaps = Vec::new();
    let mut sets = Vec::new();
    for i in 0..200 {
        let (plugin, params, change) = if i % 2 == 0 {
            (
                "impedance_force",
                json!({"k_p": 3.0}),
                json!({"k_p": 2.5 + 0.001 * i as f64}),
            )
        } else {
            ("pd_torsional", pd(), json!({"k_p": 30.0 + 0.01 * i as f64}))
        };
        let a = bench.change(switch(plugin, params));
        assert_eq!(
            (a.op, a.plugin.as_str()),
            (ChangeOp::Switch, plugin),
            "swap {i}"
        );
        swaps.push(a.active_cycle);
        let b = bench.change(set(change.clone()));
        assert_eq!(b.op, ChangeOp::Set, "set {i}");
        // Merged onto the swapped-in controller's parameters: only k_p changed.
        let mut merged = a.params.clone();
        merged["k_p"] = change["k_p"].clone();
        assert_eq!(b.params, merged, "set {i}");
        assert!(b.active_cycle >= b.requested_cycle.unwrap());
        sets.push(b.active_cycle);
        // The scheduler's status counts both changes and reports the merged parameters active.
        let st = bench.status();
        assert_eq!(
            (st.swaps, st.param_changes),
            (i as u64 + 1, i as u64 + 1),
            "after change {i}: {st:?}"
        );
        assert_eq!(
            (st.active.plugin.as_str(), &st.active.params),
            (plugin, &merged),
            "after change {i}"
        );
    }
    let v = bench.stop();
    let s = &v["result"]["scheduler"];
    assert_eq!(s["swaps"], 200, "{s}");
    assert_eq!(s["param_changes"], 200, "{s}");
    assert_eq!(s["refused_changes"], 0, "{s}");
    assert_eq!(s["faults"], 0, "{s}");
    assert_eq!(s["final_controller"], "pd_torsional");
    // 400 changes applied on the loop thread without an allocation of our own: only
    // iceoryx2's one per loan (one per cycle, the command; served from the real-time pool) and
    // a few when a peer disconnects at the end (an allocation per change would add hundreds).
    let cycles = s["cycles"].as_u64().unwrap();
    let allocs = s["rt_allocations"].as_u64().unwrap();
    assert!(allocs <= 16, "{allocs}: {s}");
    let pooled = s["rt_pooled_allocations"].as_u64().unwrap();
    assert!(
        (cycles - 1..=cycles - 1 + 8).contains(&pooled),
        "{pooled}: {s}"
    );

    // No gap: one trace row per cycle, each with the command the plant received for it.
    let t = column(&trace, "t");
    let u = column(&trace, "torque_ref");
    let n = u.len();
    assert!(
        n as u64 >= s["cycles"].as_u64().unwrap() - 1 && n > 1000,
        "{n} rows"
    );
    for (k, tk) in t.iter().enumerate() {
        assert!((tk - k as f64 * 1e-4).abs() < 1e-9, "row {k}: t = {tk}");
    }
    let answered = n - 1; // the run was stopped; the last row may have no command yet
    assert!(
        u[..answered].iter().all(|x| x.is_finite()),
        "a cycle without command"
    );
    assert!(*swaps.last().unwrap() < answered as u64);

    // Continuity: at a swap the command continues the old controller's output exactly (the
    // blend starts from it), so the jump there is no larger than an ordinary cycle-to-cycle
    // change. "Ordinary" is every cycle that is not a swap or a parameter change (those are
    // applied directly: a gain change moves the output by ΔK times the state).
    let mut special = vec![false; n];
    for &c in &swaps {
        special[c as usize] = true;
    }
    for &c in &sets {
        special[c as usize] = true;
    }
    let step = |k: usize| (u[k] - u[k - 1]).abs();
    let normal = (1..answered)
        .filter(|&k| !special[k])
        .map(step)
        .fold(0.0, f64::max);
    // A swap that landed on cycle 0 (the bench answers requests before its first sample) has
    // no previous command to continue.
    let worst_swap = swaps
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| step(c as usize))
        .fold(0.0, f64::max);
    eprintln!(
        "largest ordinary cycle-to-cycle change {normal:.4} Nm, largest at a swap {worst_swap:.4} Nm"
    );
    for &c in swaps.iter().filter(|&&c| c > 0) {
        let c = c as usize;
        assert!(
            step(c) <= normal + 1e-12,
            "swap at {c}: jump {} > ordinary {normal}",
            step(c)
        );
    }
}

fn sample_from_trace(
    theta_m: f64,
    theta_l: f64,
    torque_motor: f64,
    d_l: f64,
    k: usize,
) -> SensorSample {
    let mut s = SensorSample {
        cycle: k as u64,
        time: k as f64 * 1e-4,
        joint_count: 1,
        ..Default::default()
    };
    s.joints[0].motor_angle = backdrive_plant_sim::model::quantise(theta_m, Some(20));
    s.joints[0].load_angle = backdrive_plant_sim::model::quantise(theta_l, Some(20));
    s.joints[0].motor_torque = torque_motor;
    s.joints[0].force = d_l;
    s
}

/// A scheduled swap at cycle N: the commands equal, cycle by cycle, the old controller's
/// before N and those of the new controller started from the same state after N.
#[test]
fn swap_at_cycle_n_equals_old_then_new_controller() {
    let dir = scratch("swapn");
    let trace = dir.join("t.csv");
    let n_swap = 2000usize;
    run_json(
        "paper/proposed.ron",
        &[
            "--trace",
            trace.to_str().unwrap(),
            "--set",
            "blend_cycles=0",
            "--set",
            "schedule=[(cycle: 2000, change: Switch((plugin: \"impedance_force\", params: (k_p: 3.0))))]",
        ],
    );
    let col = |n: &str| column(&trace, n);
    let (tm, tl, tq, dl, u) = (
        col("theta_m"),
        col("theta_l"),
        col("torque_motor"),
        col("d_l"),
        col("torque_ref"),
    );
    let samples: Vec<SensorSample> = (0..u.len())
        .map(|k| sample_from_trace(tm[k], tl[k], tq[k], dl[k], k))
        .collect();
    let info = CreateInfo {
        period_s: 1e-4,
        joint_count: 1,
        reserved: 0,
    };
    let old = Plugin::load(&bin_dir().join("libpd_torsional.so")).unwrap();
    let new = Plugin::load(&bin_dir().join("libimpedance_force.so")).unwrap();
    let mut a = old.create(&info, &pd().to_string()).unwrap();
    a.start(&[], None).unwrap();
    let mut last = ActuatorCommand::default();
    for k in 0..n_swap {
        let mut c = ActuatorCommand::answering(&samples[k]);
        a.step(&samples[k], &mut c).unwrap();
        assert_eq!(c.torque_ref[0], u[k], "old controller differs at cycle {k}");
        last = c;
    }
    let mut b = new.create(&info, r#"{"k_p": 3.0}"#).unwrap();
    b.start_rt(&samples[n_swap - 4..n_swap], &last).unwrap();
    for k in n_swap..u.len() {
        let mut c = ActuatorCommand::answering(&samples[k]);
        b.step(&samples[k], &mut c).unwrap();
        assert_eq!(c.torque_ref[0], u[k], "new controller differs at cycle {k}");
    }
}

#[test]
fn refused_changes_leave_the_loop_running_unchanged() {
    let bench = Bench::start("paper/proposed.ron", &["--duration", "36000"]);
    let cycle = |b: &Bench| b.status().cycle;
    let cases = [
        (switch("no_such_plugin", json!({})), "libno_such_plugin.so"),
        (switch("test_bad_abi", json!({})), "built for ABI version 1"),
        (set(json!({"k_p": -3.0})), "k_p"),
        (set(json!({"kq": 1.0})), "kq"),
        (
            switch("test_panic", json!({"panic_at": 0, "fail_create": true})),
            "fail_create is set",
        ),
        (switch("pd_torsional", json!({"k_p": 1.0})), "k_d"),
    ];
    for (req, reason) in cases {
        let before = cycle(&bench);
        let e = bench.refusal(req);
        assert!(e.contains(reason), "{e} should mention {reason}");
        let t = std::time::Instant::now();
        while cycle(&bench) <= before {
            assert!(
                t.elapsed() < TIMEOUT,
                "the loop did not go on after a refusal (cycle {before})"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let st = bench.status();
        assert_eq!(st.active.plugin, "pd_torsional");
        assert_eq!(st.active.params, pd());
        assert_eq!(st.active.state, ControllerState::Active);
    }
    let Answer::List(list) = bench.ask(Request::List) else {
        panic!("list was not answered with a listing")
    };
    assert_eq!(list.loaded.len(), 1, "{list:?}");
    assert_eq!(list.loaded[0].plugin, "pd_torsional");
    assert_eq!(list.loaded[0].state, ControllerState::Active);
    let find = |name: &str| list.available.iter().find(|p| p.name == name).unwrap();
    assert_eq!(find("pd_torsional").abi, "ok");
    assert_eq!(
        find("pd_torsional").controller.as_deref(),
        Some("pd_torsional")
    );
    let bad = find("test_bad_abi");
    assert!(bad.abi.contains("built for ABI version 1"), "{bad:?}");
    assert_eq!(bad.controller, None);
    // Test fixtures are marked, and the text listing shows only the real plug-ins.
    assert!(bad.fixture && !find("pd_torsional").fixture);
    let text = Reaped::spawn(backdrive(&["list", "--instance", &bench.instance])).wait(TIMEOUT);
    assert!(text.status.success(), "{}", text.stderr);
    assert!(
        text.stdout.contains("available  pd_torsional"),
        "{}",
        text.stdout
    );
    assert!(!text.stdout.contains("available  test_"), "{}", text.stdout);
    assert!(
        text.stdout.contains("test fixtures `test_*` not shown"),
        "{}",
        text.stdout
    );
    let v = bench.stop();
    let s = &v["result"]["scheduler"];
    assert_eq!(s["swaps"], 0);
    assert_eq!(s["refused_changes"], 6);
    assert_eq!(s["faults"], 0);
}

#[test]
fn a_rebuilt_plugin_is_reloaded_without_restart() {
    let dir = scratch("reload");
    let plug = dir.join("plugins");
    std::fs::create_dir_all(&plug).unwrap();
    let target = plug.join("libtest_const.so");
    std::fs::copy(bin_dir().join("libtest_const_a.so"), &target).unwrap();
    let trace = dir.join("t.csv");
    let dirs = format!("plugin_dirs=[\"{}\"]", plug.display());
    let bench = Bench::start(
        "paper/proposed.ron",
        &[
            "--duration",
            "36000",
            "--set",
            &dirs,
            "--set",
            "blend_cycles=0",
            "--trace",
            trace.to_str().unwrap(),
        ],
    );
    let first = bench.change(switch("test_const", json!({}))).active_cycle as usize;
    // "Rebuild": a new file at the same path with a different constant.
    std::fs::remove_file(&target).unwrap();
    std::fs::copy(bin_dir().join("libtest_const_b.so"), &target).unwrap();
    let second = bench.change(switch("test_const", json!({}))).active_cycle as usize;
    let third = bench.change(switch("pd_torsional", pd())).active_cycle as usize;
    // Each build ran at least one cycle (an empty range would check nothing).
    assert!(
        first < second && second < third,
        "swaps at {first}, {second}, {third}"
    );
    wait_for_cycle(&bench.instance, third as u64 + 10, TIMEOUT);
    bench.stop();
    let u = column(&trace, "torque_ref");
    assert!(u.len() > third, "{} rows, last swap at {third}", u.len());
    assert!(u[first..second].iter().all(|&x| x == 1e-3), "old build");
    assert!(
        u[second..third].iter().all(|&x| x == 2e-3),
        "new build after reload"
    );
}

#[test]
fn swaps_from_another_process_in_realtime_at_1khz() {
    let bench = Bench::start(
        "paper/proposed.ron",
        &[
            "--mode",
            "realtime",
            "--set",
            "rate_hz=1000",
            "--duration",
            "600",
            "--set",
            SINE_LOAD,
        ],
    );
    for i in 0..10 {
        let (plugin, params) = if i % 2 == 0 {
            ("impedance_force", "(k_p: 0.6)".to_string())
        } else {
            (
                "pd_torsional",
                "(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)".to_string(),
            )
        };
        let out = Reaped::spawn(backdrive(&[
            "switch",
            plugin,
            "--params",
            &params,
            "--instance",
            &bench.instance,
            "--json",
        ]))
        .wait(TIMEOUT);
        assert!(out.status.success(), "{}", out.stderr);
        match Answer::from_json(out.stdout.trim()).unwrap() {
            Answer::Done(d) => assert_eq!((d.op, d.plugin.as_str()), (ChangeOp::Switch, plugin)),
            other => panic!("switch {i} answered {other:?}"),
        }
    }
    let out = Reaped::spawn(backdrive(&[
        "status",
        "--instance",
        &bench.instance,
        "--json",
    ]))
    .wait(TIMEOUT);
    let Answer::Status(st) = Answer::from_json(out.stdout.trim()).unwrap() else {
        panic!("status answered {}", out.stdout)
    };
    assert_eq!(st.swaps, 10);
    assert_eq!(st.active.plugin, "pd_torsional");
    let v = bench.stop();
    assert_eq!(v["result"]["scheduler"]["swaps"], 10);
    assert!(v["result"]["plant"]["cycles"].as_u64().unwrap() > 10);
}
