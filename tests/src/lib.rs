//! Helpers for the end-to-end tests: locate the built binaries, give every test its own
//! instance name, run commands with a timeout and always reap them.

pub mod leftovers;
pub mod venv;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// `target/<profile>` holding the workspace's binaries and plug-ins (the test binary lives in
/// its `deps/` folder).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    assert!(
        dir.join("backdrive").is_file(),
        "{} has no backdrive binary: run `cargo build --release --workspace` before the tests",
        dir.display()
    );
    dir.to_path_buf()
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A config of the repository.
pub fn config(rel: &str) -> PathBuf {
    repo().join("configs").join(rel)
}

/// An instance name no other test (or parallel test run) uses.
pub fn instance(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A fresh scratch directory for one test, removed when dropped (also when the test panics).
pub fn scratch(tag: &str) -> Scratch {
    use std::os::unix::fs::PermissionsExt;
    // Unpredictable and owner-only (tempfile with mode 0700: its default follows the umask).
    let dir = tempfile::Builder::new()
        .prefix(&format!("backdrive-test-{}-", instance(tag)))
        .permissions(std::fs::Permissions::from_mode(0o700))
        .tempdir()
        .expect("scratch directory");
    Scratch(dir)
}

/// A test's scratch directory; derefs to its path.
pub struct Scratch(tempfile::TempDir);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        self.0.path()
    }
}

/// `backdrive export <file> --csv <csv>`, finished.
pub fn export(file: &Path, csv: &Path) -> Output {
    Reaped::spawn(backdrive(&[
        "export",
        file.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]))
    .wait(TIMEOUT)
}

/// Output of a finished command.
#[derive(Debug)]
pub struct Output {
    /// Exit status.
    pub status: ExitStatus,
    /// Captured stdout.
    pub stdout: String,
    /// Captured stderr.
    pub stderr: String,
}

/// A child that is killed and reaped when dropped, so a failing test leaves nothing behind.
pub struct Reaped(pub Option<Child>);

impl Reaped {
    /// Spawns `cmd` with piped output.
    pub fn spawn(mut cmd: Command) -> Self {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        Reaped(Some(cmd.spawn().expect("spawn")))
    }

