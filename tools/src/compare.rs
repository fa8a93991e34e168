//! `backdrive compare`: run several experiments through the real processes and regenerate the
//! paper's Section IV figures and a metrics table.

use crate::analysis::{Metrics, Trace};
use crate::launch::{LaunchOptions, launch};
use crate::load_experiment;
use crate::plots::{PALETTE, Panel, Series, figure};
use anyhow::{Context, bail};
use backdrive_core::config::{Experiment, plugin_search_dirs};
use plotters::style::RGBColor;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// One experiment of a comparison.
#[derive(Debug, Clone)]
pub struct Method {
    /// Name (file stem, made unique).
    pub name: String,
    /// Its config file.
    pub config: PathBuf,
    /// Resolved experiment.
    pub exp: Experiment,
}

/// Method names from config paths: the file stem, prefixed with its folder where stems clash.
pub fn method_names(configs: &[PathBuf]) -> Vec<String> {
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "method".into())
    };
    let stems: Vec<String> = configs.iter().map(|p| stem(p)).collect();
    configs
        .iter()
        .zip(&stems)
        .map(|(p, s)| {
            if stems.iter().filter(|t| *t == s).count() > 1 {
                let dir = p
                    .parent()
                    .and_then(|d| d.file_name())
                    .map(|d| d.to_string_lossy().into_owned())
                    .unwrap_or_default();
                format!("{dir}_{s}")
            } else {
                s.clone()
            }
        })
        .collect()
}

struct Progress {
    total: usize,
    done: usize,
    running: Vec<String>,
}

impl Progress {
    fn draw(&self) {
        let width = 30;
        let filled = width * self.done / self.total.max(1);
        eprint!(
            "\r[{}{}] {}/{} {:<50}",
            "#".repeat(filled),
            "-".repeat(width - filled),
            self.done,
            self.total,
            if self.running.is_empty() {
                "done".to_string()
            } else {
                format!("running: {}", self.running.join(", "))
            }
        );
        let _ = std::io::stderr().flush();
    }
}

/// Runs `methods` (up to `jobs` at once), writing `<out>/<name>.csv` traces.
fn run_all(methods: &[Method], out: &Path, jobs: usize) -> anyhow::Result<()> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let progress = Mutex::new(Progress {
        total: methods.len(),
        done: 0,
        running: Vec::new(),
    });
    let errors = Mutex::new(Vec::<String>::new());
    progress.lock().unwrap().draw();
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(m) = methods.get(i) else { break };
                    {
                        let mut p = progress.lock().unwrap();
                        p.running.push(m.name.clone());
                        p.draw();
                    }
                    let opts = LaunchOptions {
                        trace: Some(out.join(format!("{}.csv", m.name))),
                        extended_trace: true,
                        plugin_dirs: plugin_search_dirs(&m.exp, m.config.parent()),
                        forward_stderr: false,
                        ..Default::default()
                    };
                    let inst = format!("cmp{}-{i}", std::process::id());
                    if let Err(e) = launch(&m.exp, &inst, &opts, &stop) {
                        errors.lock().unwrap().push(format!(
                            "{} ({}): {e:#}",
                            m.name,
                            m.config.display()
                        ));
                    }
                    let mut p = progress.lock().unwrap();
                    p.running.retain(|n| n != &m.name);
                    p.done += 1;
                    p.draw();
                }
            });
        }
    });
    eprintln!();
    let errors = errors.into_inner().unwrap();
    if !errors.is_empty() {
        bail!(
            "{} of {} runs failed:\n{}",
            errors.len(),
            methods.len(),
            errors.join("\n")
        );
    }
    Ok(())
}

fn fmt_opt(v: Option<f64>, scale: f64, prec: usize) -> String {
    v.map_or("—".to_string(), |x| format!("{:.*}", prec, x * scale))
}

