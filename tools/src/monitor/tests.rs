//! The model fed with known samples, and frames drawn from it with ratatui's `TestBackend`.

use super::state::{MAX_POINTS, STATUS_FAILURES_TO_END};
use super::*;
use backdrive_core::control::{ActiveStatus, ControlEvent, ControllerState, Event, Status};
use backdrive_core::sample::{GroundTruth, LoopStats, SENSOR_LAST, STATS_MISSED, SensorSample};
use serde_json::json;

const RATE: f64 = 1000.0;
const EPS: f64 = 0.006;

fn status(params: serde_json::Value, missed: u64) -> Status {
    Status {
        instance: "demo".into(),
        rate_hz: RATE,
        mode: "Realtime".into(),
        joints: 1,
        cycle: 999,
        cycles: 1000,
        missed_deadlines: missed,
        faults: 1,
        first_fault: Some((321, "panic in controller 'x': boom".into())),
        max_compute_us: 12.5,
        max_change_compute_us: 3.0,
        swaps: 2,
        param_changes: 3,
        refused: 0,
        active: ActiveStatus {
            plugin: "pd_torsional".into(),
            file: "/p/libpd_torsional.so".into(),
            params,
            since_cycle: 0,
            state: ControllerState::Active,
        },
        fallback: None,
        tasks: Vec::new(),
        driver: [("plant".into(), json!({"backlash_eps": EPS, "k": 1000.0}))].into(),
    }
}

fn sensor(cycle: u64, dtheta: f64, status: u32) -> SensorSample {
    let mut s = SensorSample {
        cycle,
        time: cycle as f64 / RATE,
        joint_count: 1,
        status,
        ..Default::default()
    };
    s.joints[0].motor_angle = 1.0 + dtheta;
    s.joints[0].load_angle = 1.0;
    s
}

fn truth(cycle: u64, dtheta: f64, omega_l: f64) -> GroundTruth {
    let mut g = GroundTruth {
        cycle,
        time: cycle as f64 / RATE,
        joint_count: 1,
        ..Default::default()
    };
    g.joints[0].theta_m = 0.5 + dtheta;
    g.joints[0].theta_l = 0.5;
    g.joints[0].omega_l = omega_l;
    g.joints[0].omega_model = omega_l;
    g
}

/// 1000 cycles at 1 kHz: Δθ up to 4 mrad, lateness k µs in cycle k-1, cycles 100, 200 and
/// 300 missed, a parameter change at cycle 500.
fn fed() -> MonitorState {
    let mut s = MonitorState::new("demo", 1.0, RATE);
    s.on_status(status(json!({"k_p": 40.0, "k_d": 0.3}), 7));
    for k in 0..1000u64 {
        let d = 0.004 * (k as f64 * 0.01).sin();
        s.on_sensor(&sensor(k, d, 0));
        s.on_truth(&truth(k, d, 0.25));
        let missed = [100, 200, 300].contains(&k);
        s.on_stats(&LoopStats {
            cycle: k,
            t_start_ns: k * 1_000_000,
            compute_ns: 2_000,
            lateness_ns: (k + 1) * 1_000,
            flags: if missed { STATS_MISSED } else { 0 },
            skipped: 0,
        });
    }
    let set = Event::Set {
        plugin: "pd_torsional".into(),
        params: json!({"k_p": 40.0}),
        task: None,
    };
    s.on_event(
        ControlEvent::of(500, &set)
            .decode()
            .map_err(|e| e.to_string()),
    );
    let fault = Event::Fault {
        error: "panic in controller 'x': boom".into(),
        fallback: true,
    };
    s.on_event(
        ControlEvent::of(600, &fault)
            .decode()
            .map_err(|e| e.to_string()),
    );
    s
}

#[test]
fn the_model_derives_rate_percentiles_misses_and_eps_from_what_it_was_fed() {
    let s = fed();
    assert_eq!(s.eps(0), Some(EPS));
    assert_eq!(s.joints, 1);
    let late = s.lateness_us();
    assert_eq!((late.p50, late.p99, late.max), (500.0, 990.0, 1000.0));
    assert_eq!(s.compute_us().p50, 2.0);
    assert_eq!(s.window_misses(), 3);
    approx::assert_relative_eq!(s.loop_rate_hz().unwrap(), RATE, max_relative = 1e-12);
    assert!(s.dtheta_from_truth);
    approx::assert_relative_eq!(s.max_abs_dtheta(0), 0.004, max_relative = 1e-3);
    assert_eq!((s.samples, s.samples_missed), (1000, 0));
    assert!(s.ended.is_none());
}

#[test]
fn buffers_stay_bounded_and_lost_cycles_are_counted() {
    let mut s = MonitorState::new("demo", 0.1, RATE);
    for k in 0..10_000u64 {
        if k % 1000 != 999 {
            s.on_sensor(&sensor(k, 0.0, 0));
        }
        s.on_stats(&LoopStats {
            cycle: k,
            ..Default::default()
        });
    }
    assert_eq!(s.stats_cycles(), 100);
    assert!(s.dtheta(0).count() <= 101);
    assert_eq!(s.samples_missed, 9);
    // A fast bench and a long window: every n-th cycle, never more than MAX_POINTS.
    let mut s = MonitorState::new("fast", 10.0, 100_000.0);
    for k in 0..2_000_000u64 {
        s.on_truth(&truth(k, 0.0, 0.0));
    }
    let n = s.omega_l(0).count();
    assert!(n <= MAX_POINTS + 1 && n > MAX_POINTS / 2, "{n}");
}

