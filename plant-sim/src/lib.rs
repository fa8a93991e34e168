//! The plant simulator: a two-inertia motor bench with backlash as a backdrive driver, and the
//! simulator's (and the paper's) content kept out of the middleware.
//!
//! * [`config`]: its own experiment sections, `plant:` and `disturbance:`, which core carries
//!   unread; [`load_experiment`] and [`with_overrides`] read and check them beside core's part.
//! * [`table1`]: the paper's Table I, once.
//! * [`model`]: the physics; [`Sim`] wraps it as a [`Backend`] for the shared driver protocol,
//!   adds the sensors (encoder quantisation, force sensor) and keeps one trace row per control
//!   cycle in memory, preallocated, so the loop never allocates.
//! * [`metrics`]: the one metrics implementation `run` ([`PlantSummary`]) and `compare` use.
//!
//! May depend on `backdrive-core` (driver protocol, generic config) and on no other workspace
//! crate.

#![warn(missing_docs)]

pub mod config;
pub mod metrics;
pub mod model;
pub mod summary;
pub use backdrive_sdk::table1;

pub use config::{
    DisturbanceConfig, ForceSensorConfig, PlantConfig, SimConfig, SineProfile, StepProfile,
};
pub use summary::{PlantSummary, summarize};

use anyhow::Context;
use backdrive_core::config::{ConfigError, Experiment, Override, is_json, read_text};
use backdrive_core::driver::{Backend, run_driver};
use backdrive_core::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, GroundTruth, JointSensor, JointTruth,
    SensorSample,
};
use model::{Plant, quantise};
use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Columns of the per-cycle trace, in SI units.
pub const TRACE_COLUMNS: &str =
    "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model";

/// One control cycle: true states at the sample instant and the command computed from it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TraceRow {
    /// t_k [s].
    pub t: f64,
    /// θ_M [rad].
    pub theta_m: f64,
    /// θ_L [rad].
    pub theta_l: f64,
    /// ω_M [rad/s].
    pub omega_m: f64,
    /// ω_L [rad/s].
    pub omega_l: f64,
    /// Δθ [rad].
    pub dtheta: f64,
    /// T_M* of this cycle [Nm].
    pub torque_ref: f64,
    /// T_M [Nm].
    pub torque_motor: f64,
    /// T_s [Nm].
    pub shaft_torque: f64,
    /// d_L [Nm].
    pub d_l: f64,
    /// Model response ω [rad/s].
    pub omega_model: f64,
    /// Controller's d̂_L (NaN if none).
    pub d_hat: f64,
    /// Controller's ω_L* (NaN if none).
    pub omega_l_ref: f64,
}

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
    rows: Vec<TraceRow>,
}

impl Sim {
    /// A bench for experiment `exp` with sections `sim`, with room for every cycle's trace row.
    pub fn new(exp: &Experiment, sim: &SimConfig) -> Self {
        let n = exp.cycles() as usize;
        let f = sim.plant.force_sensor.clone();
        Self {
            plant: Plant::new(&sim.plant, &sim.disturbance, exp.period_s()),
            encoder_bits: sim.plant.encoder_bits,
            force_delay: VecDeque::with_capacity(f.delay_samples as usize + 1),
            noise: Noise::new(f.seed),
            force: f,
            rows: Vec::with_capacity(n + 1),
        }
    }

    /// The trace rows recorded so far (one per sensed cycle).
    pub fn rows(&self) -> &[TraceRow] {
        &self.rows
    }

    /// The underlying plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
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

    /// Summary metrics over the recorded rows.
    pub fn summary(&self, eps: f64) -> PlantSummary {
        summarize(&self.rows, eps, self.plant.substeps())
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
        if self.rows.len() as u64 == cycle && self.rows.len() < self.rows.capacity() {
            self.rows.push(TraceRow {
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
            });
        }
        (s, Some(g))
    }

