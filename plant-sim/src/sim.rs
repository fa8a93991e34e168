//! [`Sim`]: the plant model as a driver [`Backend`], with the sensors (encoder quantisation,
//! force sensor), the run's summary computed as it goes and trace rows streamed as they are
//! finished, so neither grows with the run.
//!
//! Everything here runs on the driver loop, the real-time thread in real-time mode: no
//! allocation after [`Sim::new`], no lock, no syscall (rows leave through
//! [`TraceWriter::push`]).

use crate::config::{ForceSensorConfig, SimConfig};
use crate::metrics::{MetricsAcc, Point};
use crate::model::{Plant, quantise};
use crate::summary::{PlantSummary, from_metrics};
use crate::trace::{TraceError, TraceRow, TraceWriter};
use backdrive_core::config::Experiment;
use backdrive_core::driver::Backend;
use backdrive_core::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, GroundTruth, JointSensor, JointTruth,
    SensorSample,
};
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

/// The simulated bench as a driver backend.
pub struct Sim {
    plant: Plant,
    encoder_bits: Option<u32>,
    force: ForceSensorConfig,
    force_delay: VecDeque<f64>,
    noise: Noise,
    eps: f64,
    /// The row of the cycle sensed last, until its command arrives.
    pending: Option<(u64, TraceRow)>,
    /// The next cycle that starts a row (each cycle is traced once, when first sensed).
    next_cycle: u64,
    metrics: MetricsAcc,
    trace: Option<TraceWriter>,
    /// The first cycle whose state was NaN or infinite.
    non_finite_at: Option<u64>,
}

impl Sim {
    /// A bench for experiment `exp` with sections `sim`.
    pub fn new(exp: &Experiment, sim: &SimConfig) -> Self {
        let f = sim.plant.force_sensor.clone();
        Self {
            plant: Plant::new(&sim.plant, &sim.disturbance, exp.period_s()),
            encoder_bits: sim.plant.encoder_bits,
            force_delay: VecDeque::with_capacity(f.delay_samples as usize + 1),
            noise: Noise::new(f.seed),
            force: f,
            eps: sim.plant.backlash_eps,
            pending: None,
            next_cycle: 0,
            metrics: MetricsAcc::new(sim.plant.backlash_eps),
            trace: None,
            non_finite_at: None,
        }
    }

    /// Streams every finished row to `w` from now on.
    pub fn stream_trace(&mut self, w: TraceWriter) {
        self.trace = Some(w);
    }

    /// The underlying plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The first cycle whose simulated state was NaN or infinite, if any.
    pub fn non_finite_at(&self) -> Option<u64> {
        self.non_finite_at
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

    /// A finished row: into the summary and the trace.
    fn emit(&mut self, row: TraceRow) {
        self.metrics.push(Point::from(&row));
        if let Some(w) = &mut self.trace {
            w.push(row);
        }
    }

    /// Summary metrics over the rows finished so far.
    pub fn summary(&self) -> PlantSummary {
        from_metrics(&self.metrics.finish(), self.eps, self.plant.substeps())
    }

    /// Ends the run: a row sensed but never answered is kept as it is (no command), then the
    /// trace is completed. Returns the summary of every row.
    pub fn finish(&mut self) -> (PlantSummary, Result<(), TraceError>) {
        if let Some((_, row)) = self.pending.take() {
            self.emit(row);
        }
        let trace = self.trace.take().map_or(Ok(()), TraceWriter::finish);
        (self.summary(), trace)
    }
}

impl Backend for Sim {
    fn sense(&mut self, cycle: u64, time: f64) -> (SensorSample, Option<GroundTruth>) {
        let p = &self.plant;
        let truth = JointTruth {
            theta_m: p.theta_m(),
            theta_l: p.theta_l(),
            omega_m: p.omega_m(),
            omega_l: p.omega_l(),
            torque_motor: p.torque_motor(),
            shaft_torque: p.shaft_torque(),
            d_l: p.d_l(),
            omega_model: p.omega_model(),
        };
        let force = self.force_reading(truth.d_l);
        let mut s = SensorSample {
            cycle,
            time,
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0] = JointSensor {
            motor_angle: quantise(truth.theta_m, self.encoder_bits),
            load_angle: quantise(truth.theta_l, self.encoder_bits),
            motor_torque: truth.torque_motor,
            force,
        };
        let mut g = GroundTruth {
            cycle,
            time,
            joint_count: 1,
            ..Default::default()
        };
        g.joints[0] = truth;
        let finite = [
            truth.theta_m,
            truth.theta_l,
            truth.omega_m,
            truth.omega_l,
            truth.torque_motor,
            truth.d_l,
            truth.omega_model,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite && self.non_finite_at.is_none() {
            self.non_finite_at = Some(cycle);
        }
        if cycle == self.next_cycle {
            if let Some((_, row)) = self.pending.take() {
                self.emit(row);
            }
            self.next_cycle += 1;
            self.pending = Some((
                cycle,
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
                },
            ));
        }
        (s, Some(g))
    }

    fn actuate(&mut self, cycle: u64, cmd: &ActuatorCommand) {
        self.plant.set_command(cmd.torque_ref[0]);
        // The command answering the pending row finishes it.
        if let Some((k, mut row)) = self.pending
            && k == cycle
        {
            self.pending = None;
            row.torque_ref = cmd.torque_ref[0];
            row.d_hat = cmd.diag[0][DIAG_D_HAT];
            row.omega_l_ref = cmd.diag[0][DIAG_OMEGA_L_REF];
            self.emit(row);
        }
    }

