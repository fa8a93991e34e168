//! `none`: no control. The motor gets zero torque; the bench shows the bare plant.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate};
use backdrive_sdk::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};

/// Takes no parameters (an empty struct `()`).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl Validate for Params {}

/// The zero-torque controller.
pub struct NoControl {
    p: Params,
}

impl Controller for NoControl {
    const NAME: &'static str = "none";
    type Params = Params;

    fn new(p: Params, _info: &CreateInfo) -> Result<Self, String> {
        Ok(NoControl { p })
    }

    fn process(
        &mut self,
        _ctx: &StepContext,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            out.torque_ref[j] = 0.0;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}

backdrive_sdk::export_controller!(NoControl);
