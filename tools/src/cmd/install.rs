//! `backdrive install --prefix <dir>`: copies a built (or installed) backdrive into a prefix
//! laid out as `bin/`, `lib/backdrive/plugins/` and `share/backdrive/configs/`, so it runs
//! from any directory without the repository.
//!
//! A subcommand rather than a script: it knows where the running binaries and plug-ins are
//! (`exe_dir`), needs nothing but the binary itself, and the scheduler's plug-in search
//! (`<exe dir>/../lib/backdrive/plugins`) is kept in step with the layout written here.

use crate::launch::exe_dir;
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};

/// The example configs at build time; used when the running binary is not inside a
/// repository build tree or an install.
const BUILD_CONFIGS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");

/// Installs into `prefix`; `configs` overrides where the example configs are taken from.
pub fn run(prefix: &Path, configs: Option<&Path>) -> anyhow::Result<i32> {
    let from = exe_dir()?;
    let bin = prefix.join("bin");
    let plugins = prefix.join("lib/backdrive/plugins");
    let share = prefix.join("share/backdrive/configs");
    let configs = match configs {
        Some(c) => c.to_path_buf(),
        None => find_configs(&from)?,
    };
    if bin.canonicalize().ok() == from.canonicalize().ok() {
        bail!(
            "{} is where this backdrive runs from: it is installed there already",
            bin.display()
        );
    }
    let n_bin = copy_matching(&from, &bin, is_binary)?;
    let mut n_plugins = copy_matching(&from, &plugins, is_plugin)?;
    // An installed backdrive keeps its plug-ins beside, not next to, itself.
    if let Some(installed) = from.parent().map(|p| p.join("lib/backdrive/plugins"))
        && installed.is_dir()
        && installed.canonicalize().ok() != plugins.canonicalize().ok()
    {
        n_plugins += copy_matching(&installed, &plugins, is_plugin)?;
    }
    if !bin.join("backdrive-plant-sim").is_file() || !bin.join("backdrive-scheduler").is_file() {
        bail!(
            "{} lacks backdrive-plant-sim or backdrive-scheduler (build the whole workspace: cargo build --release --workspace)",
            from.display()
        );
    }
    let n_configs = copy_tree(&configs, &share)?;
    println!(
        "installed {n_bin} binaries into {}, {n_plugins} plug-ins into {}, {n_configs} configs into {}",
        bin.display(),
        plugins.display(),
        share.display()
    );
    Ok(crate::exit::OK)
}

/// The example configs: an install's `share/`, the build tree's repository, or the build's.
fn find_configs(exe_dir: &Path) -> anyhow::Result<PathBuf> {
    let candidates = [
        exe_dir.join("../share/backdrive/configs"),
        exe_dir.join("../../configs"),
        PathBuf::from(BUILD_CONFIGS),
    ];
    candidates
        .iter()
        .find(|c| c.join("paper").is_dir())
        .cloned()
        .with_context(|| {
            format!(
                "cannot find the example configs (tried {}): pass --configs <dir>",
                candidates
                    .iter()
                    .map(|c| c.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

/// Copies the files of `from` that `keep` accepts into `to`; their count.
fn copy_matching(from: &Path, to: &Path, keep: fn(&Path, &str) -> bool) -> anyhow::Result<usize> {
    let mut n = 0;
    for entry in
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?
    {
        let path = entry?.path();
        let name = path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        if keep(&path, &name) {
            copy(&path, &to.join(&name))?;
            n += 1;
        }
    }
    Ok(n)
}

/// A `backdrive*` executable (not cargo's `.d` dependency files).
fn is_binary(path: &Path, name: &str) -> bool {
    use std::os::unix::fs::PermissionsExt;
    name.starts_with("backdrive")
        && !name.contains('.')
        && path
            .metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// A controller plug-in; the test fixtures (`libtest_*`) stay out of an install.
fn is_plugin(_path: &Path, name: &str) -> bool {
    name.starts_with("lib") && name.ends_with(".so") && !name.starts_with("libtest_")
}

fn copy(from: &Path, to: &Path) -> anyhow::Result<()> {
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // Replaced, not overwritten in place: a running bench may have the old file mapped.
    let _ = std::fs::remove_file(to);
    std::fs::copy(from, to)
        .with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
    Ok(())
}

/// Copies the files under `from` to `to`, keeping the folders; their count.
fn copy_tree(from: &Path, to: &Path) -> anyhow::Result<usize> {
    let mut n = 0;
    for entry in
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?
    {
        let path = entry?.path();
        let dest = to.join(path.file_name().unwrap_or_default());
        if path.is_dir() {
            n += copy_tree(&path, &dest)?;
        } else if path.is_file() {
            copy(&path, &dest)?;
            n += 1;
        }
    }
    Ok(n)
}
