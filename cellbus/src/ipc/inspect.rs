//! What iceoryx2 itself sees of a live run: its services and nodes and their state, listed
//! with the run's own configuration (`RunNamespace::config`: its root and prefix), for
//! `harness inspect`. Reading only: nothing is opened, joined or cleaned.

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;

use super::run::RunNamespace;

/// A node's state as iceoryx2 tells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NodeLife {
    /// Its process runs.
    Alive,
    /// Its process died without cleaning up; another process may clean its resources.
    Dead,
    /// This process may not tell (permissions).
    Inaccessible,
    /// Parts of it are missing or inconsistent.
    Undefined,
}

/// One node of the run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NodeInfo {
    pub name: String,
    pub pid: Option<i32>,
    pub executable: String,
    pub life: NodeLife,
}

/// One service of the run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ServiceInfo {
    pub name: String,
    /// `publish-subscribe`, `event`, `blackboard` or `request-response`.
    pub pattern: &'static str,
    /// The nodes registered at it, and of them the alive ones.
    pub nodes: usize,
    pub alive: usize,
}

/// Every service and node of a run.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Inventory {
    pub services: Vec<ServiceInfo>,
    pub nodes: Vec<NodeInfo>,
}

/// Why a run could not be inspected.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error("the run's iceoryx2 configuration")]
    Config(#[from] super::names::NameError),
    #[error("iceoryx2 cannot list the run's {what}")]
    List { what: &'static str, source: super::run::Cause },
}

fn life<S: iceoryx2::service::Service>(state: &NodeState<S>) -> (NodeLife, Option<&iceoryx2::node::NodeDetails>) {
    match state {
        NodeState::Alive(v) => (NodeLife::Alive, v.details().as_ref()),
        NodeState::Dead(v) => (NodeLife::Dead, v.details().as_ref()),
        NodeState::Inaccessible(_) => (NodeLife::Inaccessible, None),
        NodeState::Undefined(_) => (NodeLife::Undefined, None),
    }
}

/// List the services and nodes of the run in `ns`, sorted by name.
pub fn inspect(ns: &RunNamespace) -> Result<Inventory, InspectError> {
    let config = ns.config()?;
    let mut inventory = Inventory::default();
    ipc::Service::list(&config, |s| {
        use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Pattern;
        let pattern = match s.static_details.messaging_pattern() {
            Pattern::PublishSubscribe(_) => "publish-subscribe",
            Pattern::Event(_) => "event",
            Pattern::RequestResponse(_) => "request-response",
            Pattern::Blackboard(_) => "blackboard",
            _ => "other",
        };
        let nodes = s.dynamic_details.as_ref().map_or(&[][..], |d| &d.nodes[..]);
        inventory.services.push(ServiceInfo {
            name: s.static_details.name().as_str().to_string(),
            pattern,
            nodes: nodes.len(),
            alive: nodes.iter().filter(|n| matches!(n, NodeState::Alive(_))).count(),
        });
        CallbackProgression::Continue
    })
    .map_err(|e| InspectError::List { what: "services", source: Box::new(e) })?;
    Node::<ipc::Service>::list(&config, |state| {
        let (life, details) = life(&state);
        inventory.nodes.push(NodeInfo {
            name: details.map_or(String::new(), |d| d.name().as_str().to_string()),
            pid: details.map(|d| d.process_id().value()),
            executable: details.map_or(String::new(), |d| d.executable().to_string()),
            life,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| InspectError::List { what: "nodes", source: Box::new(e) })?;
    inventory.services.sort_by(|a, b| a.name.cmp(&b.name));
    inventory.nodes.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(inventory)
}
