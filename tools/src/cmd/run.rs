//! `backdrive run`: one experiment through the real processes, with its summary, and with
//! `--out` the paper's metrics and figures of that one run.

use crate::cli::RunArgs;
use crate::exit;
use crate::experiment::{load_experiment, preflight};
use crate::launch::{Driver, LaunchOptions, RunResult, launch, stop_flag};
use crate::paper::analysis::{Metrics, Trace};
use crate::paper::{Method, write_figures, write_metrics};
use crate::summary::print_summary;
use anyhow::Context;
use backdrive_core::config::{Experiment, Override, plugin_search_dirs};
use std::path::{Path, PathBuf};

/// Runs `backdrive run`; returns the exit code (3: recording problem, 130: interrupted,
/// [`exit::FAULTED`]: ended faulted).
pub fn run(a: RunArgs) -> anyhow::Result<i32> {
    if a.json && a.trace.as_deref() == Some(Path::new("-")) {
        anyhow::bail!("--trace - and --json both write to stdout: give --trace a file name");
    }
    let (mut exp, overrides) = load_experiment(&a.config, &a.set, a.mode.as_deref(), a.duration)?;
    if let Some(i) = &a.instance {
        exp.instance = Some(i.clone());
        exp.validate("--instance")?;
    }
    let instance = exp.instance_or_default();
    preflight(
        &exp,
        &plugin_search_dirs(&exp, a.config.parent()),
        &origin(&a.config, &overrides),
    )?;
    tracing::info!(
        "backdrive: running {} as instance `{instance}` ({} s, {:?}); control it with `backdrive status --instance {instance}`",
        a.config.display(),
        exp.duration_s,
        exp.mode
    );
    let stem = a
        .config
        .file_stem()
        .map_or("run".to_string(), |s| s.to_string_lossy().into_owned());
    let stdout_trace = stdout_trace(&a)?;
    let (mut trace, record) = output_files(&a, &exp, &stem)?;
    if let Some(t) = &stdout_trace {
        trace = Some(t.path().to_path_buf());
    }
    let opts = LaunchOptions {
        trace: trace.clone(),
        extended_trace: a.out.is_some() && a.trace.is_none(),
        plugin_dirs: plugin_search_dirs(&exp, a.config.parent()),
        forward_stderr: false,
        record,
        live: a.live,
        driver: match a.driver.as_str() {
            "passthrough" => Driver::PassThrough,
            _ => Driver::PlantSim,
        },
    };
    let stop = stop_flag();
    let r = launch(&exp, &instance, &opts, &stop)
        .with_context(|| format!("running {}", a.config.display()))?;
    let written = match (&a.out, &trace) {
        (Some(o), Some(t)) => write_paper_output(o, t, &stem, &a.config, &exp)?,
        _ => Vec::new(),
    };
    if let Some(t) = &stdout_trace {
        let mut f = t
            .reopen()
            .context("cannot read back the trace for --trace -")?;
        std::io::copy(&mut f, &mut std::io::stdout().lock())
            .context("writing the trace to stdout")?;
        report(
            &mut std::io::stderr(),
            &a,
            &overrides,
            Some(Path::new("-")),
            &written,
            &exp,
            &r,
        );
    } else {
        report(
            &mut std::io::stdout(),
            &a,
            &overrides,
            trace.as_deref(),
            &written,
            &exp,
            &r,
        );
    }
    if let Some(rec) = &r.recording
        && let Some(p) = &rec.problem
    {
        tracing::warn!("warning: recording {}: {p}", rec.file.display());
        return Ok(exit::RECORDING_INCOMPLETE);
    }
    Ok(if r.scheduler.interrupted || r.driver_interrupted() {
        exit::INTERRUPTED
    } else if r.scheduler.final_faulted {
        eprintln!(
            "backdrive: the run ended faulted ({}); see the incidents",
            r.scheduler.final_controller
        );
        exit::FAULTED
    } else {
        exit::OK
    })
}