/// Writes `metrics.csv` and `metrics.md`; returns the Markdown table.
pub fn write_metrics(out: &Path, rows: &[(Method, Metrics)]) -> anyhow::Result<String> {
    let mut csv = String::from(
        "method,controller,max_abs_dtheta_rad,within_backlash,time_in_contact_s,impacts,omega_l_rms_error,omega_l_max_error,peak_abs_shaft_torque,d_hat_rms_error\n",
    );
    let mut md = String::from(
        "| method | controller | max \\|Δθ\\| [mrad] | within ε | time in contact [ms] | impacts | ω_L RMS error [rad/s] | ω_L max error [rad/s] | peak \\|T_s\\| [Nm] | d̂_L RMS error [Nm] |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (m, x) in rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            m.name,
            m.exp.controller.plugin,
            x.max_abs_dtheta,
            x.within_backlash,
            x.time_in_contact_s,
            x.impacts,
            x.omega_l_rms_error,
            x.omega_l_max_error,
            x.peak_shaft_torque,
            x.d_hat_rms_error
                .map_or("NaN".to_string(), |v| v.to_string())
        ));
        md.push_str(&format!(
            "| {} | {} | {:.3} | {} | {:.1} | {} | {:.4} | {:.4} | {:.4} | {} |\n",
            m.name,
            m.exp.controller.plugin,
            x.max_abs_dtheta * 1e3,
            if x.within_backlash { "yes" } else { "no" },
            x.time_in_contact_s * 1e3,
            x.impacts,
            x.omega_l_rms_error,
            x.omega_l_max_error,
            x.peak_shaft_torque,
            fmt_opt(x.d_hat_rms_error, 1.0, 5),
        ));
    }
    std::fs::write(out.join("metrics.csv"), csv).context("writing metrics.csv")?;
    std::fs::write(out.join("metrics.md"), &md).context("writing metrics.md")?;
    Ok(md)
}

fn series(
    name: &str,
    color: RGBColor,
    dashed: bool,
    t: &[f64],
    y: impl Iterator<Item = f64>,
) -> Series {
    Series {
        name: name.to_string(),
        color,
        dashed,
        points: t.iter().copied().zip(y).collect(),
    }
}

const BLACK: RGBColor = RGBColor(0, 0, 0);
const GREY: RGBColor = RGBColor(120, 120, 120);

