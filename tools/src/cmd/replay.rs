//! `backdrive replay`: a recording's sensor samples replayed in lockstep against a controller
//! (the recorded one with its changes, or another), and the commands compared.
//!
//! What is fed is what the recorded controller stepped on ([`recording::stepped`]): every
//! sample of a lockstep recording; of a real-time one the stepped samples only, in order, with
//! their cycle numbers, so the scheduler derives the same skipped counts and step contexts and
//! the recorded controller reproduces its commands bit for bit.

use crate::experiment::preflight;
use crate::launch::{self, LaunchOptions, RunResult, launch, stop_flag};
use crate::recording::{self, Recording};
use anyhow::Context;
use backdrive_core::config::{Experiment, Mode, plugin_search_dirs};
use backdrive_core::sample::ActuatorCommand;
use std::path::{Path, PathBuf};

/// Runs `backdrive replay`; returns the exit code.
pub fn run(
    file: &Path,
    controller: Option<String>,
    params: Option<String>,
    config: Option<PathBuf>,
    out: Option<PathBuf>,
    json: bool,
) -> anyhow::Result<i32> {
    let rec = Recording::read(file)?;
    if let Some(e) = &rec.error {
        eprintln!(
            "warning: {} is truncated ({e}); replaying the complete part",
            file.display()
        );
    }
    let mut exp = rec.experiment()?;
    let recorded_controller = exp.controller.plugin.clone();
    let stepped =
        recording::stepped(&rec).with_context(|| format!("cannot replay {}", file.display()))?;
    let n = stepped.cycles();
    if n == 0 {
        anyhow::bail!("{} has no complete cycles to replay", file.display());
    }
    exp.mode = Mode::Lockstep;
    // Samples a real-time driver withheld are simply not among the stepped ones.
    exp.inject = Default::default();
    exp.duration_s = n as f64 / exp.rate_hz;
    exp.instance = None;
    // The recorded swaps and parameter changes, at their cycles, unless a controller is given.
    exp.schedule = recording::schedule_from_events(&rec.events)
        .into_iter()
        .filter(|c| c.cycle < n as u64)
        .collect();
    choose_controller(&mut exp, controller, params.as_deref(), config.as_deref())?;
    exp.validate("replay")?;
    preflight(
        &exp,
        &plugin_search_dirs(&exp, None),
        "replay (give --params for the controller)",
    )?;
    let (r, replayed) = replay(&exp, file, out.clone())?;
    let stepped_n = stepped.samples.len();
    let (cycles, first, max, bit_identical) =
        recording::compare_commands(&stepped.commands, &replayed);
    if json {
        let v = serde_json::json!({
            "recording": file,
            "recording_kind": stepped.kind(),
            "stepped_samples": stepped_n,
            "skipped_samples": stepped.skipped(),
            "recorded_controller": recorded_controller,
            "controller": exp.controller.plugin,
            "params": exp.controller.params,
            "replayed_changes": exp.schedule.len(),
            "cycles": cycles,
            "first_difference_cycle": first,
            "max_abs_difference": max,
            "identical": first.is_none() && cycles == stepped_n,
            "bit_identical": bit_identical && cycles == stepped_n,
            "out": out,
            "scheduler": r.scheduler,
        });
        println!("{v}");
    } else {
        println!(
            "replay of {} against {} {}",
            file.display(),
            exp.controller.plugin,
            exp.controller.params
        );
        println!("  recording          {}", stepped.describe());
        println!(
            "  cycles             {cycles} compared (with {} recorded changes applied)",
            exp.schedule.len()
        );
        print_verdict(first, max, bit_identical);
        if let Some(o) = &out {
            println!("  replay recorded to {}", o.display());
        }
    }
    Ok(0)
}

/// Applies `--config`, `--controller` and `--params`; any of them drops the recorded schedule.
fn choose_controller(
    exp: &mut Experiment,
    controller: Option<String>,
    params: Option<&str>,
    config: Option<&Path>,
) -> anyhow::Result<()> {
    if let Some(c) = config {
        let e = backdrive_plant_sim::load_experiment(c)?;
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
    if let Some(p) = params {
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
            backdrive_core::config::merge_params(&exp.controller.params, &v)
        };
        exp.schedule.clear();
    }
    Ok(())
}

/// Runs the scheduler against the replay driver of `file`; returns the run and the commands
/// the driver received, cycle by cycle.
fn replay(
    exp: &Experiment,
    file: &Path,
    out: Option<PathBuf>,
) -> anyhow::Result<(RunResult, Vec<ActuatorCommand>)> {
    let instance = exp.instance_or_default();
    // Owner-only with an unpredictable name, removed when this function returns however it
    // returns; the replay driver overwrites it with the commands it received.
    let commands = tempfile::Builder::new()
        .prefix("backdrive-replay-")
        .suffix(".bin")
        .tempfile()
        .context("cannot create the replay's command file")?;
    let tmp = commands.path().to_path_buf();
    let opts = LaunchOptions {
        plugin_dirs: plugin_search_dirs(exp, None),
        forward_stderr: false,
        record: out,
        driver: launch::Driver::Replay {
            recording: file.to_path_buf(),
            commands_out: tmp.clone(),
        },
        ..Default::default()
    };
    let stop = stop_flag();
    let r = launch(exp, &instance, &opts, &stop)
        .with_context(|| format!("replaying {}", file.display()))?;
    let replayed = recording::read_commands(&tmp)?;
    Ok((r, replayed))
}

/// The comparison's line of the text output.
fn print_verdict(first: Option<u64>, max: f64, bit_identical: bool) {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use backdrive_core::config::{Change, ScheduledChange};

    /// The paper's DOB experiment with one recorded parameter change.
    fn recorded() -> Experiment {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/conv1.ron");
        let mut exp = Experiment::load(&cfg).unwrap();
        exp.schedule = vec![ScheduledChange {
            cycle: 10,
            change: Change::Set(serde_json::json!({"k_p": 1.0})),
            task: None,
        }];
        exp
    }

    #[test]
    fn params_alone_change_the_recorded_controllers_and_drop_the_schedule() {
        let mut exp = recorded();
        let before = exp.controller.params.clone();
        choose_controller(&mut exp, None, Some("(k_p: 9.5)"), None).unwrap();
        assert_eq!(exp.controller.plugin, "impedance_dob");
        assert_eq!(exp.controller.params["k_p"], 9.5);
        assert_eq!(exp.controller.params["observer"], before["observer"]);
        assert!(exp.schedule.is_empty());
    }

    #[test]
    fn a_controller_with_params_replaces_the_recorded_one_in_full() {
        let mut exp = recorded();
        choose_controller(
            &mut exp,
            Some("pd_torsional".into()),
            Some("(k_p: 2.0)"),
            None,
        )
        .unwrap();
        assert_eq!(exp.controller.plugin, "pd_torsional");
        assert_eq!(exp.controller.params, serde_json::json!({"k_p": 2.0}));
        assert!(exp.schedule.is_empty());
    }

    #[test]
    fn nothing_given_keeps_the_recorded_controller_and_its_changes() {
        let mut exp = recorded();
        let before = exp.controller.clone();
        choose_controller(&mut exp, None, None, None).unwrap();
        assert_eq!(exp.controller, before);
        assert_eq!(exp.schedule.len(), 1);
    }

    #[test]
    fn bad_params_are_refused_with_the_text() {
        let mut exp = recorded();
        let e = choose_controller(&mut exp, None, Some("(k_p: "), None).unwrap_err();
        assert!(e.to_string().contains("--params `(k_p: `"), "{e}");
    }
}
