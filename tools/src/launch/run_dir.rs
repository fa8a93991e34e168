//! The launcher's private run folder (resolved config, the children's summaries).
//!
//! Created with `tempfile`: an unpredictable name, mode 0700, removed when the launch ends.
//! A launcher killed by SIGKILL cannot remove it, so the folder carries a recognisable prefix
//! and an `owner` file with the launcher's pid and process start time; every start removes
//! the folders whose owner is gone (a reused pid has another start time). Without a readable
//! `/proc/<pid>/stat` a launch refuses to start rather than leave a folder others would take
//! for a dead launcher's.

use anyhow::Context;
use std::path::{Path, PathBuf};

/// Prefix of every run folder in the temp directory.
pub const PREFIX: &str = "backdrive-run-";
const OWNER: &str = "owner";

/// A run folder, removed when dropped.
pub(super) struct RunDir(tempfile::TempDir);

impl RunDir {
    /// Removes run folders of dead launchers, then creates this launch's folder.
    pub(super) fn create() -> anyhow::Result<Self> {
        use std::os::unix::fs::PermissionsExt;
        remove_stale(&std::env::temp_dir());
        let dir = tempfile::Builder::new()
            .prefix(PREFIX)
            .permissions(std::fs::Permissions::from_mode(0o700))
            .tempdir()
            .context("cannot create the run folder in the temp directory")?;
        write_owner(dir.path())?;
        Ok(Self(dir))
    }

    /// The folder.
    pub(super) fn path(&self) -> &Path {
        self.0.path()
    }
}

/// Writes the owner file whole or not at all: another launcher's [`remove_stale`] may read it
/// at any moment, and a half-written (empty) stamp would look like a dead owner.
fn write_owner(dir: &Path) -> anyhow::Result<()> {
    use std::io::Write;
    let owner = dir.join(OWNER);
    let stamp = owner_stamp(std::process::id())
        .with_context(|| format!("cannot read /proc/{}/stat", std::process::id()))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot create a file in {}", dir.display()))?;
    tmp.write_all(stamp.as_bytes())
        .with_context(|| format!("cannot write {}", tmp.path().display()))?;
    tmp.persist(&owner)
        .with_context(|| format!("cannot write {}", owner.display()))?;
    Ok(())
}

/// "`<pid> <start time in clock ticks since boot>`" of process `pid`, if it exists.
fn owner_stamp(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Field 22 (starttime); the command name (field 2) may hold spaces, so count after ')'.
    let start = stat.rsplit_once(')')?.1.split_whitespace().nth(19)?;
    Some(format!("{pid} {start}"))
}

/// Whether the launcher that wrote `stamp` is still running; `None` if `stamp` is not one.
fn owner_alive(stamp: &str) -> Option<bool> {
    let mut words = stamp.split_whitespace();
    let pid = words.next()?.parse().ok()?;
    words.next()?;
    Some(owner_stamp(pid).is_some_and(|now| now == stamp.trim()))
}

/// Removes the run folders in `tmp` whose launcher is gone. Only folders of this user with
/// the prefix are touched; one without a readable stamp (just being created, or written by an
/// older launcher non-atomically) is left alone unless it is older than a minute.
pub(super) fn remove_stale(tmp: &Path) -> Vec<PathBuf> {
    use std::os::unix::fs::MetadataExt;
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(tmp) else {
        return removed;
    };
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    for e in entries.flatten() {
        // The name first: a shared temp folder holds hundreds of entries, and a stat of each
        // took 1–2 ms of every launch.
        if !e.file_name().to_string_lossy().starts_with(PREFIX) {
            continue;
        }
        let path = e.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if !meta.is_dir() || meta.uid() != me {
            continue;
        }
        let alive = std::fs::read_to_string(path.join(OWNER))
            .ok()
            .and_then(|stamp| owner_alive(&stamp));
        let stale = alive.map_or_else(
            || {
                meta.modified()
                    .ok()
                    .and_then(|m| m.elapsed().ok())
                    .is_some_and(|age| age.as_secs() > 60)
            },
            |alive| !alive,
        );
        if stale && std::fs::remove_dir_all(&path).is_ok() {
            removed.push(path);
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_of_dead_owners_go_and_live_ones_stay() {
        let tmp = tempfile::tempdir().unwrap();
        let live = tmp.path().join(format!("{PREFIX}live"));
        let dead = tmp.path().join(format!("{PREFIX}dead"));
        let other = tmp.path().join("unrelated");
        for d in [&live, &dead, &other] {
            std::fs::create_dir(d).unwrap();
        }
        let me = owner_stamp(std::process::id()).unwrap();
        std::fs::write(live.join(OWNER), &me).unwrap();
        // Our own pid with another start time: a reused pid, i.e. a dead owner.
        std::fs::write(dead.join(OWNER), format!("{} 1", std::process::id())).unwrap();
        std::fs::write(other.join(OWNER), "1 1").unwrap();
        let removed = remove_stale(tmp.path());
        assert_eq!(removed, vec![dead.clone()]);
        assert!(live.is_dir() && other.is_dir() && !dead.exists());
    }

    /// Another launcher may read the owner file before it holds a stamp (CI saw a run folder
    /// vanish under its launcher that way): a fresh folder without a whole stamp stays.
    #[test]
    fn fresh_folders_without_a_whole_stamp_stay() {
        let tmp = tempfile::tempdir().unwrap();
        let empty = tmp.path().join(format!("{PREFIX}empty"));
        let partial = tmp.path().join(format!("{PREFIX}partial"));
        let none = tmp.path().join(format!("{PREFIX}none"));
        for d in [&empty, &partial, &none] {
            std::fs::create_dir(d).unwrap();
        }
        std::fs::write(empty.join(OWNER), "").unwrap();
        std::fs::write(partial.join(OWNER), std::process::id().to_string()).unwrap();
        assert!(remove_stale(tmp.path()).is_empty());
        assert!(empty.is_dir() && partial.is_dir() && none.is_dir());
    }

    #[test]
    fn run_dir_is_owner_only_and_removed_on_drop() {
        use std::os::unix::fs::PermissionsExt;
        let d = RunDir::create().unwrap();
        let p = d.path().to_path_buf();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        assert_eq!(
            owner_alive(&std::fs::read_to_string(p.join(OWNER)).unwrap()),
            Some(true)
        );
        // Only the owner file beside the folder's own: the stamp's temp file was renamed.
        assert_eq!(std::fs::read_dir(&p).unwrap().count(), 1);
        drop(d);
        assert!(!p.exists());
    }
}
