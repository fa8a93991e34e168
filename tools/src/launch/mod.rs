//! Starts the processes of one bench run, supervises them and collects their summaries.
//!
//! The driver (plant simulator, pass-through or replay) and the scheduler are separate OS
//! processes that find each other through iceoryx2 services namespaced by the instance name.
//! If either fails, the other is stopped (SIGTERM, then SIGKILL after a grace period) and the
//! failing child's own message is returned. Every child is reaped before [`launch`] returns, whatever happens.

mod live;
mod monitor;
mod process;
mod restart;
mod results;
mod run_dir;
mod schedulers;
mod supervise;
mod trace_join;

use anyhow::{Context, anyhow, bail};
use backdrive_core::config::Experiment;
use backdrive_core::transport::{Role, WakeShare};
use process::Proc;
pub use results::{RecordingResult, RunResult};
use results::{read_driver_incidents, read_results};
pub use run_dir::PREFIX as RUN_DIR_PREFIX;
pub use schedulers::SchedulerPart;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of one launch.
#[derive(Debug, Clone, Default)]
pub struct LaunchOptions {
    /// Per-cycle trace CSV.
    pub trace: Option<PathBuf>,
    /// Add `d_hat,omega_l_ref` columns to the trace.
    pub extended_trace: bool,
    /// Plug-in directories for the scheduler.
    pub plugin_dirs: Vec<PathBuf>,
    /// Forward the children's stderr lines to ours, prefixed.
    pub forward_stderr: bool,
    /// Record every service to this MCAP file (a recorder process alongside).
    pub record: Option<PathBuf>,
    /// What drives the bench.
    pub driver: Driver,
    /// Serve the bench to Foxglove on this address (`backdrive live` alongside).
    pub live: Option<std::net::SocketAddr>,
}

/// The driver process of a run.
#[derive(Debug, Clone, Default)]
pub enum Driver {
    /// The plant simulator.
    #[default]
    PlantSim,
    /// The pass-through driver (`backdrive-passthrough`): each command echoed into the next
    /// sample, no physics, to measure the middleware alone.
    PassThrough,
    /// Recorded sensor samples, cycle by cycle (`backdrive replay`).
    Replay {
        /// The recording.
        recording: PathBuf,
        /// Where the driver writes the commands it received.
        commands_out: PathBuf,
    },
}

/// The run was stopped by SIGINT/SIGTERM before it produced a result (e.g. during start-up);
/// the command exits with 130. Everything started was stopped and cleaned up.
#[derive(Debug)]
pub struct Interrupted(pub &'static str);

impl Driver {
    /// The name in results and summaries: `sim`, `passthrough` or `replay`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PlantSim => "sim",
            Self::PassThrough => "passthrough",
            Self::Replay { .. } => "replay",
        }
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "interrupted by a signal while {}; every process was stopped",
            self.0
        )
    }
}

impl std::error::Error for Interrupted {}

/// Directory holding this executable and its sibling binaries and plug-ins.
pub fn exe_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the running executable")?;
    Ok(exe
        .parent()
        .ok_or_else(|| anyhow!("executable {} has no directory", exe.display()))?
        .to_path_buf())
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let p = exe_dir()?.join(name);
    if !p.is_file() {
        bail!(
            "cannot find {} next to this executable (build the whole workspace: cargo build --release --workspace)",
            p.display()
        );
    }
    Ok(p)
}

