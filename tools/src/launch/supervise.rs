//! Supervision of a running bench: deaths and stalls of the scheduler, the driver and the
//! recorder are detected, reported as incidents with the process's name, the signal by name
//! (or the exit status) and the last cycle each side saw, and handled by the restart policy
//! (`watchdog:` in the experiment): a dead or stalled driver is restarted for the rest of the
//! run, and a dead or stalled scheduler is replaced by one that joins the running driver,
//! each up to `restart_limit` times; anything else ends the run.
//!
//! Nothing here waits without a bound: a stopped child (SIGSTOP) is found from `/proc` within
//! `watchdog.stall_s` and ended with SIGTERM + SIGCONT (so it still writes its summary), and
//! SIGKILL only after a grace period; a stalled scheduler that will be replaced is SIGKILLed at
//! once (continued, it would publish commands from a state seconds old next to its
//! replacement). A signal the launcher sent itself is never blamed.

use super::monitor::{ActiveAt, Monitor};
use super::process::Proc;
use backdrive_core::config::Experiment;
use backdrive_core::incident::{Incident, IncidentKind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The launcher's name in incidents.
const LAUNCHER: &str = "backdrive-run";
/// Polling period of the short waits for a child asked to end (how late its exit is seen).
pub(super) const POLL: Duration = Duration::from_millis(1);
/// Supervision's round: the stall check's `/proc` reads and the recorder's progress. A
/// child's exit (pidfd) and a signal to the launcher (EINTR) end a round at once, so this is
/// not how late the end of a run is seen. At 1 ms its wake-ups took a spinning lockstep loop's
/// CPU 1 000 times a second (`perf sched timehist` of the paper's scenario: 7–14 wake-ups,
/// 0.2–0.3 ms of a 7–15 ms loop).
const ROUND: Duration = Duration::from_millis(5);
/// Grace a child gets to shut down cleanly once the launcher asks it to.
const GRACE: Duration = Duration::from_secs(3);
/// After SIGINT/SIGTERM to the launcher, children are killed after this long at most.
const INTERRUPT_CAP: Duration = Duration::from_secs(10);

/// What a replacement process must do.
#[derive(Debug, Clone)]
pub(super) enum Restart {
    /// A driver for the last `duration_s` of the run.
    Driver {
        /// Seconds left.
        duration_s: f64,
    },
    /// A scheduler joining the running driver (whose cycle 0 is run cycle `offset`), with the
    /// controller active at the last status answer, if one came.
    Scheduler {
        /// Run cycle of the running driver's cycle 0.
        offset: u64,
        /// The active controller, and as of which cycle.
        active: Option<ActiveAt>,
    },
}

/// Starts a replacement: `(attempt, what)` → the process and its summary file.
pub(super) type Respawn<'a> = dyn FnMut(u32, Restart) -> anyhow::Result<(Proc, PathBuf)> + 'a;

/// One scheduler process of the run.
#[derive(Debug, Clone)]
pub(super) struct SchedulerRun {
    /// Its summary file (absent when it was killed).
    pub(super) summary: PathBuf,
    /// Cycles it did as last seen on `progress` (its summary, when written, is exact).
    pub(super) cycles_seen: u64,
    /// Last run cycle seen from it.
    pub(super) last_cycle: Option<u64>,
    /// How it ended, if it failed (`killed by SIGKILL`, ...).
    pub(super) ended: Option<String>,
}

/// How supervision ended.
pub(super) struct Supervised {
    /// The child (0 scheduler, 1 driver) whose failure ended the run, and why.
    pub(super) failure: Option<(usize, String)>,
    /// A signal stopped the run.
    pub(super) interrupted: bool,
    /// The launcher's incidents, in order.
    pub(super) incidents: Vec<Incident>,
    /// Summary files of every driver that ran (the first, then each restart), each with the
    /// scheduler cycle its cycle 0 corresponds to.
    pub(super) driver_summaries: Vec<(PathBuf, u64)>,
    /// Every scheduler process that ran (the first, then each restart).
    pub(super) schedulers: Vec<SchedulerRun>,
    /// Why the recorder ended early, if it did.
    pub(super) recorder_problem: Option<String>,
}

/// A running bench under supervision.
pub(super) struct Bench<'a> {
    pub(super) exp: &'a Experiment,
    pub(super) procs: [Proc; 2],
    pub(super) recorder: Option<&'a mut Proc>,
    pub(super) monitor: &'a Monitor,
    pub(super) respawn: Option<&'a mut Respawn<'a>>,
    stalled: [Option<Instant>; 3],
    out: Supervised,
}