#[test]
fn the_bench_ends_with_its_last_sample_or_when_it_stops_answering() {
    let mut s = MonitorState::new("demo", 1.0, RATE);
    s.on_sensor(&sensor(41, 0.0, SENSOR_LAST));
    assert!(s.ended.as_deref().unwrap().contains("cycle 41"));
    let mut s = MonitorState::new("demo", 1.0, RATE);
    for _ in 1..STATUS_FAILURES_TO_END {
        s.on_status_failed("timeout");
    }
    s.on_status(status(json!({}), 0));
    s.on_status_failed("timeout");
    assert!(s.ended.is_none(), "an answer in between resets the count");
    for _ in 1..STATUS_FAILURES_TO_END {
        s.on_status_failed("timeout");
    }
    assert!(s.ended.as_deref().unwrap().contains("stopped answering"));
}

#[test]
fn a_frame_shows_controller_parameters_misses_events_and_eps_bounds() {
    let frame = text::snapshot(&fed(), 120, 44);
    for want in [
        "pd_torsional (active) since cycle 0",
        "k_p = 40.0",
        "k_d = 0.3",
        "misses    7 total, 3 in window",
        "faults    1, first at cycle 321",
        "p50 500.0  p99 990.0  max 1000.0 µs",
        "1000.0 Hz measured",
        "#1 cycle 500  set pd_torsional",
        "#2 cycle 600  fault: panic in controller 'x': boom (fallback took over)",
        "±ε = ±6.000 mrad",
        // Δθ's bounds are ±2ε, so its labels read ±ε halfway.
        "12.000",
        "-12.000",
        "6.000",
        "-6.000",
        "running",
    ] {
        assert!(frame.contains(want), "no `{want}` in\n{frame}");
    }
}

#[test]
fn an_ended_bench_is_said_and_small_or_empty_states_still_draw() {
    let mut s = fed();
    s.end("the run finished (last sample, cycle 999)".into());
    let frame = text::snapshot(&s, 120, 44);
    assert!(frame.contains("bench ended: the run finished"), "{frame}");
    assert!(frame.contains("ENDED"), "{frame}");
    let empty = MonitorState::new("idle", 2.0, RATE);
    let frame = text::snapshot(&empty, 20, 20);
    assert!(frame.lines().count() == 20);
    let line = text::line(&fed());
    for want in [
        "cycle 999",
        "misses 7",
        "pd_torsional",
        "ε 6.000 mrad",
        "p99 990.0",
    ] {
        assert!(line.contains(want), "no `{want}` in {line}");
    }
}

/// A three-joint bench (ε 6, 3, 10 mrad): joint j's Δθ peaks at (j + 1) mrad, its ω_L is j.
fn three_joints() -> MonitorState {
    let mut s = MonitorState::new("three", 1.0, RATE);
    let mut st = status(json!({"k_p": 31.2}), 0);
    st.joints = 3;
    st.driver = [(
        "axes".into(),
        json!([{"plant": {"backlash_eps": 0.006}}, {"plant": {"backlash_eps": 0.003}},
               {"plant": {"backlash_eps": 0.010}}]),
    )]
    .into();
    s.on_status(st);
    for k in 0..1000u64 {
        let mut g = truth(k, 0.0, 0.0);
        g.joint_count = 3;
        for j in 0..3 {
            let x = &mut g.joints[j];
            x.theta_m = 1e-3 * (j + 1) as f64 * (k as f64 * 0.01).sin();
            x.theta_l = 0.0;
            (x.omega_l, x.omega_model) = (j as f64, j as f64);
        }
        s.on_truth(&g);
    }
    s
}

#[test]
fn every_joint_has_its_eps_its_largest_dtheta_and_its_plots() {
    let mut s = three_joints();
    assert_eq!(s.joints, 3);
    for (j, eps) in [0.006, 0.003, 0.010].into_iter().enumerate() {
        assert_eq!(s.eps(j), Some(eps));
        approx::assert_relative_eq!(
            s.max_abs_dtheta(j),
            1e-3 * (j + 1) as f64,
            max_relative = 1e-3
        );
        assert_eq!(s.omega_l(j).last().unwrap().1, j as f64);
    }
    assert!(!s.select_joint(3), "the bench has 3 joints");
    let frame = text::snapshot(&s, 120, 50);
    for want in [
        "▶ joint 0   ε 6.000 mrad   max |Δθ| 1.000 mrad",
        "joint 1   ε 3.000 mrad   max |Δθ| 2.000 mrad",
        "joint 2   ε 10.000 mrad   max |Δθ| 3.000 mrad",
        "joint 0: Δθ [mrad] against ±ε = ±6.000 mrad",
        "0–2 / Tab: plot joint (now 0)",
    ] {
        assert!(frame.contains(want), "no `{want}` in\n{frame}");
    }
    assert!(s.select_joint(2));
    let frame = text::snapshot(&s, 120, 50);
    for want in [
        "▶ joint 2",
        "joint 2: Δθ [mrad] against ±ε = ±10.000 mrad",
        "joint 2: ω_L [rad/s] (true)",
        // Δθ's bounds are ±2ε of joint 2.
        "-20.000",
    ] {
        assert!(frame.contains(want), "no `{want}` in\n{frame}");
    }
    let line = text::line(&s);
    for want in [
        "joint 0: max|Δθ| 1.000 mrad / ε 6.000 mrad  ω_L 0.0000 rad/s",
        "joint 1: max|Δθ| 2.000 mrad / ε 3.000 mrad  ω_L 1.0000 rad/s",
        "joint 2: max|Δθ| 3.000 mrad / ε 10.000 mrad  ω_L 2.0000 rad/s",
    ] {
        assert!(line.contains(want), "no `{want}` in {line}");
    }
}