/// Runs `exp` as instance `instance` with `opts`; `stop` aborts it early (SIGTERM to children).
pub fn launch(
    exp: &Experiment,
    instance: &str,
    opts: &LaunchOptions,
    stop: &AtomicBool,
) -> anyhow::Result<RunResult> {
    let started = Instant::now();
    backdrive_core::clock::mark("launch");
    if stop.load(Ordering::Relaxed) {
        return Err(Interrupted("starting").into());
    }
    // First: a second bench on an instance in use is refused before it starts anything.
    let _claim = backdrive_core::transport::Claim::take(instance, Role::Bench)?;
    let run_dir = run_dir::RunDir::create()?;
    let dir = run_dir.path();
    let cfg = write_experiment(dir, "experiment.json", exp)?;
    let driver_json = dir.join("plant.json");
    let sched_json = dir.join("scheduler.json");
    // The scheduler's and the drivers' shared "about to block" flags (transport::wake).
    let wake = WakeShare::create().context("cannot create the wake-flag memfd")?;
    let mut sched_cmd = scheduler_command(&cfg, instance, &sched_json, opts)?;
    let (driver_name, mut driver_cmd) = driver_command(&cfg, instance, &driver_json, opts)?;
    wake.share_with(&mut sched_cmd);
    wake.share_with(&mut driver_cmd);
    // The recorder starts first and says "ready" once subscribed, so it sees cycle 0.
    let mut recorder = (opts.record.as_ref())
        .map(|file| start_recorder(exp, &cfg, instance, file, opts.forward_stderr, stop))
        .transpose()?;
    let _live = live::start(exp, &cfg, instance, opts, stop)?; // reaped on return
    let monitor = monitor::Monitor::start(instance);
    // The driver first: its start-up (plant, node, ports) is the longer one, and the
    // scheduler's first cycle waits for its first sample.
    let driver = Proc::spawn(driver_name, driver_cmd, opts.forward_stderr)?;
    let procs = [
        Proc::spawn("scheduler", sched_cmd, opts.forward_stderr)?,
        driver,
    ];
    let mut respawn = |attempt: u32, what: supervise::Restart| match what {
        supervise::Restart::Driver { duration_s } => {
            respawn_driver(exp, instance, opts, (dir, &wake), attempt, duration_s)
        }
        supervise::Restart::Scheduler { offset, active } => {
            let rest = restart::scheduler_experiment(exp, active.as_ref());
            respawn_scheduler(&rest, instance, opts, (dir, &wake), attempt, offset)
        }
    };
    let restartable = matches!(opts.driver, Driver::PlantSim | Driver::PassThrough);
    let bench = supervise::Bench::new(
        exp,
        procs,
        recorder.as_mut(),
        &monitor,
        restartable.then_some(&mut respawn as &mut supervise::Respawn),
        (driver_json.clone(), sched_json.clone()),
    );
    let (mut procs, sup) = bench.run(stop);
    wind_down(exp, &mut procs, &sup);
    drop(monitor);
    // The bench is done (or failed): let the recorder drain and finalise its file.
    let recording = recorder.as_mut().map(|r| {
        finish_recording(
            r,
            opts.record.clone().unwrap_or_default(),
            sup.recorder_problem.clone(),
        )
    });
    // A child stopped by our SIGTERM before it was running failed because we stopped it.
    let last_sched = sup.schedulers.last().map(|r| r.summary.clone());
    if sup.interrupted && (sup.failure.is_some() || !last_sched.is_some_and(|f| f.is_file())) {
        return Err(Interrupted("the bench was starting").into());
    }
    if let Some((i, why)) = &sup.failure {
        bail!(failure_message(&mut procs, *i, why, &sup));
    }
    for p in procs.iter_mut() {
        p.message();
    }
    let ((scheduler, scheduler_processes), plant, driver_report, incidents) =
        read_results(opts, &sup)?;
    let trace_rows_lost = join_plant_traces(exp, opts, dir, &sup.driver_summaries)?;
    backdrive_core::clock::mark("launch over");
    Ok(RunResult {
        instance: instance.to_string(),
        driver: opts.driver.name(),
        scheduler,
        scheduler_processes,
        plant,
        driver_report,
        wall_s: started.elapsed().as_secs_f64(),
        recording,
        incidents,
        driver_restarts: sup.driver_summaries.len() as u32 - 1,
        scheduler_restarts: sup.schedulers.len() as u32 - 1,
        plant_from_cycle: sup.driver_summaries.last().map_or(0, |d| d.1),
        trace_rows_lost,
    })
}

/// Starts replacement scheduler number `attempt` with experiment `rest` (see
/// [`restart::scheduler_experiment`]), joining the running driver whose cycle 0 is run cycle
/// `offset`; returns it and its summary file.
fn respawn_scheduler(
    rest: &Experiment,
    instance: &str,
    opts: &LaunchOptions,
    (dir, wake): (&Path, &WakeShare),
    attempt: u32,
    offset: u64,
) -> anyhow::Result<(Proc, PathBuf)> {
    let cfg = write_experiment(dir, &format!("experiment-scheduler-{attempt}.json"), rest)?;
    let summary = dir.join(format!("scheduler-{attempt}.json"));
    let mut cmd = scheduler_command(&cfg, instance, &summary, opts)?;
    cmd.arg("--resume-offset").arg(offset.to_string());
    wake.share_with(&mut cmd);
    Ok((Proc::spawn("scheduler", cmd, opts.forward_stderr)?, summary))
}

