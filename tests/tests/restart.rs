//! Restarts with real processes: a killed or stopped scheduler is replaced by one that joins
//! the running plant and finishes the run; a killed plant is replaced and served again. After
//! either, the commands the plant receives (its own trace) continue from the plant's state
//! with no kick from differentiating across the restart.

mod fault_kit;

use backdrive_e2e::{Reaped, column, scratch};
use fault_kit::*;
use serde_json::Value;
use std::path::Path;

/// The proposed controller's gains in configs/paper/proposed.ron (K' and K_d).
const K_P: f64 = 31.2;
const K_D: f64 = 0.243;

/// Commands checked after a restart.
const AFTER: usize = 5;

/// Largest |τ[j+1] − τ[j]| over rows `from..to` of the trace's `torque_ref`.
fn max_step(torque: &[f64], from: usize, to: usize) -> f64 {
    torque[from..to]
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max)
}

fn part(v: &Value, i: usize) -> &Value {
    &v["result"]["scheduler_processes"][i]
}

/// The plant-side story of a lost scheduler, in the plant's numbering: the cycle its
/// watchdog zeroed the torque and the cycle fresh commands came back.
fn zero_and_back(v: &Value) -> (usize, usize) {
    let zero = incidents(v, "safe_torque")[0]["cycle"].as_u64().unwrap();
    let back = incidents(v, "scheduler_back")
        .into_iter()
        .map(|i| i["cycle"].as_u64().unwrap())
        .find(|c| *c > zero)
        .expect("no scheduler_back after the safe torque");
    (zero as usize, back as usize)
}

/// Waits until `run` has both peers and its scheduler has done `cycles` cycles, sends `sig`
/// to its `victim`, and returns the JSON of the run, which must complete.
fn signalled((run, launcher): (Reaped, u32), victim: &str, cycles: u64, sig: i32) -> Value {
    let pid = wait_child(launcher, victim, None);
    wait_child(launcher, "backdrive-scheduler", None);
    wait_child(launcher, "backdrive-plant-sim", None);
    wait_cycles(launcher, cycles);
    kill(pid, sig);
    let out = finish(run);
    assert!(out.status.success(), "{}\n{}", out.status, out.stderr);
    json(&out)
}

#[test]
fn killed_scheduler_is_replaced_and_takes_over_from_the_plants_state() {
    let _one = serial();
    let dir = scratch("rs-kill-sched");
    let trace = dir.join("t.csv");
    // 10 s of real time: the replacement's start-up on a loaded machine fits well within it.
    let run = start("rs-kill-sched", "10", &["--trace", trace.to_str().unwrap()]);
    // Killed at 3 s: the launcher's monitor asks for the active controller every 100 ms, and
    // by then one of its ~30 requests has surely been answered on a loaded machine.
    let v = signalled(run, "backdrive-scheduler", 3000, libc::SIGKILL);
    let died = incidents(&v, "process_died");
    assert_eq!(died.len(), 1, "{died:?}");
    let text = died[0]["detail"].as_str().unwrap();
    assert!(
        text.contains("scheduler died (killed by SIGKILL)"),
        "{text}"
    );
    let restarted = incidents(&v, "process_restarted");
    assert_eq!(restarted.len(), 1);
    assert!(
        restarted[0]["detail"]
            .as_str()
            .unwrap()
            .contains("pd_torsional (active at cycle"),
        "{}",
        restarted[0]
    );
    assert!(!incidents(&v, "scheduler_lost").is_empty());
    let (zero, back) = zero_and_back(&v);
    assert!(zero < back);
    // Every scheduler process is in the summary: the killed one as last seen, the replacement
    // from its own summary, and the run's total is their sum.
    let r = &v["result"];
    assert_eq!(r["scheduler_restarts"], 1);
    assert_eq!(part(&v, 0)["summary_written"], false);
    assert_eq!(part(&v, 0)["ended"], "killed by SIGKILL");
    let (c0, c1) = (
        part(&v, 0)["cycles"].as_u64().unwrap(),
        part(&v, 1)["cycles"].as_u64().unwrap(),
    );
    assert!(c0 > 500 && c1 > 500, "{c0} {c1}");
    assert_eq!(r["scheduler"]["cycles"].as_u64().unwrap(), c0 + c1);
    // The replacement continued the run's numbering and ran it to its end.
    assert_eq!(r["plant"]["cycles"], 10_000);
    assert_eq!(r["plant"]["interrupted"], false);
    // The plant's own trace: zero torque within its watchdog periods of the last command
    // until the replacement's commands (their values: the lockstep test below, where stale
    // samples of a loaded machine do not shift them).
    let torque = column(&trace, "torque_ref");
    assert_eq!(torque.len(), 10_000, "the trace covers the whole run");
    let last_live = torque[..zero].iter().rposition(|t| *t != 0.0).unwrap();
    assert!(
        zero - last_live <= 11,
        "zero {zero}, last command {last_live}"
    );
    assert!(torque[zero..back].iter().all(|t| *t == 0.0));
    assert!(
        torque[back..].iter().any(|t| *t != 0.0),
        "no command after {back}"
    );
}

