//! Swarms across machines: where each robot of a run runs (`placement`), and the network
//! endpoints a host daemon listens on and a harness connects to, with the rule that keeps a
//! daemon without credentials on loopback (`endpoint`).
//!
//! Deployment only: nothing here is part of a scenario, and nothing here changes what a robot
//! computes.

pub mod endpoint;
pub mod placement;

pub use endpoint::{Endpoint, EndpointError, ListenError, Transport, check_listen};
pub use placement::{HostShare, Placement, PlacementError};
