//! The `backdrive` command line and the `backdrive-scheduler` process, as a library so the
//! binaries stay thin.

#![warn(missing_docs)]

pub mod analysis;
pub mod bench;
pub mod compare;
pub mod control_cli;
pub mod launch;
pub mod plots;
pub mod recording;

use anyhow::Context;
use backdrive_core::config::{Experiment, Mode, Override, plugin_search_dirs};
use backdrive_core::control::Request;
use clap::{Parser, Subcommand};
use control_cli::{control_cmd, set_request, switch_request};
use launch::{LaunchOptions, RunResult, launch, stop_flag};
use std::path::{Path, PathBuf};

/// backdrive: a shared-memory real-time control middleware with plug-in controllers.
#[derive(Debug, Parser)]
#[command(name = "backdrive", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Cmd,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// Run one experiment: start the plant simulator and the scheduler, print a summary.
    Run(RunArgs),
    /// Show a running bench: active controller, loop rate, cycles, lateness, faults.
    Status {
        /// Instance of the running bench (printed by `backdrive run`).
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// List loaded and available controller plug-ins of a running bench.
    List {
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Swap the controller of a running bench (bumplessly, at a cycle boundary).
    Switch {
        /// Plug-in name or path (or take it from --config).
        plugin: Option<String>,
        /// Parameters as RON, e.g. --params "(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)"
        #[arg(long)]
        params: Option<String>,
        /// Take plug-in and parameters from this experiment file's `controller` section.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Change parameters of the active controller of a running bench: name=value...
    Set {
        /// Assignments, e.g. k_p=40 k_d=0.3
        #[arg(required = true)]
        assignments: Vec<String>,
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Describe a recording: channels, counts, duration, cycle range, gaps, embedded config.
    Info {
        /// The MCAP file.
        file: PathBuf,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export a recording as the per-cycle trace CSV (same columns as `run --trace`).
    Export {
        /// The MCAP file.
        file: PathBuf,
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Replay a recording's sensor samples against a controller and compare the commands.
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// Controller plug-in to replay against (default: the recorded one, with its changes).
        #[arg(long)]
        controller: Option<String>,
        /// Its parameters (RON); with --controller, or alone to change the recorded one's.
        #[arg(long)]
        params: Option<String>,
        /// Take the controller from this experiment file.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Record the replay as a new MCAP file.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// (internal) Replay driver process.
    #[command(hide = true)]
    ReplayDriver {
        /// Resolved experiment (JSON).
        #[arg(long)]
        config: PathBuf,
        /// Recording.
        #[arg(long)]
        recording: PathBuf,
        /// Instance.
        #[arg(long)]
        instance: String,
        /// Where to write the received commands.
        #[arg(long)]
        commands_out: PathBuf,
    },
    /// Run several experiments and write the paper's figures, metrics and traces into a folder.
    Compare {
        /// Experiment configs (RON); each becomes one method named after its file.
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Override a field in every config, e.g. --set rate_hz=1000
        #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
        set: Vec<String>,
        /// Runs at once (default: number of CPUs).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Measure the loop's round trip against a bare iceoryx2 ping-pong of the same payloads.
    Bench {
        /// Round trips per measurement.
        #[arg(long, default_value_t = 20000)]
        cycles: u64,
        /// Scenario whose plant, rate and wall time are measured.
        #[arg(long, default_value = "configs/paper/proposed.ron")]
        scenario: PathBuf,
    },
    /// (internal) Echo side of `backdrive bench`.
    #[command(hide = true)]
    BenchPong {
        /// Instance.
        #[arg(long)]
        instance: String,
        /// Wait strategy as JSON.
        #[arg(long)]
        wait: String,
        /// Number of pings.
        #[arg(long)]
        count: u64,
    },
}

/// Arguments of `backdrive run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Experiment config (RON).
    pub config: PathBuf,
    /// Write one CSV row per control cycle here.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write everything into this folder: `<name>.csv` (trace with `d_hat,omega_l_ref`),
    /// `<name>.mcap` (recording), metrics and the figures (fig14/15/16, fig12 for observers).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Record every cycle (sensor, command, ground truth, loop statistics, events) to MCAP.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override a config field by its path, e.g. --set disturbance.step.amplitude=0.03
    #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
    pub set: Vec<String>,
    /// Override the mode.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    pub mode: Option<String>,
    /// Override the duration [s].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Instance name (service namespace); default from the config, else unique per run.
    #[arg(long)]
    pub instance: Option<String>,
}

/// Runs the command line; returns the process exit code.
pub fn main(cli: Cli) -> i32 {
    // Piping into `head` must end the program quietly, not with a print panic.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let r = match cli.command {
        Cmd::Run(a) => cmd_run(a),
        Cmd::Info { file, json } => recording::info(&file, json),
        Cmd::Export { file, csv } => recording::export(&file, &csv),
        Cmd::Replay {
            file,
            controller,
            params,
            config,
            out,
            json,
        } => cmd_replay(&file, controller, params, config, out, json),
        Cmd::ReplayDriver {
            config,
            recording,
            instance,
            commands_out,
        } => recording::replay_driver(&config, &recording, &instance, &commands_out).map(|_| 0),
        Cmd::Status { instance, json } => control_cmd(&instance, Request::Status, json),
        Cmd::List { instance, json } => control_cmd(&instance, Request::List, json),
        Cmd::Switch {
            plugin,
            params,
            config,
            instance,
            json,
        } => switch_request(plugin, params, config).and_then(|r| control_cmd(&instance, r, json)),
        Cmd::Set {
            assignments,
            instance,
            json,
        } => set_request(&assignments).and_then(|r| control_cmd(&instance, r, json)),
        Cmd::Compare {
            configs,
            out,
            set,
            jobs,
        } => {
            let jobs =
                jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
            compare::run(&configs, &out, &set, jobs).map(|_| 0)
        }
        Cmd::Bench { cycles, scenario } => bench::run(cycles, &scenario).map(|_| 0),
        Cmd::BenchPong {
            instance,
            wait,
            count,
        } => bench::pong(&instance, &wait, count).map(|_| 0),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn cmd_replay(
    file: &Path,
    controller: Option<String>,
    params: Option<String>,
    config: Option<PathBuf>,
    out: Option<PathBuf>,
    json: bool,
) -> anyhow::Result<i32> {
    let rec = recording::Recording::read(file)?;
    if let Some(e) = &rec.error {
        eprintln!(
            "warning: {} is truncated ({e}); replaying the complete part",
            file.display()
        );
    }
    let mut exp = rec.experiment()?;
    let recorded_controller = exp.controller.plugin.clone();
    let n = rec
        .sensor
        .iter()
        .enumerate()
        .take_while(|(k, s)| s.cycle == *k as u64)
        .count()
        .min(rec.command.len());
    if n == 0 {
        anyhow::bail!("{} has no complete cycles to replay", file.display());
    }
    exp.mode = Mode::Lockstep;
    exp.duration_s = n as f64 / exp.rate_hz;
    exp.instance = None;
    // The recorded swaps and parameter changes, at their cycles, unless a controller is given.
    exp.schedule = recording::schedule_from_events(&rec.events)
        .into_iter()
        .filter(|c| c.cycle < n as u64)
        .collect();
    if let Some(c) = &config {
        let e = Experiment::load(c)?;
        exp.controller = e.controller;
        exp.schedule.clear();
    }
    let controller_given = controller.is_some();
    if let Some(c) = controller {
        exp.controller.plugin = c;
        exp.controller.params = serde_json::json!({});
        exp.schedule.clear();
    }
    let replace = controller_given || config.is_some();
    if let Some(p) = &params {
        let v = backdrive_core::config::ron_to_json(p)
            .map_err(|e| anyhow::anyhow!("--params `{p}`: {e}"))?;
        let v = if v.is_null() {
            serde_json::json!({})
        } else {
            v
        };
        // Alone, --params changes the recorded controller's parameters; with --controller or
        // --config it gives the new controller's parameters in full.
        exp.controller.params = if replace {
            v
        } else {
            let mut merged = exp.controller.params.clone();
            if let (Some(m), Some(c)) = (merged.as_object_mut(), v.as_object()) {
                for (k, x) in c {
                    m.insert(k.clone(), x.clone());
                }
            }
            merged
        };
        exp.schedule.clear();
    }
    exp.validate("replay")?;
    preflight(
        &exp,
        &plugin_search_dirs(&exp, None),
        "replay (give --params for the controller)",
    )?;
    let instance = exp.instance_or_default();
    let tmp = std::env::temp_dir().join(format!(
        "backdrive-replay-{}-commands.bin",
        std::process::id()
    ));
    struct Remove(PathBuf);
    impl Drop for Remove {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    let _cleanup = Remove(tmp.clone());
    let opts = LaunchOptions {
        plugin_dirs: plugin_search_dirs(&exp, None),
        forward_stderr: false,
        record: out.clone(),
        driver: launch::Driver::Replay {
            recording: file.to_path_buf(),
            commands_out: tmp.clone(),
        },
        ..Default::default()
    };
    let stop = stop_flag();
    let r = launch(&exp, &instance, &opts, &stop)
        .with_context(|| format!("replaying {}", file.display()))?;
    let replayed = recording::read_commands(&tmp)?;
    let (cycles, first, max, bit_identical) =
        recording::compare_commands(&rec.command[..n], &replayed);
    let v = serde_json::json!({
        "recording": file,
        "recorded_controller": recorded_controller,
        "controller": exp.controller.plugin,
        "params": exp.controller.params,
        "replayed_changes": exp.schedule.len(),
        "cycles": cycles,
        "first_difference_cycle": first,
        "max_abs_difference": max,
        "identical": first.is_none() && cycles == n,
        "bit_identical": bit_identical && cycles == n,
        "out": out,
        "scheduler": r.scheduler,
    });
    if json {
        println!("{v}");
    } else {
        println!(
            "replay of {} against {} {}",
            file.display(),
            exp.controller.plugin,
            exp.controller.params
        );
        println!(
            "  cycles             {cycles} (with {} recorded changes applied)",
            exp.schedule.len()
        );
        match first {
            None if bit_identical => {
                println!("  commands           bit-identical to the recording")
            }
            None => println!(
                "  commands           equal to the recording (differing only in the sign of zeros)"
            ),
            Some(c) => println!(
                "  commands           differ from cycle {c} on; max |Δ torque_ref| = {max:.6e} Nm"
            ),
        }
        if let Some(o) = &out {
            println!("  replay recorded to {}", o.display());
        }
    }
    Ok(0)
}

/// Checks, before any process starts, that every controller the experiment names (active,
/// fallback, scheduled) loads and accepts its parameters; errors name the config field.
pub fn preflight(exp: &Experiment, dirs: &[PathBuf], origin: &str) -> anyhow::Result<()> {
    use backdrive_core::config::Change;
    let check =
        |field: &str, cc: &backdrive_core::config::ControllerConfig| -> anyhow::Result<()> {
            let path = backdrive_core::loader::resolve(&cc.plugin, dirs)
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.plugin`: {e}"))?;
            let plugin = backdrive_core::loader::Plugin::load(&path)
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.plugin`: {e}"))?;
            plugin
                .parse_params(&cc.params.to_string())
                .map_err(|e| anyhow::anyhow!("{origin}: `{field}.params`: {e}"))?;
            Ok(())
        };
    check("controller", &exp.controller)?;
    if let Some(f) = &exp.fallback {
        check("fallback", f)?;
    }
    for (i, c) in exp.schedule.iter().enumerate() {
        if let Change::Switch(cc) = &c.change {
            check(&format!("schedule[{i}].change"), cc)?;
        }
    }
    Ok(())
}

/// Loads a config and applies `--set`-style overrides (validated like the file).
pub fn load_experiment(
    path: &Path,
    set: &[String],
    mode: Option<&str>,
    duration: Option<f64>,
) -> anyhow::Result<(Experiment, Vec<Override>)> {
    let exp = Experiment::load(path)?;
    let mut overrides: Vec<Override> = set.iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
    if let Some(m) = mode {
        let v = if m == "realtime" {
            "Realtime"
        } else {
            "Lockstep"
        };
        overrides.push(format!("mode={v}").parse()?);
    }
    if let Some(d) = duration {
        overrides.push(format!("duration_s={d}").parse()?);
    }
    let exp = if overrides.is_empty() {
        exp
    } else {
        exp.with_overrides(&overrides)
            .with_context(|| format!("applying overrides to {}", path.display()))?
    };
    Ok((exp, overrides))
}

fn cmd_run(a: RunArgs) -> anyhow::Result<i32> {
    let (mut exp, overrides) = load_experiment(&a.config, &a.set, a.mode.as_deref(), a.duration)?;
    if let Some(i) = &a.instance {
        exp.instance = Some(i.clone());
        exp.validate("--instance")?;
    }
    let instance = exp.instance_or_default();
    let origin = if overrides.is_empty() {
        a.config.display().to_string()
    } else {
        let o: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        format!("{} with --set {}", a.config.display(), o.join(" "))
    };
    preflight(&exp, &plugin_search_dirs(&exp, a.config.parent()), &origin)?;
    eprintln!(
        "backdrive: running {} as instance `{instance}` ({} s, {:?}); control it with `backdrive status --instance {instance}`",
        a.config.display(),
        exp.duration_s,
        exp.mode
    );
    let stem = a
        .config
        .file_stem()
        .map_or("run".to_string(), |s| s.to_string_lossy().into_owned());
    if let Some(o) = &a.out {
        std::fs::create_dir_all(o).with_context(|| format!("cannot create {}", o.display()))?;
    }
    let out_trace = a.out.as_ref().map(|o| o.join(format!("{stem}.csv")));
    let trace = a
        .trace
        .clone()
        .or_else(|| out_trace.clone())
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
    let opts = LaunchOptions {
        trace: trace.clone(),
        extended_trace: a.out.is_some() && a.trace.is_none(),
        plugin_dirs: plugin_search_dirs(&exp, a.config.parent()),
        forward_stderr: false,
        record,
        ..Default::default()
    };
    let stop = stop_flag();
    let r = launch(&exp, &instance, &opts, &stop)
        .with_context(|| format!("running {}", a.config.display()))?;
    let mut written = Vec::new();
    if let (Some(o), Some(t)) = (&a.out, &trace) {
        let tr = analysis::Trace::read(t)?;
        let method = compare::Method {
            name: stem.clone(),
            config: a.config.clone(),
            exp: exp.clone(),
        };
        let m = analysis::Metrics::of(&tr, exp.plant.backlash_eps);
        compare::write_metrics(o, &[(method.clone(), m)])?;
        for f in compare::write_figures(o, &[method], &[tr])? {
            written.push(o.join(format!("{f}.png")));
        }
    }
    if a.json {
        let v = serde_json::json!({
            "config": a.config,
            "overrides": overrides.iter().map(|o| o.to_string()).collect::<Vec<_>>(),
            "trace": trace,
            "figures": written,
            "result": r,
        });
        println!("{v}");
    } else {
        print_summary(&a.config, &overrides, trace.as_deref(), &exp, &r);
        if !written.is_empty() {
            let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
            println!("  figures        {} (and .svg)", names.join(", "));
        }
    }
    if let Some(rec) = &r.recording
        && let Some(p) = &rec.problem
    {
        eprintln!("warning: recording {}: {p}", rec.file.display());
        return Ok(3);
    }
    Ok(if r.scheduler.interrupted || r.plant.interrupted {
        130
    } else {
        0
    })
}

fn print_summary(
    config: &Path,
    overrides: &[Override],
    trace: Option<&Path>,
    exp: &Experiment,
    r: &RunResult,
) {
    let s = &r.scheduler;
    let p = &r.plant;
    println!(
        "backdrive run {}  (instance {})",
        config.display(),
        r.instance
    );
    if !overrides.is_empty() {
        let o: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        println!("  overrides      {}", o.join(" "));
    }
    println!("  controller     {} ({})", s.controller, s.controller_path);
    println!(
        "  loop           {:.0} Hz {}, {} cycles, {} missed deadlines{}",
        s.rate_hz,
        s.mode,
        s.cycles,
        s.missed_deadlines,
        if s.interrupted { ", INTERRUPTED" } else { "" }
    );
    println!(
        "  compute        p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs",
        s.compute.p50_us, s.compute.p99_us, s.compute.max_us
    );
    println!(
        "  cycle time     p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs  (sample to sample, through the plant)",
        s.cycle_time.p50_us, s.cycle_time.p99_us, s.cycle_time.max_us
    );
    if exp.mode == Mode::Realtime {
        println!(
            "  lateness       p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs; stale samples {}, plant missed {} commands",
            s.lateness.p50_us,
            s.lateness.p99_us,
            s.lateness.max_us,
            s.stale_samples,
            p.commands_missed
        );
    }
    println!(
        "  wall time      {:.3} s (loop), {:.3} s (whole run)",
        s.wall_s, r.wall_s
    );
    if s.swaps + s.param_changes + s.refused_changes > 0 {
        println!(
            "  changes        {} swaps, {} parameter changes, {} refused; request-to-active ≤ {} cycles (mean {:.1}); worst compute {:.1} µs on change cycles vs {:.1} µs ordinary; active at end: {}",
            s.swaps,
            s.param_changes,
            s.refused_changes,
            s.change_latency_cycles_max,
            s.change_latency_cycles_mean,
            s.change_compute.max_us,
            s.compute.max_us,
            s.final_controller
        );
    }
    if let Some((k, m)) = &s.first_fault {
        println!(
            "  FAULT          {} faulted cycles, first at cycle {k}: {m}",
            s.faults
        );
    }
    println!(
        "  backlash       max |Δθ| {:.3} mrad vs ε {:.3} mrad: {}",
        p.max_abs_dtheta * 1e3,
        p.backlash_eps * 1e3,
        if p.within_backlash {
            "stays within"
        } else {
            "LEAVES the backlash"
        }
    );
    let rel = if p.omega_model_peak > 0.0 {
        100.0 * p.omega_l_max_error / p.omega_model_peak
    } else {
        0.0
    };
    println!(
        "  ω_L vs model   RMS error {:.3e} rad/s, max {:.3e} rad/s ({:.2} % of the model's peak {:.3} rad/s)",
        p.omega_l_rms_error, p.omega_l_max_error, rel, p.omega_model_peak
    );
    if let Some(t) = trace {
        println!("  trace          {}", t.display());
    }
    if let Some(rec) = &r.recording {
        println!(
            "  recording      {}{}",
            rec.file.display(),
            if rec.finalized {
                ""
            } else {
                " (NOT finalised: see warning)"
            }
        );
    }
}
