//! Plug-in loading for the scheduler, off the real-time thread: every file is loaded from its
//! own copy, and controllers are created from their config.

use crate::abi::CreateInfo;
use crate::config::{ControllerConfig, Experiment};
use crate::loader::{ControllerInstance, Plugin, PluginError, resolve};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Inode, size and modification time of a plug-in file.
type FileStamp = (u64, u64, std::time::SystemTime);

/// Loads plug-in files, each from its own copy, so that a rebuilt file at the same path is
/// really loaded again (dlopen of a path it already holds returns the old code).
pub struct PluginCache {
    dirs: Vec<PathBuf>,
    copies: PathBuf,
    n: u64,
    // Loaded files by (path, size, mtime): an unchanged file is not loaded again.
    loaded: HashMap<PathBuf, (FileStamp, std::sync::Weak<Plugin>)>,
}

impl PluginCache {
    /// A cache searching `dirs`.
    pub fn new(dirs: &[PathBuf]) -> Self {
        Self {
            dirs: dirs.to_vec(),
            copies: std::env::temp_dir().join(format!("backdrive-plugins-{}", std::process::id())),
            n: 0,
            loaded: HashMap::new(),
        }
    }

    /// The search directories.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }

    /// Resolves `name` and loads a private copy of its current file.
    pub fn load(&mut self, name: &str) -> Result<(Arc<Plugin>, PathBuf), PluginError> {
        let path = resolve(name, &self.dirs)?;
        let stamp = std::fs::metadata(&path).ok().and_then(|m| {
            use std::os::unix::fs::MetadataExt;
            Some((m.ino(), m.len(), m.modified().ok()?))
        });
        if let (Some(st), Some((seen, weak))) = (stamp, self.loaded.get(&path))
            && st == *seen
            && let Some(p) = weak.upgrade()
        {
            return Ok((p, path));
        }
        self.n += 1;
        let file = path
            .file_name()
            .map_or("plugin.so".into(), |f| f.to_string_lossy().into_owned());
        let copy = self.copies.join(format!("{}-{file}", self.n));
        let copied =
            std::fs::create_dir_all(&self.copies).and_then(|_| std::fs::copy(&path, &copy));
        let plugin = match copied {
            // Once mapped, the copy can go: the mapping stays valid after unlink.
            Ok(_) => {
                let r = Plugin::load(&copy);
                let _ = std::fs::remove_file(&copy);
                r.map_err(|e| e.at(&path))?
            }
            // A read-only temp dir should not stop a bench: fall back to the original path.
            Err(_) => Plugin::load(&path)?,
        };
        if let Some(st) = stamp {
            self.loaded
                .insert(path.clone(), (st, Arc::downgrade(&plugin)));
        }
        Ok((plugin, path))
    }
}

impl Drop for PluginCache {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.copies);
    }
}

/// What a controller is created with.
pub fn create_info(exp: &Experiment) -> CreateInfo {
    CreateInfo {
        period_s: exp.period_s(),
        joint_count: 1,
        reserved: 0,
    }
}

/// Loads the configured plug-in and creates the controller (off the real-time path).
pub fn load_controller(
    exp: &Experiment,
    plugin_dirs: &[PathBuf],
) -> Result<ControllerInstance, PluginError> {
    let mut cache = PluginCache::new(plugin_dirs);
    create(&mut cache, &exp.controller, exp).map(|(c, _)| c)
}

/// Loads `cc.plugin` through `cache` and creates a controller with `cc.params`.
pub fn create(
    cache: &mut PluginCache,
    cc: &ControllerConfig,
    exp: &Experiment,
) -> Result<(ControllerInstance, PathBuf), PluginError> {
    let (plugin, path) = cache.load(&cc.plugin)?;
    let ctrl = plugin.create(&create_info(exp), &cc.params.to_string())?;
    Ok((ctrl, path))
}