    /// Sends `sig` to the child.
    pub fn signal(&self, sig: i32) {
        if let Some(c) = &self.0 {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(c.id() as i32, sig) };
        }
    }

    /// Waits up to `timeout` and returns its output (kills it on timeout and panics).
    pub fn wait(mut self, timeout: Duration) -> Output {
        let mut child = self.0.take().unwrap();
        let mut out = child.stdout.take().unwrap();
        let mut err = child.stderr.take().unwrap();
        let t_out = std::thread::spawn(move || {
            let mut s = String::new();
            std::io::Read::read_to_string(&mut out, &mut s).ok();
            s
        });
        let t_err = std::thread::spawn(move || {
            let mut s = String::new();
            std::io::Read::read_to_string(&mut err, &mut s).ok();
            s
        });
        let start = Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break st;
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                let _ = child.wait();
                panic!("command timed out after {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        Output {
            status,
            stdout: t_out.join().unwrap(),
            stderr: t_err.join().unwrap(),
        }
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            // SIGTERM first so a launcher stops and reaps its own children, then SIGKILL.
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(10) {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Generous: these machines are shared and loaded.
pub const TIMEOUT: Duration = Duration::from_secs(300);

/// A `backdrive` command with a unique instance.
pub fn backdrive(args: &[&str]) -> Command {
    let mut c = Command::new(bin_dir().join("backdrive"));
    c.args(args);
    c
}

/// Runs `backdrive run <config> --json --instance <unique> <extra>` and returns its JSON.
pub fn run_json(config_rel: &str, extra: &[&str]) -> serde_json::Value {
    let cfg = config(config_rel);
    let inst = instance("run");
    let mut args = vec!["run", cfg.to_str().unwrap(), "--json", "--instance", &inst];
    args.extend_from_slice(extra);
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(
        out.status.success(),
        "backdrive run {config_rel} {extra:?} failed: {}\n{}",
        out.status,
        out.stderr
    );
    serde_json::from_str(out.stdout.trim())
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", out.stdout))
}

/// Reads a column of a trace CSV by name.
pub fn column(csv: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

/// `--set` value of a 3 Hz sine load that keeps the bench moving for the whole run (the
/// paper's step load ends at 0.25 s and the bench comes to rest), so a swap shows in the
/// commands whenever it lands.
pub const SINE_LOAD: &str = "disturbance.sine=(amplitude: 0.01, frequency_hz: 3.0, phase_rad: 0.0)";

/// The `backdrive run` options of a real-time run at 1 kHz.
pub const REALTIME_1KHZ: [&str; 4] = ["--mode", "realtime", "--set", "rate_hz=1000"];

/// `REALTIME_1KHZ` followed by `extra`.
pub fn realtime_1khz<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = REALTIME_1KHZ.to_vec();
    v.extend_from_slice(extra);
    v
}

/// The trace lines (header first) of `backdrive run <config_rel> --duration <duration>
/// --trace <trace>` on a fresh instance, which must succeed.
pub fn traced_run(config_rel: &str, duration: &str, trace: &Path) -> Vec<String> {
    let cfg = config(config_rel);
    let inst = instance("traced");
    let (cfg, trace_arg) = (cfg.to_str().unwrap(), trace.to_str().unwrap());
    let args = ["run", cfg, "--instance", &inst, "--duration", duration];
    let mut cmd = backdrive(&args);
    cmd.args(["--trace", trace_arg]);
    let out = Reaped::spawn(cmd).wait(TIMEOUT);
    assert!(out.status.success(), "{config_rel}: {}", out.stderr);
    let text = std::fs::read_to_string(trace).unwrap();
    text.lines().map(str::to_string).collect()
}

/// A control client of `instance` once its scheduler answers `status`; panics after `limit`.
pub fn serving_client(instance: &str, limit: Duration) -> backdrive_core::control::ControlClient {
    use backdrive_core::control::{ControlClient, Request};
    let t = Instant::now();
    loop {
        if let Ok(c) = ControlClient::connect(instance)
            && c.call(&Request::Status, Duration::from_secs(5)).is_ok()
        {
            return c;
        }
        assert!(t.elapsed() < limit, "bench {instance} never came up");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until the scheduler of `instance` reports cycle `cycles` or later (polling its
/// status every 5 ms), at most `limit`; panics with the last status otherwise, or at once
/// on an answer that is not a status. A request left unanswered (a scheduler the host
/// stalled for seconds: seen with two CPU hogs) is asked again on a new connection. The
/// client is closed on return.
pub fn wait_for_cycle(instance: &str, cycles: u64, limit: Duration) {
    use backdrive_core::control::{Answer, Request};
    let t = Instant::now();
    let mut client = serving_client(instance, limit);
    let mut last = None;
    while t.elapsed() < limit {
        match client.call(&Request::Status, Duration::from_secs(5)) {
            Ok(Answer::Status(s)) if s.cycle >= cycles => return,
            Ok(Answer::Status(s)) => last = Some(Ok(s.cycle)),
            Ok(other) => panic!("status of {instance} was answered {other:?}"),
            Err(e) => {
                last = Some(Err(e));
                client = serving_client(instance, limit.saturating_sub(t.elapsed()));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("{instance} never reached cycle {cycles} within {limit:?} (last seen: {last:?})");
}

/// A `backdrive run` in the background, controllable through its instance.
pub struct Bench {
    /// The run's process.
    pub child: Option<Reaped>,
    /// Its instance.
    pub instance: String,
    /// Control client connected to it.
    pub client: backdrive_core::control::ControlClient,
}

impl Bench {
    /// Starts `backdrive run <config> --json --instance <unique> <extra>` and waits until its
    /// control service answers.
    pub fn start(config_rel: &str, extra: &[&str]) -> Self {
        let instance = instance("bench");
        let cfg = config(config_rel);
        let mut args = vec![
            "run",
            cfg.to_str().unwrap(),
            "--json",
            "--instance",
            &instance,
        ];
        args.extend_from_slice(extra);
        let child = Reaped::spawn(backdrive(&args));
        let client = serving_client(&instance, Duration::from_secs(120));
        Bench {
            child: Some(child),
            instance,
            client,
        }
    }

    /// The pid of the launcher (`backdrive run`).
    pub fn launcher_pid(&self) -> u32 {
        self.child.as_ref().unwrap().0.as_ref().unwrap().id()
    }

    /// One request; panics if there is no answer.
    pub fn ask(&self, req: backdrive_core::control::Request) -> backdrive_core::control::Answer {
        self.client
            .call(&req, Duration::from_secs(60))
            .expect("answer")
    }

    /// One request, the answer in its wire JSON form.
    pub fn call(&self, req: backdrive_core::control::Request) -> serde_json::Value {
        serde_json::from_str(&self.ask(req).to_json()).expect("answer JSON")
    }

    /// A switch or set that must take effect; panics with the refusal otherwise.
    pub fn change(
        &self,
        req: backdrive_core::control::Request,
    ) -> backdrive_core::control::ChangeDone {
        match self.ask(req.clone()) {
            backdrive_core::control::Answer::Done(d) => d,
            other => panic!("{req:?} was answered {other:?}"),
        }
    }

    /// A request that must be refused; returns the reason.
    pub fn refusal(&self, req: backdrive_core::control::Request) -> String {
        match self.ask(req.clone()) {
            backdrive_core::control::Answer::Refused(r) => r.error,
            other => panic!("{req:?} should be refused, was answered {other:?}"),
        }
    }

    /// The scheduler's status.
    pub fn status(&self) -> backdrive_core::control::Status {
        match self.ask(backdrive_core::control::Request::Status) {
            backdrive_core::control::Answer::Status(s) => *s,
            other => panic!("status was answered {other:?}"),
        }
    }

    /// Stops the run with SIGTERM and returns its JSON summary.
    pub fn stop(mut self) -> serde_json::Value {
        let child = self.child.take().unwrap();
        child.signal(libc::SIGTERM);
        let out = child.wait(TIMEOUT);
        assert_eq!(out.status.code(), Some(130), "{}", out.stderr);
        serde_json::from_str(out.stdout.trim()).unwrap_or_else(|e| panic!("{e}: {}", out.stdout))
    }
}

/// Switch request.
pub fn switch(plugin: &str, params: serde_json::Value) -> backdrive_core::control::Request {
    backdrive_core::control::Request::Switch {
        plugin: plugin.to_string(),
        params,
    }
}

/// Set request.
pub fn set(params: serde_json::Value) -> backdrive_core::control::Request {
    backdrive_core::control::Request::Set { params }
}

/// The pid of a child of `parent` whose command line has an argument containing `name`, if
/// one is running (read from /proc: no `pgrep`).
pub fn child_process(parent: u32, name: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // The parent pid is the second field after the parenthesised command name.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if ppid != Some(parent) {
            continue;
        }
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if cmd
            .split(|b| *b == 0)
            .any(|a| String::from_utf8_lossy(a).contains(name))
        {
            return Some(pid);
        }
    }
    None
}
