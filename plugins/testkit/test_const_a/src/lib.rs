//! Test plug-in `test_const`, build "a": outputs 1.0 mNm.

const VALUE: f64 = 1.0;
include!("../../test_const.rs");
