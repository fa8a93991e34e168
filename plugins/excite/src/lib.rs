//! `excite`: the excitation of `backdrive freqresp` — a random-phase multisine on the motor
//! torque reference, T_M* = r(k) − k_p·(θ_M − θ_M0) − k_d·ω_M. It records r in the command's
//! diagnostic slot `DIAG_AUX0` and, in each measured period, the position in it as
//! `index + i/n` in `DIAG_AUX1` (the period's index, sample i of n; NaN while settling), so
//! the tool finds the excitation and whole periods in the recording alone, without reading
//! these parameters.
//!
//! Keeping the free plant in range: r is zero-mean (no DC line) and periodic, and a weak PD
//! loop on the motor encoder holds the operating point against what a zero mean alone does
//! not stop (friction, current-sensor offset, the start-up transient) and damps the
//! transients between realisations so they settle within a period. The loop changes what the
//! plant receives, not the plant: the tool estimates G = S_ry / S_ru against the reference r
//! (u = T_M* as sent, y the encoder angles), which is exact for any linear feedback, so the
//! loop's effect is removed from the estimate.
//!
//! The run is `realisations` blocks of `settle_periods + periods` multisine periods; each
//! block draws new phases ([`multisine`]). The signal is indexed by the sample's cycle
//! number, so skipped samples do not shift it. Parameters (all optional):
//! `(amplitude: 0.3, f_min_hz: 2.0, f_max_hz: 300.0, period_s: 0.5, lines: 100,
//! realisations: 3, settle_periods: 1, periods: 2, seed: 1, k_p: 2.0, k_d: 0.1)`.
//! Every joint gets the same excitation r and its own holding loop around where it started;
//! `k_p` and `k_d` are each one number for every joint or a list of one per joint.
//! The crate depends on `backdrive-sdk` and `serde` only.

pub mod multisine;

use backdrive_sdk::abi::{
    Controller, CreateInfo, StepContext, Validate, require_non_negative, require_positive,
};
use backdrive_sdk::blocks::BackwardDiff;
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, DIAG_AUX0, DIAG_AUX1, MAX_JOINTS, SensorSample};

/// The diagnostic slot holding the excitation r(k) [Nm].
pub const DIAG_EXCITATION: usize = DIAG_AUX0;
/// The diagnostic slot holding the position in the measured periods, `index + i/n` (NaN while
/// settling).
pub const DIAG_SEGMENT: usize = DIAG_AUX1;

/// Parameters, parsed and validated off the real-time thread.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Peak of the multisine [Nm].
    pub amplitude: f64,
    /// Lowest line [Hz] (rounded up to the grid 1/period_s).
    pub f_min_hz: f64,
    /// Highest line [Hz] (rounded down to the grid, below Nyquist).
    pub f_max_hz: f64,
    /// Multisine period [s]: the frequency resolution is its inverse; a whole number of
    /// control periods.
    pub period_s: f64,
    /// Largest number of lines (log-spaced; fewer where the grid is coarser).
    pub lines: usize,
    /// Phase realisations (blocks).
    pub realisations: usize,
    /// Periods per block left to settle before measuring (≥ 1: the first period after a
    /// phase change holds the transient).
    pub settle_periods: usize,
    /// Measured periods per block.
    pub periods: usize,
    /// Seed of the phases.
    pub seed: u64,
    /// Stabilising position gain [Nm/rad], per joint.
    pub k_p: PerJoint,
    /// Stabilising damping [Nms/rad], per joint.
    pub k_d: PerJoint,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            amplitude: 0.3,
            f_min_hz: 2.0,
            f_max_hz: 300.0,
            period_s: 0.5,
            lines: 100,
            realisations: 3,
            settle_periods: 1,
            periods: 2,
            seed: 1,
            k_p: PerJoint::all(2.0),
            k_d: PerJoint::all(0.1),
        }
    }
}

