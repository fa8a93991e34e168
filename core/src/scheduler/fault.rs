//! What makes a controller's step a fault, and the rule that retires a controller.
//!
//! A step is a fault when the controller returns an error or panics, when it commands a
//! non-finite torque, |torque| above `faults.torque_limit`, or when the step takes longer than
//! `faults.step_budget_us` (measured around the step with the monotonic clock).
//!
//! The retire rule: an error or a panic retires the controller at once (it says it cannot go
//! on, or its state is unknown after the unwind). A fault the host detects (non-finite or
//! out-of-limit torque, over budget) costs the cycle its output; `retire_after` of them within
//! `retire_window` cycles retire the controller. A controller with an armed fallback behind it
//! is replaced by the fallback on any fault.
//!
//! Real-time path: plain arithmetic and the clock, no allocation.

use super::handoff::Step;
use crate::config::{FaultConfig, MAX_RETIRE_AFTER};
use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};

/// Why a controller's step was a fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultReason {
    /// It panicked (caught inside the plug-in).
    Panic,
    /// It returned an error.
    Error,
    /// It commanded a NaN or infinite torque.
    NonFinite {
        /// Joint index.
        joint: usize,
        /// The value.
        torque: f64,
    },
    /// It commanded |torque| above the configured limit.
    OverLimit {
        /// Joint index.
        joint: usize,
        /// The value [N·m].
        torque: f64,
        /// The limit [N·m].
        limit: f64,
    },
    /// Its step took longer than the configured budget.
    OverBudget {
        /// Time the step took [ns].
        took_ns: u64,
        /// The budget [ns].
        budget_ns: u64,
    },
}

impl FaultReason {
    /// Whether the controller itself gave up (error or panic): it is retired at once.
    pub fn retires_at_once(self) -> bool {
        matches!(self, Self::Panic | Self::Error)
    }

    /// Short name for messages: `panic`, `error`, `non-finite torque`, ...
    pub fn describe(self) -> String {
        match self {
            Self::Panic => "panic".into(),
            Self::Error => "error".into(),
            Self::NonFinite { joint, torque } => {
                format!("non-finite torque {torque} on joint {joint}")
            }
            Self::OverLimit {
                joint,
                torque,
                limit,
            } => format!("torque {torque} N·m on joint {joint} beyond the limit {limit} N·m"),
            Self::OverBudget { took_ns, budget_ns } => format!(
                "step took {:.1} µs, over its budget of {:.1} µs",
                took_ns as f64 / 1e3,
                budget_ns as f64 / 1e3
            ),
        }
    }
}

impl From<StepFault> for FaultReason {
    fn from(f: StepFault) -> Self {
        match f {
            StepFault::Panic => Self::Panic,
            StepFault::Error => Self::Error,
        }
    }
}

/// The fault checks and retire rule of a run, from the `faults` config section.
#[derive(Debug, Clone, Copy)]
pub struct FaultPolicy {
    torque_limit: f64,
    budget_ns: u64,
    retire_after: usize,
    retire_window: u64,
    clock: fn() -> u64,
}

impl Default for FaultPolicy {
    fn default() -> Self {
        Self::of(&FaultConfig::default())
    }
}

impl FaultPolicy {
    /// The policy of a validated `faults` section.
    pub fn of(c: &FaultConfig) -> Self {
        Self {
            torque_limit: c.torque_limit,
            budget_ns: (c.step_budget_us * 1e3).round() as u64,
            retire_after: (c.retire_after as usize).clamp(1, MAX_RETIRE_AFTER as usize),
            retire_window: c.retire_window,
            clock: crate::clock::now_ns,
        }
    }

    /// The same policy timing steps with `clock` [ns] (tests simulate slow steps with it).
    pub fn with_clock(self, clock: fn() -> u64) -> Self {
        Self { clock, ..self }
    }

    /// Steps `c` and checks the step and its output. Real-time safe: the clock is read only
    /// when a budget is configured.
    pub fn step<C: Step>(
        &self,
        c: &mut C,
        s: &SensorSample,
        cmd: &mut ActuatorCommand,
    ) -> Result<(), FaultReason> {
        let t0 = if self.budget_ns > 0 {
            (self.clock)()
        } else {
            0
        };
        c.step(s, cmd)?;
        let joints = (s.joint_count as usize).min(MAX_JOINTS);
        for (joint, &torque) in cmd.torque_ref[..joints].iter().enumerate() {
            if !torque.is_finite() {
                return Err(FaultReason::NonFinite { joint, torque });
            }
            if self.torque_limit > 0.0 && torque.abs() > self.torque_limit {
                return Err(FaultReason::OverLimit {
                    joint,
                    torque,
                    limit: self.torque_limit,
                });
            }
        }
        if self.budget_ns > 0 {
            let took_ns = (self.clock)().saturating_sub(t0);
            if took_ns > self.budget_ns {
                return Err(FaultReason::OverBudget {
                    took_ns,
                    budget_ns: self.budget_ns,
                });
            }
        }
        Ok(())
    }
}

/// The cycles of one controller's recent host-detected faults, for the retire rule.
#[derive(Debug, Clone, Copy, Default)]
pub struct Strikes {
    cycles: [u64; MAX_RETIRE_AFTER as usize],
    count: usize,
}

impl Strikes {
    /// Notes a fault of cycle `k`; returns whether the controller is to be retired.
    pub fn strike(&mut self, k: u64, reason: FaultReason, p: &FaultPolicy) -> bool {
        if reason.retires_at_once() {
            return true;
        }
        // Keep the last `retire_after` fault cycles, oldest first.
        let n = p.retire_after;
        if self.count == n {
            self.cycles.copy_within(1..n, 0);
            self.count -= 1;
        }
        self.cycles[self.count] = k;
        self.count += 1;
        self.count == n && k - self.cycles[0] < p.retire_window
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(retire_after: u32, retire_window: u64) -> FaultPolicy {
        FaultPolicy::of(&FaultConfig {
            retire_after,
            retire_window,
            ..Default::default()
        })
    }

    const NAN: FaultReason = FaultReason::NonFinite {
        joint: 0,
        torque: f64::NAN,
    };

    #[test]
    fn errors_and_panics_retire_at_once() {
        let p = policy(3, 100);
        assert!(Strikes::default().strike(5, FaultReason::Panic, &p));
        assert!(Strikes::default().strike(5, FaultReason::Error, &p));
        assert!(!Strikes::default().strike(5, NAN, &p));
    }

    #[test]
    fn host_detected_faults_retire_after_n_within_the_window() {
        let p = policy(3, 100);
        let mut s = Strikes::default();
        assert!(!s.strike(10, NAN, &p));
        assert!(!s.strike(20, NAN, &p));
        // The third fault 100 cycles after the first is outside the window.
        assert!(!s.strike(110, NAN, &p));
        // Now 20, 110, 115 lie within 100 cycles.
        assert!(s.strike(115, NAN, &p));
        let p1 = policy(1, 1);
        assert!(Strikes::default().strike(0, NAN, &p1));
    }
}
