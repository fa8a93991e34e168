//! `none`: no control. The motor gets zero torque; the bench shows the bare plant.

use backdrive_core::abi::{Controller, CreateInfo, parse_params};
use backdrive_core::sample::{ActuatorCommand, SensorSample};

/// Takes no parameters (an empty struct `()`).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// The zero-torque controller.
pub struct NoControl;

impl Controller for NoControl {
    const NAME: &'static str = "none";
    type Params = Params;

    fn parse_params(params_json: &str) -> Result<Params, String> {
        parse_params(params_json)
    }

    fn new(_params: Params, _info: &CreateInfo) -> Result<Self, String> {
        Ok(NoControl)
    }

    fn swap_params(&mut self, _params: &mut Params) {}

    fn process(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
        for j in 0..input.joint_count as usize {
            out.torque_ref[j] = 0.0;
        }
        Ok(())
    }
}

backdrive_core::export_controller!(NoControl);
