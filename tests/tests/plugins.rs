//! The plug-in boundary: ABI and layout checks, refusals, and a panicking controller.

use backdrive_core::abi::CreateInfo;
use backdrive_core::loader::{Plugin, PluginError};
use backdrive_e2e::*;

fn info() -> CreateInfo {
    CreateInfo {
        period_s: 1e-4,
        joint_count: 1,
        reserved: 0,
    }
}

#[test]
fn plugin_of_another_abi_version_is_refused_naming_file_and_versions() {
    let path = bin_dir().join("libtest_bad_abi.so");
    let err = Plugin::load(&path).unwrap_err();
    assert!(
        matches!(
            err,
            PluginError::AbiVersion {
                found: 999,
                expected: 1,
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("libtest_bad_abi.so") && msg.contains("999") && msg.contains("ABI version 1"),
        "{msg}"
    );
}

#[test]
fn file_that_is_not_a_plugin_is_refused() {
    let dir = scratch("garbage");
    let path = dir.join("libgarbage.so");
    std::fs::write(&path, b"this is not an ELF shared object").unwrap();
    let msg = Plugin::load(&path).unwrap_err().to_string();
    assert!(
        msg.contains("cannot load plug-in file") && msg.contains("libgarbage.so"),
        "{msg}"
    );
    let missing = Plugin::load(&dir.join("libnothing.so"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("libnothing.so"), "{missing}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn real_plugin_loads_and_reports_itself() {
    let p = Plugin::load(&bin_dir().join("libpd_torsional.so")).unwrap();
    assert_eq!(p.name(), "pd_torsional");
    let bad = p
        .create(&info(), r#"{"k_p": 1.0}"#)
        .err()
        .unwrap()
        .to_string();
    assert!(bad.contains("k_d"), "{bad}");
    let mut c = p
        .create(
            &info(),
            r#"{"k_p": 31.2, "k_d": 0.0, "derivative_cutoff_hz": 1000.0}"#,
        )
        .unwrap();
    let mut s = backdrive_core::sample::SensorSample {
        joint_count: 1,
        ..Default::default()
    };
    s.joints[0].load_angle = 0.001;
    let mut out = backdrive_core::sample::ActuatorCommand::answering(&s);
    c.step(&s, &mut out).unwrap();
    assert!(
        (out.torque_ref[0] - 0.0312).abs() < 1e-12,
        "{}",
        out.torque_ref[0]
    );
    assert_eq!(out.controller_id, c.id());
}

#[test]
fn panic_in_step_is_caught_and_the_run_completes_with_zero_torque() {
    let dir = scratch("panic");
    let t = dir.join("t.csv");
    let v = run_json(
        "paper/none.ron",
        &[
            "--set",
            "controller.plugin=test_panic",
            "--set",
            "controller.params=(panic_at: 100, torque: 0.001)",
            "--trace",
            t.to_str().unwrap(),
        ],
    );
    let s = &v["result"]["scheduler"];
    assert_eq!(s["cycles"], 5000, "{s}");
    assert_eq!(s["faults"], 4900, "{s}");
    assert_eq!(s["first_fault"][0], 100, "{s}");
    let msg = s["first_fault"][1].as_str().unwrap();
    assert!(
        msg.contains("panic") && msg.contains("deliberate panic at cycle 100"),
        "{msg}"
    );
    let torque = column(&t, "torque_ref");
    assert!(torque[..100].iter().all(|&x| x == 0.001));
    assert!(torque[100..].iter().all(|&x| x == 0.0));
    std::fs::remove_dir_all(dir).ok();
}

fn run_fails(extra: &[&str]) -> String {
    let cfg = config("paper/proposed.ron");
    let inst = instance("fail");
    let mut args = vec!["run", cfg.to_str().unwrap(), "--instance", &inst];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(!out.status.success(), "expected failure for {extra:?}");
    out.stderr
}

#[test]
fn refusals_reach_the_user_with_their_reason() {
    let e = run_fails(&["--set", "controller.plugin=test_bad_abi"]);
    assert!(
        e.contains("ABI version 999") && e.contains("controller.plugin"),
        "{e}"
    );
    let e = run_fails(&["--set", "controller.params.kq=1"]);
    assert!(
        e.contains("refused its parameters") && e.contains("kq"),
        "{e}"
    );
    let e = run_fails(&[
        "--set",
        "controller.plugin=test_panic",
        "--set",
        "controller.params=(panic_at: 0, fail_create: true)",
    ]);
    assert!(e.contains("fail_create is set"), "{e}");
    let e = run_fails(&["--set", "controller.plugin=no_such_controller"]);
    assert!(
        e.contains("libno_such_controller.so") && e.contains("not found"),
        "{e}"
    );
}

/// The template plug-in does what its doc says: T = −b·ω_M with ω_M by backward difference.
#[test]
fn damper_template_opposes_motor_velocity() {
    let p = Plugin::load(&bin_dir().join("libdamper.so")).unwrap();
    let mut c = p.create(&info(), r#"{"b": 0.01}"#).unwrap();
    c.start(&[], None).unwrap();
    let mut last = 0.0;
    for k in 0..5 {
        let mut s = backdrive_core::sample::SensorSample {
            cycle: k,
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0].motor_angle = 2.0 * k as f64 * 1e-4; // 2 rad/s
        let mut out = backdrive_core::sample::ActuatorCommand::answering(&s);
        c.step(&s, &mut out).unwrap();
        last = out.torque_ref[0];
    }
    assert!((last + 0.02).abs() < 1e-9, "{last}");
    assert!(
        p.create(&info(), r#"{"b": -1.0}"#)
            .err()
            .unwrap()
            .to_string()
            .contains("`b`")
    );
}
