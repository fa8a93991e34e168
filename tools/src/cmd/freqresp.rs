//! `backdrive freqresp`: identify the bench's two-inertia model from its frequency response
//! (the paper's Section II.A, Figs 4 and 5).

use crate::experiment::load_experiment;
use crate::ident::freqresp::{FreqResp, config_current_loop_hz, identify};
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};

/// Arguments of `backdrive freqresp`.
#[derive(Debug, clap::Args)]
pub struct FreqrespArgs {
    /// Experiment config whose controller is the `excite` plug-in (e.g.
    /// configs/ident/freqresp.ron).
    pub config: PathBuf,
    /// Write the Bode plots (Figs 4 and 5: measured points, coherence, fitted model) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override a config field, e.g. --set plant.backlash_eps=0
    #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
    pub set: Vec<String>,
    /// Bandwidth of the drive's current loop [Hz], a known first-order lag divided out before
    /// fitting (default: the config's `plant.current_loop_hz`; 0: none).
    #[arg(long, value_name = "HZ")]
    pub current_loop_hz: Option<f64>,
    /// The joint (axis) to identify, 0 to the bench's joint count − 1: its encoders, its
    /// torque command and its excitation.
    #[arg(long, default_value_t = 0)]
    pub joint: usize,
    /// Instance name (default: unique to this run).
    #[arg(long)]
    pub instance: Option<String>,
}

/// Runs `backdrive freqresp`; returns the exit code.
pub fn run(a: FreqrespArgs) -> anyhow::Result<i32> {
    let (mut exp, _) = load_experiment(&a.config, &a.set, None, None)?;
    if let Some(i) = &a.instance {
        exp.instance = Some(i.clone());
        exp.validate("--instance")?;
    }
    let current_loop_hz = match a.current_loop_hz {
        Some(f) if !(f.is_finite() && f >= 0.0) => {
            bail!("--current-loop-hz must be a finite number >= 0 (0: no lag), got {f}")
        }
        Some(f) => (f > 0.0).then_some(f),
        None => config_current_loop_hz(&exp),
    };
    if let Some(o) = &a.out {
        std::fs::create_dir_all(o).with_context(|| format!("cannot create {}", o.display()))?;
    }
    if !a.json {
        eprintln!(
            "backdrive: exciting {} ({} s, {:?}, controller `{}`, joint {})",
            a.config.display(),
            exp.duration_s,
            exp.mode,
            exp.controller.plugin,
            a.joint
        );
    }
    let id = identify(&exp, &a.config, a.joint, current_loop_hz)?;
    let written = match &a.out {
        Some(o) => crate::ident::bode::write(o, &id)?,
        None => Vec::new(),
    };
    if a.json {
        let mut j = id.to_json();
        j["joint"] = a.joint.into();
        println!("{j}");
    } else {
        print_text(&a.config, a.joint, &id, &written);
    }
    Ok(crate::exit::OK)
}

/// RMS |ln(G_model/G)| above which the text output warns that the fit is poor.
const FIT_WARN: f64 = 0.1;

fn print_text(config: &Path, joint: usize, id: &FreqResp, written: &[PathBuf]) {
    let m = &id.fit.model;
    let r = &id.response;
    let hz = |v: Option<f64>| v.map_or("-".to_string(), |f| format!("{f:.2} Hz"));
    println!("backdrive freqresp {} (joint {joint})", config.display());
    println!(
        "  excitation     {} lines {:.1}–{:.1} Hz, {} periods of {} samples averaged",
        r.freq_hz.len(),
        r.freq_hz.first().copied().unwrap_or(f64::NAN),
        r.freq_hz.last().copied().unwrap_or(f64::NAN),
        r.segments,
        r.n
    );
    println!(
        "  resonance      {:.2} Hz (fit, √(K(1/J_M+1/J_L))/2π); measured peak {}",
        m.resonance_hz(),
        hz(id.peak_hz)
    );
    println!(
        "  antiresonance  {:.2} Hz (fit, √(K/J_L)/2π); measured dip {}",
        m.antiresonance_hz(),
        hz(id.dip_hz)
    );
    println!(
        "  fit            J_M {:.4e} kg m², J_L {:.4e} kg m², K {:.4} Nm/rad, D_M {:.3e} Nms/rad, D_L {:.3e} Nms/rad",
        m.j_m, m.j_l, m.k, m.d_m, m.d_l
    );
    println!(
        "  fit error      {:.2e} RMS |ln(G_model/G)|; known lag divided out: ZOH of {} s{}",
        id.fit.rms_relative_error,
        id.lag.period_s,
        id.lag
            .current_loop_hz
            .map_or(String::new(), |f| format!(", current loop {f} Hz"))
    );
    println!("  coherence      min {:.4}", id.coherence_min());
    if id.fit.rms_relative_error > FIT_WARN {
        println!(
            "  warning        the two-inertia model does not describe this bench well (RMS log error above {FIT_WARN}): a nonlinearity such as backlash? (try --set plant.backlash_eps=0 on the simulator, or a smaller or larger amplitude)"
        );
    }
    for w in written {
        println!("  figure         {}", w.display());
    }
}
