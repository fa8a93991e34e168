//! The excitation signal: random-phase multisines on an exact DFT grid, one table per
//! realisation, computed once when the controller is created (never on the real-time path).
//!
//! Lines sit on bins k·f₀ of the multisine period (f₀ = 1/period), so a whole number of
//! periods holds a whole number of cycles of every line and the estimator needs no window.
//! They are spread logarithmically over the band (every bin where the log grid is denser than
//! the bins), like the log-frequency axis of a Bode plot. Each realisation draws new phases:
//! a linear plant answers every realisation alike, while a nonlinearity (backlash) answers
//! each differently, which the estimator sees as a coherence below 1.

use std::f64::consts::PI;

/// The DFT bins (multiples of 1/period) of `lines` log-spaced lines in `[f_min, f_max]`
/// (deduplicated, increasing, DC and Nyquist excluded); `n` samples per period.
pub fn line_bins(
    f_min_hz: f64,
    f_max_hz: f64,
    period_s: f64,
    lines: usize,
    n: usize,
) -> Vec<usize> {
    let k_min = ((f_min_hz * period_s).ceil() as usize).max(1);
    let k_max = ((f_max_hz * period_s).floor() as usize).min(n.saturating_sub(1) / 2);
    if k_max < k_min || lines == 0 {
        return Vec::new();
    }
    let mut bins: Vec<usize> = (0..lines)
        .map(|i| {
            let x = if lines == 1 {
                0.0
            } else {
                i as f64 / (lines - 1) as f64
            };
            (k_min as f64 * (k_max as f64 / k_min as f64).powf(x)).round() as usize
        })
        .collect();
    bins.dedup();
    bins
}

/// A small deterministic generator (xorshift64*), so a seed gives the same phases on every
/// machine and in every build.
struct XorShift(u64);

impl XorShift {
    fn new(seed: u64) -> Self {
        // Zero is a fixed point of xorshift: mix the seed first.
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// Uniform in [0, 1).
    fn next_unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One period (`n` samples) of the multisine of `bins` with phases from `seed`, scaled to a
/// peak of `amplitude`.
pub fn period_table(bins: &[usize], n: usize, amplitude: f64, seed: u64) -> Vec<f64> {
    let mut rng = XorShift::new(seed);
    let phases: Vec<f64> = bins.iter().map(|_| 2.0 * PI * rng.next_unit()).collect();
    let mut t: Vec<f64> = (0..n)
        .map(|i| {
            bins.iter()
                .zip(&phases)
                .map(|(&k, &p)| {
                    // (k·i) mod n keeps the argument small: exact periodicity in floating point.
                    (2.0 * PI * ((k * i) % n) as f64 / n as f64 + p).cos()
                })
                .sum()
        })
        .collect();
    let peak = t.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if peak > 0.0 {
        let s = amplitude / peak;
        t.iter_mut().for_each(|v| *v *= s);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_log_spaced_inside_the_band_without_duplicates() {
        let b = line_bins(2.0, 300.0, 0.5, 100, 5000);
        assert_eq!(*b.first().unwrap(), 1);
        assert_eq!(*b.last().unwrap(), 150);
        assert!(b.windows(2).all(|w| w[1] > w[0]));
        // Low bins are all taken (the log grid is denser there), high ones thinned out.
        assert_eq!(&b[..4], &[1, 2, 3, 4]);
        assert!(b.len() < 100 && b.len() > 40, "{}", b.len());
        assert!(line_bins(300.0, 2.0, 0.5, 100, 5000).is_empty());
        // Nothing at or above Nyquist.
        assert!(line_bins(1.0, 1e6, 1.0, 50, 100).iter().all(|&k| k < 50));
    }

    #[test]
    fn the_table_has_its_peak_and_only_its_lines() {
        let (n, bins) = (200, [3usize, 7, 20]);
        let t = period_table(&bins, n, 0.25, 4);
        let peak = t.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        approx::assert_relative_eq!(peak, 0.25, max_relative = 1e-12);
        for k in 0..n / 2 {
            let (re, im) = t.iter().enumerate().fold((0.0, 0.0), |(a, b), (i, v)| {
                let w = 2.0 * PI * (k * i) as f64 / n as f64;
                (a + v * w.cos(), b - v * w.sin())
            });
            let mag = (re * re + im * im).sqrt() / n as f64;
            assert_eq!(mag > 1e-9, bins.contains(&k), "bin {k}: {mag}");
        }
        // Another seed, other phases, same lines.
        assert_ne!(t, period_table(&bins, n, 0.25, 5));
    }
}
