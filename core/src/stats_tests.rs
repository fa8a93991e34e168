//! Quantiles of the latency histogram against known distributions.

use super::{COARSE_NS, FINE_NS, Histogram, LatencySummary, MICRO_NS};
use approx::assert_relative_eq;

/// The quantile lies in the bucket of the true value: at most one bucket width above it.
fn assert_within_bucket(h: &Histogram, q: f64, truth: u64, width: u64) {
    let got = h.quantile(q);
    assert!(
        truth <= got && got <= truth + width,
        "q{q}: {got} ns, true {truth} ns, bucket {width} ns"
    );
}

#[test]
fn quantiles_of_a_uniform_distribution_in_the_fine_range() {
    let mut h = Histogram::new();
    for ns in 1..=100_000 {
        h.record(ns);
    }
    for q in [0.01, 0.25, 0.5, 0.9, 0.99, 0.999] {
        assert_within_bucket(&h, q, (q * 100_000.0) as u64, FINE_NS);
    }
    let s = h.summary();
    assert_eq!(s.count, 100_000);
    assert_relative_eq!(s.min_us, 0.001);
    assert_relative_eq!(s.max_us, 100.0);
    assert_relative_eq!(s.mean_us, 50.0005, max_relative = 1e-12);
}

#[test]
fn quantiles_of_a_uniform_distribution_in_the_coarse_range() {
    let mut h = Histogram::new();
    // 2 ms to 12 ms in 100 ns steps.
    let n = 100_000u64;
    for i in 1..=n {
        h.record(2_000_000 + i * 100);
    }
    for q in [0.1, 0.5, 0.99] {
        let truth = 2_000_000 + (q * n as f64) as u64 * 100;
        assert_within_bucket(&h, q, truth, COARSE_NS);
    }
}

#[test]
fn quantiles_of_an_exponential_distribution_across_both_ranges() {
    // Inverse CDF at evenly spread probabilities: mean 400 µs, so p99.9 ≈ 2.76 ms.
    let (n, mean) = (200_000usize, 400_000.0f64);
    let mut h = Histogram::new();
    for i in 0..n {
        let p = (i as f64 + 0.5) / n as f64;
        h.record((-mean * (1.0 - p).ln()) as u64);
    }
    for (q, width) in [(0.5, FINE_NS), (0.99, COARSE_NS), (0.999, COARSE_NS)] {
        let truth = (-mean * (1.0f64 - q).ln()) as u64;
        // The sample quantile differs from the true one by less than one sample spacing.
        let slack = (mean / ((1.0 - q) * n as f64)) as u64 + 1;
        let got = h.quantile(q);
        assert!(
            truth.saturating_sub(slack) <= got && got <= truth + width + slack,
            "q{q}: {got} ns, true {truth} ns"
        );
    }
    assert_relative_eq!(h.summary().mean_us, 400.0, max_relative = 1e-3);
}

#[test]
fn a_rare_outlier_shows_in_the_tail_only() {
    let mut h = Histogram::new();
    for i in 0..1000 {
        h.record(if i % 100 == 0 { 1_000_000 } else { 1_000 });
    }
    let s = h.summary();
    // 1 µs lies in the bucket [1, 1.025) µs. Exactly 1% outliers: the 990th of 1000 values is
    // still an ordinary one, the 999th an outlier, whose quantile is capped at the maximum.
    assert_relative_eq!(s.p50_us, 1.025);
    assert_relative_eq!(s.p99_us, 1.025);
    assert_relative_eq!(s.p999_us, 1000.0);
    assert_relative_eq!(s.max_us, 1000.0);
}

#[test]
fn values_beyond_the_buckets_give_the_maximum() {
    let mut h = Histogram::new();
    for ns in [30_000_000, 40_000_000, 50_000_000] {
        h.record(ns);
    }
    assert_eq!(h.quantile(0.5), 50_000_000);
    assert_eq!(h.summary().min_us, 30_000.0);
    assert_eq!(Histogram::new().summary(), LatencySummary::default());
}

#[test]
fn microsecond_medians_are_told_apart_to_a_few_percent() {
    // A 1.5 µs and a 2.0 µs round trip (with jitter of ±0.2 µs) fell into neighbouring 0.5 µs
    // buckets; below 20 µs the quantile is within one 25 ns bucket of the true value.
    for median in [1_500u64, 2_000, 19_000] {
        let mut h = Histogram::new();
        for i in 0..=400 {
            h.record(median - 200 + i);
        }
        assert_within_bucket(&h, 0.5, median, MICRO_NS);
    }
    // The tiers meet without a gap: 19.99 µs and 20.0 µs land in neighbouring buckets.
    let mut h = Histogram::new();
    h.record(19_990);
    h.record(20_000);
    assert_eq!(h.quantile(0.5), 20_000);
    assert_eq!(h.quantile(1.0), 20_000);
}

#[test]
fn merged_counts_give_the_summary_of_all_values_recorded_in_one() {
    // Values in all three tiers and beyond, split between two histograms.
    let values: Vec<u64> = (0..5_000u64)
        .map(|i| (i * 7_919) % 30_000_000 + i % 13)
        .collect();
    let (mut one, mut a, mut b) = (Histogram::new(), Histogram::new(), Histogram::new());
    for (i, &v) in values.iter().enumerate() {
        one.record(v);
        if i % 3 == 0 { a.record(v) } else { b.record(v) }
    }
    let mut pooled = Histogram::from_counts(&a.counts()).unwrap();
    pooled.merge(&b.counts()).unwrap();
    assert_eq!(pooled.summary(), one.summary());
    assert!(
        one.counts().overflow > 0,
        "the values reach past the last bucket"
    );
    // An empty histogram's counts change nothing.
    pooled.merge(&Histogram::new().counts()).unwrap();
    assert_eq!(pooled.summary(), one.summary());
}

#[test]
fn counts_of_another_layout_are_refused_by_bucket_index() {
    let mut c = Histogram::new().counts();
    c.buckets.push([1_000_000, 1]);
    let err = Histogram::from_counts(&c).err().unwrap().to_string();
    assert!(err.contains("bucket 1000000"), "{err}");
}

#[test]
fn counts_whose_total_is_not_their_buckets_are_refused() {
    let mut h = Histogram::new();
    [1_000, 2_000, 3_000_000].iter().for_each(|&v| h.record(v));
    let mut c = h.counts();
    c.count = 4;
    let err = Histogram::from_counts(&c).err().unwrap().to_string();
    assert!(
        err.contains("say 4 values") && err.contains("hold 3"),
        "{err}"
    );
    // Nothing of the refused counts was added.
    let mut pooled = Histogram::new();
    assert!(pooled.merge(&c).is_err());
    assert_eq!(pooled.summary().count, 0);
}
