//! The pass-through driver through real processes: each command comes back, bit for bit, in
//! the next sample's `joints[0].motor_torque` (see `backdrive_core::passthrough`).

use backdrive_e2e::*;
use backdrive_tools::recording::Recording;
use std::path::Path;

/// A fixed-torque controller swapped twice, so the blends between 1 and 2 mNm give commands
/// that are not round numbers.
const CONFIG: &str = r#"(
    rate_hz: 10000.0,
    mode: Lockstep,
    duration_s: 0.05,
    controller: (plugin: "test_const_a"),
    schedule: [
        (cycle: 100, change: Switch((plugin: "test_const_b"))),
        (cycle: 300, change: Switch((plugin: "test_const_a"))),
    ],
)
"#;

/// Runs `CONFIG` with the pass-through driver and a recording; returns the run's JSON and
/// the recording.
fn run_recorded(dir: &Path, extra: &[&str]) -> (serde_json::Value, Recording) {
    let cfg = dir.join("passthrough.ron");
    std::fs::write(&cfg, CONFIG).unwrap();
    let rec = dir.join("p.mcap");
    let inst = instance("pass");
    let mut args = vec![
        "run",
        cfg.to_str().unwrap(),
        "--driver",
        "passthrough",
        "--record",
        rec.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
    ];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(out.status.success(), "{}\n{}", out.status, out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    (v, Recording::read(&rec).unwrap())
}

#[test]
fn lockstep_every_sample_echoes_the_previous_command_bit_for_bit() {
    let dir = scratch("pass-lock");
    let (v, r) = run_recorded(&dir, &[]);
    let result = &v["result"];
    assert_eq!(result["driver"], "passthrough");
    assert!(result.get("plant").is_none(), "no plant metrics: {result}");
    assert_eq!(result["driver_report"]["cycles"], 500);
    // Lockstep has no clock to be late against.
    assert_eq!(result["driver_report"]["tick_lateness"]["count"], 0);
    assert!(
        result["driver_report"]
            .get("tick_lateness_counts")
            .is_none()
    );
    assert_eq!((r.sensor.len(), r.command.len()), (500, 500));
    assert!(
        r.truth.is_empty(),
        "the pass-through driver has no ground truth"
    );
    assert_eq!(
        r.sensor[0].joints[0].motor_torque.to_bits(),
        0.0f64.to_bits()
    );
    for (k, (c, s)) in r.command.iter().zip(&r.sensor[1..]).enumerate() {
        assert_eq!((c.cycle, s.cycle), (k as u64, k as u64 + 1));
        assert_eq!(
            s.joints[0].motor_torque.to_bits(),
            c.torque_ref[0].to_bits(),
            "sample {} does not echo command {k}",
            s.cycle
        );
        assert_eq!(s.time, s.cycle as f64 * 1e-4);
    }
    // The echo was of something: constant parts and the blends in between.
    let mut torques: Vec<u64> = r
        .command
        .iter()
        .map(|c| c.torque_ref[0].to_bits())
        .collect();
    torques.sort_unstable();
    torques.dedup();
    assert!(torques.len() > 10, "{} distinct torques", torques.len());
}

#[test]
fn real_time_samples_echo_the_command_they_answer_unless_flagged_missed() {
    let dir = scratch("pass-rt");
    let (v, r) = run_recorded(&dir, &realtime_1khz(&["--duration", "0.5"]));
    assert_eq!(v["result"]["driver"], "passthrough");
    // The driver timed every tick it ran, and says so in its report.
    let d = &v["result"]["driver_report"];
    assert_eq!(d["cycles"], 500, "{d}");
    assert_eq!(d["tick_lateness"]["count"], 500, "{d}");
    assert_eq!(d["tick_lateness_counts"]["count"], 500, "{d}");
    let by_cycle: std::collections::BTreeMap<u64, f64> = r
        .command
        .iter()
        .map(|c| (c.cycle, c.torque_ref[0]))
        .collect();
    let mut checked = 0;
    for s in &r.sensor[1..] {
        let missed = s.status & backdrive_core::sample::SENSOR_COMMAND_MISSED != 0;
        if let (false, Some(t)) = (missed, by_cycle.get(&(s.cycle - 1))) {
            assert_eq!(s.joints[0].motor_torque.to_bits(), t.to_bits(), "{s:?}");
            checked += 1;
        }
    }
    // 0.5 s at 1 kHz: most of the 499 answered samples arrive in time even on a loaded VM.
    assert!(checked > 100, "only {checked} samples checked");
}
