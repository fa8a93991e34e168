// Shared source of the test plug-ins `test_const_a` and `test_const_b`: the same controller,
// `test_const`, built twice with a different constant, to stand in for "the same plug-in
// rebuilt with a change" in the reload test.

use backdrive_core::abi::{Controller, CreateInfo, parse_params};
use backdrive_core::sample::{ActuatorCommand, SensorSample};

/// No parameters.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// Outputs `VALUE` mNm.
pub struct TestConst;

impl Controller for TestConst {
    const NAME: &'static str = "test_const";
    type Params = Params;
    fn parse_params(json: &str) -> Result<Params, String> {
        parse_params(json)
    }
    fn new(_p: Params, _info: &CreateInfo) -> Result<Self, String> {
        Ok(TestConst)
    }
    fn process(&mut self, _input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
        out.torque_ref[0] = VALUE * 1e-3;
        Ok(())
    }
    fn swap_params(&mut self, _p: &mut Params) {}
}

backdrive_core::export_controller!(TestConst);
