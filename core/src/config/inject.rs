//! Fault injection (`inject:` section of an experiment): faults a driver forces on purpose, so
//! that real-time behaviour which otherwise depends on luck (a skipped sample) can be
//! provoked and tested. Every field's default is off; a lockstep run must not set any.

use super::error::ConfigError;
use super::schema::Mode;
use serde::{Deserialize, Serialize};

/// Faults the driver injects (real time only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InjectConfig {
    /// Withhold every n-th sensor sample (cycles n, 2n, …; never the handshake's cycle 0 nor
    /// the last one): the driver still senses and acts, but does not publish the sample, so
    /// the scheduler skips it and steps the next one with `skipped ≥ 1`. 0 = off; 1 would
    /// withhold every sample, so it must be 0 or ≥ 2. With the default
    /// `watchdog.sample_periods: 2` a withheld sample can make the scheduler report the driver
    /// lost and back (`driver_lost`/`driver_back`); that is the watchdog seeing the gap.
    pub drop_sample_every: u64,
}

impl InjectConfig {
    /// True when sample `cycle` of a run of `cycles` cycles is withheld.
    #[inline]
    pub fn drops_sample(&self, cycle: u64, cycles: u64) -> bool {
        let n = self.drop_sample_every;
        n != 0 && cycle != 0 && cycle.is_multiple_of(n) && cycle + 1 < cycles
    }

    /// How many samples of cycles `first..=last` a run of `cycles` cycles withholds.
    pub fn dropped_between(&self, first: u64, last: u64, cycles: u64) -> u64 {
        let n = self.drop_sample_every;
        let (a, b) = (first.max(1), last.min(cycles.saturating_sub(2)));
        if n == 0 || a > b {
            return 0;
        }
        b / n - (a - 1) / n
    }

    /// Checks the ranges and that nothing is injected in lockstep; errors name `file` and the
    /// field.
    pub fn validate(&self, file: &str, mode: Mode) -> Result<(), ConfigError> {
        let field = "inject.drop_sample_every";
        if self.drop_sample_every == 1 {
            return Err(ConfigError::invalid(
                file,
                field,
                "1 would withhold every sample; use 0 (off) or >= 2",
            ));
        }
        if mode == Mode::Lockstep && self.drop_sample_every != 0 {
            return Err(ConfigError::invalid(
                file,
                field,
                format!(
                    "is {} but the mode is Lockstep: a lockstep driver waits for the answer to \
                     every sample, so withholding one would stall the run; set it in real time \
                     only (mode: Realtime), or 0",
                    self.drop_sample_every
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_nth_sample_is_dropped_but_not_the_first_or_last() {
        let i = InjectConfig {
            drop_sample_every: 3,
        };
        let dropped: Vec<u64> = (0..10).filter(|&k| i.drops_sample(k, 10)).collect();
        assert_eq!(dropped, [3, 6]);
        // 12 is the last cycle of 13: it always goes out.
        assert_eq!((0..13).filter(|&k| i.drops_sample(k, 13)).count(), 3);
        assert!(!i.drops_sample(9, 10), "the last sample always goes out");
        assert!(!InjectConfig::default().drops_sample(3, 10));
        for (a, b, cycles) in [(0, 9, 10), (0, 12, 13), (4, 11, 20), (7, 7, 8), (5, 2, 10)] {
            let counted = (a..=b).filter(|&k| i.drops_sample(k, cycles)).count() as u64;
            assert_eq!(
                i.dropped_between(a, b, cycles),
                counted,
                "{a}..={b} of {cycles}"
            );
        }
    }

    #[test]
    fn lockstep_with_dropping_and_dropping_everything_are_refused_by_field() {
        let i = InjectConfig {
            drop_sample_every: 5,
        };
        assert!(i.validate("f.ron", Mode::Realtime).is_ok());
        let e = i.validate("f.ron", Mode::Lockstep).unwrap_err().to_string();
        assert!(
            e.contains("f.ron") && e.contains("inject.drop_sample_every") && e.contains("Lockstep"),
            "{e}"
        );
        let one = InjectConfig {
            drop_sample_every: 1,
        };
        let e = one
            .validate("f.ron", Mode::Realtime)
            .unwrap_err()
            .to_string();
        assert!(e.contains("every sample"), "{e}");
        assert!(
            InjectConfig::default()
                .validate("f.ron", Mode::Lockstep)
                .is_ok()
        );
    }
}
