//! One simulated axis: its plant, its sensors (encoder quantisation, force sensor) and the
//! metrics of its rows. [`crate::Sim`] runs one per joint, independently.
//!
//! Real-time path (called from the driver loop): no allocation after [`Axis::new`] (the force
//! sensor's delay line is reserved there), no lock, no syscall.

use crate::axes::AxisConfig;
use crate::config::ForceSensorConfig;
use crate::metrics::{MetricsAcc, Point};
use crate::model::{Plant, quantise};
use crate::trace::TraceRow;
use backdrive_core::sample::{JointSensor, JointTruth};
use std::collections::VecDeque;

/// Small seeded Gaussian generator for the force-sensor noise (xorshift64* + Box–Muller), so
/// runs are reproducible without a dependency.
#[derive(Debug, Clone)]
struct Noise {
    s: u64,
}

impl Noise {
    fn new(seed: u64) -> Self {
        Self {
            s: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }
    fn uniform(&mut self) -> f64 {
        self.s ^= self.s >> 12;
        self.s ^= self.s << 25;
        self.s ^= self.s >> 27;
        let v = self.s.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((v >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// One axis of the bench.
pub(crate) struct Axis {
    pub(crate) plant: Plant,
    encoder_bits: Option<u32>,
    force: ForceSensorConfig,
    force_delay: VecDeque<f64>,
    noise: Noise,
    pub(crate) eps: f64,
    pub(crate) metrics: MetricsAcc,
}

impl Axis {
    /// The axis `a` at control period `period`.
    pub(crate) fn new(a: &AxisConfig, period: f64) -> Self {
        let f = a.plant.force_sensor.clone();
        Self {
            plant: Plant::new(&a.plant, &a.disturbance, period),
            encoder_bits: a.plant.encoder_bits,
            force_delay: VecDeque::with_capacity(f.delay_samples as usize + 1),
            noise: Noise::new(f.seed),
            force: f,
            eps: a.plant.backlash_eps,
            metrics: MetricsAcc::new(a.plant.backlash_eps),
        }
    }

    /// The true states now.
    pub(crate) fn truth(&self) -> JointTruth {
        let p = &self.plant;
        JointTruth {
            theta_m: p.theta_m(),
            theta_l: p.theta_l(),
            omega_m: p.omega_m(),
            omega_l: p.omega_l(),
            torque_motor: p.torque_motor(),
            shaft_torque: p.shaft_torque(),
            d_l: p.d_l(),
            omega_model: p.omega_model(),
        }
    }

    /// The sensors' readings of `truth` (once per sample: the force sensor's delay line and
    /// noise advance).
    pub(crate) fn sense(&mut self, truth: &JointTruth) -> JointSensor {
        JointSensor {
            motor_angle: quantise(truth.theta_m, self.encoder_bits),
            load_angle: quantise(truth.theta_l, self.encoder_bits),
            motor_torque: truth.torque_motor,
            force: self.force_reading(truth.d_l),
        }
    }

    fn force_reading(&mut self, d_l: f64) -> f64 {
        let n = self.force.delay_samples as usize;
        self.force_delay.push_back(d_l);
        let delayed = if self.force_delay.len() > n {
            self.force_delay.pop_front().unwrap_or(d_l)
        } else {
            0.0
        };
        if self.force.noise_std > 0.0 {
            delayed + self.force.noise_std * self.noise.gauss()
        } else {
            delayed
        }
    }

    /// A finished row of this axis, into its metrics.
    pub(crate) fn account(&mut self, row: &TraceRow) {
        self.metrics.push(Point::from(row));
    }
}

/// Whether every state of `truth` is finite.
pub(crate) fn finite(truth: &JointTruth) -> bool {
    [
        truth.theta_m,
        truth.theta_l,
        truth.omega_m,
        truth.omega_l,
        truth.torque_motor,
        truth.d_l,
        truth.omega_model,
    ]
    .iter()
    .all(|v| v.is_finite())
}

/// The row of a cycle sensed at `time` with `truth`, before its command (NaN there).
pub(crate) fn row_of(time: f64, truth: &JointTruth) -> TraceRow {
    TraceRow {
        t: time,
        theta_m: truth.theta_m,
        theta_l: truth.theta_l,
        omega_m: truth.omega_m,
        omega_l: truth.omega_l,
        dtheta: truth.theta_m - truth.theta_l,
        torque_ref: f64::NAN,
        torque_motor: truth.torque_motor,
        shaft_torque: truth.shaft_torque,
        d_l: truth.d_l,
        omega_model: truth.omega_model,
        d_hat: f64::NAN,
        omega_l_ref: f64::NAN,
    }
}