impl Params {
    /// Control periods in one multisine period at control period `t`, if whole.
    pub fn samples_per_period(&self, t: f64) -> Result<usize, String> {
        let n = self.period_s / t;
        if !(n.round() >= 4.0 && (n - n.round()).abs() < 1e-6 * n) {
            return Err(format!(
                "`period_s` = {} s must be a whole number (≥ 4) of control periods of {t} s",
                self.period_s
            ));
        }
        Ok(n.round() as usize)
    }

    /// Length of the whole excitation [s].
    pub fn duration_s(&self) -> f64 {
        (self.realisations * (self.settle_periods + self.periods)) as f64 * self.period_s
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        require_positive("amplitude", self.amplitude)?;
        require_positive("f_min_hz", self.f_min_hz)?;
        require_positive("period_s", self.period_s)?;
        self.k_p.each("k_p", require_non_negative)?;
        self.k_d.each("k_d", require_non_negative)?;
        if !(self.f_max_hz.is_finite() && self.f_max_hz > self.f_min_hz) {
            return Err(format!(
                "`f_max_hz` = {} must be finite and above `f_min_hz` = {}",
                self.f_max_hz, self.f_min_hz
            ));
        }
        for (name, v) in [
            ("settle_periods", self.settle_periods),
            ("lines", self.lines),
            ("realisations", self.realisations),
            ("periods", self.periods),
        ] {
            if v == 0 {
                return Err(format!("`{name}` must be at least 1"));
            }
        }
        Ok(())
    }
}

/// The excitation: one precomputed period per realisation; nothing allocated per step.
pub struct Excite {
    p: Params,
    n: usize,
    tables: Vec<Vec<f64>>,
    vel: [BackwardDiff; MAX_JOINTS],
    origin: [Option<f64>; MAX_JOINTS],
}

impl Excite {
    /// r at cycle `k` and the index of its measured period, if it is in one (the blocks
    /// repeat after the last).
    fn excitation(&self, k: u64) -> (f64, Option<u64>) {
        let (n, settle, periods) = (
            self.n as u64,
            self.p.settle_periods as u64,
            self.p.periods as u64,
        );
        let block = k / (n * (settle + periods));
        let period = k / n - block * (settle + periods);
        let table = &self.tables[(block % self.tables.len() as u64) as usize];
        let segment = (period >= settle).then(|| block * periods + period - settle);
        (table[(k % n) as usize], segment)
    }
}

impl Controller for Excite {
    const NAME: &'static str = "excite";
    type Params = Params;

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.k_p.check_len("k_p", info.joint_count)?;
        p.k_d.check_len("k_d", info.joint_count)?;
        let n = p.samples_per_period(info.period_s)?;
        let bins = multisine::line_bins(p.f_min_hz, p.f_max_hz, p.period_s, p.lines, n);
        if bins.is_empty() {
            return Err(format!(
                "no multisine line between `f_min_hz` = {} and `f_max_hz` = {} on the grid of 1/`period_s` = {} Hz below Nyquist",
                p.f_min_hz,
                p.f_max_hz,
                1.0 / p.period_s
            ));
        }
        let tables = (0..p.realisations)
            .map(|r| multisine::period_table(&bins, n, p.amplitude, p.seed.wrapping_add(r as u64)))
            .collect();
        Ok(Self {
            p,
            n,
            tables,
            vel: [BackwardDiff::new(info.period_s); MAX_JOINTS],
            origin: [None; MAX_JOINTS],
        })
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        _last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        // Hold the bench where it is when the excitation takes over.
        if let Some(last) = history.last() {
            for j in 0..(last.joint_count as usize).min(MAX_JOINTS) {
                self.vel[j].prime(last.joints[j].motor_angle);
                self.origin[j] = Some(last.joints[j].motor_angle);
            }
        }
        Ok(())
    }

    fn process(
        &mut self,
        ctx: &StepContext,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        let (r, segment) = self.excitation(input.cycle);
        let i = (input.cycle % self.n as u64) as f64;
        let position = segment.map_or(f64::NAN, |s| s as f64 + i / self.n as f64);
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            let theta = input.joints[j].motor_angle;
            let origin = *self.origin[j].get_or_insert(theta);
            let omega = self.vel[j].step(theta, ctx);
            out.torque_ref[j] =
                r - self.p.k_p.get(j) * (theta - origin) - self.p.k_d.get(j) * omega;
            out.diag[j][DIAG_EXCITATION] = r;
            out.diag[j][DIAG_SEGMENT] = position;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    /// Only the loop gains take effect on a live change: the tables (and so the signal the
    /// tool segments) stay those the controller was created with.
    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p.k_p, &mut params.k_p);
        std::mem::swap(&mut self.p.k_d, &mut params.k_d);
    }
}

