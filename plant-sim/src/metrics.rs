//! The run metrics, computed once for `backdrive run` (the simulator's summary) and for
//! `compare` (read back from trace files): backlash contact, ω_L against the model response,
//! shaft torque and the observer's estimate.
//!
//! ```
//! use backdrive_plant_sim::metrics::{Metrics, Point};
//! let at = |t, dtheta| Point { t, dtheta, ..Point::default() };
//! let m = Metrics::of([at(0.0, 0.0), at(0.1, 0.007), at(0.2, 0.007)], 0.006);
//! assert_eq!(m.impacts, 1);
//! assert!(!m.within_backlash);
//! ```

use serde::{Deserialize, Serialize};

/// The values of one trace row the metrics read (NaN where a trace lacks them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// t [s].
    pub t: f64,
    /// Δθ [rad].
    pub dtheta: f64,
    /// ω_L [rad/s].
    pub omega_l: f64,
    /// ω_model [rad/s].
    pub omega_model: f64,
    /// T_s [Nm].
    pub shaft_torque: f64,
    /// d_L [Nm].
    pub d_l: f64,
    /// d̂_L [Nm], NaN where the controller has no estimate.
    pub d_hat: f64,
}

impl Default for Point {
    fn default() -> Self {
        Self {
            t: 0.0,
            dtheta: 0.0,
            omega_l: 0.0,
            omega_model: 0.0,
            shaft_torque: 0.0,
            d_l: 0.0,
            d_hat: f64::NAN,
        }
    }
}

/// Metrics of one run (the paper's Section IV comparison and the simulator's summary).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Metrics {
    /// Rows read.
    pub rows: usize,
    /// max |Δθ| [rad].
    pub max_abs_dtheta: f64,
    /// max |Δθ| < ε.
    pub within_backlash: bool,
    /// Time with |Δθ| > ε [s] (rows in contact × the first row interval).
    pub time_in_contact_s: f64,
    /// Entries into contact.
    pub impacts: u32,
    /// RMS of ω_L − ω_model [rad/s].
    pub omega_l_rms_error: f64,
    /// max |ω_L − ω_model| [rad/s].
    pub omega_l_max_error: f64,
    /// max |ω_model| [rad/s].
    pub omega_model_peak: f64,
    /// max |ω_L| [rad/s].
    pub omega_l_peak: f64,
    /// max |T_s| [Nm].
    pub peak_shaft_torque: f64,
    /// RMS of d̂_L − d_L over the rows with an estimate [Nm].
    pub d_hat_rms_error: Option<f64>,
}

impl Metrics {
    /// Computes the metrics of `points` (in time order) for backlash half-width `eps`.
    pub fn of(points: impl IntoIterator<Item = Point>, eps: f64) -> Self {
        let mut acc = MetricsAcc::new(eps);
        for p in points {
            acc.push(p);
        }
        acc.finish()
    }
}

/// [`Metrics`] computed one point at a time, in constant memory (the simulator's summary over
/// a run of any length). No allocation: `push` may run on the real-time thread.
#[derive(Debug, Clone)]
pub struct MetricsAcc {
    m: Metrics,
    eps: f64,
    first_t: Option<f64>,
    dt: f64,
    in_contact: bool,
    contact_rows: u32,
    sq: f64,
    d_sq: f64,
    d_rows: usize,
}

impl MetricsAcc {
    /// No points yet, for backlash half-width `eps`.
    pub fn new(eps: f64) -> Self {
        Self {
            m: Metrics::default(),
            eps,
            first_t: None,
            dt: 0.0,
            in_contact: false,
            contact_rows: 0,
            sq: 0.0,
            d_sq: 0.0,
            d_rows: 0,
        }
    }

    /// Points so far.
    pub fn rows(&self) -> usize {
        self.m.rows
    }

