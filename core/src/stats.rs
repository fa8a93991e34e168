//! Allocation-free latency histograms and the run summaries each process reports.
//!
//! ```
//! use backdrive_core::stats::Histogram;
//! let mut h = Histogram::new();
//! for v in [1_000, 2_000, 3_000] { h.record(v); }
//! let s = h.summary();
//! assert_eq!(s.count, 3);
//! assert_eq!(s.max_us, 3.0);
//! ```

use serde::{Deserialize, Serialize};
use std::path::Path;

// Three tiers, so a µs-scale round trip is resolved to a few percent (a 0.5 µs bucket is a
// third of a 1.5 µs median, too coarse to compare the loop with the bare transport) while
// a whole 1 kHz period and millisecond stalls still fit in a few pages.
const MICRO_BUCKETS: usize = 800; // 25 ns wide: 0 .. 20 µs
const MICRO_NS: u64 = 25;
const MICRO_TOP: u64 = MICRO_NS * MICRO_BUCKETS as u64;
const FINE_BUCKETS: usize = 4000; // 0.5 µs wide: 0 .. 2 ms (a 1 kHz period fits); the
// buckets below MICRO_TOP stay empty
const FINE_NS: u64 = 500;
const COARSE_BUCKETS: usize = 2000; // 10 µs wide: 2 ms .. 22 ms
const COARSE_NS: u64 = 10_000;

/// Fixed-bucket histogram of nanosecond durations; `record` never allocates.
#[derive(Clone)]
pub struct Histogram {
    micro: Box<[u64; MICRO_BUCKETS]>,
    fine: Box<[u64; FINE_BUCKETS]>,
    coarse: Box<[u64; COARSE_BUCKETS]>,
    overflow: u64,
    count: u64,
    sum: f64,
    min: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates once, here).
    pub fn new() -> Self {
        Self {
            micro: Box::new([0; MICRO_BUCKETS]),
            fine: Box::new([0; FINE_BUCKETS]),
            coarse: Box::new([0; COARSE_BUCKETS]),
            overflow: 0,
            count: 0,
            sum: 0.0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// Adds one value [ns].
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let fine_top = FINE_NS * FINE_BUCKETS as u64;
        if ns < MICRO_TOP {
            self.micro[(ns / MICRO_NS) as usize] += 1;
        } else if ns < fine_top {
            self.fine[(ns / FINE_NS) as usize] += 1;
        } else {
            let i = ((ns - fine_top) / COARSE_NS) as usize;
            if i < COARSE_BUCKETS {
                self.coarse[i] += 1;
            } else {
                self.overflow += 1;
            }
        }
        self.count += 1;
        self.sum += ns as f64;
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Reads and writes back every bucket, so the pages of an unused histogram are resident
    /// before the loop records into it (called after `mlockall`; the counts are unchanged).
    pub fn prefault(&mut self) {
        let all = self.micro.iter_mut().chain(self.fine.iter_mut());
        for b in all.chain(self.coarse.iter_mut()) {
            // black_box: the compiler may not drop the store as a no-op.
            *b = std::hint::black_box(*b);
        }
    }

    /// Upper edge [ns] of the bucket holding quantile `q`.
    fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let target = ((q * self.count as f64).ceil() as u64).max(1);
        let mut acc = 0;
        for (i, c) in self.micro.iter().enumerate() {
            acc += c;
            if acc >= target {
                return ((i as u64 + 1) * MICRO_NS).min(self.max);
            }
        }
        for (i, c) in self.fine.iter().enumerate() {
            acc += c;
            if acc >= target {
                return ((i as u64 + 1) * FINE_NS).min(self.max);
            }
        }
        let fine_top = FINE_NS * FINE_BUCKETS as u64;
        for (i, c) in self.coarse.iter().enumerate() {
            acc += c;
            if acc >= target {
                return (fine_top + (i as u64 + 1) * COARSE_NS).min(self.max);
            }
        }
        self.max
    }

    /// The non-empty buckets and totals, to ship across processes and [`Histogram::merge`]
    /// there (off the real-time path: allocates).
    pub fn counts(&self) -> HistogramCounts {
        let all = self.micro.iter().chain(self.fine.iter());
        let buckets = all
            .chain(self.coarse.iter())
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| [i as u64, *c])
            .collect();
        HistogramCounts {
            buckets,
            overflow: self.overflow,
            count: self.count,
            sum_ns: self.sum,
            min_ns: self.min,
            max_ns: self.max,
        }
    }

    /// A histogram holding `counts` (see [`Histogram::merge`] for the error).
    pub fn from_counts(counts: &HistogramCounts) -> Result<Self, StatsError> {
        let mut h = Self::new();
        h.merge(counts)?;
        Ok(h)
    }

    /// Adds `other`'s values, as if each had been recorded here. Bucket indices out of range
    /// (counts from a histogram of another layout) and a total that is not the sum of the
    /// buckets (it would shift every quantile) are refused before anything is added.
    pub fn merge(&mut self, other: &HistogramCounts) -> Result<(), StatsError> {
        let n = MICRO_BUCKETS + FINE_BUCKETS + COARSE_BUCKETS;
        if let Some(&[index, _]) = other.buckets.iter().find(|[i, _]| *i as usize >= n) {
            return Err(StatsError::BucketOutOfRange { index, buckets: n });
        }
        let in_buckets = other.buckets.iter().map(|[_, c]| c).sum::<u64>() + other.overflow;
        if in_buckets != other.count {
            return Err(StatsError::CountMismatch {
                count: other.count,
                in_buckets,
            });
        }
        for &[i, c] in &other.buckets {
            let i = i as usize;
            if i < MICRO_BUCKETS {
                self.micro[i] += c;
            } else if i < MICRO_BUCKETS + FINE_BUCKETS {
                self.fine[i - MICRO_BUCKETS] += c;
            } else {
                self.coarse[i - MICRO_BUCKETS - FINE_BUCKETS] += c;
            }
        }
        self.overflow += other.overflow;
        self.count += other.count;
        self.sum += other.sum_ns;
        if other.count > 0 {
            self.min = self.min.min(other.min_ns);
            self.max = self.max.max(other.max_ns);
        }
        Ok(())
    }

    /// Summary in microseconds.
    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| ns as f64 / 1000.0;
        LatencySummary {
            count: self.count,
            min_us: if self.count == 0 { 0.0 } else { us(self.min) },
            mean_us: if self.count == 0 {
                0.0
            } else {
                self.sum / self.count as f64 / 1000.0
            },
            p50_us: us(self.quantile(0.5)),
            p99_us: us(self.quantile(0.99)),
            p999_us: us(self.quantile(0.999)),
            max_us: us(self.max),
        }
    }
}

