//! Discrete-time building blocks shared by every controller plug-in.
//!
//! One implementation each, unit-tested against the analytic response, so that two plug-ins
//! that both "low-pass at 1 kHz" really do the same thing.
//!
//! ```
//! use backdrive_core::blocks::LowPass;
//! let mut f = LowPass::new(1000.0, 1e-4);
//! let y = f.step(1.0);
//! assert!(y > 0.0 && y < 1.0);
//! ```

/// First-order low-pass 1/(τs + 1), discretised exactly for a piecewise-constant input:
/// y[k] = a·y[k−1] + (1 − a)·u[k], a = e^(−T/τ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    a: f64,
    y: f64,
}

impl LowPass {
    /// A filter with cutoff `cutoff_hz` sampled every `period_s`; `cutoff_hz = ∞` passes through.
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        let a = if cutoff_hz.is_infinite() {
            0.0
        } else {
            (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp()
        };
        Self { a, y: 0.0 }
    }

    /// Feeds one input and returns the new output.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        self.y = self.a * self.y + (1.0 - self.a) * u;
        self.y
    }

    /// Current output.
    pub fn output(&self) -> f64 {
        self.y
    }

    /// Sets the state, e.g. for a bumpless start.
    pub fn set_output(&mut self, y: f64) {
        self.y = y;
    }

    /// The pole `a`.
    pub fn pole(&self) -> f64 {
        self.a
    }
}

/// Backward difference (x[k] − x[k−1]) / T; the first call returns 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackwardDiff {
    inv_t: f64,
    prev: Option<f64>,
}

impl BackwardDiff {
    /// A differentiator for samples every `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            inv_t: 1.0 / period_s,
            prev: None,
        }
    }

    /// Feeds one sample and returns the difference quotient.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let d = match self.prev {
            Some(p) => (x - p) * self.inv_t,
            None => 0.0,
        };
        self.prev = Some(x);
        d
    }

    /// Primes the previous sample so the next step continues without a spike.
    pub fn prime(&mut self, x: f64) {
        self.prev = Some(x);
    }

    /// Forgets the previous sample.
    pub fn reset(&mut self) {
        self.prev = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn lowpass_step_response_matches_continuous_solution() {
        let (fc, t) = (30.0, 1e-4);
        let tau = 1.0 / (2.0 * std::f64::consts::PI * fc);
        let mut f = LowPass::new(fc, t);
        for k in 1..=2000 {
            let y = f.step(1.0);
            // A constant input is exactly piecewise constant, so the samples are exact.
            assert_relative_eq!(y, 1.0 - (-(k as f64) * t / tau).exp(), epsilon = 1e-12);
        }
    }

    #[test]
    fn backward_diff_of_ramp_is_slope() {
        let mut d = BackwardDiff::new(1e-3);
        assert_eq!(d.step(0.0), 0.0);
        for k in 1..10 {
            assert_relative_eq!(d.step(2.5 * k as f64 * 1e-3), 2.5, epsilon = 1e-9);
        }
    }
}