    fn advance(&mut self, _dt: f64) {
        self.plant.advance();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim_with(force: ForceSensorConfig) -> Sim {
        let text = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
                disturbance: (step: Some((amplitude: 0.02, start_s: 0.01, end_s: 0.05)), lowpass_hz: None),
                controller: (plugin: "none"))"#;
        let exp = Experiment::from_ron_str(text, "t.ron").unwrap();
        let mut sim = SimConfig::from_ron(text, "t.ron").unwrap();
        sim.plant.force_sensor = force;
        Sim::new(&exp, &sim)
    }

    fn readings(sim: &mut Sim) -> Vec<(f64, f64)> {
        (0..100)
            .map(|k| {
                let (s, g) = sim.sense(k, k as f64 * 1e-3);
                sim.actuate(k, &ActuatorCommand::answering(&s));
                sim.advance(1e-3);
                (s.joints[0].force, g.unwrap().joints[0].d_l)
            })
            .collect()
    }

    #[test]
    fn ideal_force_sensor_reads_d_l() {
        let r = readings(&mut sim_with(ForceSensorConfig::default()));
        assert!(r.iter().all(|(f, d)| f == d));
        assert!(r.iter().any(|(f, _)| *f == 0.02));
    }

    #[test]
    fn force_sensor_delay_shifts_by_whole_samples() {
        let ideal = readings(&mut sim_with(ForceSensorConfig::default()));
        let delayed = readings(&mut sim_with(ForceSensorConfig {
            delay_samples: 3,
            ..Default::default()
        }));
        for k in 3..100 {
            assert_eq!(delayed[k].0, ideal[k - 3].0, "sample {k}");
        }
        assert!(delayed[..3].iter().all(|(f, _)| *f == 0.0));
    }

    #[test]
    fn force_sensor_noise_is_seeded_and_has_the_configured_spread() {
        let cfg = ForceSensorConfig {
            noise_std: 0.001,
            seed: 7,
            ..Default::default()
        };
        let a = readings(&mut sim_with(cfg.clone()));
        let b = readings(&mut sim_with(cfg.clone()));
        assert_eq!(a, b, "same seed, same noise");
        let c = readings(&mut sim_with(ForceSensorConfig { seed: 8, ..cfg }));
        assert_ne!(a, c);
        let e: Vec<f64> = a.iter().map(|(f, d)| f - d).collect();
        let std = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
        assert!((0.0007..0.0013).contains(&std), "std {std}");
    }

    /// The streamed summary and trace equal those of the whole run's rows kept in memory
    /// (what the simulator did before it streamed), including a last row sensed but never
    /// answered, as when a run is interrupted.
    #[test]
    fn streamed_summary_and_trace_equal_those_of_all_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.csv");
        let mut sim = sim_with(ForceSensorConfig::default());
        sim.stream_trace(TraceWriter::create(&path, true, true).unwrap());
        let mut rows = Vec::new();
        for k in 0..60u64 {
            let (s, g) = sim.sense(k, k as f64 * 1e-3);
            let g = g.unwrap().joints[0];
            let mut row = TraceRow {
                t: k as f64 * 1e-3,
                theta_m: g.theta_m,
                theta_l: g.theta_l,
                omega_m: g.omega_m,
                omega_l: g.omega_l,
                dtheta: g.theta_m - g.theta_l,
                torque_ref: f64::NAN,
                torque_motor: g.torque_motor,
                shaft_torque: g.shaft_torque,
                d_l: g.d_l,
                omega_model: g.omega_model,
                d_hat: f64::NAN,
                omega_l_ref: f64::NAN,
            };
            if k < 59 {
                let mut c = ActuatorCommand::answering(&s);
                c.torque_ref[0] = 0.01 * (k as f64).sin();
                c.diag[0][DIAG_D_HAT] = k as f64;
                row.torque_ref = c.torque_ref[0];
                row.d_hat = k as f64;
                row.omega_l_ref = c.diag[0][DIAG_OMEGA_L_REF];
                sim.actuate(k, &c);
                sim.advance(1e-3);
            }
            rows.push(row);
        }
        let (summary, trace) = sim.finish();
        trace.unwrap();
        let eps = SimConfig::default().plant.backlash_eps;
        assert_eq!(
            summary,
            crate::summarize(&rows, eps, sim.plant().substeps())
        );
        assert_eq!(summary.cycles, 60);
        let kept = dir.path().join("kept.csv");
        crate::write_trace(&kept, &rows, true).unwrap();
        assert_eq!(std::fs::read(&kept).unwrap(), std::fs::read(&path).unwrap());
    }

    #[test]
    fn a_state_driven_to_infinity_is_caught_with_its_cycle() {
        let mut sim = sim_with(ForceSensorConfig::default());
        for k in 0..5u64 {
            let (s, _) = sim.sense(k, k as f64 * 1e-3);
            let mut c = ActuatorCommand::answering(&s);
            // The exact integrator keeps a huge finite torque's motion finite (as it is), so
            // the command itself must be infinite to drive the state there.
            c.torque_ref[0] = if k == 2 { f64::INFINITY } else { 0.0 };
            sim.actuate(k, &c);
            sim.advance(1e-3);
        }
        let at = sim.non_finite_at().expect("caught");
        assert!((3..5).contains(&at), "{at}");
        assert_eq!(sim_with(ForceSensorConfig::default()).non_finite_at(), None);
    }
}
