//! Test plug-in `test_panic`: outputs `torque`, and on cycles `panic_at .. panic_at + count`
//! misbehaves as `fault` says: `"panic"` (the default), `"error"` (returns an error), `"nan"`,
//! `"inf"` or `"huge"` (commands NaN, +∞ or `huge` N·m), or `"slow"` (sleeps `slow_us` µs in
//! `step`). It refuses to be created when `fail_create` is set, and panics in `stop` when
//! `panic_in_stop` is set. The fault suite uses it for every kind of controller fault.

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
    #[serde(default = "panic")]
    fault: String,
    #[serde(default = "one")]
    count: u64,
    #[serde(default = "slow_us")]
    slow_us: u64,
    #[serde(default = "huge")]
    huge: f64,
}

fn panic() -> String {
    "panic".into()
}
fn one() -> u64 {
    1
}
fn slow_us() -> u64 {
    5000
}
fn huge() -> f64 {
    1e9
}

const FAULTS: [&str; 6] = ["panic", "error", "nan", "inf", "huge", "slow"];

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        if FAULTS.contains(&self.fault.as_str()) {
            Ok(())
        } else {
            Err(format!(
                "`fault`: `{}` is not one of {FAULTS:?}",
                self.fault
            ))
        }
    }
}

/// Misbehaves on purpose.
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
        let k = input.cycle;
        out.torque_ref[0] = self.p.torque;
        if !(self.p.panic_at..self.p.panic_at.saturating_add(self.p.count)).contains(&k) {
            return Ok(());
        }
        match self.p.fault.as_str() {
            "panic" => panic!("test_panic: deliberate panic at cycle {k}"),
            "error" => return Err(format!("test_panic: deliberate error at cycle {k}")),
            "nan" => out.torque_ref[0] = f64::NAN,
            "inf" => out.torque_ref[0] = f64::INFINITY,
            "huge" => out.torque_ref[0] = self.p.huge,
            _ => std::thread::sleep(std::time::Duration::from_micros(self.p.slow_us)),
        }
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
