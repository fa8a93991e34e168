//! Real-time options of the scheduler and the driver (`realtime:` section of an experiment):
//! SCHED_FIFO priority, CPU affinity, memory locking, timer slack and idle polling, per
//! process.
//!
//! A field left out (or `None`) is "auto", resolved by [`Experiment::realtime_for`] from the
//! run's mode: in real time the process asks for SCHED_FIFO (driver 80, scheduler 79),
//! `mlockall`, a 1 ns timer slack and idle CPUs that poll, and goes on at normal priority, reporting why, where the
//! OS refuses; a loop thread at SCHED_FIFO without `cpus` is pinned to the highest CPU it may
//! use, the same for scheduler and driver up to 2 kHz, apart above (`realtime::apply_as`), and
//! up to 2 kHz a real-time loop left at normal priority shares that CPU too where its wait
//! sleeps and neither process has `cpus` (`realtime::apply_for`); in
//! lockstep nothing is applied but placement (the
//! two loop threads on CPUs apart, `realtime::place_lockstep`). Lockstep results
//! do not depend on timing, and a lockstep pair never sleeps (each side busy-waits for the
//! other's answer), so at SCHED_FIFO
//! it would occupy both cores of a small machine for the whole run, starve the recorder and
//! every other process, and run into the kernel's RT throttling. Explicit values apply in
//! either mode. `realtime.rs` (the module, not this section) applies and reports them.

use super::error::ConfigError;
use super::schema::{Experiment, Mode};
use serde::{Deserialize, Deserializer, Serialize};

/// Highest SCHED_FIFO priority on Linux.
pub const MAX_PRIORITY: u8 = 99;
/// CPUs a CPU list may name (`cpu_set_t` holds 1024).
pub const MAX_CPU: usize = 1023;
/// Auto SCHED_FIFO priority of the scheduler in real time: below the driver's, so that on a
/// shared CPU the driver's tick preempts the scheduler and the scheduler can wait for each
/// sample by the clock (`realtime::timed_wait`). Measured on this VM with the paper's proposed
/// controller at 1 kHz under a CPU hog per core (three interleaved 10 s pairs, BENCHMARKS.md):
/// lateness p50 2.3–3.3 against 33–36.5 µs and p99 31.5–52.5 against 215–471 µs with the
/// scheduler above the driver polling; missed 40, 13, 24 against 101, 28, 24 of ~9 980.
pub const AUTO_SCHEDULER_PRIORITY: u8 = 79;
/// Auto SCHED_FIFO priority of the driver in real time: the sample's timing is the bench's.
pub const AUTO_DRIVER_PRIORITY: u8 = 80;
/// Auto timer slack in real time [ns] (Linux's default is 50 µs, which makes sleeps late).
pub const AUTO_TIMER_SLACK_NS: u64 = 1;

/// The `realtime:` section: one set of options per real-time process.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// The scheduler's loop thread.
    pub scheduler: ProcessRt,
    /// The driver's (plant simulator's) loop thread.
    pub driver: ProcessRt,
}

