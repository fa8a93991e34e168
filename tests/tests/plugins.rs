//! The plug-in boundary: ABI and layout checks, refusals, and a panicking controller.

use backdrive_core::abi::{ABI_MINOR, CreateInfo};
use backdrive_core::loader::{Plugin, PluginError};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_e2e::*;

fn info() -> CreateInfo {
    CreateInfo {
        period_s: 1e-4,
        joint_count: 1,
        reserved: 0,
    }
}

/// test_bad_abi's table is a v1 header over zeros: had the host called anything in it, the
/// test process would crash instead of getting this error.
#[test]
fn plugin_built_for_abi_v1_is_refused_naming_file_and_versions() {
    let path = bin_dir().join("libtest_bad_abi.so");
    let err = Plugin::load(&path).unwrap_err();
    assert!(
        matches!(
            err,
            PluginError::AbiVersion {
                found: 1,
                expected: 2,
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("libtest_bad_abi.so")
            && msg.contains("built for ABI version 1")
            && msg.contains("speaks ABI version 2"),
        "{msg}"
    );
}

/// Same names, size and alignment; only the offsets of two JointSensor fields differ.
#[test]
fn plugin_with_two_fields_swapped_is_refused_naming_the_type() {
    let path = bin_dir().join("libtest_bad_layout.so");
    let err = Plugin::load(&path).unwrap_err();
    let PluginError::Layout { which, .. } = &err else {
        panic!("expected a layout refusal, got {err:?}");
    };
    assert_eq!(*which, "JointSensor");
    let msg = err.to_string();
    assert!(
        msg.contains("libtest_bad_layout.so") && msg.contains("layout of JointSensor differs"),
        "{msg}"
    );
}

#[test]
fn plugin_built_with_panic_abort_is_refused() {
    let path = bin_dir().join("libtest_abort.so");
    let err = Plugin::load(&path).unwrap_err();
    assert!(matches!(err, PluginError::PanicAbort { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("libtest_abort.so") && msg.contains("panic = \"abort\""),
        "{msg}"
    );
}

/// A plug-in of a later minor version with an entry point appended loads, and runs through
/// the part of the table this host knows.
#[test]
fn plugin_of_a_newer_minor_version_loads_and_runs() {
    let p = Plugin::load(&bin_dir().join("libtest_newer_minor.so")).unwrap();
    assert_eq!(p.name(), "test_newer_minor");
    assert_eq!(p.abi_minor(), ABI_MINOR + 1);
    let mut c = p.create(&info(), "{}").unwrap();
    c.start(&[], None).unwrap();
    let s = SensorSample {
        joint_count: 1,
        ..Default::default()
    };
    let mut out = ActuatorCommand::answering(&s);
    c.step(&s, &mut out).unwrap();
    assert_eq!(out.torque_ref[0], 3e-3);
}

#[test]
fn file_that_is_not_a_plugin_is_refused() {
    let dir = scratch("garbage");
    let path = dir.join("libgarbage.so");
    std::fs::write(&path, b"this is not an ELF shared object").unwrap();
    let msg = Plugin::load(&path).unwrap_err().to_string();
    assert!(
        msg.contains("not a loadable shared object") && msg.contains("libgarbage.so"),
        "{msg}"
    );
    let missing = Plugin::load(&dir.join("libnothing.so"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("libnothing.so"), "{missing}");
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
    let mut s = SensorSample {
        joint_count: 1,
        ..Default::default()
    };
    s.joints[0].load_angle = 0.001;
    let mut out = ActuatorCommand::answering(&s);
    c.step(&s, &mut out).unwrap();
    assert!(
        (out.torque_ref[0] - 0.0312).abs() < 1e-12,
        "{}",
        out.torque_ref[0]
    );
    assert_eq!(out.controller_id, c.id());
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
        e.contains("built for ABI version 1") && e.contains("controller.plugin"),
        "{e}"
    );
    let e = run_fails(&["--set", "controller.plugin=test_bad_layout"]);
    assert!(e.contains("layout of JointSensor differs"), "{e}");
    let e = run_fails(&["--set", "controller.plugin=test_abort"]);
    assert!(e.contains("libtest_abort.so") && e.contains("abort"), "{e}");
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
        let mut s = SensorSample {
            cycle: k,
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0].motor_angle = 2.0 * k as f64 * 1e-4; // 2 rad/s
        let mut out = ActuatorCommand::answering(&s);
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

/// The host derives the step context from the cycles it hands a controller: with samples
/// missing in between, the damper's velocity (hence torque) stays that of the 2 rad/s ramp.
/// The history given to `start` counts as seen, so the first step after it is checked too.
#[test]
fn host_steps_controllers_by_the_actual_interval_over_skipped_samples() {
    let p = Plugin::load(&bin_dir().join("libdamper.so")).unwrap();
    let mut c = p.create(&info(), r#"{"b": 0.01}"#).unwrap();
    let ramp = |k: u64| {
        let mut s = SensorSample {
            cycle: k,
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0].motor_angle = 2.0 * k as f64 * 1e-4;
        s
    };
    let history = [ramp(7), ramp(8)];
    c.start(&history, None).unwrap();
    for k in [11, 12, 13, 20, 21, 40] {
        let s = ramp(k);
        let mut out = ActuatorCommand::answering(&s);
        c.step(&s, &mut out).unwrap();
        assert!(
            (out.torque_ref[0] + 0.02).abs() < 1e-9,
            "cycle {k}: {}",
            out.torque_ref[0]
        );
    }
}

/// `stop` runs when an instance is dropped; a panic in it is caught inside the plug-in (an
/// uncaught one would abort this test process).
#[test]
fn panic_in_stop_is_caught_when_the_instance_is_retired() {
    let p = Plugin::load(&bin_dir().join("libtest_panic.so")).unwrap();
    let c = p
        .create(&info(), r#"{"panic_at": 1000, "panic_in_stop": true}"#)
        .unwrap();
    drop(c);
    // Still alive and the plug-in still usable.
    let mut c = p
        .create(&info(), r#"{"panic_at": 1000, "torque": 0.5}"#)
        .unwrap();
    let s = SensorSample {
        joint_count: 1,
        ..Default::default()
    };
    let mut out = ActuatorCommand::answering(&s);
    c.step(&s, &mut out).unwrap();
    assert_eq!(out.torque_ref[0], 0.5);
}
