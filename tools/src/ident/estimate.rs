//! The frequency-response estimate from one excitation run: the multisine's exact DFT bins,
//! averaged over every measured period of every phase realisation.
//!
//! With the stabilising loop closed, the plant input u = T_M* is correlated with everything
//! the loop feeds back, so u is not a clean input. The estimate is taken against the
//! excitation reference r instead: Ĝ = S_ry / S_ru, the ratio of two H1 estimates with the
//! noise-free input r (r → y and r → u), which is unbiased whatever linear feedback the loop
//! applies. The coherence reported is that of r → y, |S_ry|² / (S_rr S_yy): 1 for a linear,
//! noise-free bench; noise (encoder quantisation) and nonlinearity (backlash answers each
//! realisation's phases differently) pull it below 1.
//!
//! No window is needed: each segment is one whole multisine period, on whose grid every
//! excited line falls exactly. A drift over a segment is taken out as the ramp
//! (x[end−1] − x[start−1])·i/n, the change over one period (zero in a periodic steady state;
//! the sample before the segment is the previous period of the same realisation, hence at
//! least one settling period).

use nalgebra::Complex;
use std::f64::consts::PI;

/// Errors of the frequency-response identification (estimate and fit).
#[derive(Debug, thiserror::Error)]
pub enum FreqrespError {
    /// The capture holds no complete measured period.
    #[error(
        "the capture holds no complete measured period of the excitation (the controller must write r into DIAG_AUX0 and the period index into DIAG_AUX1, as `excite` does, and `duration_s` must cover at least one settling and one measured period)"
    )]
    NoSegments,
    /// The excitation has no line.
    #[error("the recorded excitation r has no line between DC and Nyquist (is it all zero?)")]
    NoLines,
    /// Too few usable points for the five parameters.
    #[error("{0} frequency points are too few to fit the two-inertia model (need at least 3)")]
    TooFewPoints(usize),
    /// The fit found no physical model.
    #[error("the two-inertia fit failed: {0}")]
    Fit(String),
}

/// The measured periods of a run: their start cycles and their common length n, read
/// from the position slot (`index + i/n` in sample i of n of a measured period, NaN
/// elsewhere). A period cut short, with a missing sample, or without a sample before it (the
/// drift ramp needs it) is left out.
pub fn segments(s: &Signals) -> Result<(Vec<usize>, usize), FreqrespError> {
    let pos = &s.segment;
    // n from the step of the position within a period.
    let n = (1..pos.len())
        .find(|&i| pos[i - 1].is_finite() && pos[i].floor() == pos[i - 1].floor())
        .map(|i| (1.0 / (pos[i] - pos[i - 1])).round())
        .filter(|n| n.is_finite() && *n >= 4.0 && *n < 1e9)
        .ok_or(FreqrespError::NoSegments)? as usize;
    let at = |k: usize, i: usize| {
        let v = pos[k];
        v.is_finite() && ((v - v.floor()) * n as f64 - i as f64).abs() < 1e-3
    };
    let complete = |start: usize| {
        start >= 1
            && start + n <= pos.len()
            && (0..n).all(|i| at(start + i, i) && pos[start + i].floor() == pos[start].floor())
            && [&s.r, &s.u, &s.theta_m, &s.theta_l].iter().all(|x| {
                x.len() >= start + n && x[start - 1..start + n].iter().all(|v| v.is_finite())
            })
    };
    let starts: Vec<usize> = (0..pos.len())
        .filter(|&k| {
            at(k, 0) && (k == 0 || !pos[k - 1].is_finite() || pos[k - 1].floor() != pos[k].floor())
        })
        .filter(|&k| complete(k))
        .collect();
    if starts.is_empty() {
        return Err(FreqrespError::NoSegments);
    }
    Ok((starts, n))
}

/// The signals of a run, one value per cycle from cycle 0.
#[derive(Debug, Clone, Default)]
pub struct Signals {
    /// Excitation reference r [Nm].
    pub r: Vec<f64>,
    /// Torque reference sent, u = T_M* [Nm].
    pub u: Vec<f64>,
    /// Position in the measured periods, `index + i/n`; NaN while settling.
    pub segment: Vec<f64>,
    /// Motor encoder θ_M [rad].
    pub theta_m: Vec<f64>,
    /// Load encoder θ_L [rad].
    pub theta_l: Vec<f64>,
}

