//! `backdrive compare`: run several experiments through the real processes and regenerate the
//! paper's Section IV figures and a metrics table.

use crate::experiment::{load_experiment, preflight};
use crate::launch::{LaunchOptions, launch};
use crate::paper::analysis::{Metrics, Trace};
use crate::paper::{Method, write_figures, write_metrics};
use anyhow::{Context, bail};
use backdrive_core::config::plugin_search_dirs;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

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

/// Progress of the runs: an indicatif bar on a terminal; elsewhere (a file, a pipe, CI) one
/// plain line per finished run, never `\r` frames.
struct Progress {
    bar: ProgressBar,
    running: Vec<String>,
}

impl Progress {
    fn new(total: usize) -> Self {
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template("[{bar:30}] {pos}/{len} {wide_msg}") {
            bar.set_style(style.progress_chars("#-"));
        }
        Self {
            bar,
            running: Vec::new(),
        }
    }

    fn start(&mut self, name: &str) {
        self.running.push(name.to_string());
        self.show();
    }

    fn finish(&mut self, name: &str, ok: bool) {
        self.running.retain(|n| n != name);
        self.bar.inc(1);
        if self.bar.is_hidden() {
            eprintln!(
                "compare: {name} {} ({}/{})",
                if ok { "done" } else { "failed" },
                self.bar.position(),
                self.bar.length().unwrap_or(0)
            );
        }
        self.show();
    }

    fn show(&self) {
        self.bar.set_message(if self.running.is_empty() {
            "done".to_string()
        } else {
            format!("running: {}", self.running.join(", "))
        });
    }
}

/// Runs `methods` (up to `jobs` at once), writing `<out>/<name>.csv` traces.
fn run_all(methods: &[Method], out: &Path, jobs: usize) -> anyhow::Result<()> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let progress = Mutex::new(Progress::new(methods.len()));
    let errors = Mutex::new(Vec::<String>::new());
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(m) = methods.get(i) else { break };
                    progress.lock().unwrap().start(&m.name);
                    let opts = LaunchOptions {
                        trace: Some(out.join(format!("{}.csv", m.name))),
                        extended_trace: true,
                        plugin_dirs: plugin_search_dirs(&m.exp, m.config.parent()),
                        forward_stderr: false,
                        ..Default::default()
                    };
                    let inst = format!("cmp{}-{i}", std::process::id());
                    let r = launch(&m.exp, &inst, &opts, &stop);
                    if let Err(e) = &r {
                        errors.lock().unwrap().push(format!(
                            "{} ({}): {e:#}",
                            m.name,
                            m.config.display()
                        ));
                    }
                    progress.lock().unwrap().finish(&m.name, r.is_ok());
                }
            });
        }
    });
    progress.into_inner().unwrap().bar.finish();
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

/// Runs the comparison and writes everything into `out`.
pub fn run(configs: &[PathBuf], out: &Path, set: &[String], jobs: usize) -> anyhow::Result<()> {
    if configs.is_empty() {
        bail!("give at least one config");
    }
    let names = method_names(configs);
    let mut methods = Vec::new();
    for (c, name) in configs.iter().zip(names) {
        let (exp, _) = load_experiment(c, set, None, None)?;
        preflight(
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

#[cfg(test)]
mod tests {
    use super::method_names;
    use std::path::PathBuf;

    #[test]
    fn methods_are_named_by_stem_and_by_folder_where_stems_clash() {
        let configs: Vec<PathBuf> = [
            "paper/proposed.ron",
            "paper/1khz/proposed.ron",
            "x/conv1.ron",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        assert_eq!(
            method_names(&configs),
            ["paper_proposed", "1khz_proposed", "conv1"]
        );
    }
}