/// Errors of pooling histograms.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// Counts name a bucket this histogram does not have (another layout or version).
    #[error("histogram bucket {index} is out of range (this histogram has {buckets})")]
    BucketOutOfRange {
        /// The bucket index in the counts.
        index: u64,
        /// Buckets of this histogram.
        buckets: usize,
    },
    /// Counts whose total is not what their buckets and overflow hold.
    #[error("histogram counts say {count} values but their buckets and overflow hold {in_buckets}")]
    CountMismatch {
        /// The counts' total.
        count: u64,
        /// The sum of the buckets and the overflow.
        in_buckets: u64,
    },
}

/// A [`Histogram`]'s non-empty buckets (`[index, count]`, index over its three tiers in
/// order) and totals: what a process reports so another can pool several runs' values
/// exactly (the bench's interleaved runs) instead of averaging their quantiles.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HistogramCounts {
    /// `[bucket index, count]` of each non-empty bucket.
    pub buckets: Vec<[u64; 2]>,
    /// Values beyond the last bucket.
    pub overflow: u64,
    /// Values recorded.
    pub count: u64,
    /// Their sum [ns].
    pub sum_ns: f64,
    /// Smallest [ns] (`u64::MAX` when empty).
    pub min_ns: u64,
    /// Largest [ns].
    pub max_ns: u64,
}