/// The measured responses T_M* → θ_M and T_M* → θ_L at the excited lines.
#[derive(Debug, Clone, Default)]
pub struct Response {
    /// Line frequencies [Hz].
    pub freq_hz: Vec<f64>,
    /// T_M* → θ_M [rad/Nm].
    pub g_m: Vec<Complex<f64>>,
    /// T_M* → θ_L [rad/Nm].
    pub g_l: Vec<Complex<f64>>,
    /// Coherence r → θ_M.
    pub coh_m: Vec<f64>,
    /// Coherence r → θ_L.
    pub coh_l: Vec<f64>,
    /// Segments (measured periods) averaged.
    pub segments: usize,
    /// Samples per segment.
    pub n: usize,
}

/// DFT of one segment at `bins`, after taking out the drift ramp.
struct Dft {
    cos: Vec<f64>,
    sin: Vec<f64>,
}

impl Dft {
    fn new(n: usize) -> Self {
        let w = |i: usize| 2.0 * PI * i as f64 / n as f64;
        Self {
            cos: (0..n).map(|i| w(i).cos()).collect(),
            sin: (0..n).map(|i| w(i).sin()).collect(),
        }
    }

    /// X_k = Σ x'[i] e^{−j2πki/n} of x' = x[start..start+n] minus its drift ramp
    /// (`start` ≥ 1).
    fn at(&self, x: &[f64], start: usize, k: usize) -> Complex<f64> {
        let n = self.cos.len();
        let seg = &x[start..start + n];
        let slope = (seg[n - 1] - x[start - 1]) / n as f64;
        let (mut re, mut im, mut idx) = (0.0, 0.0, 0usize);
        for (i, v) in seg.iter().enumerate() {
            let v = v - slope * i as f64;
            re += v * self.cos[idx];
            im -= v * self.sin[idx];
            idx += k;
            if idx >= n {
                idx -= n;
            }
        }
        Complex::new(re, im)
    }
}

/// The excited bins in `[k_lo, k_hi]`: those holding more than 1e-12 of r's power in the
/// first segment (a multisine line holds about 1/lines of it, an empty bin rounding noise).
fn excited_bins(dft: &Dft, r: &[f64], start: usize, k_lo: usize, k_hi: usize) -> Vec<usize> {
    let n = dft.cos.len() as f64;
    let power: f64 = r[start..start + dft.cos.len()]
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        * n;
    (k_lo..=k_hi)
        .filter(|&k| power > 0.0 && dft.at(r, start, k).norm_sqr() > 1e-12 * power)
        .collect()
}

