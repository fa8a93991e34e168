//! Single-state linear blocks: low-pass, backward difference, model impedance.
//!
//! Each is built for the nominal period and precomputes its coefficients for it. A step gets
//! the [`StepContext`]: at the nominal interval (`skipped == 0`) it uses those coefficients,
//! so lockstep results do not move by a bit; after skipped samples it recomputes them for the
//! actual interval on the spot (a few flops and an `exp`, no allocation, no syscall).

use crate::abi::StepContext;

/// First-order low-pass 1/(τs + 1), discretised exactly for a piecewise-constant input:
/// y[k] = a·y[k−1] + (1 − a)·u[k], a = e^(−Δt/τ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    a: f64,
    cutoff_hz: f64,
    y: f64,
}

impl LowPass {
    /// A filter with cutoff `cutoff_hz` sampled every `period_s`; `cutoff_hz = ∞` passes through.
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        Self {
            a: Self::pole_for(cutoff_hz, period_s),
            cutoff_hz,
            y: 0.0,
        }
    }

    fn pole_for(cutoff_hz: f64, dt: f64) -> f64 {
        if cutoff_hz.is_infinite() {
            0.0
        } else {
            (-2.0 * std::f64::consts::PI * cutoff_hz * dt).exp()
        }
    }

    /// Feeds one input, held since the previous sample, and returns the new output.
    #[inline]
    pub fn step(&mut self, u: f64, ctx: &StepContext) -> f64 {
        let a = if ctx.is_nominal() {
            self.a
        } else {
            Self::pole_for(self.cutoff_hz, ctx.interval_s)
        };
        self.y = a * self.y + (1.0 - a) * u;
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

    /// The pole `a` at the nominal period.
    pub fn pole(&self) -> f64 {
        self.a
    }

    /// Changes the cutoff, keeping the output (no bump).
    pub fn retune(&mut self, cutoff_hz: f64, period_s: f64) {
        let y = self.y;
        *self = Self::new(cutoff_hz, period_s);
        self.y = y;
    }
}

