//! The Python virtual environment holding the ROS 2 ecosystem's MCAP readers
//! (`tests/python/requirements.txt`: `mcap`, `mcap-ros2-support`, `rosbags`), created under
//! `target/py-venv` on first use so that a plain `cargo test` works on a fresh machine.
//!
//! Parallel tests (and parallel test binaries) take a file lock around the check and the
//! install; the venv is reused while its recorded hash of the requirements file matches.
//! Any failing step panics naming the step and showing its output — never a silent skip.
//! `BACKDRIVE_PYTHON` names the interpreter that creates it (default `python3`).

use sha2::Digest;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The requirements file.
pub fn requirements() -> PathBuf {
    crate::repo().join("tests/python/requirements.txt")
}

/// The venv's Python, with the pinned readers installed.
pub fn python() -> PathBuf {
    let target = crate::bin_dir()
        .parent()
        .expect("target/ above target/<profile>")
        .to_path_buf();
    let venv = target.join("py-venv");
    let lock = std::fs::File::create(target.join("py-venv.lock")).expect("create the venv lock");
    // SAFETY: flock(2) on a descriptor this function owns; released when `lock` is dropped.
    let rc = unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&lock), libc::LOCK_EX) };
    assert_eq!(rc, 0, "cannot lock {}/py-venv.lock", target.display());
    let reqs = std::fs::read(requirements()).expect("read tests/python/requirements.txt");
    let hash: String = sha2::Sha256::digest(&reqs)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let stamp = venv.join("requirements.sha256");
    let py = venv.join("bin/python");
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(hash.as_str()) && py.is_file() {
        return py;
    }
    if venv.exists() {
        std::fs::remove_dir_all(&venv).expect("remove the outdated venv");
    }
    let base = std::env::var("BACKDRIVE_PYTHON").unwrap_or_else(|_| "python3".into());
    step(
        "creating the Python venv for the interop tests",
        Command::new(&base).arg("-m").arg("venv").arg(&venv),
        &format!("needs Python 3 with venv (`{base}`; Debian: apt-get install python3-venv)"),
    );
    step(
        "installing tests/python/requirements.txt into the venv",
        Command::new(&py)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "-q",
                "-r",
            ])
            .arg(requirements()),
        "needs PyPI to be reachable",
    );
    std::fs::write(&stamp, hash).expect("write the venv's requirements stamp");
    py
}

/// Runs one set-up step, panicking with its name, its output and `hint` if it fails.
fn step(what: &str, cmd: &mut Command, hint: &str) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start {:?} ({e}); {hint}", cmd.get_program()));
    assert!(
        out.status.success(),
        "{what} failed ({}); {hint}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `script` (under `tests/python/`) with `args` in the venv; returns its output.
pub fn run_script(script: &str, args: &[&Path]) -> crate::Output {
    let mut cmd = Command::new(python());
    cmd.arg(crate::repo().join("tests/python").join(script))
        .args(args);
    crate::Reaped::spawn(cmd).wait(crate::TIMEOUT)
}