backdrive_sdk::export_controller!(Excite);

#[cfg(test)]
mod tests {
    use super::*;

    fn info(t: f64) -> CreateInfo {
        CreateInfo {
            period_s: t,
            joint_count: 1,
            reserved: 0,
        }
    }

    #[test]
    fn torque_is_the_excitation_minus_the_position_loop_and_r_is_recorded() {
        let p = Excite::parse_params(r#"{"period_s": 0.01, "f_min_hz": 100.0, "f_max_hz": 400.0}"#)
            .unwrap();
        let mut c = Excite::new(p, &info(1e-3)).unwrap();
        let mut last_r = Vec::new();
        for k in 0..40u64 {
            let mut s = SensorSample {
                cycle: k,
                joint_count: 1,
                ..Default::default()
            };
            s.joints[0].motor_angle = 0.5 + 1e-3 * k as f64; // 1 rad/s from 0.5 rad
            let mut out = ActuatorCommand::answering(&s);
            c.process(&StepContext::nominal(1e-3), &s, &mut out)
                .unwrap();
            let r = out.diag[0][DIAG_EXCITATION];
            assert!(r.abs() <= 0.3 + 1e-12);
            if k > 0 {
                let expect = r - 2.0 * 1e-3 * k as f64 - 0.1 * 1.0;
                approx::assert_relative_eq!(out.torque_ref[0], expect, epsilon = 1e-9);
            }
            let seg = out.diag[0][DIAG_SEGMENT];
            match k {
                0..10 => assert!(seg.is_nan(), "settling at {k}: {seg}"),
                10..20 => {
                    approx::assert_relative_eq!(seg, (k - 10) as f64 / 10.0, epsilon = 1e-12)
                }
                20..30 => {
                    approx::assert_relative_eq!(seg, 1.0 + (k - 20) as f64 / 10.0, epsilon = 1e-12)
                }
                _ => assert!(seg.is_nan(), "settling at {k}: {seg}"),
            }
            last_r.push(r);
        }
        // Periodic within a block (10 samples a period, 3 periods a block), new phases after.
        assert_eq!(last_r[0..10], last_r[10..20]);
        assert_ne!(last_r[0..10], last_r[30..40]);
    }

    #[test]
    fn bad_parameters_are_refused_by_name() {
        let e = Excite::parse_params(r#"{"f_max_hz": 1.0}"#).err().unwrap();
        assert!(e.contains("f_max_hz"), "{e}");
        let e = Excite::parse_params(r#"{"periods": 0}"#).err().unwrap();
        assert!(e.contains("`periods`"), "{e}");
        let e = Excite::parse_params(r#"{"settle_periods": 0}"#)
            .err()
            .unwrap();
        assert!(e.contains("`settle_periods`"), "{e}");
        let p = Excite::parse_params(r#"{"period_s": 0.00025}"#).unwrap();
        let e = Excite::new(p, &info(1e-4)).err().unwrap();
        assert!(e.contains("period_s"), "{e}");
        let p = Excite::parse_params(r#"{"period_s": 0.01, "f_min_hz": 900.0, "f_max_hz": 990.0}"#)
            .unwrap();
        let e = Excite::new(p, &info(1e-3)).err().unwrap();
        assert!(e.contains("no multisine line"), "{e}");
    }
}
