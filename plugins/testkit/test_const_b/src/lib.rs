//! Test plug-in `test_const`, build "b": outputs 2.0 mNm.

const VALUE: f64 = 2.0;
include!("../../test_const.rs");
