//! Bit-exact replay of a real-time recording: the replay feeds the samples the controller
//! stepped on, with their cycle numbers, so the skipped counts and step contexts are the live
//! run's. Skipped samples are forced by the driver's fault injection, not left to luck.

use backdrive_e2e::*;
use backdrive_tools::recording::Recording;

/// Every 10th sample withheld by the plant simulator.
const DROP_EVERY: u64 = 10;

#[test]
fn a_real_time_recording_with_skipped_samples_replays_bit_identically() {
    let dir = scratch("replay-rt");
    let rec = dir.join("rt.mcap");
    let drop = format!("inject.drop_sample_every={DROP_EVERY}");
    // 1 kHz, 0.5 s: the load step (0.05 s to 0.25 s) moves the plant, so the proposed
    // controller's derivative (which divides by the step's interval) is far from zero.
    let v = run_json(
        "paper/proposed.ron",
        &realtime_1khz(&[
            "--duration",
            "0.5",
            "--set",
            &drop,
            "--record",
            rec.to_str().unwrap(),
        ]),
    );
    assert_eq!(v["result"]["recording"]["finalized"], true, "{v}");

    // The recording really has skipped cycles: none stepped where a sample was withheld, and
    // the next stepped cycle says so.
    let r = Recording::read(&rec).unwrap();
    let n: u64 = 500;
    let withheld: Vec<u64> = (1..n - 1)
        .filter(|k| k.is_multiple_of(DROP_EVERY))
        .collect();
    for k in &withheld {
        assert!(
            !r.sensor.iter().any(|s| s.cycle == *k),
            "sample {k} was withheld"
        );
        let next = r
            .stats
            .iter()
            .find(|s| s.cycle > *k)
            .expect("a later cycle");
        assert!(
            next.skipped >= 1,
            "cycle {} after withheld {k}: {next:?}",
            next.cycle
        );
    }
    let skipped: u64 = r.stats.iter().map(|s| u64::from(s.skipped)).sum();
    assert!(skipped >= withheld.len() as u64, "{skipped} skipped");
    let stepped = r.stats.len();
    assert!(r.truth.len() as u64 == n, "every cycle has ground truth");

    let out = Reaped::spawn(backdrive(&["replay", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let same: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(same["recording_kind"], "realtime", "{same}");
    assert_eq!(same["stepped_samples"], stepped as u64);
    assert_eq!(same["skipped_samples"], skipped);
    assert_eq!(same["cycles"], stepped as u64);
    assert_eq!(same["bit_identical"], true, "{same}");
    assert!(same["first_difference_cycle"].is_null());

    // The comparison can fail: other gains give other commands after the load step.
    let out = Reaped::spawn(backdrive(&[
        "replay",
        rec.to_str().unwrap(),
        "--json",
        "--params",
        "(k_p: 40.0)",
    ]))
    .wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let changed: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(changed["identical"], false, "{changed}");

    // The text output says what kind of recording it replays.
    let out = Reaped::spawn(backdrive(&["replay", rec.to_str().unwrap()])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(
        out.stdout.contains(&format!(
            "real time: {stepped} stepped samples, {skipped} skipped"
        )),
        "{}",
        out.stdout
    );
    assert!(out.stdout.contains("bit-identical"), "{}", out.stdout);
}

#[test]
fn a_lockstep_recording_replays_as_lockstep() {
    let dir = scratch("replay-lock");
    let rec = dir.join("l.mcap");
    run_json(
        "paper/1khz/proposed.ron",
        &["--duration", "0.1", "--record", rec.to_str().unwrap()],
    );
    let out = Reaped::spawn(backdrive(&["replay", rec.to_str().unwrap(), "--json"])).wait(TIMEOUT);
    assert!(out.status.success(), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(v["recording_kind"], "lockstep", "{v}");
    assert_eq!(
        (v["stepped_samples"].as_u64(), v["skipped_samples"].as_u64()),
        (Some(100), Some(0))
    );
    assert_eq!(v["bit_identical"], true, "{v}");
}

#[test]
fn dropping_samples_in_lockstep_is_a_config_error_naming_the_field() {
    let cfg = config("paper/proposed.ron");
    let out = Reaped::spawn(backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--set",
        "inject.drop_sample_every=5",
        "--instance",
        &instance("inject-lock"),
    ]))
    .wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(1), "{}", out.stderr);
    assert!(
        out.stderr.contains("inject.drop_sample_every") && out.stderr.contains("Lockstep"),
        "{}",
        out.stderr
    );
}
