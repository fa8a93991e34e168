//! Test plug-in `test_panic`: outputs `torque` and panics in `step` at cycle `panic_at`,
//! refuses to be created when `fail_create` is set, and panics in `stop` when
//! `panic_in_stop` is set.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate};
use backdrive_sdk::sample::{ActuatorCommand, SensorSample};

/// Parameters of the test plug-in.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    panic_at: u64,
    #[serde(default)]
    torque: f64,
    #[serde(default)]
    fail_create: bool,
    #[serde(default)]
    panic_in_stop: bool,
}

impl Validate for Params {}

/// Panics on purpose.
pub struct TestPanic {
    p: Params,
}

impl Controller for TestPanic {
    const NAME: &'static str = "test_panic";
    type Params = Params;

    fn new(p: Params, _info: &CreateInfo) -> Result<Self, String> {
        if p.fail_create {
            return Err("fail_create is set".into());
        }
        Ok(Self { p })
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    fn process(
        &mut self,
        _ctx: &StepContext,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        if input.cycle == self.p.panic_at {
            panic!("test_panic: deliberate panic at cycle {}", input.cycle);
        }
        out.torque_ref[0] = self.p.torque;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), String> {
        if self.p.panic_in_stop {
            panic!("test_panic: deliberate panic in stop");
        }
        Ok(())
    }
}

backdrive_sdk::export_controller!(TestPanic);
