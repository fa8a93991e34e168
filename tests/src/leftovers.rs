//! What a run leaves in `/tmp`, `/dev/shm` and iceoryx2's folder, for the clean-up tests.
//!
//! Files are attributed to a run without relying on their (hashed) names: iceoryx2 node
//! folders by the node name in their details, services by the service name in their static
//! config, `/dev/shm` segments by the processes that mapped them, and the launcher's run
//! folder by the owner pid written inside it.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// iceoryx2's folder as backdrive configures it (on tmpfs, see core's transport).
pub fn iceoryx2_root() -> PathBuf {
    backdrive_core::transport::iceoryx2_root()
}

fn entries(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.path()).collect())
        .unwrap_or_default()
}

/// iceoryx2 node folders whose node name contains `backdrive` and `instance`.
pub fn node_dirs(instance: &str) -> Vec<PathBuf> {
    entries(&iceoryx2_root().join("nodes"))
        .into_iter()
        .filter(|d| {
            std::fs::read_to_string(d.join("iox2_node.details")).is_ok_and(|t| {
                t.lines().any(|l| {
                    l.starts_with("name = ")
                        && l.contains("backdrive")
                        && l.ends_with(&format!("-{instance}\""))
                })
            })
        })
        .collect()
}

/// iceoryx2 static service files of `backdrive/<instance>/…`.
pub fn service_files(instance: &str) -> Vec<PathBuf> {
    let wanted = format!("service_name = \"backdrive/{instance}/");
    entries(&iceoryx2_root().join("services"))
        .into_iter()
        .filter(|f| std::fs::read_to_string(f).is_ok_and(|t| t.contains(&wanted)))
        .collect()
}

/// Files under `/dev/shm` (and iceoryx2's folder) that process `pid` maps or holds open.
pub fn shm_files_of(pid: u32) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let root = iceoryx2_root();
    let ours = |p: &Path| p.starts_with("/dev/shm") || p.starts_with(&root);
    if let Ok(maps) = std::fs::read_to_string(format!("/proc/{pid}/maps")) {
        for l in maps.lines() {
            if let Some(p) = l.split_whitespace().nth(5).map(PathBuf::from)
                && ours(&p)
            {
                out.insert(p);
            }
        }
    }
    for fd in entries(Path::new(&format!("/proc/{pid}/fd"))) {
        if let Ok(p) = std::fs::read_link(fd)
            && ours(&p)
        {
            out.insert(p);
        }
    }
    out
}

/// The files in `/dev/shm` now (not folders: iceoryx2's root folder lives there too).
pub fn shm_now() -> BTreeSet<PathBuf> {
    entries(Path::new("/dev/shm"))
        .into_iter()
        .filter(|p| !p.is_dir())
        .collect()
}

/// Whether any live process maps or holds `file` open.
pub fn in_use(file: &Path) -> bool {
    entries(Path::new("/proc")).iter().any(|p| {
        p.file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.parse::<u32>().ok())
            .is_some_and(|pid| shm_files_of(pid).contains(file))
    })
}

/// Launcher run folders (and old-style plug-in copy folders) in the temp directory that
/// belong to process `pid`.
pub fn tmp_dirs_of(pid: u32) -> Vec<PathBuf> {
    entries(&std::env::temp_dir())
        .into_iter()
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
            let name = name.unwrap_or_default();
            let owner = std::fs::read_to_string(p.join("owner")).unwrap_or_default();
            (name.starts_with(backdrive_tools::launch::RUN_DIR_PREFIX)
                && owner.split_whitespace().next() == Some(&pid.to_string()))
                || name == format!("backdrive-plugins-{pid}")
                || (name.starts_with("backdrive-") && name.ends_with(&format!("-{pid}")))
        })
        .collect()
}

/// Private plug-in copies on disk (the tempfile fallback), if any.
pub fn plugin_copies() -> Vec<PathBuf> {
    entries(&std::env::temp_dir())
        .into_iter()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("backdrive-plugin-"))
        })
        .collect()
}

/// The direct children of process `pid`.
pub fn children_of(pid: u32) -> Vec<u32> {
    entries(Path::new("/proc"))
        .iter()
        .filter_map(|p| {
            let n: u32 = p.file_name()?.to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(p.join("stat")).ok()?;
            let ppid: u32 = stat
                .rsplit_once(')')?
                .1
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()?;
            (ppid == pid).then_some(n)
        })
        .collect()
}

/// The command name of process `pid` (`/proc/<pid>/comm`).
pub fn comm(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .unwrap_or_default()
        .trim()
        .to_string()
}

/// Whether process `pid` exists (and is not a zombie).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .map(|(_, r)| r.trim_start().starts_with('Z'))
        })
        .is_some_and(|zombie| !zombie)
}

/// Everything of `instance` (run by launcher `launcher`) still in iceoryx2's folder and
/// `/tmp`, plus the given `/dev/shm` files that still exist and no live process uses.
pub fn remaining(instance: &str, launcher: u32, shm: &BTreeSet<PathBuf>) -> Vec<PathBuf> {
    let mut left = node_dirs(instance);
    left.extend(service_files(instance));
    left.extend(tmp_dirs_of(launcher));
    left.extend(shm.iter().filter(|f| f.exists() && !in_use(f)).cloned());
    left
}