/// The signal's name (`SIGKILL`), or its number for an unusual one.
pub(super) fn signal_name(sig: i32) -> String {
    let name = match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGTRAP => "SIGTRAP",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGUSR2 => "SIGUSR2",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGALRM => "SIGALRM",
        libc::SIGTERM => "SIGTERM",
        libc::SIGXCPU => "SIGXCPU",
        libc::SIGSYS => "SIGSYS",
        _ => return format!("signal {sig}"),
    };
    name.to_string()
}

/// How a child ended, in words: `killed by SIGKILL`, `exit status 1`, or what the launcher did.
pub(super) fn describe_end(p: &Proc) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    if let Some(by) = p.ended_by_launcher {
        return format!("ended by the launcher ({by})");
    }
    match p.status {
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exit status {c}"),
            (None, Some(sig)) => format!(
                "killed by {}{}",
                signal_name(sig),
                if s.core_dumped() {
                    " (core dumped)"
                } else {
                    ""
                }
            ),
            _ => s.to_string(),
        },
        None => "still running".to_string(),
    }
}

impl<'a> Bench<'a> {
    pub(super) fn new(
        exp: &'a Experiment,
        procs: [Proc; 2],
        recorder: Option<&'a mut Proc>,
        monitor: &'a Monitor,
        respawn: Option<&'a mut Respawn<'a>>,
        (first_driver, first_scheduler): (PathBuf, PathBuf),
    ) -> Self {
        Self {
            exp,
            procs,
            recorder,
            monitor,
            respawn,
            stalled: [None; 3],
            out: Supervised {
                failure: None,
                interrupted: false,
                incidents: Vec::new(),
                driver_summaries: vec![(first_driver, 0)],
                schedulers: vec![SchedulerRun {
                    summary: first_scheduler,
                    cycles_seen: 0,
                    last_cycle: None,
                    ended: None,
                }],
                recorder_problem: None,
            },
        }
    }

    /// "scheduler at cycle 12, driver at cycle 13": the last cycle each side was seen at.
    fn last_cycles(&self) -> String {
        self.monitor.await_ready();
        let c = |v: Option<u64>| v.map_or("none".to_string(), |c| c.to_string());
        format!(
            "last cycles seen: scheduler {}, driver {}",
            c(self.monitor.scheduler_cycle()),
            c(self.monitor.driver_cycle())
        )
    }

    fn cycle(&self) -> u64 {
        self.monitor.scheduler_cycle().unwrap_or(0)
    }

    fn incident(&mut self, kind: IncidentKind, detail: String) {
        let i = Incident::new(self.cycle(), kind, LAUNCHER, detail);
        // Reported as it happens: the run may go on for a long time after it.
        eprintln!("backdrive: cycle {}: {}", i.cycle, i.detail);
        self.out.incidents.push(i);
    }

    /// Supervises until both children exited, one failed for good, or a signal ended the run.
    pub(super) fn run(mut self, stop: &AtomicBool) -> ([Proc; 2], Supervised) {
        let mut interrupted_at: Option<Instant> = None;
        loop {
            if stop.load(Ordering::Relaxed) && interrupted_at.is_none() {
                interrupted_at = Some(Instant::now());
                self.out.interrupted = true;
                for p in self.procs.iter() {
                    p.signal(libc::SIGTERM);
                    p.signal(libc::SIGCONT);
                }
            }
            if interrupted_at.is_some_and(|t| t.elapsed() > INTERRUPT_CAP) {
                for p in self.procs.iter_mut() {
                    p.stop(GRACE);
                }
            }
            self.watch_recorder();
            if self.step() {
                break;
            }
            super::process::wait_for_exit(&self.procs, ROUND);
        }
        (self.procs, self.out)
    }

