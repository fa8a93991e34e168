//! One child process of a bench run: started with its stderr captured, polled, signalled,
//! and always reaped.

use anyhow::Context;
use std::io::{BufRead, BufReader};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A supervised child; dropping it stops and reaps the child.
pub(super) struct Proc {
    pub(super) name: &'static str,
    pub(super) child: Child,
    stderr: Arc<Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
    pub(super) status: Option<std::process::ExitStatus>,
    /// Why the launcher itself ended this child, if it did (so its signal is never blamed).
    pub(super) ended_by_launcher: Option<&'static str>,
    /// Readable once the child has exited (`None` where `pidfd_open` is not available).
    pidfd: Option<OwnedFd>,
}

/// Sleeps up to `timeout`, returning early when one of the running `procs` exits: the
/// supervisor then sees a child's exit at once, not up to a poll period later (half a
/// millisecond of every run on average, where the paper's scenario takes ~25 ms).
pub(super) fn wait_for_exit(procs: &[Proc], timeout: Duration) {
    let mut fds: Vec<libc::pollfd> = (procs.iter())
        .filter(|p| p.status.is_none())
        .filter_map(|p| p.pidfd.as_ref())
        .map(|fd| libc::pollfd {
            fd: fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    if fds.is_empty() {
        std::thread::sleep(timeout);
        return;
    }
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as i32;
    // SAFETY: `fds` is a live array of `fds.len()` pollfd structs for the duration of the call.
    unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms) };
}

/// A pidfd of child `pid` (Linux ≥ 5.3), if the kernel gives one.
fn pidfd_of(pid: u32) -> Option<OwnedFd> {
    // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
    if fd < 0 {
        return None;
    }
    // SAFETY: `fd` was just returned by pidfd_open and is owned by nobody else.
    Some(unsafe { OwnedFd::from_raw_fd(fd as i32) })
}

impl Proc {
    pub(super) fn spawn(
        name: &'static str,
        mut cmd: Command,
        forward: bool,
    ) -> anyhow::Result<Self> {
        Self::spawn_with(name, cmd.stdout(Stdio::null()), forward)
    }

    pub(super) fn spawn_with(
        name: &'static str,
        cmd: &mut Command,
        forward: bool,
    ) -> anyhow::Result<Self> {
        backdrive_core::clock::mark(&format!("launcher spawns {name}"));
        cmd.stdin(Stdio::null()).stderr(Stdio::piped());
        // If the launcher dies (even by SIGKILL), its children get SIGTERM and shut down
        // cleanly instead of running on as orphans.
        // SAFETY: prctl is async-signal-safe and touches only the child being set up.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(cmd, || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start {name} ({:?})", cmd.get_program()))?;
        let pipe = child.stderr.take().expect("stderr is piped");
        let stderr = Arc::new(Mutex::new(String::new()));
        let sink = Arc::clone(&stderr);
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                // Every child line is a log event under the child's name: shown with -v (or
                // always when the caller asked to forward them), kept for the report either way.
                if forward {
                    tracing::info!(process = name, "[{name}] {line}");
                } else {
                    tracing::debug!(process = name, "[{name}] {line}");
                }
                let mut s = sink.lock().unwrap_or_else(|e| e.into_inner());
                s.push_str(&line);
                s.push('\n');
            }
        });
        let pidfd = pidfd_of(child.id());
        Ok(Self {
            name,
            child,
            stderr,
            reader: Some(reader),
            status: None,
            ended_by_launcher: None,
            pidfd,
        })
    }

    pub(super) fn poll(&mut self) -> Option<std::process::ExitStatus> {
        if self.status.is_none()
            && let Ok(Some(st)) = self.child.try_wait()
        {
            self.status = Some(st);
        }
        self.status
    }

    pub(super) fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid; harmless if it already exited.
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
    }

    /// Stops the child (SIGTERM, with SIGCONT so a stopped child gets it too; SIGKILL after
    /// `grace`) and reaps it; notes that the launcher ended it.
    pub(super) fn stop(&mut self, grace: Duration) {
        self.stop_with(libc::SIGTERM, grace);
    }

    /// Like [`Proc::stop`] with signal `sig` first (the recorder finalises on SIGINT).
    pub(super) fn stop_with(&mut self, sig: i32, grace: Duration) {
        if self.poll().is_some() {
            return;
        }
        self.ended_by_launcher.get_or_insert(match sig {
            libc::SIGINT => "SIGINT from the launcher",
            _ => "SIGTERM from the launcher",
        });
        self.signal(sig);
        self.signal(libc::SIGCONT);
        let t = Instant::now();
        while self.poll().is_none() && t.elapsed() < grace {
            std::thread::sleep(super::supervise::POLL);
        }
        if self.poll().is_none() {
            self.ended_by_launcher = Some("SIGKILL from the launcher after it ignored SIGTERM");
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// Whether the child is stopped (SIGSTOP, SIGTSTP, or traced), from `/proc/<pid>/stat`.
    pub(super) fn is_stopped(&self) -> bool {
        if self.status.is_some() {
            return false;
        }
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{}/stat", self.child.id())) else {
            return false;
        };
        // The state follows the parenthesised command name, which may itself hold spaces.
        stat.rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|st| st == "T" || st == "t")
    }

    /// The first line the child prints on its (piped) stdout, waiting up to `timeout`
    /// (`None`: none came); stops the child and returns [`super::Interrupted`]`(what)` if
    /// `stop` is raised meanwhile.
    pub(super) fn first_line(
        &mut self,
        timeout: Duration,
        stop: &AtomicBool,
        what: &'static str,
    ) -> anyhow::Result<Option<String>> {
        let out = self.child.stdout.take().expect("stdout is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(out).read_line(&mut line);
            let _ = tx.send(line);
        });
        let deadline = Instant::now() + timeout;
        loop {
            match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(l) => return Ok(Some(l)),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) if Instant::now() < deadline => {}
                Err(_) => return Ok(None),
            }
            if stop.load(Ordering::Relaxed) {
                self.stop(Duration::from_secs(3));
                return Err(super::Interrupted(what).into());
            }
        }
    }

    pub(super) fn message(&mut self) -> String {
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let s = self
            .stderr
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        s.trim().to_string()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Never leave a child behind, even on an early return or a panic in the caller.
        self.stop(Duration::from_secs(2));
    }
}
