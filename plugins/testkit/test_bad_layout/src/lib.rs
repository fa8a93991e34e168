//! Test plug-in `test_bad_layout`: built as if its SDK had `JointSensor` with `motor_angle`
//! and `load_angle` swapped. Same names, same size and alignment, only two offsets differ:
//! the host must refuse it from the layout hash alone, naming `JointSensor`.

use backdrive_sdk::abi::{PluginVTable, vtable_for};

const NAME: &str = "test_bad_layout";
const TORQUE: f64 = 1e-3;
include!("../../fixed_torque.rs");

/// The SDK's `JointSensor` with its first two fields swapped.
mod swapped {
    #[repr(C)]
    pub struct JointSensor {
        pub load_angle: f64,
        pub motor_angle: f64,
        pub motor_torque: f64,
        pub force: f64,
    }
}

static TABLE: PluginVTable = {
    let mut t = vtable_for::<FixedTorque>(env!("CARGO_PKG_VERSION"), cfg!(panic = "abort"));
    // Through the same const-hash code the real table uses.
    t.layout.joint = {
        use swapped::JointSensor;
        backdrive_sdk::type_layout!(JointSensor {
            load_angle,
            motor_angle,
            motor_torque,
            force
        })
    };
    t
};

/// Entry point with the standard name; returns the address of a static, so cannot panic.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const PluginVTable {
    &TABLE
}
