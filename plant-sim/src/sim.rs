//! [`Sim`]: the plant model as a driver [`Backend`], one independent [`Axis`] per joint, with
//! the run's summary computed as it goes and trace rows streamed as they are finished, so
//! neither grows with the run.
//!
//! Everything here runs on the driver loop, the real-time thread in real-time mode: no
//! allocation after [`Sim::new`], no lock, no syscall (rows leave through
//! [`TraceWriter::push_frame`], lock-free; only a lockstep run whose trace queue is full
//! yields there until the writer catches up, so no row is lost).

use crate::axis::{Axis, finite, row_of};
use crate::config::SimConfig;
use crate::model::Plant;
use crate::summary::{PlantSummary, from_axes};
use crate::trace::{TraceError, TraceRow, TraceWriter};
use backdrive_core::config::Experiment;
use backdrive_core::driver::Backend;
use backdrive_core::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, GroundTruth, MAX_JOINTS, SensorSample,
};

/// The simulated bench as a driver backend.
pub struct Sim {
    axes: Vec<Axis>,
    /// The rows (one per axis) of the cycle sensed last, until its command arrives.
    pending: Option<(u64, [TraceRow; MAX_JOINTS])>,
    /// The next cycle that starts a row (each cycle is traced once, when first sensed).
    next_cycle: u64,
    trace: Option<TraceWriter>,
    /// The first cycle whose state was NaN or infinite.
    non_finite_at: Option<u64>,
}

impl Sim {
    /// A bench for experiment `exp` with sections `sim`: one axis per entry of `sim`.
    pub fn new(exp: &Experiment, sim: &SimConfig) -> Self {
        Self {
            axes: sim
                .axes()
                .iter()
                .map(|a| Axis::new(a, exp.period_s()))
                .collect(),
            pending: None,
            next_cycle: 0,
            trace: None,
            non_finite_at: None,
        }
    }

    /// Streams every finished row to `w` from now on.
    pub fn stream_trace(&mut self, w: TraceWriter) {
        self.trace = Some(w);
    }

    /// Number of axes (the samples' `joint_count`).
    pub fn axis_count(&self) -> usize {
        self.axes.len()
    }

    /// The plant of axis 0.
    pub fn plant(&self) -> &Plant {
        &self.axes[0].plant
    }

    /// The first cycle whose simulated state was NaN or infinite, if any.
    pub fn non_finite_at(&self) -> Option<u64> {
        self.non_finite_at
    }

    /// A finished cycle (one row per axis): into the summary and the trace.
    fn emit(&mut self, rows: &[TraceRow; MAX_JOINTS]) {
        let n = self.axes.len();
        for (a, r) in self.axes.iter_mut().zip(rows) {
            a.account(r);
        }
        if let Some(w) = &mut self.trace {
            w.push_frame(&rows[..n]);
        }
    }

    /// Summary metrics over the rows finished so far.
    pub fn summary(&self) -> PlantSummary {
        from_axes(&self.axes)
    }

    /// Ends the run: a row sensed but never answered is kept as it is (no command), then the
    /// trace is completed. Returns the summary of every row.
    pub fn finish(&mut self) -> (PlantSummary, Result<(), TraceError>) {
        if let Some((_, rows)) = self.pending.take() {
            self.emit(&rows);
        }
        let trace = self.trace.take().map_or(Ok(()), TraceWriter::finish);
        (self.summary(), trace)
    }
}

impl Backend for Sim {
    fn sense(&mut self, cycle: u64, time: f64) -> (SensorSample, Option<GroundTruth>) {
        let n = self.axes.len();
        let mut s = SensorSample {
            cycle,
            time,
            joint_count: n as u32,
            ..Default::default()
        };
        let mut g = GroundTruth {
            cycle,
            time,
            joint_count: n as u32,
            ..Default::default()
        };
        let mut all_finite = true;
        for (j, a) in self.axes.iter_mut().enumerate() {
            let truth = a.truth();
            s.joints[j] = a.sense(&truth);
            g.joints[j] = truth;
            all_finite &= finite(&truth);
        }
        if !all_finite && self.non_finite_at.is_none() {
            self.non_finite_at = Some(cycle);
        }
        if cycle == self.next_cycle {
            if let Some((_, rows)) = self.pending.take() {
                self.emit(&rows);
            }
            self.next_cycle += 1;
            let mut rows = [TraceRow::default(); MAX_JOINTS];
            for (r, truth) in rows.iter_mut().zip(&g.joints[..n]) {
                *r = row_of(time, truth);
            }
            self.pending = Some((cycle, rows));
        }
        (s, Some(g))
    }

    fn actuate(&mut self, cycle: u64, cmd: &ActuatorCommand) {
        for (j, a) in self.axes.iter_mut().enumerate() {
            a.plant.set_command(cmd.torque_ref[j]);
        }
        // The command answering the pending rows finishes them.
        if let Some((k, mut rows)) = self.pending
            && k == cycle
        {
            self.pending = None;
            for (j, row) in rows.iter_mut().take(self.axes.len()).enumerate() {
                row.torque_ref = cmd.torque_ref[j];
                row.d_hat = cmd.diag[j][DIAG_D_HAT];
                row.omega_l_ref = cmd.diag[j][DIAG_OMEGA_L_REF];
            }
            self.emit(&rows);
        }
    }

    fn advance(&mut self, _dt: f64) {
        for a in &mut self.axes {
            a.plant.advance();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ForceSensorConfig;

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
