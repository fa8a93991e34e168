//! `backdrive design`: K' and K_d for the proposed method from the largest force and the
//! backlash width, with the linearised loop's limits, margins and root loci
//! ([`crate::design`]); optionally a ready experiment with the designed gains.

use crate::design::locus::{LocusLoop, locus, poles_at};
use crate::design::plot::{LocusPanel, locus_figure};
use crate::design::report::Inputs;
use crate::design::source::{controller_of, plant_of, plant_of_fit};
use crate::design::{Report, RuleSettings, Side, analyse};
use anyhow::Context;
use backdrive_core::config::{ControllerConfig, Experiment};
use std::path::{Path, PathBuf};

/// Arguments of `backdrive design`.
#[derive(Debug, clap::Args)]
pub struct DesignArgs {
    /// Largest expected external force on the load [Nm].
    #[arg(long, allow_hyphen_values = true)]
    pub max_force: f64,
    /// Backlash half-width ε [rad] (e.g. from `backdrive backlash-id`).
    #[arg(long, allow_hyphen_values = true)]
    pub eps: f64,
    /// Experiment giving the plant, the rate and the controller (default: the paper's
    /// configs/paper/proposed.ron, built in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Take J_M, J_L, K, D_M, D_L from a `backdrive freqresp --json` result instead.
    #[arg(long)]
    pub fit: Option<PathBuf>,
    /// Write the root loci (`root_locus_p`, `root_locus_pd`, `.png` and `.svg`) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write the experiment with `pd_torsional` at the designed gains (RON) to this file.
    #[arg(long)]
    pub write_config: Option<PathBuf>,
    /// Override a config field, e.g. --set rate_hz=1000
    #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
    pub set: Vec<String>,
    /// Margin m of the rule: |Δθ| under the largest force stays within ε/m.
    #[arg(long, default_value_t = RuleSettings::default().margin)]
    pub margin: f64,
    /// Damping ratio ζ of the free-motor mode.
    #[arg(long, default_value_t = RuleSettings::default().zeta)]
    pub zeta: f64,
}

fn load(a: &DesignArgs) -> anyhow::Result<(Experiment, String)> {
    match &a.config {
        Some(path) => {
            let (exp, _) = crate::experiment::load_experiment(path, &a.set, None, None)?;
            Ok((exp, path.display().to_string()))
        }
        None => {
            let label = "configs/paper/proposed.ron (built in)";
            let exp = backdrive_plant_sim::load_experiment_str(
                crate::cmd::bench::scenario::PROPOSED,
                label,
            )?;
            let overrides: Vec<_> = a.set.iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
            let exp = if overrides.is_empty() {
                exp
            } else {
                backdrive_plant_sim::with_overrides(&exp, &overrides)?
            };
            Ok((exp, label.to_string()))
        }
    }
}

/// Runs `backdrive design`.
pub fn run(a: DesignArgs) -> anyhow::Result<i32> {
    let (exp, origin) = load(&a)?;
    let sim = backdrive_plant_sim::SimConfig::from_experiment(&exp, &origin)?;
    let configured = controller_of(&exp.controller, &origin)?;
    let (plant, plant_source) = match &a.fit {
        Some(f) => {
            let text =
                std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
            let name = f.display().to_string();
            (
                plant_of_fit(&text, &name, sim.plant.current_loop_hz)?,
                format!("fit {name}"),
            )
        }
        None => (plant_of(&sim.plant), origin.clone()),
    };
    let inputs = Inputs {
        plant,
        plant_source,
        rate_hz: exp.rate_hz,
        max_force: a.max_force,
        eps: a.eps,
        settings: RuleSettings {
            margin: a.margin,
            zeta: a.zeta,
        },
        configured,
    };
    let report = analyse(&inputs)?;
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write_loci(&report, dir)?;
    }
    if let Some(file) = &a.write_config {
        write_config(&exp, &report, file)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.text());
        if let Some(dir) = &a.out {
            println!(
                "  figures        {0}/root_locus_p.png, {0}/root_locus_pd.png (and .svg)",
                dir.display()
            );
        }
        if let Some(file) = &a.write_config {
            println!(
                "  config         {} (pd_torsional at the designed gains)",
                file.display()
            );
        }
    }
    Ok(0)
}

/// The experiment with the active controller replaced by `pd_torsional` at the designed gains.
fn write_config(exp: &Experiment, r: &Report, file: &Path) -> anyhow::Result<()> {
    let mut out = exp.clone();
    out.controller = ControllerConfig {
        plugin: "pd_torsional".into(),
        params: serde_json::json!({
            "k_p": r.k_p,
            "k_d": r.k_d,
            "derivative_cutoff_hz": r.derivative_cutoff_hz,
        }),
    };
    let header = format!(
        "// Written by `backdrive design --max-force {} --eps {}` from {}.\n// {}\n",
        r.max_force_nm, r.eps_rad, r.plant_source, r.rule
    );
    std::fs::write(file, header + &out.to_ron()? + "\n")
        .with_context(|| format!("writing {}", file.display()))
}

/// Figs 8 and 9: P only (continuous) and PD (sampled, at the designed K_d).
fn write_loci(r: &Report, dir: &Path) -> anyhow::Result<()> {
    let p = &r.plant;
    let resonance = 2.0 * std::f64::consts::PI * p.resonances_hz().0;
    let pd = LocusLoop::Pd {
        k_d: r.k_d,
        cutoff_hz: r.derivative_cutoff_hz,
        period_s: 1.0 / r.rate_hz,
    };
    for (stem, l, limits, title) in [
        (
            "root_locus_p",
            LocusLoop::P,
            &r.p_only_limit,
            "Root locus, P only on Δθ (continuous, as Fig. 8)",
        ),
        (
            "root_locus_pd",
            pd,
            &r.pd_limit,
            "Root locus, PD on Δθ at the designed K_d (sampled, as Fig. 9)",
        ),
    ] {
        let panels: Vec<LocusPanel> = Side::BOTH
            .iter()
            .map(|&s| {
                let lim = match s {
                    Side::Free => limits.free,
                    Side::Contact => limits.contact,
                };
                let top = lim.unwrap_or(r.k_p * 10.0).max(r.k_p) * 2.0;
                let limit = lim.map(|k| poles_at(p, s, l, k));
                // Show the poles that matter: the resonance and the pair that crosses at the limit.
                let crossing = limit.iter().flatten().fold((f64::MIN, 0.0), |b, z| {
                    if z.re > b.0 { (z.re, z.norm()) } else { b }
                });
                LocusPanel {
                    title: format!(
                        "{} (K' from {:.2} to {:.0} Nm/rad)",
                        s.name(),
                        r.k_p / 100.0,
                        top
                    ),
                    points: locus(p, s, l, r.k_p / 100.0, top, 240),
                    designed: poles_at(p, s, l, r.k_p),
                    limit,
                    radius: 1.5 * resonance.max(crossing.1),
                }
            })
            .collect();
        locus_figure(&dir.join(stem), title, &panels)?;
    }
    Ok(())
}