#[test]
fn lockstep_replacement_scheduler_takes_over_without_a_derivative_kick() {
    let _one = serial();
    let dir = scratch("rs-ls-kick");
    let trace = dir.join("t.csv");
    // Lockstep at 1 kHz, killed by progress at cycle 1200 or later of 100 000 (a lockstep
    // second takes milliseconds, so the kill lands mid-run on any machine): the commands
    // depend on the simulated state only, not on how late samples arrive.
    let args = ["--set", "rate_hz=1000", "--trace", trace.to_str().unwrap()];
    let run = start_run("rs-ls-kick", "100", &args);
    // Killed at 3 s: the launcher's monitor asks for the active controller every 100 ms, and
    // by then one of its ~30 requests has surely been answered on a loaded machine.
    let v = signalled(run, "backdrive-scheduler", 3000, libc::SIGKILL);
    assert_eq!(v["result"]["scheduler_restarts"], 1);
    let lost = incidents(&v, "scheduler_lost")[0]["cycle"]
        .as_u64()
        .unwrap() as usize;
    let back = incidents(&v, "scheduler_back")[0]["cycle"]
        .as_u64()
        .unwrap() as usize;
    assert!(1200 <= lost && lost <= back, "{lost} {back}");
    let torque = column(&trace, "torque_ref");
    assert_eq!(torque.len(), 100_000, "the trace covers the whole run");
    // The new scheduler's first commands: the controller's law on the plant's state now,
    // never a kick from differentiating across the gap (its unprimed first difference would
    // see the whole travel since cycle 0 in one period).
    let (dtheta, wm, wl) = (
        column(&trace, "dtheta"),
        column(&trace, "omega_m"),
        column(&trace, "omega_l"),
    );
    // Each command and each step between them stays within twice the law's terms on the true
    // state plus the run's ordinary cycle-to-cycle step (the derivative starts from the
    // primed history, i.e. from zero, and reaches the true relative velocity next cycle).
    let ordinary = max_step(&torque, 1, lost);
    assert!(ordinary > 0.0);
    for j in back..back + AFTER {
        let law = K_P * dtheta[j].abs() + K_D * (wl[j] - wm[j]).abs();
        let step = (torque[j] - torque[j - 1]).abs();
        assert!(
            torque[j].abs().max(step) <= 2.0 * law + ordinary,
            "cycle {j}: torque {} (step {step}) vs law bound {law} (ordinary step {ordinary})",
            torque[j]
        );
    }
}

#[test]
fn stopped_scheduler_is_killed_and_replaced_and_the_run_completes() {
    let _one = serial();
    let run = start("rs-stop-sched", "10", &STALL_ARGS);
    let v = signalled(run, "backdrive-scheduler", 800, libc::SIGSTOP);
    let stalled = incidents(&v, "process_stalled");
    assert_eq!(stalled.len(), 1, "{stalled:?}");
    let text = stalled[0]["detail"].as_str().unwrap();
    assert_stall_detail(text, "scheduler");
    assert_eq!(incidents(&v, "process_restarted").len(), 1);
    assert_eq!(v["result"]["scheduler_restarts"], 1);
    assert_eq!(part(&v, 0)["ended"], "ended by the launcher (stalled)");
    zero_and_back(&v);
    assert_eq!(v["result"]["plant"]["cycles"], 10_000);
}

/// Channel message counts of a recording (`backdrive info --json`).
fn recorded(file: &Path) -> Value {
    let out = finish(Reaped::spawn(backdrive_e2e::backdrive(&[
        "info",
        file.to_str().unwrap(),
        "--json",
    ])));
    assert!(out.status.success(), "{}", out.stderr);
    serde_json::from_str::<Value>(&out.stdout).unwrap()["channels"].clone()
}

