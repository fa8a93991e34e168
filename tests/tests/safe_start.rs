//! No leftovers: a signal during start-up ends a run with exit 130 and a SIGKILLed launcher
//! or scheduler leaves nothing that the next start does not remove, in `/tmp`, `/dev/shm` or
//! iceoryx2's folder.
//!
//! The tests here run one at a time: each attributes the files that appeared during its run
//! to that run, which a parallel run of the same binary would confuse.

use backdrive_e2e::leftovers::{self, remaining, shm_files_of, shm_now};
use backdrive_e2e::*;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A short lockstep run on a fresh instance: what "the next start" does.
fn next_start() {
    let out = run_json("paper/proposed.ron", &["--duration", "0.05"]);
    assert_eq!(out["result"]["scheduler"]["cycles"], 500);
}

#[test]
fn a_signal_during_start_up_exits_130_and_leaves_nothing() {
    let _one = serial();
    let dir = scratch("sigstart");
    let cfg = config("paper/proposed.ron");
    for sig in [libc::SIGINT, libc::SIGTERM] {
        for delay_ms in [10, 50, 100] {
            for record in [false, true] {
                let inst = instance("sigstart");
                let rec = dir.join(format!("{inst}.mcap"));
                // 5 s of wall-clock time: still running at every delay. (A lockstep run
                // is no fit: 5 s of simulated time is over in tens of milliseconds.)
                let mut args = vec!["run", cfg.to_str().unwrap()];
                args.extend_from_slice(&realtime_1khz(&["--duration", "5", "--instance", &inst]));
                if record {
                    args.extend_from_slice(&["--record", rec.to_str().unwrap()]);
                }
                let shm_before = shm_now();
                let copies_before = leftovers::plugin_copies();
                let child = Reaped::spawn(backdrive(&args));
                let launcher = child.0.as_ref().unwrap().id();
                std::thread::sleep(Duration::from_millis(delay_ms));
                child.signal(sig);
                let out = child.wait(TIMEOUT);
                let case = format!("signal {sig} after {delay_ms} ms, record {record}");
                assert_eq!(out.status.code(), Some(130), "{case}: {}", out.stderr);
                assert!(!out.stderr.contains("failed"), "{case}: {}", out.stderr);
                let new_shm: BTreeSet<PathBuf> =
                    shm_now().difference(&shm_before).cloned().collect();
                let left = remaining(&inst, launcher, &new_shm);
                assert!(left.is_empty(), "{case}: left {left:?}");
                assert_eq!(leftovers::plugin_copies(), copies_before, "{case}");
            }
        }
    }
}

/// Waits until none of `pids` is running.
fn wait_gone(pids: &[u32]) {
    let t = Instant::now();
    while pids.iter().any(|p| leftovers::alive(*p)) {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "processes {pids:?} never ended"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts a recorded real-time run, SIGKILLs the process `victim` picks from (launcher,
/// its children), ends the run, starts another, and returns what of the killed run is left.
fn kill_and_restart(victim: &str) -> Vec<PathBuf> {
    let dir = scratch("sigkill");
    let rec = dir.join("run.mcap");
    let args = realtime_1khz(&["--duration", "600", "--record", rec.to_str().unwrap()]);
    let mut bench = Bench::start("paper/proposed.ron", &args);
    let launcher = bench.launcher_pid();
    let children = leftovers::children_of(launcher);
    assert!(
        children.len() >= 3,
        "scheduler, driver, recorder: {children:?}"
    );
    let mut shm: BTreeSet<PathBuf> = shm_files_of(launcher);
    for c in &children {
        shm.extend(shm_files_of(*c));
    }
    assert!(!shm.is_empty(), "the run maps no shared memory?");
    let target = match victim {
        "launcher" => launcher,
        name => *children
            .iter()
            .find(|c| leftovers::comm(**c).starts_with(name))
            .unwrap_or_else(|| panic!("no {name} among {children:?}")),
    };
    // SAFETY: kill(2) on a process this test started (directly or through the launcher).
    unsafe { libc::kill(target as i32, libc::SIGKILL) };
    wait_gone(&[target]);
    if victim == "launcher" {
        // Its run folder cannot have been removed by itself.
        assert!(!leftovers::tmp_dirs_of(launcher).is_empty());
    }
    // End what is left of the run (a launcher reaps its children; orphans get SIGTERM).
    let child = bench.child.take().unwrap();
    child.signal(libc::SIGTERM);
    let _ = child.wait(TIMEOUT);
    wait_gone(&children);
    // The test's own control client keeps the control service open: close it too.
    let instance = bench.instance.clone();
    drop(bench);
    next_start();
    remaining(&instance, launcher, &shm)
}

#[test]
fn a_sigkilled_launcher_or_scheduler_leaves_nothing_after_the_next_start() {
    let _one = serial();
    for victim in ["launcher", "backdrive-sched"] {
        let left = kill_and_restart(victim);
        assert!(left.is_empty(), "SIGKILL of the {victim}: left {left:?}");
    }
}
