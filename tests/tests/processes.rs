//! Process-level behaviour: config errors, handshake timeouts, signals and clean-up,
//! real-time mode.

use backdrive_e2e::*;
use std::time::Duration;

#[test]
fn bad_config_names_file_position_and_field() {
    let dir = scratch("badcfg");
    let p = dir.join("bad.ron");
    std::fs::write(
        &p,
        "(\n  rate_hz: 1000.0,\n  mode: Lockstep,\n  duration_s: 0.1,\n  plant: (j_mm: 1.0),\n  controller: (plugin: \"none\"),\n)\n",
    )
    .unwrap();
    let out = Reaped::spawn(backdrive(&["run", p.to_str().unwrap()])).wait(TIMEOUT);
    assert!(!out.status.success());
    assert!(out.stderr.contains("bad.ron:5:"), "{}", out.stderr);
    assert!(out.stderr.contains("j_mm"), "{}", out.stderr);

    let out = Reaped::spawn(backdrive(&[
        "run",
        config("paper/proposed.ron").to_str().unwrap(),
        "--set",
        "plant.k=-3",
    ]))
    .wait(TIMEOUT);
    assert!(!out.status.success());
    assert!(out.stderr.contains("plant.k"), "{}", out.stderr);
}

fn short_timeout_config(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(config("paper/proposed.ron"))
        .unwrap()
        .replacen(
            "rate_hz: 10000.0,",
            "rate_hz: 10000.0, startup_timeout_s: 1.0,",
            1,
        );
    let p = dir.join("short.ron");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn scheduler_without_driver_times_out_with_a_clear_error() {
    let dir = scratch("nodriver");
    let cfg = short_timeout_config(&dir);
    let inst = instance("nodriver");
    let mut cmd = std::process::Command::new(bin_dir().join("backdrive-scheduler"));
    cmd.args(["--config", cfg.to_str().unwrap(), "--instance", &inst]);
    let out = Reaped::spawn(cmd).wait(TIMEOUT);
    assert!(!out.status.success());
    let want = format!("no driver appeared on `backdrive/{inst}/sensor`");
    assert!(out.stderr.contains(&want), "{}", out.stderr);
    assert!(
        backdrive_core::transport::services_of(&inst)
            .unwrap()
            .is_empty()
    );

    let mut cmd = std::process::Command::new(bin_dir().join("backdrive-plant-sim"));
    cmd.args(["--config", cfg.to_str().unwrap(), "--instance", &inst]);
    let out = Reaped::spawn(cmd).wait(TIMEOUT);
    assert!(!out.status.success());
    assert!(
        out.stderr.contains("no scheduler answered"),
        "{}",
        out.stderr
    );
}

#[test]
fn sigterm_shuts_down_cleanly_and_leaves_no_services() {
    let inst = instance("sig");
    let cfg = config("paper/proposed.ron");
    let child = Reaped::spawn(backdrive(&[
        "run",
        cfg.to_str().unwrap(),
        "--json",
        "--instance",
        &inst,
        "--mode",
        "realtime",
        "--duration",
        "600",
        "--set",
        "rate_hz=1000",
    ]));
    // Wait until the bench's services exist, i.e. both processes are up.
    let t = std::time::Instant::now();
    while backdrive_core::transport::services_of(&inst).unwrap().len() < 5 {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "bench never came up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // Stopped once its loop has answered a cycle.
    wait_for_cycle(&inst, 1, TIMEOUT);
    child.signal(libc::SIGTERM);
    let out = child.wait(TIMEOUT);
    assert_eq!(out.status.code(), Some(130), "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(v["result"]["scheduler"]["interrupted"], true);
    assert!(v["result"]["scheduler"]["cycles"].as_u64().unwrap() > 0);
    assert!(
        backdrive_core::transport::services_of(&inst)
            .unwrap()
            .is_empty(),
        "stale services: {:?}",
        backdrive_core::transport::services_of(&inst)
    );
}

#[test]
fn realtime_1khz_run_completes() {
    let v = run_json(
        "paper/proposed.ron",
        &[
            "--mode",
            "realtime",
            "--set",
            "rate_hz=1000",
            "--duration",
            "0.5",
        ],
    );
    let s = &v["result"]["scheduler"];
    assert_eq!(s["mode"], "Realtime");
    // Every cycle is either answered or counted as skipped; none vanish.
    let answered = s["cycles"].as_u64().unwrap();
    let skipped = s["stale_samples"].as_u64().unwrap();
    assert_eq!(answered + skipped, 500, "{s}");
    assert_eq!(v["result"]["plant"]["cycles"], 500);
    assert!(s["lateness"]["count"].as_u64().unwrap() == answered);
}