#[test]
fn lockstep_scheduler_killed_is_replaced_and_the_recording_keeps_every_cycle() {
    let _one = serial();
    let dir = scratch("rs-ls-sched");
    let rec = dir.join("r.mcap");
    // Killed at cycle 20 000 of 300 000 (30 s of lockstep take about 4.5 s): the kill may
    // come a second or two late on a loaded machine and still leave the replacement most of
    // the run.
    let run = start_run("rs-ls-sched", "30", &["--record", rec.to_str().unwrap()]);
    let v = signalled(run, "backdrive-scheduler", 20_000, libc::SIGKILL);
    let r = &v["result"];
    assert_eq!(r["scheduler_restarts"], 1);
    assert_eq!(r["recording"]["finalized"], true, "{}", r["recording"]);
    // The plant waited for the replacement (lockstep: nothing moves meanwhile) and applied a
    // command every cycle; the lockstep plant names the loss and the return.
    assert_eq!(r["plant"]["cycles"], 300_000);
    assert_eq!(incidents(&v, "scheduler_lost").len(), 1);
    assert_eq!(incidents(&v, "scheduler_back").len(), 1);
    let c1 = part(&v, 1)["cycles"].as_u64().unwrap();
    assert!(c1 > 100_000 && c1 <= 280_000, "{c1}");
    // Every command the plant applied is in the recording, from both schedulers.
    let ch = recorded(&rec);
    assert!(ch["command"].as_u64().unwrap() >= 300_000, "{ch}");
    assert!(ch["sensor"].as_u64().unwrap() >= 300_000, "{ch}");
}

#[test]
fn restarted_plant_gets_no_derivative_kick_across_the_jump() {
    let _one = serial();
    let dir = scratch("rs-kill-plant");
    let trace = dir.join("t.csv");
    // Lockstep at 1 kHz (the commands depend on the simulated state only, not on stale
    // samples of a loaded machine), killed by progress at cycle 1000 or later of 100 000.
    // After the disturbance the bench has travelled about 2 rad from where a restarted plant
    // starts: a difference across the restart would see that jump in one period.
    let args = ["--set", "rate_hz=1000", "--trace", trace.to_str().unwrap()];
    let run = start_run("rs-kill-plant", "100", &args);
    let v = signalled(run, "backdrive-plant-sim", 1000, libc::SIGKILL);
    assert_eq!(v["result"]["driver_restarts"], 1);
    assert!(
        incidents(&v, "driver_back")
            .iter()
            .any(|i| i["detail"].as_str().unwrap().contains("new driver")),
        "{v}"
    );
    // One trace for the run, row k = run cycle k: the killed plant's rows (those its writer
    // had not written are NaN), then the restarted plant's from run cycle `from` on.
    let all = column(&trace, "torque_ref");
    assert_eq!(all.len(), 100_000);
    let from = v["result"]["plant_from_cycle"].as_u64().unwrap() as usize;
    let lost = v["result"]["trace_rows_lost"].as_u64().unwrap() as usize;
    assert!(from > 500 && lost < from, "{from} {lost}");
    assert!(all[..from - lost].iter().all(|t| t.is_finite()));
    assert!(all[from - lost..from].iter().all(|t| t.is_nan()));
    let t = column(&trace, "t");
    assert!((t[from] - from as f64 * 1e-3).abs() < 1e-9, "{}", t[from]);
    // The restarted plant's rows start at its cycle 0, right after `driver_back`; it sees
    // the scenario's disturbance again, so its later rows are ordinary control.
    let torque = &all[from..];
    let n = torque.len() - 1; // the last row is sensed, never answered
    assert!(n > 1000, "{n}");
    // The controller restarts from the new samples with its output continuing from its last
    // command (`start` primes the filters bumplessly), which then decays on a plant at rest:
    // the first commands stay within the level of the commands before the kill plus the
    // run's ordinary step, never a kick from differentiating across the jump.
    let ordinary = max_step(torque, AFTER, n);
    assert!(ordinary > 0.0);
    let old = &all[(from - lost).saturating_sub(100)..from - lost];
    let level = old.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let first = torque[0].abs().max(max_step(torque, 0, AFTER + 1));
    assert!(
        first <= 2.0 * level + ordinary,
        "first commands {:?} vs level before {level} and ordinary step {ordinary}",
        &torque[..AFTER + 1]
    );
}