/// Real-time options of one process, applied to its loop thread after the handshake
/// (`mlockall` is process-wide). `None` is auto (see the module doc).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessRt {
    /// SCHED_FIFO priority 1..=99; 0: SCHED_OTHER (no change).
    #[serde(deserialize_with = "plain_or_option")]
    pub priority: Option<u8>,
    /// CPUs the loop thread may run on; empty: when the thread gets SCHED_FIFO, the highest
    /// CPU the process may use (scheduler and driver then share one CPU up to 2 kHz, apart
    /// above); at normal priority in real time up to 2 kHz that same CPU (where its wait
    /// sleeps and neither process has `cpus`; not a driver beside a scheduler that may be at
    /// SCHED_FIFO); else no change.
    pub cpus: Vec<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` and pre-faulting of the stack reserve.
    #[serde(deserialize_with = "plain_or_option")]
    pub lock_memory: Option<bool>,
    /// Timer slack of the loop thread [ns]; 0: no change.
    #[serde(deserialize_with = "plain_or_option")]
    pub timer_slack_ns: Option<u64>,
    /// While the process runs, hold a 0 µs CPU wake-up latency request (PM QoS,
    /// `/dev/cpu_dma_latency`, as `cyclictest` does): idle CPUs poll instead of halting, so a
    /// timer wakes the loop in microseconds. System-wide, and it needs root; idle CPUs then
    /// burn power (on a VM, host CPU) for as long as the bench runs.
    #[serde(deserialize_with = "plain_or_option")]
    pub idle_poll: Option<bool>,
}

/// Which process a set of options is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtRole {
    /// The scheduler (controller loop).
    Scheduler,
    /// The driver (plant simulator or hardware driver).
    Driver,
}

impl RtRole {
    /// The section's key and the name in reports: `scheduler` or `driver`.
    pub fn name(self) -> &'static str {
        match self {
            RtRole::Scheduler => "scheduler",
            RtRole::Driver => "driver",
        }
    }
}

impl RealtimeConfig {
    /// Nothing asked for by either process (explicitly, in any mode): the "without RT
    /// options" side of a comparison. In real time up to 2 kHz the loops still share the
    /// highest CPU (`realtime::apply_for`), as a user without SCHED_FIFO gets.
    pub fn off() -> Self {
        let off = ProcessRt {
            priority: Some(0),
            cpus: Vec::new(),
            lock_memory: Some(false),
            timer_slack_ns: Some(0),
            idle_poll: Some(false),
        };
        Self {
            scheduler: off.clone(),
            driver: off,
        }
    }

    /// Checks the ranges; errors name `file` and the dotted field.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        for (role, p) in [
            (RtRole::Scheduler, &self.scheduler),
            (RtRole::Driver, &self.driver),
        ] {
            let field = |f: &str| format!("realtime.{}.{f}", role.name());
            if let Some(pr) = p.priority
                && pr > MAX_PRIORITY
            {
                return Err(ConfigError::invalid(
                    file,
                    &field("priority"),
                    format!(
                        "SCHED_FIFO priorities are 1 to {MAX_PRIORITY} (0: normal scheduling), got {pr}"
                    ),
                ));
            }
            if let Some(c) = p.cpus.iter().find(|&&c| c > MAX_CPU) {
                return Err(ConfigError::invalid(
                    file,
                    &field("cpus"),
                    format!("CPU {c} is beyond the {} a CPU set can hold", MAX_CPU + 1),
                ));
            }
            if let Some((i, c)) = p
                .cpus
                .iter()
                .enumerate()
                .find(|(i, c)| p.cpus[..*i].contains(c))
            {
                return Err(ConfigError::invalid(
                    file,
                    &field(&format!("cpus[{i}]")),
                    format!("CPU {c} is listed twice"),
                ));
            }
        }
        Ok(())
    }
}

impl Experiment {
    /// The options `role` applies in this run, auto fields resolved from the mode: every
    /// field of the result is `Some`.
    pub fn realtime_for(&self, role: RtRole) -> ProcessRt {
        let (p, auto_priority) = match role {
            RtRole::Scheduler => (&self.realtime.scheduler, AUTO_SCHEDULER_PRIORITY),
            RtRole::Driver => (&self.realtime.driver, AUTO_DRIVER_PRIORITY),
        };
        let rt = self.mode == Mode::Realtime;
        ProcessRt {
            priority: Some(p.priority.unwrap_or(if rt { auto_priority } else { 0 })),
            cpus: p.cpus.clone(),
            lock_memory: Some(p.lock_memory.unwrap_or(rt)),
            timer_slack_ns: Some(p.timer_slack_ns.unwrap_or(if rt {
                AUTO_TIMER_SLACK_NS
            } else {
                0
            })),
            idle_poll: Some(p.idle_poll.unwrap_or(rt)),
        }
    }
}

/// An option written plainly (`80`), as `Some(80)`, or as `None` (JSON: a value or `null`),
/// so the section reads like the rest of a config and like the form RON writes back.
fn plain_or_option<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    use serde::de::{IntoDeserializer, Visitor};
    struct V<T>(std::marker::PhantomData<T>);
    impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
        type Value = Option<T>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a value, Some(value) or None")
        }
        fn visit_none<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> Result<Self::Value, D2::Error> {
            T::deserialize(d).map(Some)
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Self::Value, E> {
            T::deserialize(v.into_deserializer()).map(Some)
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
            T::deserialize(v.into_deserializer()).map(Some)
        }
        fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<Self::Value, E> {
            T::deserialize(v.into_deserializer()).map(Some)
        }
    }
    d.deserialize_any(V(std::marker::PhantomData))
}

#[cfg(test)]
#[path = "realtime_tests.rs"]
mod tests;
