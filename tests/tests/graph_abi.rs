//! ABI 2.1's `ports` entry point: plug-ins declare their signal ports, and a plug-in of ABI
//! 2.0 (a table ending before the entry) still loads, with no ports.

use backdrive_core::abi::CreateInfo;
use backdrive_core::loader::Plugin;
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_e2e::*;

#[test]
fn a_plugin_of_abi_2_0_loads_with_no_ports_and_runs() {
    let p = Plugin::load(&bin_dir().join("libtest_minor0.so")).unwrap();
    assert_eq!((p.name(), p.abi_minor()), ("test_minor0", 0));
    assert!(p.ports().inputs.is_empty() && p.ports().outputs.is_empty());
    let info = CreateInfo {
        period_s: 1e-4,
        joint_count: 1,
        reserved: 0,
    };
    let mut c = p.create(&info, "{}").unwrap();
    c.start(&[], None).unwrap();
    let s = SensorSample {
        joint_count: 1,
        ..Default::default()
    };
    let mut out = ActuatorCommand::answering(&s);
    c.step(&s, &mut out).unwrap();
    assert_eq!(out.torque_ref[0], 4e-3);
}

#[test]
fn a_current_plugin_reports_minor_1_and_no_ports_unless_it_declares_some() {
    let p = Plugin::load(&bin_dir().join("libimpedance_dob.so")).unwrap();
    // A literal: the plug-in and the host take ABI_MINOR from the same SDK constant.
    assert_eq!(p.abi_minor(), 1);
    assert!(p.ports().inputs.is_empty() && p.ports().outputs.is_empty());
}