/// Writes a process's end-of-run summary as pretty JSON to `to` (where the launcher reads it)
/// or, without a path, to stdout. The error names the file.
pub fn write_summary<T: Serialize>(summary: &T, to: Option<&Path>) -> std::io::Result<()> {
    let json = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    match to {
        Some(p) => std::fs::write(p, json).map_err(|e| {
            std::io::Error::new(
                e.kind(),
                format!("cannot write summary {}: {e}", p.display()),
            )
        }),
        None => {
            println!("{json}");
            Ok(())
        }
    }
}

#[cfg(test)]
#[path = "stats_tests.rs"]
mod tests;

/// Distribution of a duration [µs]; quantiles are bucket upper edges (25 ns wide below 20 µs,
/// 0.5 µs below 2 ms, 10 µs up to 22 ms, beyond that the maximum).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Number of values.
    pub count: u64,
    /// Smallest.
    pub min_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// What the scheduler reports at the end of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SchedulerSummary {
    /// Cycles completed.
    pub cycles: u64,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// "Lockstep" or "Realtime".
    pub mode: String,
    /// Active controller's name.
    pub controller: String,
    /// Its plug-in file.
    pub controller_path: String,
    /// Cycles whose command was published after the deadline (realtime: the next period's
    /// start; lockstep: compute time longer than one period).
    pub missed_deadlines: u64,
    /// Time from taking the sample to publishing the command, on ordinary cycles.
    pub compute: LatencySummary,
    /// The same on cycles that applied a swap, a parameter change or a fault fallback.
    pub change_compute: LatencySummary,
    /// Controller swaps applied.
    pub swaps: u64,
    /// Parameter changes applied.
    pub param_changes: u64,
    /// Changes refused.
    pub refused_changes: u64,
    /// Largest request-to-active latency [cycles] of changes asked for by clients.
    pub change_latency_cycles_max: u64,
    /// Mean request-to-active latency [cycles].
    pub change_latency_cycles_mean: f64,
    /// Controller active at the end (`none (zero torque after fault)` when a fault left none).
    pub final_controller: String,
    /// The run ended with no controller active: a fault retired it and nothing took over.
    #[serde(default)]
    pub final_faulted: bool,
    /// Cycles the lockstep loop waited for a recorder to catch up.
    pub recorder_waits: u64,
    /// A recorder stopped progressing and the loop went on without it.
    pub recorder_lost: bool,
    /// Heap allocations the host made on the real-time thread after the handshake (only
    /// counted when the process installs `rtcheck::CountingAlloc`; plug-ins not included).
    pub rt_allocations: Option<u64>,
    /// Small allocations on the real-time thread served from the preallocated pool instead
    /// (iceoryx2's one per loan; see `rtcheck`).
    #[serde(default)]
    pub rt_pooled_allocations: Option<u64>,
    /// Wake-up lateness against each cycle's start (realtime only).
    pub lateness: LatencySummary,
    /// Its histogram's counts (realtime only), to pool runs exactly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lateness_counts: Option<HistogramCounts>,
    /// Time from one sample to the next (lockstep round trip through the plant), but the
    /// interval after this process's first sample (the set-up after the handshake).
    pub cycle_time: LatencySummary,
    /// Its histogram's counts, to pool runs exactly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_time_counts: Option<HistogramCounts>,
    /// Cycles with no new sensor sample (realtime).
    pub stale_samples: u64,
    /// Controller faults, each counted once: error or panic, non-finite or out-of-limit
    /// torque, a step over its time budget.
    pub faults: u64,
    /// First fault: cycle and message.
    pub first_fault: Option<(u64, String)>,
    /// Every fault, loss, resumption and refusal the scheduler saw, in order.
    #[serde(default)]
    pub incidents: Vec<crate::incident::Incident>,
    /// Stopped by a signal before the end.
    pub interrupted: bool,
    /// Wall time of the loop [s].
    pub wall_s: f64,
    /// Real-time options of the loop thread: requested, applied, refused with the reason.
    #[serde(default)]
    pub realtime: crate::realtime::RtReport,
    /// The loop waited for each sample by the clock (real time, spin-then-wait, on a CPU of
    /// its own or below the driver's priority; `realtime::timed_wait`): slept until 50 µs
    /// before it was due, then spun.
    #[serde(default)]
    pub timed_wait: bool,
}
