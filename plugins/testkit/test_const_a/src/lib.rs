//! Test plug-in `test_const`, build "a": outputs 1.0 mNm. With `test_const_b` it stands in
//! for "the same plug-in rebuilt with a change" in the reload test.

const NAME: &str = "test_const";
const TORQUE: f64 = 1.0e-3;
include!("../../fixed_torque.rs");
backdrive_sdk::export_controller!(FixedTorque);
