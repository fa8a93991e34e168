//! The CPU hog of the `realtime` figure: one busy child process per core (`backdrive
//! bench-hog`), killed when the [`Hogs`] guard is dropped — on success, on error and on
//! Ctrl-C (the bench returns through the guard) — and, should the bench itself be killed,
//! by the kernel (`PR_SET_PDEATHSIG` with SIGKILL).

use crate::launch::exe_dir;
use anyhow::Context;
use std::process::{Child, Command, Stdio};

/// The running hogs; dropping this kills and reaps every one.
pub struct Hogs(Vec<Child>);

impl Hogs {
    /// Starts one hog per online CPU.
    pub fn start() -> anyhow::Result<Self> {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        let mut hogs = Hogs(Vec::with_capacity(n));
        for _ in 0..n {
            let mut c = Command::new(exe_dir()?.join("backdrive"));
            c.arg("bench-hog")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null());
            // SAFETY: prctl is async-signal-safe and touches only the child being set up.
            unsafe {
                std::os::unix::process::CommandExt::pre_exec(&mut c, || {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                    Ok(())
                });
            }
            hogs.0
                .push(c.spawn().context("cannot start `backdrive bench-hog`")?);
        }
        Ok(hogs)
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The hog process itself: spins until killed (or until its parent is gone).
pub fn hog() -> ! {
    let parent = std::os::unix::process::parent_id();
    let mut x = 0u64;
    loop {
        for _ in 0..1_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        if std::os::unix::process::parent_id() != parent {
            std::process::exit(0);
        }
    }
}