    /// One round of checks; true when supervision is over.
    fn step(&mut self) -> bool {
        for i in 0..2 {
            let stalled = self.check_stall(i);
            let st = self.procs[i].poll();
            let died =
                st.is_some_and(|s| !s.success()) && self.procs[i].ended_by_launcher.is_none();
            let text = match stalled {
                Some(t) => t,
                None if died => {
                    let name = self.procs[i].name;
                    let why = format!("{name} died ({})", describe_end(&self.procs[i]));
                    let text = format!("{why}; {}", self.last_cycles());
                    self.incident(IncidentKind::ProcessDied, text.clone());
                    text
                }
                None => continue,
            };
            let restarted = match i {
                0 => self.try_restart_scheduler(),
                _ => self.try_restart(),
            };
            if restarted {
                continue;
            }
            self.out.failure = Some((i, text));
            return true;
        }
        self.procs.iter_mut().all(|p| p.poll().is_some())
    }

    /// Detects a stopped child; a stall of `stall_s` ends it (SIGTERM + SIGCONT) and returns
    /// the incident's text.
    fn check_stall(&mut self, i: usize) -> Option<String> {
        let stopped = self.procs[i].is_stopped();
        match (stopped, self.stalled[i]) {
            (false, _) => {
                self.stalled[i] = None;
                None
            }
            (true, None) => {
                self.stalled[i] = Some(Instant::now());
                None
            }
            (true, Some(t)) if t.elapsed().as_secs_f64() >= self.exp.watchdog.stall_s => {
                let name = self.procs[i].name;
                let detail = format!(
                    "{name} stopped responding (process stopped, e.g. SIGSTOP, for {:.1} s); {}; the launcher ends it",
                    t.elapsed().as_secs_f64(),
                    self.last_cycles()
                );
                self.incident(IncidentKind::ProcessStalled, detail.clone());
                if i == 0 && self.may_restart_scheduler() {
                    let p = &mut self.procs[0];
                    let _ = p.child.kill();
                    p.status = p.child.wait().ok();
                } else {
                    self.procs[i].stop(GRACE);
                }
                self.procs[i].ended_by_launcher = Some("stalled");
                self.stalled[i] = None;
                Some(detail)
            }
            (true, Some(_)) => None,
        }
    }

    /// Restarts the driver for the rest of the run if the policy allows; true if it did.
    fn try_restart(&mut self) -> bool {
        let w = &self.exp.watchdog;
        let attempt = self.out.driver_summaries.len() as u32;
        let scheduler_running = self.procs[0].poll().is_none();
        if !w.restart_driver
            || attempt > w.restart_limit
            || !scheduler_running
            || self.out.interrupted
        {
            return false;
        }
        let Some(respawn) = self.respawn.as_mut() else {
            return false;
        };
        let n = self.exp.cycles();
        // The new driver runs exactly the cycles left, so both sides end together.
        let done = self.monitor.settled_scheduler_cycle().map_or(0, |c| c + 1);
        let remaining = n.saturating_sub(done).max(1);
        let what = Restart::Driver {
            duration_s: remaining as f64 / self.exp.rate_hz,
        };
        match respawn(attempt, what) {
            Ok((p, summary)) => {
                self.procs[1] = p;
                self.out.driver_summaries.push((summary, done));
                let detail = format!(
                    "{} restarted ({attempt} of {} allowed) for the remaining {remaining} cycles",
                    self.procs[1].name, w.restart_limit
                );
                self.incident(IncidentKind::ProcessRestarted, detail);
                true
            }
            Err(e) => {
                self.incident(
                    IncidentKind::ProcessDied,
                    format!("cannot restart the driver: {e:#}"),
                );
                false
            }
        }
    }