/// Writes the figures of `methods` (with their traces) into `out`; returns the figure names.
pub fn write_figures(
    out: &Path,
    methods: &[Method],
    traces: &[Trace],
) -> anyhow::Result<Vec<String>> {
    let mut written = Vec::new();
    let color = |i: usize| PALETTE[i % PALETTE.len()];
    let t0 = traces[0].need("t")?;
    // Fig. 14: ω_L and its error from the model response.
    let mut a = Panel {
        title: "(a) ω_L responses".into(),
        y_label: "ω_L [rad/s]".into(),
        series: Vec::new(),
    };
    let mut b = Panel {
        title: "(b) ω_L errors from the model response".into(),
        y_label: "ω_L − ω_model [rad/s]".into(),
        series: Vec::new(),
    };
    for (i, (m, tr)) in methods.iter().zip(traces).enumerate() {
        let t = tr.need("t")?;
        let (wl, wm) = (tr.need("omega_l")?, tr.need("omega_model")?);
        a.series
            .push(series(&m.name, color(i), false, t, wl.iter().copied()));
        b.series.push(series(
            &m.name,
            color(i),
            false,
            t,
            wl.iter().zip(wm).map(|(x, y)| x - y),
        ));
    }
    a.series.push(series(
        "Model 1/(J_L s + D_L)",
        BLACK,
        true,
        t0,
        traces[0].need("omega_model")?.iter().copied(),
    ));
    figure(
        &out.join("fig14"),
        "Fig. 14 — load-side velocity",
        "time [s]",
        &[a, b],
    )?;
    written.push("fig14".to_string());

    // Fig. 15: Δθ with the backlash limits.
    let mut p = Panel {
        title: "Δθ responses (dashed: ±ε)".into(),
        y_label: "Δθ = θ_M − θ_L [mrad]".into(),
        series: Vec::new(),
    };
    for (i, (m, tr)) in methods.iter().zip(traces).enumerate() {
        p.series.push(series(
            &m.name,
            color(i),
            false,
            tr.need("t")?,
            tr.need("dtheta")?.iter().map(|x| x * 1e3),
        ));
    }
    let eps = backdrive_plant_sim::backlash_eps(&methods[0].exp) * 1e3;
    p.series
        .push(series("+ε", GREY, true, t0, t0.iter().map(|_| eps)));
    p.series
        .push(series("−ε", GREY, true, t0, t0.iter().map(|_| -eps)));
    figure(
        &out.join("fig15"),
        "Fig. 15 — torsional angle",
        "time [s]",
        &[p],
    )?;
    written.push("fig15".to_string());

    // Fig. 16: shaft torque and load-side torque T_L = T_s + d_L.
    let mut a = Panel {
        title: "(a) joint torque T_s".into(),
        y_label: "T_s [Nm]".into(),
        series: Vec::new(),
    };
    let mut b = Panel {
        title: "(b) load-side torque T_L = T_s + d_L".into(),
        y_label: "T_L [Nm]".into(),
        series: Vec::new(),
    };
    for (i, (m, tr)) in methods.iter().zip(traces).enumerate() {
        let t = tr.need("t")?;
        let (ts, dl) = (tr.need("shaft_torque")?, tr.need("d_l")?);
        a.series
            .push(series(&m.name, color(i), false, t, ts.iter().copied()));
        b.series.push(series(
            &m.name,
            color(i),
            false,
            t,
            ts.iter().zip(dl).map(|(x, y)| x + y),
        ));
    }
    b.series.push(series(
        "d_L",
        BLACK,
        true,
        t0,
        traces[0].need("d_l")?.iter().copied(),
    ));
    figure(
        &out.join("fig16"),
        "Fig. 16 — joint and load-side torque",
        "time [s]",
        &[a, b],
    )?;
    written.push("fig16".to_string());

    // Fig. 12: observer estimates against d_L, one panel per DOB method.
    let mut panels = Vec::new();
    let mut dobs: Vec<(usize, &Method, &Trace)> = methods
        .iter()
        .zip(traces)
        .enumerate()
        .filter(|(_, (m, _))| m.exp.controller.plugin == "impedance_dob")
        .map(|(i, (m, t))| (i, m, t))
        .collect();
    // As in the paper: (a) rigid body model, (b) two-inertia model.
    dobs.sort_by_key(|(_, m, _)| m.exp.controller.params["observer"] != "rigid");
    for (i, m, tr) in dobs {
        let observer = m.exp.controller.params["observer"]
            .as_str()
            .unwrap_or("?")
            .replace('_', "-");
        let t = tr.need("t")?;
        let letter = (b'a' + panels.len() as u8) as char;
        panels.push(Panel {
            title: format!("({letter}) {} — {observer} model based DOB", m.name),
            y_label: "torque [Nm]".into(),
            series: vec![
                series(
                    "d_hat (estimate)",
                    color(i),
                    false,
                    t,
                    tr.need("d_hat")?.iter().copied(),
                ),
                series(
                    "d_L (true)",
                    BLACK,
                    true,
                    t,
                    tr.need("d_l")?.iter().copied(),
                ),
            ],
        });
    }
    if !panels.is_empty() {
        figure(
            &out.join("fig12"),
            "Fig. 12 — force estimation by DOB",
            "time [s]",
            &panels,
        )?;
        written.push("fig12".to_string());
    }
    Ok(written)
}

/// Runs the comparison and writes everything into `out`.
pub fn run(configs: &[PathBuf], out: &Path, set: &[String], jobs: usize) -> anyhow::Result<()> {
    if configs.is_empty() {
        bail!("give at least one config");
    }
    let names = method_names(configs);
    let mut methods = Vec::new();
    for (c, name) in configs.iter().zip(names) {
        let (exp, _) = load_experiment(c, set, None, None)?;
        crate::preflight(
            &exp,
            &plugin_search_dirs(&exp, c.parent()),
            &c.display().to_string(),
        )?;
        methods.push(Method {
            name,
            config: c.clone(),
            exp,
        });
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    run_all(&methods, out, jobs)?;
    let traces: Vec<Trace> = methods
        .iter()
        .map(|m| Trace::read(&out.join(format!("{}.csv", m.name))))
        .collect::<Result<_, _>>()?;
    let rows: Vec<(Method, Metrics)> = methods
        .iter()
        .zip(&traces)
        .map(|(m, t)| {
            (
                m.clone(),
                Metrics::of(t.points(), backdrive_plant_sim::backlash_eps(&m.exp)),
            )
        })
        .collect();
    let md = write_metrics(out, &rows)?;
    let figs = write_figures(out, &methods, &traces)?;
    println!("{md}");
    println!(
        "wrote {}: {}.{{png,svg}}, metrics.csv, metrics.md, {}",
        out.display(),
        figs.join(".{png,svg}, "),
        methods
            .iter()
            .map(|m| format!("{}.csv", m.name))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
