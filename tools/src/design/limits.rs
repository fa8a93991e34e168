//! Stability limits of one gain: the largest value up to which the loop stays stable, by a
//! geometric scan from a small gain (the first crossing) and bisection on the growth rate.

/// Where a loop stops being stable as one gain rises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Limit {
    /// Stable below this gain, unstable just above it.
    Bounded(f64),
    /// Stable over the whole range searched, up to this gain.
    NoneUpTo(f64),
    /// Already unstable at the smallest gain tried.
    UnstableFrom(f64),
}

impl Limit {
    /// The limit, if the loop has one in the range searched.
    pub fn value(&self) -> Option<f64> {
        match self {
            Limit::Bounded(v) => Some(*v),
            _ => None,
        }
    }

    /// For text output: "50.37" or "none up to 1e6" or "unstable from 1e-3".
    pub fn describe(&self, digits: usize) -> String {
        match self {
            Limit::Bounded(v) => format!("{v:.digits$}"),
            Limit::NoneUpTo(v) => format!("none (stable up to {v:.0e})"),
            Limit::UnstableFrom(v) => format!("unstable already at {v:.0e}"),
        }
    }
}

/// The first gain in [`from`, `to`] at which `stable` turns false, to a relative 1e-9.
pub fn largest_stable(stable: impl Fn(f64) -> bool, from: f64, to: f64) -> Limit {
    if !stable(from) {
        return Limit::UnstableFrom(from);
    }
    let mut lo = from;
    loop {
        let hi = lo * 1.25;
        if hi > to {
            return Limit::NoneUpTo(to);
        }
        if !stable(hi) {
            return Limit::Bounded(bisect(&stable, lo, hi));
        }
        lo = hi;
    }
}

fn bisect(stable: &impl Fn(f64) -> bool, mut lo: f64, mut hi: f64) -> f64 {
    while (hi - lo) > 1e-9 * hi {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::closed_loop::{continuous_p_loop, discrete_loop};
    use crate::design::controller::impedance_force;
    use crate::design::plant::{PlantParams, Side};
    use approx::assert_relative_eq;

    fn plant(k: f64) -> PlantParams {
        PlantParams {
            k,
            ..PlantParams::table1()
        }
    }

    /// Textbook loop: a damped inertia behind a first-order lag under P position feedback,
    /// τJ s³ + (J + τD) s² + D s + K' = 0. Routh: stable iff K' < D(J + τD)/(τJ).
    #[test]
    fn p_on_free_motor_matches_routh() {
        let p = plant(0.0);
        let (j, d, tau) = (p.j_m, p.d_m, p.tau_c());
        let routh = d * (j + tau * d) / (tau * j);
        let lim = largest_stable(
            |g| continuous_p_loop(&p, Side::Free, g).is_stable(),
            1e-3,
            1e6,
        );
        assert_relative_eq!(lim.value().unwrap(), routh, max_relative = 1e-6);
    }

    /// Textbook sampled loop: velocity P on a pure inertia with an ideal actuator and the
    /// backward difference v[k] = (θ[k] − θ[k−1])/T, u = −K v. With a = K T/J the ZOH gives
    /// ω[k+1] = ω[k] − a·v[k], v[k+1] = ω[k] − (a/2)·v[k]: z² + (a/2 − 1)z + a/2, a complex
    /// pair with |z|² = a/2, which leaves the unit circle at a = 2, i.e. K = 2J/T.
    #[test]
    fn velocity_p_on_inertia_with_backward_difference_matches_closed_form() {
        // A current loop 10⁴ × faster than the sampling is an ideal actuator to 1e-4 here.
        let p = PlantParams {
            d_m: 0.0,
            current_loop_hz: 1e7,
            ..plant(0.0)
        };
        let t = 1e-3;
        let lim = largest_stable(
            |g| discrete_loop(&p, Side::Free, t, &impedance_force(g, t)).is_stable(),
            1e-4,
            1e3,
        );
        assert_relative_eq!(lim.value().unwrap(), 2.0 * p.j_m / t, max_relative = 1e-3);
    }

    #[test]
    fn reports_no_limit_and_unstable_start() {
        assert_eq!(largest_stable(|_| true, 1.0, 100.0), Limit::NoneUpTo(100.0));
        assert_eq!(
            largest_stable(|_| false, 1.0, 100.0),
            Limit::UnstableFrom(1.0)
        );
        assert_relative_eq!(
            largest_stable(|g| g < 7.3, 1.0, 100.0).value().unwrap(),
            7.3,
            max_relative = 1e-8
        );
    }
}
