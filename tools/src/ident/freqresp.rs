//! `backdrive freqresp` as a library: one excitation run through the real loop
//! ([`super::capture`]), the frequency responses T_M* → θ_M and T_M* → θ_L
//! ([`super::estimate`]), the two-inertia fit ([`super::fit`]) and the result as JSON.

use super::capture::{Capture, capture};
use super::estimate::{Response, Signals, estimate};
use super::fit::{Fit, Lag, fit, peak_and_dip};
use anyhow::Context;
use backdrive_core::config::Experiment;
use backdrive_core::sample::{DIAG_AUX0, DIAG_AUX1};
use std::path::Path;

/// Everything `freqresp` found.
#[derive(Debug, Clone)]
pub struct FreqResp {
    /// The measured responses.
    pub response: Response,
    /// The known lag divided out before fitting.
    pub lag: Lag,
    /// The fitted model.
    pub fit: Fit,
    /// Peak of the measured |ω² θ_M/T_M| [Hz].
    pub peak_hz: Option<f64>,
    /// Dip below it [Hz].
    pub dip_hz: Option<f64>,
}

impl FreqResp {
    /// The lowest coherence of either response over all lines.
    pub fn coherence_min(&self) -> f64 {
        let r = &self.response;
        r.coh_m.iter().chain(&r.coh_l).copied().fold(1.0, f64::min)
    }

    /// The `--json` object: the fields first, then the details.
    pub fn to_json(&self) -> serde_json::Value {
        let m = &self.fit.model;
        let r = &self.response;
        serde_json::json!({
            "resonance_hz": m.resonance_hz(),
            "antiresonance_hz": m.antiresonance_hz(),
            "fit": m,
            "coherence_min": self.coherence_min(),
            "measured_peak_hz": self.peak_hz,
            "measured_dip_hz": self.dip_hz,
            "fit_rms_log_error": self.fit.rms_relative_error,
            "lines": r.freq_hz.len(),
            "band_hz": [r.freq_hz.first(), r.freq_hz.last()],
            "segments": r.segments,
            "known_lag": {
                "current_loop_hz": self.lag.current_loop_hz,
                "zero_order_hold_s": self.lag.period_s,
            },
        })
    }
}

/// The current-loop bandwidth the config states for its bench (`plant.current_loop_hz`),
/// if it has one.
pub fn config_current_loop_hz(exp: &Experiment) -> Option<f64> {
    exp.driver
        .get("plant")
        .and_then(|p| p.get("current_loop_hz"))
        .and_then(|v| v.as_f64())
        .filter(|f| *f > 0.0)
}

/// The signals of a capture as dense per-cycle arrays from cycle 0 (NaN where a cycle is
/// missing) of joint `joint`: r and the segment index from its command's DIAG_AUX0/DIAG_AUX1.
/// `joint` must be below [`Capture::joint_count`].
pub fn signals(c: &Capture, joint: usize) -> Signals {
    let len = c
        .sensor
        .iter()
        .map(|s| s.cycle)
        .chain(c.command.iter().map(|x| x.cycle))
        .max()
        .map_or(0, |m| m as usize + 1);
    let nan = vec![f64::NAN; len];
    let mut s = Signals {
        r: nan.clone(),
        u: nan.clone(),
        segment: nan.clone(),
        theta_m: nan.clone(),
        theta_l: nan,
    };
    for x in &c.sensor {
        let i = x.cycle as usize;
        s.theta_m[i] = x.joints[joint].motor_angle;
        s.theta_l[i] = x.joints[joint].load_angle;
    }
    for x in &c.command {
        let i = x.cycle as usize;
        s.u[i] = x.torque_ref[joint];
        s.r[i] = x.diag[joint][DIAG_AUX0];
        s.segment[i] = x.diag[joint][DIAG_AUX1];
    }
    s
}

/// Identifies joint `joint` of the bench `exp` describes: runs its excitation, estimates,
/// fits, with the current-loop lag at `current_loop_hz` (None: no current-loop lag) divided
/// out.
pub fn identify(
    exp: &Experiment,
    config_path: &Path,
    joint: usize,
    current_loop_hz: Option<f64>,
) -> anyhow::Result<FreqResp> {
    let cap = capture(exp, config_path, "the frequency-response excitation")?;
    cap.check_joint(joint)
        .with_context(|| format!("freqresp on {}", config_path.display()))?;
    analyse(&cap, joint, current_loop_hz).with_context(|| {
        format!(
            "analysing joint {joint} of the excitation run of {} (controller `{}`)",
            config_path.display(),
            exp.controller.plugin
        )
    })
}

/// [`identify`] from a capture, on joint `joint` (below [`Capture::joint_count`]).
pub fn analyse(
    cap: &Capture,
    joint: usize,
    current_loop_hz: Option<f64>,
) -> anyhow::Result<FreqResp> {
    let response = estimate(&signals(cap, joint), cap.period_s)?;
    let lag = Lag {
        period_s: cap.period_s,
        current_loop_hz,
    };
    let fit = fit(&response, &lag)?;
    let (peak_hz, dip_hz) = peak_and_dip(&response, &lag);
    Ok(FreqResp {
        response,
        lag,
        fit,
        peak_hz,
        dip_hz,
    })
}