/// Estimates the responses at every line of the excitation from the measured periods of
/// `s`; `period_s` is the control period.
pub fn estimate(s: &Signals, period_s: f64) -> Result<Response, FreqrespError> {
    let (segs, n) = segments(s)?;
    let t_p = n as f64 * period_s;
    let dft = Dft::new(n);
    let bins = excited_bins(&dft, &s.r, segs[0], 1, (n - 1) / 2);
    if bins.is_empty() {
        return Err(FreqrespError::NoLines);
    }
    let mut out = Response {
        segments: segs.len(),
        n,
        ..Default::default()
    };
    for &k in &bins {
        let (mut s_ru, mut s_rm, mut s_rl) =
            (Complex::default(), Complex::default(), Complex::default());
        let (mut s_rr, mut s_mm, mut s_ll) = (0.0, 0.0, 0.0);
        for &start in &segs {
            let r = dft.at(&s.r, start, k);
            let (u, m, l) = (
                dft.at(&s.u, start, k),
                dft.at(&s.theta_m, start, k),
                dft.at(&s.theta_l, start, k),
            );
            s_ru += r.conj() * u;
            s_rm += r.conj() * m;
            s_rl += r.conj() * l;
            s_rr += r.norm_sqr();
            s_mm += m.norm_sqr();
            s_ll += l.norm_sqr();
        }
        let coh = |s_ry: Complex<f64>, s_yy: f64| {
            if s_yy > 0.0 {
                (s_ry.norm_sqr() / (s_rr * s_yy)).min(1.0)
            } else {
                0.0
            }
        };
        out.freq_hz.push(k as f64 / t_p);
        out.g_m.push(s_rm / s_ru);
        out.g_l.push(s_rl / s_ru);
        out.coh_m.push(coh(s_rm, s_mm));
        out.coh_l.push(coh(s_rl, s_ll));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Blocks of `settle` + `periods` periods of `n` samples; the position slot as `excite`
    /// writes it.
    fn segment_slot(k: usize, n: usize, settle: usize, periods: usize) -> f64 {
        let (block, p) = (k / (n * (settle + periods)), k / n % (settle + periods));
        if p >= settle {
            (block * periods + p - settle) as f64 + (k % n) as f64 / n as f64
        } else {
            f64::NAN
        }
    }

    /// A known discrete plant y[k] = a·y[k−1] + b·u[k−1] under feedback u = r − c·y, excited
    /// by a multisine with new phases per block: the estimate against r recovers
    /// b e^{−jω}/(1 − a e^{−jω}), not the closed loop, with coherence 1.
    #[test]
    fn recovers_a_known_plant_inside_a_feedback_loop() {
        let (n, a, b, c) = (64usize, 0.9, 0.5, 0.4);
        let bins = [2usize, 5, 11];
        let mut s = Signals::default();
        let (mut y, mut u_prev) = (0.0f64, 0.0f64);
        for k in 0..2 * 5 * n {
            let block = k / (n * 5);
            let r: f64 = bins
                .iter()
                .map(|&l| (2.0 * PI * (l * k % n) as f64 / n as f64 + (block * l) as f64).cos())
                .sum();
            y = a * y + b * u_prev;
            let u = r - c * y;
            s.r.push(r);
            s.u.push(u);
            s.segment.push(segment_slot(k, n, 3, 2));
            s.theta_m.push(y);
            s.theta_l.push(2.0 * y + 0.1); // a gain and an offset
            u_prev = u;
        }
        let resp = estimate(&s, 1e-3).unwrap();
        assert_eq!((resp.segments, resp.n), (4, n));
        let t_p = n as f64 * 1e-3;
        let want: Vec<f64> = bins.iter().map(|&k| k as f64 / t_p).collect();
        assert_eq!(resp.freq_hz.len(), want.len());
        for (f, w) in resp.freq_hz.iter().zip(&want) {
            approx::assert_relative_eq!(*f, *w, max_relative = 1e-12);
        }
        for (i, &k) in bins.iter().enumerate() {
            let z1 = Complex::from_polar(1.0, -2.0 * PI * k as f64 / n as f64);
            let g = z1 * b / (Complex::new(1.0, 0.0) - z1 * a);
            // Settling leaves 0.7^192 (the closed-loop pole a − bc) of the transient.
            assert_relative_eq!(resp.g_m[i].re, g.re, epsilon = 1e-9);
            assert_relative_eq!(resp.g_m[i].im, g.im, epsilon = 1e-9);
            assert_relative_eq!(resp.g_l[i].re, 2.0 * g.re, epsilon = 1e-9);
            assert_relative_eq!(resp.coh_m[i], 1.0, epsilon = 1e-9);
        }
        // A run cut inside its last measured period loses that period only.
        let mut cut = s.clone();
        cut.theta_l.truncate(2 * 5 * n - 10);
        assert_eq!(estimate(&cut, 1e-3).unwrap().segments, 3);
        // A lost sample drops its period.
        let mut lost = s.clone();
        lost.u[3 * n + 5] = f64::NAN;
        assert_eq!(estimate(&lost, 1e-3).unwrap().segments, 3);
        let none = Signals {
            segment: vec![f64::NAN; s.r.len()],
            ..s.clone()
        };
        assert!(matches!(
            estimate(&none, 1e-3),
            Err(FreqrespError::NoSegments)
        ));
        // Cut inside the first measured period: nothing complete.
        let mut early = s.clone();
        early.segment.truncate(3 * n + 20);
        assert!(matches!(
            estimate(&early, 1e-3),
            Err(FreqrespError::NoSegments)
        ));
        let zero = Signals {
            r: vec![0.0; s.r.len()],
            ..s
        };
        assert!(matches!(estimate(&zero, 1e-3), Err(FreqrespError::NoLines)));
    }

    /// Noise uncorrelated with r lowers the coherence; the estimate stays near the truth.
    #[test]
    fn noise_lowers_the_coherence() {
        let n = 100usize;
        let mut s = Signals::default();
        let mut seed = 7u64;
        for k in 0..9 * n {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0;
            let r = (2.0 * PI * (3 * k % n) as f64 / n as f64).cos();
            s.r.push(r);
            s.u.push(r);
            s.segment.push(segment_slot(k, n, 1, 8));
            s.theta_m.push(3.0 * r + noise);
            s.theta_l.push(3.0 * r);
        }
        let resp = estimate(&s, 1e-3).unwrap();
        assert_eq!((resp.freq_hz.clone(), resp.segments), (vec![30.0], 8));
        assert!(
            resp.coh_m[0] < 0.99 && resp.coh_m[0] > 0.5,
            "{}",
            resp.coh_m[0]
        );
        assert_relative_eq!(resp.coh_l[0], 1.0, epsilon = 1e-9);
        assert_relative_eq!(resp.g_m[0].re, 3.0, epsilon = 0.6);
    }
}