/// After a failure that ended the run, stops the survivor (once a lost scheduler's driver
/// had time to zero the torque).
fn wind_down(exp: &Experiment, procs: &mut [Proc; 2], sup: &supervise::Supervised) {
    if let Some((0, _)) = sup.failure {
        // A lost scheduler: the driver's own watchdog zeroes the torque within its periods;
        // let it get there (and report it) before it is stopped.
        let periods = f64::from(exp.watchdog.command_periods) + 5.0;
        std::thread::sleep(Duration::from_secs_f64((periods * exp.period_s()).min(2.0)));
    }
    if sup.failure.is_some() {
        // Stop the surviving peer first: a driver still republishing its handshake would keep
        // the recorder from ever going idle.
        for p in procs.iter_mut() {
            p.stop(Duration::from_secs(3));
        }
    }
}

/// Writes `exp` as JSON to `dir/name` for a child; returns the path.
fn write_experiment(dir: &Path, name: &str, exp: &Experiment) -> anyhow::Result<PathBuf> {
    let cfg = dir.join(name);
    std::fs::write(&cfg, exp.to_json()?)
        .with_context(|| format!("cannot write {}", cfg.display()))?;
    Ok(cfg)
}

/// The trace file of restarted plant number `attempt` in the run folder `dir`.
fn plant_trace(dir: &Path, attempt: u32) -> PathBuf {
    dir.join(format!("trace-{attempt}.csv"))
}

/// After plant restarts, joins every plant's trace into `opts.trace` (see `trace_join`);
/// returns the rows that were lost with a killed plant.
fn join_plant_traces(
    exp: &Experiment,
    opts: &LaunchOptions,
    dir: &Path,
    drivers: &[(PathBuf, u64)],
) -> anyhow::Result<u64> {
    let (Some(out), true) = (&opts.trace, drivers.len() > 1) else {
        return Ok(0);
    };
    let parts: Vec<(PathBuf, u64)> = drivers
        .iter()
        .enumerate()
        .map(|(i, (_, offset))| match i {
            0 => (out.clone(), 0),
            _ => (plant_trace(dir, i as u32), *offset),
        })
        .collect();
    trace_join::join_traces(out, &parts, exp.period_s())
}

/// Starts replacement driver number `attempt` for the last `duration_s` of the run; returns it
/// and its summary file.
fn respawn_driver(
    exp: &Experiment,
    instance: &str,
    opts: &LaunchOptions,
    (dir, wake): (&Path, &WakeShare),
    attempt: u32,
    duration_s: f64,
) -> anyhow::Result<(Proc, PathBuf)> {
    let mut rest = exp.clone();
    rest.duration_s = duration_s;
    let cfg = write_experiment(dir, &format!("experiment-{attempt}.json"), &rest)?;
    let summary = dir.join(format!("plant-{attempt}.json"));
    // Each plant process traces into its own file; the launcher joins them at the end.
    let mut opts = opts.clone();
    if opts.trace.is_some() {
        opts.trace = Some(plant_trace(dir, attempt));
    }
    let (name, mut cmd) = driver_command(&cfg, instance, &summary, &opts)?;
    wake.share_with(&mut cmd);
    Ok((Proc::spawn(name, cmd, opts.forward_stderr)?, summary))
}

/// The command line of sibling binary `program` joining the bench: `--config <cfg>
/// --instance <instance>`.
fn peer_command(program: &str, cfg: &Path, instance: &str) -> anyhow::Result<Command> {
    let mut c = Command::new(sibling(program)?);
    c.arg("--config").arg(cfg).arg("--instance").arg(instance);
    Ok(c)
}

/// The scheduler's command line.
fn scheduler_command(
    cfg: &Path,
    instance: &str,
    summary: &Path,
    opts: &LaunchOptions,
) -> anyhow::Result<Command> {
    let mut c = peer_command("backdrive-scheduler", cfg, instance)?;
    c.arg("--summary").arg(summary);
    for d in &opts.plugin_dirs {
        c.arg("--plugin-dir").arg(d);
    }
    Ok(c)
}

