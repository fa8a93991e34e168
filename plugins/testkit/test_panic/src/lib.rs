//! Test plug-in `test_panic`: outputs `torque` and panics in `step` at cycle `panic_at`,
//! or refuses to be created when `fail_create` is set.

use backdrive_core::abi::{Controller, CreateInfo, parse_params};
use backdrive_core::sample::{ActuatorCommand, SensorSample};

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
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

    fn new(params_json: &str, _info: &CreateInfo) -> Result<Self, String> {
        let p: Params = parse_params(params_json)?;
        if p.fail_create {
            return Err("fail_create is set".into());
        }
        Ok(Self { p })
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