/// Backward difference (x[k] − x[k−1]) / Δt; the first call returns 0.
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

    /// Feeds one sample and returns the difference quotient over the actual interval.
    #[inline]
    pub fn step(&mut self, x: f64, ctx: &StepContext) -> f64 {
        let d = match self.prev {
            Some(p) if ctx.is_nominal() => (x - p) * self.inv_t,
            Some(p) => (x - p) / ctx.interval_s,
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

/// The model impedance 1/(J s + D) as a velocity reference generator, discretised exactly for
/// an input held over the interval (zero-order hold): `step(u)` returns the model's velocity
/// one interval after `u` was applied, ω[k+1] = a·ω[k] + (1 − a)/D · u[k], a = e^(−D Δt / J).
/// With D = 0 it is the integrator ω[k+1] = ω[k] + Δt/J · u[k].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelImpedance {
    a: f64,
    b: f64,
    j: f64,
    d: f64,
    y: f64,
}

impl ModelImpedance {
    /// Impedance with inertia `j` [kg m²] and viscosity `d` [Nms/rad], sampled every `period_s`.
    pub fn new(j: f64, d: f64, period_s: f64) -> Self {
        let (a, b) = Self::coefficients(j, d, period_s);
        Self { a, b, j, d, y: 0.0 }
    }

    fn coefficients(j: f64, d: f64, dt: f64) -> (f64, f64) {
        if d > 0.0 {
            let a = (-d * dt / j).exp();
            (a, (1.0 - a) / d)
        } else {
            (1.0, dt / j)
        }
    }

    /// Feeds the torque `u` [Nm] held over the interval; returns the velocity [rad/s].
    #[inline]
    pub fn step(&mut self, u: f64, ctx: &StepContext) -> f64 {
        let (a, b) = if ctx.is_nominal() {
            (self.a, self.b)
        } else {
            Self::coefficients(self.j, self.d, ctx.interval_s)
        };
        self.y = a * self.y + b * u;
        self.y
    }

    /// Current output.
    pub fn output(&self) -> f64 {
        self.y
    }

    /// Sets the state (bumpless start).
    pub fn set_output(&mut self, y: f64) {
        self.y = y;
    }

    /// Changes the impedance, keeping the current velocity.
    pub fn retune(&mut self, j: f64, d: f64, period_s: f64) {
        let y = self.y;
        *self = Self::new(j, d, period_s);
        self.y = y;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const T: f64 = 1e-4;

    #[test]
    fn lowpass_step_response_matches_continuous_solution() {
        let fc = 30.0;
        let tau = 1.0 / (2.0 * std::f64::consts::PI * fc);
        let mut f = LowPass::new(fc, T);
        let ctx = StepContext::nominal(T);
        for k in 1..=2000 {
            let y = f.step(1.0, &ctx);
            // A constant input is exactly piecewise constant, so the samples are exact.
            assert_relative_eq!(y, 1.0 - (-(k as f64) * T / tau).exp(), epsilon = 1e-12);
        }
    }

    #[test]
    fn lowpass_over_skipped_samples_stays_on_the_continuous_solution() {
        let fc = 30.0;
        let tau = 1.0 / (2.0 * std::f64::consts::PI * fc);
        let mut f = LowPass::new(fc, T);
        let mut k = 0u64;
        for skipped in [0, 3, 0, 0, 7, 1, 0, 20] {
            k += skipped + 1;
            let y = f.step(1.0, &StepContext::after_skipping(T, skipped));
            assert_relative_eq!(y, 1.0 - (-(k as f64) * T / tau).exp(), epsilon = 1e-12);
        }
    }

    #[test]
    fn model_impedance_matches_continuous_solution() {
        let (j, d) = (0.87e-3, 1.71e-3);
        let u = 0.02;
        let ctx = StepContext::nominal(T);
        let mut m = ModelImpedance::new(j, d, T);
        for k in 1..=5000 {
            let y = m.step(u, &ctx);
            let tk = k as f64 * T;
            assert_relative_eq!(y, u / d * (1.0 - (-tk * d / j).exp()), max_relative = 1e-10);
        }
        let mut pure = ModelImpedance::new(j, 0.0, T);
        for k in 1..=10 {
            assert_relative_eq!(
                pure.step(u, &ctx),
                u / j * k as f64 * T,
                max_relative = 1e-12
            );
        }
    }

    #[test]
    fn model_impedance_over_skipped_samples_stays_on_the_continuous_solution() {
        let (j, d) = (0.87e-3, 1.71e-3);
        let u = 0.02;
        let mut m = ModelImpedance::new(j, d, T);
        let mut pure = ModelImpedance::new(j, 0.0, T);
        let mut k = 0u64;
        for skipped in [0, 4, 0, 9, 0, 0, 2] {
            k += skipped + 1;
            let ctx = StepContext::after_skipping(T, skipped);
            let tk = k as f64 * T;
            let y = m.step(u, &ctx);
            assert_relative_eq!(y, u / d * (1.0 - (-tk * d / j).exp()), max_relative = 1e-10);
            assert_relative_eq!(pure.step(u, &ctx), u / j * tk, max_relative = 1e-12);
        }
    }

    #[test]
    fn backward_diff_of_ramp_is_slope() {
        let mut d = BackwardDiff::new(1e-3);
        let ctx = StepContext::nominal(1e-3);
        assert_eq!(d.step(0.0, &ctx), 0.0);
        for k in 1..10 {
            assert_relative_eq!(d.step(2.5 * k as f64 * 1e-3, &ctx), 2.5, epsilon = 1e-9);
        }
    }

    /// The ABI v2 point: a ramp sampled with gaps still differentiates to its slope, where a
    /// nominal-period quotient would jump by (skipped + 1)×.
    #[test]
    fn backward_diff_of_ramp_with_skipped_samples_is_slope() {
        let slope = 2.5;
        let mut d = BackwardDiff::new(T);
        let mut k = 0u64;
        assert_eq!(d.step(0.0, &StepContext::nominal(T)), 0.0);
        for skipped in [0, 1, 0, 5, 0, 0, 13, 2, 0] {
            k += skipped + 1;
            let x = slope * k as f64 * T;
            let v = d.step(x, &StepContext::after_skipping(T, skipped));
            assert_relative_eq!(v, slope, max_relative = 1e-9);
        }
    }

    #[test]
    fn nominal_steps_use_the_precomputed_coefficients_bit_for_bit() {
        // The nominal context must reproduce the v1 arithmetic exactly (lockstep traces).
        let x = [0.1, 0.1003, 0.1011, 0.1013];
        let mut d = BackwardDiff::new(T);
        let mut f = LowPass::new(1000.0, T);
        let ctx = StepContext::nominal(T);
        let a = (-2.0 * std::f64::consts::PI * 1000.0 * T).exp();
        let (mut prev, mut y) = (x[0], 0.0);
        d.prime(prev);
        for &xi in &x[1..] {
            let v1 = (xi - prev) * (1.0 / T);
            y = a * y + (1.0 - a) * v1;
            prev = xi;
            assert_eq!(f.step(d.step(xi, &ctx), &ctx).to_bits(), y.to_bits());
        }
    }
}