/// The driver's name and command line: the plant simulator or the replay driver.
fn driver_command(
    cfg: &Path,
    instance: &str,
    summary: &Path,
    opts: &LaunchOptions,
) -> anyhow::Result<(&'static str, Command)> {
    Ok(match &opts.driver {
        Driver::PlantSim => {
            let mut c = peer_command("backdrive-plant-sim", cfg, instance)?;
            c.arg("--summary").arg(summary);
            if let Some(t) = &opts.trace {
                c.arg("--trace").arg(t);
                if opts.extended_trace {
                    c.arg("--extended-trace");
                }
            }
            ("plant-sim", c)
        }
        Driver::PassThrough => {
            if opts.trace.is_some() {
                bail!(
                    "the pass-through driver has no plant, so it writes no trace (drop --trace/--out, or use --driver sim)"
                );
            }
            let mut c = peer_command("backdrive-passthrough", cfg, instance)?;
            c.arg("--summary").arg(summary);
            ("passthrough", c)
        }
        Driver::Replay {
            recording,
            commands_out,
        } => {
            let mut c = Command::new(sibling("backdrive")?);
            c.arg("replay-driver")
                .arg("--config")
                .arg(cfg)
                .arg("--recording")
                .arg(recording)
                .arg("--instance")
                .arg(instance)
                .arg("--commands-out")
                .arg(commands_out);
            ("replay-driver", c)
        }
    })
}

/// Starts the recorder and waits for its "ready" (it has subscribed to every service).
fn start_recorder(
    exp: &Experiment,
    cfg: &Path,
    instance: &str,
    file: &Path,
    forward_stderr: bool,
    stop: &AtomicBool,
) -> anyhow::Result<Proc> {
    let mut c = peer_command("backdrive-recorder", cfg, instance)?;
    c.arg("--out").arg(file).stdout(Stdio::piped());
    let mut p = Proc::spawn_with("recorder", &mut c, forward_stderr)?;
    let timeout = Duration::from_secs_f64(exp.startup_timeout_s);
    let line = p.first_line(timeout, stop, "the recorder was starting")?;
    match line {
        Some(l) if l.trim() == "ready" => Ok(p),
        _ => {
            p.stop(Duration::from_secs(2));
            bail!("recorder did not start: {}", p.message());
        }
    }
}

/// Asks the recorder to drain and finalise `file` (SIGINT), waits for it (bounded; a stopped
/// recorder is found and ended), and says how it went; `problem` is what supervision saw.
fn finish_recording(r: &mut Proc, file: PathBuf, problem: Option<String>) -> RecordingResult {
    let died_early = r.poll().is_some() || problem.is_some();
    r.signal(libc::SIGINT);
    let t = Instant::now();
    let mut problem = problem;
    while r.poll().is_none() && t.elapsed() < Duration::from_secs(30) {
        if r.is_stopped() && problem.is_none() {
            problem = Some("recorder stopped responding while finalising (process stopped)".into());
            break;
        }
        std::thread::sleep(supervise::POLL);
    }
    if r.poll().is_none() && problem.is_none() {
        problem = Some("recorder did not finish finalising within 30 s".into());
    }
    r.stop_with(libc::SIGINT, Duration::from_secs(2));
    let ok = !died_early && problem.is_none() && r.status.is_some_and(|s| s.success());
    let msg = r.message();
    RecordingResult {
        file,
        finalized: ok,
        problem: (!ok).then(|| {
            let why = problem.unwrap_or_else(|| {
                format!(
                    "recorder ended with {} before the run finished",
                    supervise::describe_end(r)
                )
            });
            if msg.is_empty() {
                why
            } else {
                format!("{why}: {msg}")
            }
        }),
    }
}

/// The error of a run whose child `i` failed (`why`): its message, the survivors' view (their
/// own incidents, e.g. a driver's zero torque), and the launcher's incidents.
fn failure_message(
    procs: &mut [Proc; 2],
    i: usize,
    why: &str,
    sup: &supervise::Supervised,
) -> String {
    // Give the peer a moment to report its own view, then stop it.
    for p in procs.iter_mut() {
        p.stop(Duration::from_secs(3));
    }
    let msg = procs[i].message();
    let other = procs[1 - i].message();
    let mut text = why.to_string();
    if !msg.is_empty() {
        text.push_str(&format!(": {msg}"));
    }
    if !other.is_empty() && !sup.interrupted {
        text.push_str(&format!("\n{} said: {}", procs[1 - i].name, other));
    }
    for inc in &read_driver_incidents(&sup.driver_summaries) {
        text.push_str(&format!(
            "\n{} at cycle {}: {}",
            inc.process, inc.cycle, inc.detail
        ));
    }
    text
}

/// The flag raised by SIGINT/SIGTERM to this process (core's, shared with every loop).
pub use backdrive_core::transport::termination_flag as stop_flag;
