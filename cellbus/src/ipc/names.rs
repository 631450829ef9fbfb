//! Service and node names. Every run has its own root and prefix (`run`), so names need not
//! carry the run: two runs side by side never see each other's services.

use cellmap::CellId;
use iceoryx2::prelude::{NodeName, ServiceName};

use crate::ids::RobotId;

/// The world's half of one robot's tick link: a blackboard the world writes (the robot's
/// sample and the other answers) and only that robot reads.
pub fn robot_down(robot: RobotId) -> String {
    format!("gyreswarm/robot/{}/down", robot.0)
}

/// The robot's half of its tick link for its `incarnation`-th process: a blackboard that
/// robot writes (its requests) and the world reads. A new one is made for each new process
/// of a robot (`link`), since a killed writer keeps its entry.
pub fn robot_up(robot: RobotId, incarnation: u32) -> String {
    format!("gyreswarm/robot/{}/up/{incarnation}", robot.0)
}

/// The world's wake-up event: one notifier (the world), every robot listens.
pub const WAKE: &str = "gyreswarm/wake";

/// The robots' "I have answered" event: every robot notifies with its id, the world listens.
pub const REPLY: &str = "gyreswarm/reply";

/// Bids of a cell: every member publishes, the cell's auctioneer is the one subscriber.
pub fn cell_bids(cell: CellId) -> String {
    format!("gyreswarm/cell/{}/bids", cell.0)
}

/// The round's bid set of a cell: the auctioneer publishes, every member subscribes.
pub fn cell_set(cell: CellId) -> String {
    format!("gyreswarm/cell/{}/set", cell.0)
}

/// "The set is out": the auctioneer notifies, every member listens.
pub fn cell_set_ready(cell: CellId) -> String {
    format!("gyreswarm/cell/{}/set-ready", cell.0)
}

pub fn world_node() -> &'static str {
    "world"
}

pub fn robot_node(robot: RobotId) -> String {
    format!("robot-{}", robot.0)
}

/// A name iceoryx2 does not take (ours are short ASCII, so this means a bug or a bad run id).
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 does not take the name `{name}`")]
pub struct NameError {
    pub name: String,
    #[source]
    pub source: super::run::Cause,
}

/// A service name as iceoryx2 takes it. Our names are short ASCII, always valid.
pub(crate) fn service(name: &str) -> Result<ServiceName, NameError> {
    ServiceName::new(name).map_err(|e| NameError { name: name.to_string(), source: Box::new(e) })
}

pub(crate) fn node(name: &str) -> Result<NodeName, NameError> {
    NodeName::new(name).map_err(|e| NameError { name: name.to_string(), source: Box::new(e) })
}
