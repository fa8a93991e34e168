//! Plot helpers: decimation to the terminal's resolution, axis limits and labels.

use ratatui::text::Line;

/// At most about `2 × buckets` points of `pts` (in time order): each bucket's smallest and
/// largest value, so a spike narrower than a terminal cell still shows.
pub fn decimate(pts: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    let buckets = buckets.max(1);
    if pts.len() <= 2 * buckets {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in pts.chunks(per) {
        let lo = chunk.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(&lo), Some(&hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

/// A symmetric axis limit a little above `max_abs` (a small positive one when it is zero or
/// not finite, so the axis never collapses).
pub fn symmetric_limit(max_abs: f64) -> f64 {
    if max_abs.is_finite() && max_abs > 0.0 {
        max_abs * 1.1
    } else {
        1e-3
    }
}

/// `n` evenly spaced labels from `lo` to `hi` with `digits` decimals and `unit` appended
/// (ratatui spreads an axis's labels evenly over its bounds).
pub fn span_labels(lo: f64, hi: f64, n: usize, digits: usize, unit: &str) -> Vec<Line<'static>> {
    let n = n.max(2);
    (0..n)
        .map(|i| {
            let v = lo + (hi - lo) * i as f64 / (n - 1) as f64;
            // -0.000 reads as a sign error; show zero plainly.
            let v = if v.abs() < 0.5 * 10f64.powi(-(digits as i32)) {
                0.0
            } else {
                v
            };
            Line::raw(format!("{v:.digits$}{unit}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_each_buckets_extremes_in_time_order() {
        let pts: Vec<(f64, f64)> = (0..1000).map(|i| (i as f64, 0.0)).collect();
        let mut spiky = pts.clone();
        spiky[503].1 = 5.0;
        spiky[777].1 = -3.0;
        let d = decimate(&spiky, 10);
        assert!(d.len() <= 20, "{}", d.len());
        assert!(d.contains(&(503.0, 5.0)) && d.contains(&(777.0, -3.0)));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert_eq!(decimate(&pts[..15], 10).len(), 15);
    }

    #[test]
    fn labels_span_the_bounds_and_limits_never_collapse() {
        let l: Vec<String> = span_labels(-12.0, 12.0, 5, 1, "")
            .iter()
            .map(|l| l.to_string())
            .collect();
        assert_eq!(l, ["-12.0", "-6.0", "0.0", "6.0", "12.0"]);
        assert_eq!(symmetric_limit(0.0), 1e-3);
        assert_eq!(symmetric_limit(f64::NAN), 1e-3);
        assert!((symmetric_limit(2.0) - 2.2).abs() < 1e-12);
    }
}
