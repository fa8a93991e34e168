//! The `backdrive` command line and the `backdrive-recorder` process, as a library so the
//! binaries stay thin (the scheduler process lives beside its code in `backdrive-core`).
//!
//! Layout: [`cli`] holds the clap definitions, [`cmd`] one module per subcommand,
//! [`experiment`] a config with the command line's overrides and its preflight check,
//! [`summary`] the text summary of a run, [`control_cli`] the client side of
//! `status`/`list`/`switch`/`set`, [`launch`] starts and supervises a bench's
//! processes, [`recording`] writes, reads and replays MCAP recordings, [`live`] serves a
//! running bench to Foxglove (`backdrive live`, `run --live`), [`paper`] holds the
//! paper's metrics and figures, [`ident`] identifies a bench through the real loop
//! (`freqresp`, `backlash-id`), [`design`] does the gain design of Section III (linear loop
//! models, limits, margins, root loci) and [`monitor`] is the terminal view of a running bench.
//! This crate may depend on `backdrive-core` (runtime, config, transport),
//! `backdrive-plant-sim` (trace format, experiment reading), nalgebra (the fits' and the
//! design's linear algebra), ratatui (the monitor) and `foxglove` (the live view's WebSocket
//! server); only the end-to-end tests (`backdrive-e2e`) depend on it.

#![warn(missing_docs)]

pub mod cli;
pub mod cmd;
pub mod control_cli;
pub mod design;
pub mod exit;
pub mod experiment;
pub mod ident;
pub mod launch;
pub mod live;
pub mod logging;
pub mod monitor;
pub mod paper;
pub mod recording;
pub mod summary;

/// The paper's trace metrics, also at their former path.
pub use paper::analysis;

pub use cli::{Cli, Cmd, RunArgs};
pub use experiment::{load_experiment, preflight};

use backdrive_core::control::Request;
use control_cli::{control_cmd, set_request, switch_request};

/// Runs the command line; returns the process exit code.
pub fn main(cli: Cli) -> i32 {
    // Piping into `head` must end the program quietly, not with a print panic.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    logging::init(cli.verbose, cli.quiet);
    // A run's Ctrl-C/SIGTERM handling from the first instant, so a signal during start-up
    // stops it cleanly (exit 130) instead of killing it with its children half started.
    if matches!(
        cli.command,
        Cmd::Run(_)
            | Cmd::Replay { .. }
            | Cmd::Bench { .. }
            | Cmd::Freqresp(_)
            | Cmd::BacklashId(_)
    ) {
        let _ = launch::stop_flag();
    }
    let json = wants_json(&cli.command);
    report(dispatch(cli.command), json)
}

/// Runs one subcommand; its exit code or its error.
fn dispatch(command: Cmd) -> anyhow::Result<i32> {
    match command {
        Cmd::Run(a) => cmd::run::run(a),
        Cmd::Info { file, json, verify } => cmd::info::info(&file, json, verify),
        Cmd::Export { file, csv, signals } => cmd::export::export(&file, &csv, signals.as_deref()),
        Cmd::Live(a) => cmd::live::run(a),
        Cmd::Replay {
            file,
            controller,
            params,
            config,
            out,
            json,
        } => cmd::replay::run(&file, controller, params, config, out, json),
        Cmd::ReplayDriver {
            config,
            recording,
            instance,
            commands_out,
        } => recording::replay_driver(&config, &recording, &instance, &commands_out).map(|_| 0),
        Cmd::Status { instance, json } => control_cmd(&instance, Request::Status, json),
        Cmd::List { instance, json } => control_cmd(&instance, Request::List, json),
        Cmd::Monitor(a) => cmd::monitor::run(a),
        Cmd::Switch {
            plugin,
            params,
            config,
            task,
            instance,
            json,
        } => switch_request(plugin, params, config)
            .and_then(|r| control_cmd(&instance, r.for_task(task), json)),
        Cmd::Set {
            assignments,
            task,
            instance,
            json,
        } => set_request(&assignments).and_then(|r| control_cmd(&instance, r.for_task(task), json)),
        Cmd::Compare {
            configs,
            out,
            set,
            jobs,
        } => {
            let jobs =
                jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
            cmd::compare::run(&configs, &out, &set, jobs).map(|_| 0)
        }
        Cmd::Bench {
            quick,
            out,
            scenario,
        } => cmd::bench::run(quick, &out, scenario.as_deref()).map(|_| 0),
        Cmd::Freqresp(a) => cmd::freqresp::run(a),
        Cmd::BacklashId(a) => cmd::backlash_id::run(&a),
        Cmd::Design(a) => cmd::design::run(a),
        Cmd::Install { prefix, configs } => cmd::install::run(&prefix, configs.as_deref()),
        Cmd::BenchHog => cmd::bench::hog(),
        Cmd::Completions { shell } => {
            clap_complete::generate(
                shell,
                &mut <Cli as clap::CommandFactory>::command(),
                "backdrive",
                &mut std::io::stdout(),
            );
            Ok(exit::OK)
        }
        Cmd::Man => clap_mangen::Man::new(<Cli as clap::CommandFactory>::command())
            .render(&mut std::io::stdout())
            .map(|_| exit::OK)
            .map_err(anyhow::Error::from),
        Cmd::BenchPong {
            instance,
            wait,
            count,
            qos,
        } => cmd::bench::pong(&instance, &wait, count, qos).map(|_| 0),
    }
}

/// The exit code of `r`, printing an error (as JSON too with `json`).
fn report(r: anyhow::Result<i32>, json: bool) -> i32 {
    match r {
        Ok(code) => code,
        Err(e) => {
            let interrupted = e.chain().any(|c| c.is::<launch::Interrupted>());
            let code = if interrupted {
                exit::INTERRUPTED
            } else {
                exit::FAILED
            };
            if interrupted {
                eprintln!("backdrive: {e:#}");
            } else {
                eprintln!("error: {e:#}");
            }
            // With --json the error is JSON on stdout too, so a script reading stdout never
            // gets a half answer.
            if json {
                println!(
                    "{}",
                    serde_json::json!({"error": format!("{e:#}"), "exit_code": code})
                );
            }
            code
        }
    }
}

/// The command asked for JSON output.
fn wants_json(c: &Cmd) -> bool {
    match c {
        Cmd::Run(a) => a.json,
        Cmd::BacklashId(a) => a.json,
        Cmd::Freqresp(a) => a.json,
        Cmd::Design(a) => a.json,
        Cmd::Info { json, .. }
        | Cmd::Replay { json, .. }
        | Cmd::Status { json, .. }
        | Cmd::List { json, .. }
        | Cmd::Switch { json, .. }
        | Cmd::Set { json, .. } => *json,
        _ => false,
    }
}
