// Shared source of the test plug-ins (`test_const_a`/`_b`, `test_bad_layout`, `test_abort`,
// `test_newer_minor`): a controller named `NAME` that outputs `TORQUE` on joint 0, so a test
// that gets it loaded can see it run. Each includer defines both constants.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate};
use backdrive_sdk::sample::{ActuatorCommand, SensorSample};

/// No parameters.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl Validate for Params {}

/// Outputs `TORQUE` [Nm].
pub struct FixedTorque {
    p: Params,
}

impl Controller for FixedTorque {
    const NAME: &'static str = NAME;
    type Params = Params;
    fn new(p: Params, _info: &CreateInfo) -> Result<Self, String> {
        Ok(FixedTorque { p })
    }
    fn process(
        &mut self,
        _ctx: &StepContext,
        _input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        out.torque_ref[0] = TORQUE;
        Ok(())
    }
    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}