/// With `--trace -`, the private temporary file the plant writes the trace into; it is
/// copied to stdout after the run (the plant is another process, its stdout is not ours), and
/// the summary then goes to stderr so stdout holds the CSV alone.
fn stdout_trace(a: &RunArgs) -> anyhow::Result<Option<tempfile::NamedTempFile>> {
    if a.trace.as_deref() != Some(Path::new("-")) {
        return Ok(None);
    }
    let f = tempfile::Builder::new()
        .prefix("backdrive-trace-")
        .suffix(".csv")
        .tempfile()
        .context("cannot create a temporary file for --trace -")?;
    Ok(Some(f))
}

/// Where the config came from, for error messages: the file, and the overrides if any.
fn origin(config: &Path, overrides: &[Override]) -> String {
    if overrides.is_empty() {
        config.display().to_string()
    } else {
        let o: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        format!("{} with --set {}", config.display(), o.join(" "))
    }
}

/// The trace and recording files (the flags first, then `--out`, then the config's
/// `outputs`), with their folders created.
fn output_files(
    a: &RunArgs,
    exp: &Experiment,
    stem: &str,
) -> anyhow::Result<(Option<PathBuf>, Option<PathBuf>)> {
    if let Some(o) = &a.out {
        std::fs::create_dir_all(o).with_context(|| format!("cannot create {}", o.display()))?;
    }
    let out_trace = a.out.as_ref().map(|o| o.join(format!("{stem}.csv")));
    let trace = a
        .trace
        .clone()
        .or(out_trace)
        .or_else(|| exp.outputs.trace.clone());
    if let Some(dir) = trace.as_deref().and_then(Path::parent)
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create trace directory {}", dir.display()))?;
    }
    let record = a
        .record
        .clone()
        .or_else(|| a.out.as_ref().map(|o| o.join(format!("{stem}.mcap"))))
        .or_else(|| exp.outputs.record.clone());
    Ok((trace, record))
}

/// With `--out`: the metrics and figures of this run; returns the PNG files written.
fn write_paper_output(
    out: &Path,
    trace: &Path,
    stem: &str,
    config: &Path,
    exp: &Experiment,
) -> anyhow::Result<Vec<PathBuf>> {
    let tr = Trace::read(trace)?;
    let method = Method {
        name: stem.to_string(),
        config: config.to_path_buf(),
        exp: exp.clone(),
    };
    // A multi-axis run: a metrics row and a curve per axis.
    let (methods, traces) = crate::paper::axes::per_axis(&method, &tr)?;
    let rows: Vec<_> = methods
        .iter()
        .zip(&traces)
        .map(|(m, t)| {
            let eps = backdrive_plant_sim::backlash_eps(&m.exp);
            (m.clone(), Metrics::of(t.points(), eps))
        })
        .collect();
    write_metrics(out, &rows)?;
    Ok(write_figures(out, &methods, &traces)?
        .into_iter()
        .map(|f| out.join(format!("{f}.png")))
        .collect())
}

/// Prints the result: one JSON object with `--json`, else the summary and the figures.
fn report(
    w: &mut dyn std::io::Write,
    a: &RunArgs,
    overrides: &[Override],
    trace: Option<&Path>,
    written: &[PathBuf],
    exp: &Experiment,
    r: &RunResult,
) {
    if a.json {
        let v = serde_json::json!({
            "config": a.config,
            "overrides": overrides.iter().map(|o| o.to_string()).collect::<Vec<_>>(),
            "trace": trace,
            "figures": written,
            "result": r,
            "incidents": &r.incidents,
        });
        let _ = writeln!(w, "{v}");
    } else {
        print_summary(w, &a.config, overrides, trace, exp, r);
        if !written.is_empty() {
            let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
            let _ = writeln!(w, "  figures        {} (and .svg)", names.join(", "));
        }
    }
}
