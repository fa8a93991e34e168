//! Test plug-in `test_panic`: outputs `torque` and panics in `step` at cycle `panic_at`,
//! or refuses to be created when `fail_create` is set.

use backdrive_core::abi::{Controller, CreateInfo, parse_params};
use backdrive_core::sample::{ActuatorCommand, SensorSample};

/// Parameters of the test plug-in.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    panic_at: u64,
    #[serde(default)]
    torque: f64,
    #[serde(default)]
    fail_create: bool,
}

/// Panics on purpose.
pub struct TestPanic {
    p: Params,
}

impl Controller for TestPanic {
    const NAME: &'static str = "test_panic";
    type Params = Params;

    fn parse_params(params_json: &str) -> Result<Params, String> {
        parse_params(params_json)
    }

    fn new(p: Params, _info: &CreateInfo) -> Result<Self, String> {
        if p.fail_create {
            return Err("fail_create is set".into());
        }
        Ok(Self { p })
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
    }

    fn process(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
        if input.cycle == self.p.panic_at {
            panic!("test_panic: deliberate panic at cycle {}", input.cycle);
        }
        out.torque_ref[0] = self.p.torque;
        Ok(())
    }
}

backdrive_core::export_controller!(TestPanic);
