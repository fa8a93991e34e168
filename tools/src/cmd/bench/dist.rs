//! The shape every figure reports: a distribution (p50, p99, p99.9, max) and ratios against a
//! baseline measured in the same invocation.

use backdrive_core::stats::LatencySummary;
use serde::Serialize;

/// A distribution of one quantity (its unit is in the field name that holds it).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Dist {
    /// Smallest (exact, where the quantiles of a histogram are bucket edges).
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Number of values.
    pub count: u64,
}

impl Dist {
    /// From a histogram summary [µs], scaled by `scale` (1.0 keeps µs, 1e-3 gives ms).
    pub fn from_summary(s: &LatencySummary, scale: f64) -> Self {
        Self {
            min: s.min_us * scale,
            p50: s.p50_us * scale,
            p99: s.p99_us * scale,
            p999: s.p999_us * scale,
            max: s.max_us * scale,
            count: s.count,
        }
    }

    /// From raw values (sorted here); nearest-rank quantiles.
    pub fn from_values(v: &mut [f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Self {
            min: v[0],
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: v[v.len() - 1],
            count: v.len() as u64,
        }
    }

    /// `p50 / p99 / p99.9 / max` with `digits` decimals, for the tables.
    pub fn show(&self, digits: usize) -> String {
        format!(
            "{:.d$} / {:.d$} / {:.d$} / {:.d$}",
            self.p50,
            self.p99,
            self.p999,
            self.max,
            d = digits
        )
    }
}

/// The smallest denominator a ratio uses, so a ratio is always finite: a baseline measured as
/// 0 (below the histogram's resolution) counts as this much.
const FLOOR: f64 = 1e-3;

/// `a / b`, finite and positive for non-negative inputs (both floored at [`FLOOR`]).
pub fn ratio(a: f64, b: f64) -> f64 {
    a.max(FLOOR) / b.max(FLOOR)
}

/// Quantile-by-quantile ratios of a measurement against its baseline.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ratios {
    /// Minima: exact, where the quantiles are bucket edges.
    pub ratio_min: f64,
    /// Medians.
    pub ratio_p50: f64,
    /// 99th percentiles.
    pub ratio_p99: f64,
    /// 99.9th percentiles.
    pub ratio_p999: f64,
    /// Maxima.
    pub ratio_max: f64,
}

impl Ratios {
    /// `of` against `baseline`.
    pub fn of(of: &Dist, baseline: &Dist) -> Self {
        Self {
            ratio_min: ratio(of.min, baseline.min),
            ratio_p50: ratio(of.p50, baseline.p50),
            ratio_p99: ratio(of.p99, baseline.p99),
            ratio_p999: ratio(of.p999, baseline.p999),
            ratio_max: ratio(of.max, baseline.max),
        }
    }
}

/// A goal of the issue and whether this run met it (reported, never faked).
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// The goal, e.g. `ratio_p50 <= 1.3`.
    pub goal: String,
    /// Whether the measured value meets it.
    pub met: bool,
}

impl Goal {
    /// `value <= limit`, described as `what <= limit`.
    pub fn at_most(what: &str, value: f64, limit: f64) -> Self {
        Self {
            goal: format!("{what} <= {limit}"),
            met: value <= limit,
        }
    }

    /// `met` or `NOT met`.
    pub fn word(&self) -> &'static str {
        if self.met { "met" } else { "NOT met" }
    }
}

impl std::fmt::Display for Goal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} — {}", self.goal, self.word())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let mut v: Vec<f64> = (1..=1000).rev().map(f64::from).collect();
        let d = Dist::from_values(&mut v);
        assert_eq!(
            (d.min, d.p50, d.p99, d.p999, d.max),
            (1.0, 500.0, 990.0, 999.0, 1000.0)
        );
        assert_eq!(d.count, 1000);
    }

    #[test]
    fn ratios_stay_finite_on_a_zero_baseline() {
        let r = Ratios::of(
            &Dist {
                p50: 2.0,
                ..Dist::default()
            },
            &Dist::default(),
        );
        assert!(r.ratio_p50.is_finite() && r.ratio_p50 > 0.0);
        assert!(r.ratio_max.is_finite() && r.ratio_max > 0.0);
        assert_eq!(ratio(3.0, 1.5), 2.0);
    }
}