    fn actuate(&mut self, cycle: u64, cmd: &ActuatorCommand) {
        self.plant.set_command(cmd.torque_ref[0]);
        if let Some(r) = self.rows.get_mut(cycle as usize) {
            r.torque_ref = cmd.torque_ref[0];
            r.d_hat = cmd.diag[0][DIAG_D_HAT];
            r.omega_l_ref = cmd.diag[0][DIAG_OMEGA_L_REF];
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
}

/// Writes `rows` as CSV with [`TRACE_COLUMNS`] (plus `d_hat,omega_l_ref` when `extended`).
pub fn write_trace(path: &Path, rows: &[TraceRow], extended: bool) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(w, "{TRACE_COLUMNS}")?;
    if extended {
        write!(w, ",d_hat,omega_l_ref")?;
    }
    writeln!(w)?;
    for r in rows {
        // `{:e}`-free shortest round-trip formatting keeps the CSV exact.
        write!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.t,
            r.theta_m,
            r.theta_l,
            r.omega_m,
            r.omega_l,
            r.dtheta,
            r.torque_ref,
            r.torque_motor,
            r.shaft_torque,
            r.d_l,
            r.omega_model
        )?;
        if extended {
            write!(w, ",{},{}", r.d_hat, r.omega_l_ref)?;
        }
        writeln!(w)?;
    }
    w.flush()
}

/// Command-line arguments of the simulator process.
#[derive(Debug, clap::Parser)]
#[command(
    name = "backdrive-plant-sim",
    about = "Simulated two-inertia motor bench (a backdrive driver)"
)]
pub struct Args {
    /// Resolved experiment (JSON, as written by `backdrive run`; RON also accepted).
    #[arg(long)]
    pub config: PathBuf,
    /// Instance name (service namespace).
    #[arg(long)]
    pub instance: String,
    /// Write the per-cycle trace CSV here.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Also write `d_hat,omega_l_ref` columns.
    #[arg(long)]
    pub extended_trace: bool,
    /// Write the summary JSON here (else stdout).
    #[arg(long)]
    pub summary: Option<PathBuf>,
}

/// Loads an experiment file (JSON from the launcher or RON by hand) with the simulator's
/// sections checked (from the RON text itself, so errors have positions) and stored back
/// resolved, defaults included, ready for `--set` and for the child processes.
pub fn load_experiment(path: &Path) -> Result<Experiment, ConfigError> {
    let text = read_text(path)?;
    let file = path.display().to_string();
    let mut exp = Experiment::from_str_any(&text, &file)?;
    let sim = if is_json(&text) {
        SimConfig::from_experiment(&exp, &file)?
    } else {
        SimConfig::from_ron(&text, &file)?
    };
    sim.store(&mut exp)?;
    Ok(exp)
}

/// Applies `--set` overrides (core's and the simulator's fields) and checks the result.
pub fn with_overrides(exp: &Experiment, overrides: &[Override]) -> Result<Experiment, ConfigError> {
    let exp = exp.with_overrides(overrides)?;
    SimConfig::from_experiment(&exp, "--set")?;
    Ok(exp)
}

/// The backlash half-width ε of a loaded experiment's plant (Table I's if it has none).
pub fn backlash_eps(exp: &Experiment) -> f64 {
    SimConfig::from_experiment(exp, "experiment")
        .map_or(table1::BACKLASH_EPS, |s| s.plant.backlash_eps)
}

/// Runs the simulator process: the driver loop, then trace and summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let exp = load_experiment(&args.config)?;
    let sections = SimConfig::from_experiment(&exp, &args.config.display().to_string())?;
    let mut sim = Sim::new(&exp, &sections);
    let node = format!("backdrive-plant-sim-{}", args.instance);
    let result = run_driver(&mut sim, &exp, &args.instance, &node);
    // Whatever happened, keep what was simulated: the trace is written before any error.
    if let Some(t) = &args.trace {
        write_trace(t, sim.rows(), args.extended_trace)
            .with_context(|| format!("cannot write trace {}", t.display()))?;
    }
    let report = result.context("plant simulator")?;
    let mut summary = sim.summary(sections.plant.backlash_eps);
    summary.commands_missed = report.commands_missed;
    summary.interrupted = report.interrupted;
    summary.incidents = report.incidents;
    let json = serde_json::to_string_pretty(&summary)?;
    match &args.summary {
        Some(p) => std::fs::write(p, json)
            .with_context(|| format!("cannot write summary {}", p.display()))?,
        None => println!("{json}"),
    }
    Ok(())
}
