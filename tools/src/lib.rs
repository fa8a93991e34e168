//! The `backdrive` command line, the `backdrive-recorder` process and the
//! `backdrive-scheduler` process, as a library so the binaries stay thin.
//!
//! Layout: [`cli`] holds the clap definitions, [`cmd`] one module per subcommand,
//! [`experiment`] a config with the command line's overrides and its preflight check,
//! [`summary`] the text summary of a run, [`launch`] starts and supervises a bench's
//! processes, [`recording`] writes, reads and replays MCAP recordings, and [`paper`] holds the
//! paper's metrics and figures. This crate may depend on `backdrive-core` (runtime, config,
//! transport) and `backdrive-plant-sim` (trace format, experiment reading); nothing depends
//! on it.

#![warn(missing_docs)]

pub mod cli;
pub mod cmd;
pub mod experiment;
pub mod launch;
pub mod paper;
pub mod recording;
pub mod summary;

/// The paper's trace metrics, also at their former path.
pub use paper::analysis;

pub use cli::{Cli, Cmd, RunArgs};
pub use experiment::{load_experiment, preflight};

use anyhow::Context;
use backdrive_core::config::{Experiment, plugin_search_dirs};
use backdrive_core::control::{ControlClient, Request};
use clap::Parser;
use std::path::PathBuf;

/// Runs the command line; returns the process exit code.
pub fn main(cli: Cli) -> i32 {
    // Piping into `head` must end the program quietly, not with a print panic.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread is started.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let r = match cli.command {
        Cmd::Run(a) => cmd::run::run(a),
        Cmd::Info { file, json } => cmd::info::info(&file, json),
        Cmd::Export { file, csv } => cmd::export::export(&file, &csv),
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
            cmd::compare::run(&configs, &out, &set, jobs).map(|_| 0)
        }
        Cmd::Bench { cycles, scenario } => cmd::bench::run(cycles, &scenario).map(|_| 0),
        Cmd::BenchPong {
            instance,
            wait,
            count,
        } => cmd::bench::pong(&instance, &wait, count).map(|_| 0),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn switch_request(
    plugin: Option<String>,
    params: Option<String>,
    config: Option<PathBuf>,
) -> anyhow::Result<Request> {
    let (mut plugin, mut p) = (plugin, serde_json::json!({}));
    if let Some(c) = &config {
        let exp = backdrive_plant_sim::load_experiment(c)?;
        plugin = plugin.or(Some(exp.controller.plugin.clone()));
        p = exp.controller.params.clone();
    }
    if let Some(text) = &params {
        let v = backdrive_core::config::ron_to_json(text)
            .map_err(|e| anyhow::anyhow!("--params `{text}`: {e}"))?;
        p = if v.is_null() {
            serde_json::json!({})
        } else {
            v
        };
    }
    let plugin = plugin.ok_or_else(|| anyhow::anyhow!("give a plug-in name or --config <file>"))?;
    Ok(Request::Switch { plugin, params: p })
}

fn set_request(assignments: &[String]) -> anyhow::Result<Request> {
    let mut m = serde_json::Map::new();
    for a in assignments {
        let (k, v) = a
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("`{a}`: expected name=value"))?;
        m.insert(
            k.trim().to_string(),
            backdrive_core::config::parse_override_value(v),
        );
    }
    Ok(Request::Set {
        params: serde_json::Value::Object(m),
    })
}

fn control_cmd(instance: &str, req: Request, json: bool) -> anyhow::Result<i32> {
    let client = ControlClient::connect(instance)?;
    let answer = client.call(&req, std::time::Duration::from_secs(10))?;
    let ok = answer["ok"].as_bool().unwrap_or(false);
    if json {
        println!("{answer}");
    } else if !ok {
        eprintln!("refused: {}", answer["error"].as_str().unwrap_or("?"));
    } else {
        match req {
            Request::Status => {
                let a = &answer["active"];
                println!(
                    "instance      {}",
                    answer["instance"].as_str().unwrap_or("")
                );
                println!(
                    "active        {} {} since cycle {} ({})",
                    a["plugin"].as_str().unwrap_or(""),
                    a["params"],
                    a["since_cycle"],
                    a["state"].as_str().unwrap_or("")
                );
                if let Some(f) = answer["fallback"].as_object() {
                    println!(
                        "fallback      {} {}",
                        f["plugin"].as_str().unwrap_or(""),
                        f["params"]
                    );
                }
                println!(
                    "loop          {} Hz {}, cycle {}, {} missed deadlines",
                    answer["rate_hz"],
                    answer["mode"].as_str().unwrap_or(""),
                    answer["cycle"],
                    answer["missed_deadlines"]
                );
                println!(
                    "compute max   {:.1} µs ordinary cycles, {:.1} µs change cycles",
                    answer["max_compute_us"].as_f64().unwrap_or(0.0),
                    answer["max_change_compute_us"].as_f64().unwrap_or(0.0)
                );
                println!(
                    "changes       {} swaps, {} parameter changes, {} refused",
                    answer["swaps"], answer["param_changes"], answer["refused"]
                );
                println!(
                    "faults        {} {}",
                    answer["faults"],
                    if answer["first_fault"].is_null() {
                        String::new()
                    } else {
                        answer["first_fault"].to_string()
                    }
                );
            }
            Request::List => {
                for l in answer["loaded"].as_array().into_iter().flatten() {
                    println!(
                        "loaded     {:<18} {}  {}",
                        l["plugin"].as_str().unwrap_or(""),
                        l["state"].as_str().unwrap_or(""),
                        l["file"].as_str().unwrap_or("")
                    );
                }
                for a in answer["available"].as_array().into_iter().flatten() {
                    println!(
                        "available  {:<18} {}  {}",
                        a["name"].as_str().unwrap_or(""),
                        a["abi"].as_str().unwrap_or(""),
                        a["file"].as_str().unwrap_or("")
                    );
                }
            }
            _ => println!(
                "done: {} {} active from cycle {} (requested at cycle {})",
                answer["plugin"].as_str().unwrap_or(""),
                answer["params"],
                answer["active_cycle"],
                answer["requested_cycle"]
            ),
        }
    }
    Ok(if ok { 0 } else { 2 })
}

/// Arguments of the `backdrive-scheduler` process.
#[derive(Debug, Parser)]
#[command(
    name = "backdrive-scheduler",
    about = "The backdrive control loop process"
)]
pub struct SchedulerArgs {
    /// Resolved experiment (JSON from `backdrive run`, or RON).
    #[arg(long)]
    pub config: PathBuf,
    /// Instance name (service namespace).
    #[arg(long)]
    pub instance: String,
    /// Write the summary JSON here (else stdout).
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Plug-in directories (default: the config's, $BACKDRIVE_PLUGIN_PATH, this executable's).
    #[arg(long = "plugin-dir")]
    pub plugin_dirs: Vec<PathBuf>,
}

/// Runs the scheduler process.
pub fn scheduler_main(a: SchedulerArgs) -> anyhow::Result<()> {
    let exp = Experiment::load(&a.config)?;
    let dirs = if a.plugin_dirs.is_empty() {
        plugin_search_dirs(&exp, a.config.parent())
    } else {
        a.plugin_dirs.clone()
    };
    let summary =
        backdrive_core::scheduler::run_scheduler(&exp, &a.instance, &dirs).context("scheduler")?;
    let json = serde_json::to_string_pretty(&summary)?;
    match &a.summary {
        Some(p) => {
            std::fs::write(p, json).with_context(|| format!("cannot write {}", p.display()))?
        }
        None => println!("{json}"),
    }
    Ok(())
}
