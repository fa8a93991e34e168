//! Exclusive roles of a bench instance: one launcher, one scheduler, one driver.
//!
//! Two benches on one instance would silently share the sensor and command services (the
//! second run's recording held the first run's cycles). Each role therefore holds the only
//! publisher of a single-publisher service `backdrive/<instance>/claim/<role>`, taken before
//! any other port of the process: iceoryx2 refuses a second publisher atomically, so the claim
//! is race-free. The claim's node is named after role and instance, so a refused process can
//! name the live process that holds it. A killed holder does not block the instance: creating
//! the claim's node removes dead nodes' resources (iceoryx2's dead-node clean-up) first, and
//! taking a claim waits for that clean-up to finish.

use super::{Ipc, Names, TransportError, node, retry, service_name};
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

/// A role that at most one process of an instance may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The launcher of a run (`backdrive run`, `replay`).
    Bench,
    /// The process owning the control loop.
    Scheduler,
    /// The driver (plant simulator, replay driver, hardware).
    Driver,
}

impl Role {
    fn as_str(self) -> &'static str {
        match self {
            Role::Bench => "bench",
            Role::Scheduler => "scheduler",
            Role::Driver => "driver",
        }
    }

    fn node_name(self, instance: &str) -> String {
        format!("backdrive-claim-{}-{instance}", self.as_str())
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A held role; released (and its service removed) when dropped.
pub struct Claim {
    // Dropped before the node that owns it.
    _publisher: Publisher<Ipc, u64, ()>,
    _node: Node<Ipc>,
}

impl std::fmt::Debug for Claim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Claim")
    }
}

impl Claim {
    /// Takes `role` of `instance`, or fails at once with [`TransportError::InUse`] naming the
    /// process that holds it.
    pub fn take(instance: &str, role: Role) -> Result<Claim, TransportError> {
        // Before the node: its creation then skips the once-per-process scan (see `node`).
        remove_dead_nodes();
        let node = node(&role.node_name(instance))?;
        let name = Names::new(instance).service(&format!("claim/{role}"));
        let sn = service_name(&name)?;
        let svc = retry(&name, || {
            node.service_builder(&sn)
                .publish_subscribe::<u64>()
                .max_publishers(1)
                .max_subscribers(1)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .open_or_create()
        })?;
        // Not retried: the only expected failure is the limit of one publisher.
        match svc.publisher_builder().create() {
            Ok(p) => Ok(Claim {
                _publisher: p,
                _node: node,
            }),
            Err(e) => Err(TransportError::InUse {
                instance: instance.to_string(),
                role: role.as_str(),
                holder: holder(instance, role).unwrap_or_else(|| format!("unknown ({e:?})")),
            }),
        }
    }
}

/// This process has scanned for dead nodes (`transport::node` then need not).
pub(super) static SCANNED: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Removes what dead nodes left (their ports, their share of services, their node folder).
///
/// Node creation already tries this, but skips a dead node another process is cleaning at
/// that moment; and a clean-up that was itself interrupted leaves a node that iceoryx2 can no
/// longer clean (its details are gone, the clean-up fails with an internal error). Those
/// remains hold no shared memory any more, only files in iceoryx2's node folder, which are
/// removed here so nothing of a killed run survives the next start.
pub fn remove_dead_nodes() {
    SCANNED.store(true, std::sync::atomic::Ordering::Relaxed);
    let mut orphans = Vec::new();
    let _ = Node::<Ipc>::list(super::iceoryx2_config(), |state| {
        if let NodeState::Dead(view) = state {
            let partial = view.details().is_none();
            let id = view.id().value();
            let r = view.blocking_remove_stale_resources(std::time::Duration::from_secs(1));
            if partial && r.is_err() {
                orphans.push(id);
            }
        }
        CallbackProgression::Continue
    });
    if orphans.is_empty() {
        return;
    }
    let dir = super::iceoryx2_config().global.node_dir();
    let dir = std::path::PathBuf::from(dir.to_string());
    for id in orphans {
        let _ = std::fs::remove_dir_all(dir.join(id.to_string()));
        let prefix = format!("{}{id}.", super::iceoryx2_config().global.prefix);
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// The live process holding `role` of `instance`, as "`<executable>` (pid <n>)".
pub fn holder(instance: &str, role: Role) -> Option<String> {
    let wanted = role.node_name(instance);
    let own = std::process::id();
    let mut found = None;
    let _ = Node::<Ipc>::list(super::iceoryx2_config(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = view.details()
            && d.name().as_str() == wanted
            && d.process_id().value() as u32 != own
        {
            found = Some(format!(
                "`{}` (pid {})",
                d.executable(),
                d.process_id().value()
            ));
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_role_is_held_once_and_free_again_after_release() {
        let instance = format!("claimtest{}", std::process::id());
        let first = Claim::take(&instance, Role::Scheduler).unwrap();
        // Another role of the same instance is independent.
        let driver = Claim::take(&instance, Role::Driver).unwrap();
        let e = Claim::take(&instance, Role::Scheduler)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&instance) && e.contains("scheduler"), "{e}");
        drop(first);
        let again = Claim::take(&instance, Role::Scheduler).unwrap();
        drop((again, driver));
        assert!(super::super::services_of(&instance).unwrap().is_empty());
    }
}
