//! Swarms across machines: where each robot of a run runs (`placement`), the network
//! endpoints a host daemon listens on and a harness connects to, with the rule that keeps a
//! daemon without credentials on loopback (`endpoint`), the shared secret and mutual TLS
//! that let it listen elsewhere (`credentials`), and the run's traffic between them:
//! the world's side over every host (`split::Split`, a `WorldTransport`), each host's gateway
//! (`serve`), what they say (`wire`) and what carries it (`carrier`); and the process faults
//! a harness orders a daemon to carry out on its robots (`orders`).
//!
//! Deployment only: nothing here is part of a scenario, and nothing here changes what a robot
//! computes.

pub mod carrier;
pub mod credentials;
pub mod endpoint;
#[cfg(feature = "multi-host")]
pub mod offer;
#[cfg(feature = "multi-host")]
pub mod orders;
pub mod placement;
pub mod serve;
#[cfg(feature = "multi-host")]
pub mod session;
pub mod split;
pub mod wire;
#[cfg(feature = "multi-host")]
pub mod zenoh_carrier;

pub use credentials::{CredentialFiles, Credentials};
pub use endpoint::{Endpoint, EndpointError, ListenError, Transport, check_listen};
pub use placement::{HostShare, Placement, PlacementError};
