// Shared source of the test plug-ins `test_const_a` and `test_const_b`: the same controller,
// `test_const`, built twice with a different constant, to stand in for "the same plug-in
// rebuilt with a change" in the reload test.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate};
use backdrive_sdk::sample::{ActuatorCommand, SensorSample};

/// No parameters.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl Validate for Params {}

/// Outputs `VALUE` mNm.
pub struct TestConst {
    p: Params,
}

impl Controller for TestConst {
    const NAME: &'static str = "test_const";
    type Params = Params;
    fn new(p: Params, _info: &CreateInfo) -> Result<Self, String> {
        Ok(TestConst { p })
    }
    fn process(
        &mut self,
        _ctx: &StepContext,
        _input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        out.torque_ref[0] = VALUE * 1e-3;
        Ok(())
    }
    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}

backdrive_sdk::export_controller!(TestConst);