    /// Whether the policy lets a failed scheduler be replaced now: allowed, under the limit,
    /// the driver still running and no signal ending the run.
    fn may_restart_scheduler(&mut self) -> bool {
        let w = &self.exp.watchdog;
        let attempt = self.out.schedulers.len() as u32;
        w.restart_scheduler
            && attempt <= w.restart_limit
            && self.respawn.is_some()
            && !self.out.interrupted
            && self.procs[1].poll().is_none()
    }

    /// Replaces a failed scheduler by one that joins the running driver if the policy allows;
    /// true if it did. The dead one's count is kept as last seen (a killed process writes no
    /// summary).
    fn try_restart_scheduler(&mut self) -> bool {
        // Its last progress messages may still be in the monitor's queue.
        let last_cycle = self.monitor.settled_scheduler_cycle();
        if let Some(run) = self.out.schedulers.last_mut() {
            run.cycles_seen = self.monitor.scheduler_cycles();
            run.last_cycle = last_cycle;
            run.ended = Some(describe_end(&self.procs[0]));
        }
        if !self.may_restart_scheduler() {
            return false;
        }
        let attempt = self.out.schedulers.len() as u32;
        let offset = self.out.driver_summaries.last().map_or(0, |d| d.1);
        let active = self.monitor.active();
        let what = Restart::Scheduler {
            offset,
            active: active.clone(),
        };
        let Some(respawn) = self.respawn.as_mut() else {
            return false;
        };
        match respawn(attempt, what) {
            Ok((p, summary)) => {
                self.procs[0] = p;
                self.monitor.scheduler_replaced();
                self.out.schedulers.push(SchedulerRun {
                    summary,
                    cycles_seen: 0,
                    last_cycle: None,
                    ended: None,
                });
                let controller = active.map_or_else(
                    || "the configured controller (no status answer yet)".to_string(),
                    |a| format!("{} (active at cycle {})", a.active.plugin, a.cycle),
                );
                let detail = format!(
                    "scheduler restarted ({attempt} of {} allowed), joining the running driver after cycle {}, with {controller}",
                    self.exp.watchdog.restart_limit,
                    last_cycle.map_or("none".to_string(), |c| c.to_string()),
                );
                self.incident(IncidentKind::ProcessRestarted, detail);
                true
            }
            Err(e) => {
                self.incident(
                    IncidentKind::ProcessDied,
                    format!("cannot restart the scheduler: {e:#}"),
                );
                false
            }
        }
    }

    /// A recorder that dies or stalls is reported (`recorder_lost`); a stalled one is asked to
    /// finalise what it has (SIGINT + SIGCONT), and the bench goes on.
    fn watch_recorder(&mut self) {
        let Some(r) = self.recorder.as_deref_mut() else {
            return;
        };
        if self.out.recorder_problem.is_some() {
            return;
        }
        let stopped = r.is_stopped();
        let since = *self.stalled[2].get_or_insert_with(Instant::now);
        if !stopped {
            self.stalled[2] = None;
        }
        let problem = if stopped && since.elapsed().as_secs_f64() >= self.exp.watchdog.stall_s {
            // Not waited for here: it drains until the bench goes quiet, at the end of the run.
            r.ended_by_launcher = Some("SIGINT from the launcher after a stall");
            r.signal(libc::SIGINT);
            r.signal(libc::SIGCONT);
            Some("recorder stopped responding (process stopped, e.g. SIGSTOP); the launcher asked it to finalise the file".to_string())
        } else if r.poll().is_some() && r.ended_by_launcher.is_none() {
            Some(format!("recorder died ({})", describe_end(r)))
        } else {
            None
        };
        if let Some(p) = problem {
            let text = format!("{p}; {}", self.last_cycles());
            self.incident(IncidentKind::RecorderLost, text.clone());
            self.out.recorder_problem = Some(text);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_are_named() {
        assert_eq!(signal_name(libc::SIGKILL), "SIGKILL");
        assert_eq!(signal_name(libc::SIGSEGV), "SIGSEGV");
        assert_eq!(signal_name(libc::SIGBUS), "SIGBUS");
        assert_eq!(signal_name(64), "signal 64");
    }
}
