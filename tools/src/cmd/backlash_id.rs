//! `backdrive backlash-id`: the backlash width from velocity reversals of the motor side, run
//! through the real loop and read off the two encoders (the paper's Section II.B, Fig. 6).

use crate::cli::BacklashIdArgs;
use crate::experiment::load_experiment;
use crate::ident::backlash::plot::plot_reversal;
use crate::ident::backlash::{Estimate, Width, estimate, reversals_from_reference};
use crate::ident::capture;
use anyhow::{Context, bail};
use backdrive_core::sample::DIAG_AUX0;
use std::path::PathBuf;

/// The run's encoder angles and velocity reference, one entry per cycle from the first.
struct Signals {
    period_s: f64,
    theta_m: Vec<f64>,
    theta_l: Vec<f64>,
    reference: Vec<f64>,
}

/// Runs `backdrive backlash-id`; returns the exit code.
pub fn run(a: &BacklashIdArgs) -> anyhow::Result<i32> {
    let (exp, _) = load_experiment(&a.config, &a.set, None, None)?;
    let origin = a.config.display();
    let cap = capture(&exp, &a.config, "the backlash-identification run")?;
    cap.check_joint(a.joint)
        .with_context(|| format!("backlash-id on {origin}"))?;
    let sig = signals(&cap, a.joint, &exp.controller.plugin, &origin.to_string())?;
    let reversals = reversals_from_reference(sig.period_s, &sig.reference);
    let est = estimate(sig.period_s, &sig.theta_m, &sig.theta_l, &reversals)
        .with_context(|| format!("backlash-id on {origin}, joint {}", a.joint))?;
    let figure = match &a.out {
        Some(dir) => Some(write_figure(dir, &sig, &est)?),
        None => None,
    };
    if a.json {
        let j = serde_json::json!({
            "eps_rad": est.eps_rad,
            "eps_spread_rad": est.eps_spread_rad,
            "reversals": est.widths.len(),
            "joint": a.joint,
        });
        println!("{j}");
    } else {
        print_report(&origin.to_string(), a.joint, &est, figure.as_ref());
    }
    Ok(0)
}

/// Joint `joint`'s encoders and the reference the controller wrote into its `DIAG_AUX0`,
/// checked to be one sample per cycle.
fn signals(
    cap: &capture::Capture,
    joint: usize,
    plugin: &str,
    origin: &str,
) -> anyhow::Result<Signals> {
    let first = cap.sensor[0].cycle;
    if let Some((i, s)) = cap
        .sensor
        .iter()
        .enumerate()
        .find(|(i, s)| s.cycle != first + *i as u64)
    {
        bail!(
            "{origin}: the recording misses sensor samples (cycle {} where {} was due); \
             backlash-id needs every cycle",
            s.cycle,
            first + i as u64
        );
    }
    if cap.sensor[0].joint_count == 0 {
        bail!("{origin}: the bench reports no joint");
    }
    let mut reference = vec![f64::NAN; cap.sensor.len()];
    for c in &cap.command {
        if let Some(r) = c
            .cycle
            .checked_sub(first)
            .and_then(|k| reference.get_mut(k as usize))
        {
            *r = c.diag[joint][DIAG_AUX0];
        }
    }
    if reference.iter().all(|r| !r.is_finite()) {
        bail!(
            "{origin}: controller `{plugin}` writes no velocity reference into the command's \
             DIAG_AUX0 slot; backlash-id needs the `reversal` plug-in (see \
             configs/ident/backlash.ron)"
        );
    }
    Ok(Signals {
        period_s: cap.period_s,
        theta_m: cap
            .sensor
            .iter()
            .map(|s| s.joints[joint].motor_angle)
            .collect(),
        theta_l: cap
            .sensor
            .iter()
            .map(|s| s.joints[joint].load_angle)
            .collect(),
        reference,
    })
}

/// Plots the reversal whose width is closest to the mean (a typical one).
fn write_figure(dir: &std::path::Path, sig: &Signals, est: &Estimate) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let typical = est
        .widths
        .iter()
        .min_by(|a, b| {
            let d = |w: &&Width| (w.width_rad / 2.0 - est.eps_rad).abs();
            d(a).total_cmp(&d(b))
        })
        .context("no reversal to plot")?;
    plot_reversal(dir, sig.period_s, &sig.theta_m, &sig.theta_l, typical)
        .with_context(|| format!("writing the backlash figure into {}", dir.display()))
}

fn print_report(origin: &str, joint: usize, est: &Estimate, figure: Option<&PathBuf>) {
    println!("backdrive backlash-id {origin} (joint {joint})");
    println!(
        "  ε              {:.4} mrad ± {:.4} mrad (mean ± standard deviation over {} of {} reversals; {} contacts seen)",
        est.eps_rad * 1e3,
        est.eps_spread_rad * 1e3,
        est.widths.len(),
        est.reversals_total,
        est.contacts.len()
    );
    println!("  reversal [s]   t₁ [s]    t₂ [s]    Δθ(t₁) [mrad]  Δθ(t₂) [mrad]  2ε [mrad]");
    for w in &est.widths {
        println!(
            "  {:>12.4} {:>9.4} {:>9.4} {:>14.4} {:>14.4} {:>10.4}",
            w.reversal_s,
            w.t1_s,
            w.t2_s,
            w.dtheta_t1_rad * 1e3,
            w.dtheta_t2_rad * 1e3,
            w.width_rad * 1e3
        );
    }
    if let Some(f) = figure {
        println!("  figure         {} (and .svg)", f.display());
    }
}