    /// Adds the next point (in time order).
    pub fn push(&mut self, p: Point) {
        let m = &mut self.m;
        match self.first_t {
            None => self.first_t = Some(p.t),
            Some(t0) if m.rows == 1 => self.dt = p.t - t0,
            _ => {}
        }
        m.rows += 1;
        m.max_abs_dtheta = m.max_abs_dtheta.max(p.dtheta.abs());
        let contact = p.dtheta.abs() > self.eps;
        if contact {
            self.contact_rows += 1;
            if !self.in_contact {
                m.impacts += 1;
            }
        }
        self.in_contact = contact;
        let e = p.omega_l - p.omega_model;
        self.sq += e * e;
        m.omega_l_max_error = m.omega_l_max_error.max(e.abs());
        m.omega_model_peak = m.omega_model_peak.max(p.omega_model.abs());
        m.omega_l_peak = m.omega_l_peak.max(p.omega_l.abs());
        m.peak_shaft_torque = m.peak_shaft_torque.max(p.shaft_torque.abs());
        if p.d_hat.is_finite() {
            self.d_sq += (p.d_hat - p.d_l) * (p.d_hat - p.d_l);
            self.d_rows += 1;
        }
    }

    /// The metrics of the points pushed so far.
    pub fn finish(&self) -> Metrics {
        let mut m = self.m.clone();
        // Summed per row, as the time in contact always was.
        m.time_in_contact_s = (0..self.contact_rows).fold(0.0, |acc, _| acc + self.dt);
        m.within_backlash = m.max_abs_dtheta < self.eps;
        if m.rows > 0 {
            m.omega_l_rms_error = (self.sq / m.rows as f64).sqrt();
        }
        if self.d_rows > 0 {
            m.d_hat_rms_error = Some((self.d_sq / self.d_rows as f64).sqrt());
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn ramp(n: usize, dt: f64, f: impl Fn(f64) -> Point) -> Vec<Point> {
        (0..n).map(|k| f(k as f64 * dt)).collect()
    }

    #[test]
    fn contact_counts_entries_and_time() {
        // |Δθ| > ε on rows 2..4 and 7: two impacts, four rows of 1 ms.
        let d = [0.0, 0.001, 0.01, -0.02, 0.01, 0.0, 0.0, 0.009, 0.0];
        let pts: Vec<Point> = d
            .iter()
            .enumerate()
            .map(|(k, &dtheta)| Point {
                t: k as f64 * 1e-3,
                dtheta,
                ..Point::default()
            })
            .collect();
        let m = Metrics::of(pts, 0.006);
        assert_eq!(m.impacts, 2);
        assert_relative_eq!(m.time_in_contact_s, 4e-3, max_relative = 1e-12);
        assert_eq!(m.max_abs_dtheta, 0.02);
        assert!(!m.within_backlash);
        assert!(Metrics::of(pts_with_dtheta(0.005), 0.006).within_backlash);
    }

    fn pts_with_dtheta(d: f64) -> Vec<Point> {
        ramp(3, 1e-3, |t| Point {
            t,
            dtheta: d,
            ..Point::default()
        })
    }

    #[test]
    fn velocity_error_rms_max_and_peaks() {
        // ω_L = 2t, ω_model = t: error t over t = 0, 1, 2, 3.
        let m = Metrics::of(
            ramp(4, 1.0, |t| Point {
                t,
                omega_l: 2.0 * t,
                omega_model: -t,
                shaft_torque: -t / 10.0,
                ..Point::default()
            }),
            0.006,
        );
        // e = 3t: RMS = 3 sqrt((0 + 1 + 4 + 9) / 4).
        assert_relative_eq!(m.omega_l_rms_error, 3.0 * (14.0f64 / 4.0).sqrt());
        assert_relative_eq!(m.omega_l_max_error, 9.0);
        assert_relative_eq!(m.omega_l_peak, 6.0);
        assert_relative_eq!(m.omega_model_peak, 3.0);
        assert_relative_eq!(m.peak_shaft_torque, 0.3);
        assert_eq!(m.rows, 4);
    }

    #[test]
    fn estimate_error_only_over_rows_with_an_estimate() {
        let mut pts = ramp(4, 1.0, |_| Point {
            d_l: 1.0,
            ..Point::default()
        });
        assert_eq!(Metrics::of(pts.clone(), 0.006).d_hat_rms_error, None);
        pts[1].d_hat = 3.0; // error 2
        pts[3].d_hat = 1.0; // error 0
        let m = Metrics::of(pts, 0.006);
        assert_relative_eq!(m.d_hat_rms_error.unwrap(), 2.0f64.sqrt());
    }

    #[test]
    fn empty_run_has_zero_metrics() {
        let m = Metrics::of(Vec::new(), 0.006);
        assert_eq!(
            m,
            Metrics {
                within_backlash: true,
                ..Metrics::default()
            }
        );
    }
}
