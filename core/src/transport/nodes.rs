//! Which iceoryx2 services and nodes of an instance exist: for tools and tests (no service
//! left after a clean shutdown) and for the scheduler's lockstep liveness check on its driver.

use super::{Ipc, Names, TransportError};
use iceoryx2::prelude::*;

/// Names of the iceoryx2 services that currently exist for `instance` (for tools and tests:
/// after a clean shutdown there are none).
pub fn services_of(instance: &str) -> Result<Vec<String>, TransportError> {
    use iceoryx2::service::Service as _;
    let prefix = Names::new(instance).service("");
    let mut found = Vec::new();
    Ipc::list(super::iceoryx2_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Service {
        service: prefix.clone(),
        message: format!("cannot list services: {e:?}"),
    })?;
    Ok(found)
}

/// Node-name prefix of the plant simulator (its node is `<prefix><instance>`).
pub const PLANT_SIM_NODE_PREFIX: &str = "backdrive-plant-sim-";
/// Node-name prefix of the replay driver.
pub const REPLAY_NODE_PREFIX: &str = "backdrive-replay-";
/// Node-name prefix of any other driver (the pass-through driver, a hardware driver).
pub const DRIVER_NODE_PREFIX: &str = "backdrive-driver-";

/// Node-name prefixes of drivers, which the scheduler's lockstep liveness check looks for:
/// every driver names its node with one of them, so none is taken for dead.
pub const DRIVER_NODE_PREFIXES: &[&str] = &[
    PLANT_SIM_NODE_PREFIX,
    REPLAY_NODE_PREFIX,
    DRIVER_NODE_PREFIX,
];

/// The iceoryx2 ids of the live driver nodes of `instance` (a node whose process died is
/// reported dead, not alive). Lists every node, so it allocates: call it at start or when the
/// driver is already overdue, never per cycle.
pub fn driver_nodes(instance: &str) -> Result<Vec<u128>, TransportError> {
    use iceoryx2::node::NodeView as _;
    let mut ids = Vec::new();
    Node::<Ipc>::list(super::iceoryx2_config(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = view.details().as_ref()
        {
            let name = d.name().as_str();
            if DRIVER_NODE_PREFIXES
                .iter()
                .any(|p| name.strip_prefix(p) == Some(instance))
            {
                ids.push(view.id().value());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Service {
        service: Names::new(instance).service(""),
        message: format!("cannot list nodes: {e:?}"),
    })?;
    Ok(ids)
}
