//! The Zenoh sessions of a run across machines (feature `multi-host`): peer mode with the
//! endpoints given and nothing found by itself (no multicast or gossip scouting), so a host
//! talks only to the addresses a user named.
//!
//! Every key a run uses starts with `gyreswarm/`; a daemon's offers come on `OFFER_KEY`, and
//! a run's own traffic will carry the run's id (`run_key`), so one run's messages never
//! reach another run.

use std::time::Duration;

use zenoh::{Config, Session, Wait};

use crate::endpoint::Endpoint;

/// Where a daemon takes offers of runs.
pub const OFFER_KEY: &str = "gyreswarm/daemon/offer";

/// How long a peer may stay silent before its links are dropped: a frozen host is found
/// within about this long (a killed one at once, by its closed TCP connection).
pub const LEASE: Duration = Duration::from_secs(1);

/// Why a session could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The configuration was refused (a bug: every key here is one Zenoh 1.10 knows).
    #[error("cannot configure the Zenoh session: {0}")]
    Config(String),
    /// Zenoh could not open it (the port is taken, the address is not this machine's, ...).
    #[error("cannot open the Zenoh session (listening on {listen}, connecting to {connect}): {source}")]
    Open {
        listen: String,
        connect: String,
        #[source]
        source: zenoh::Error,
    },
}

/// The configuration of a session that listens on `listen` and connects to `connect`.
pub fn config(listen: &[Endpoint], connect: &[Endpoint]) -> Result<Config, SessionError> {
    let list = |e: &[Endpoint]| serde_json::to_string(&e.iter().map(ToString::to_string).collect::<Vec<_>>());
    let bad = |e: &dyn std::fmt::Display| SessionError::Config(e.to_string());
    let mut c = Config::default();
    let mut set = |key: &str, value: &str| c.insert_json5(key, value).map_err(|e| bad(&e));
    set("mode", r#""peer""#)?;
    set("listen/endpoints", &list(listen).map_err(|e| bad(&e))?)?;
    set("connect/endpoints", &list(connect).map_err(|e| bad(&e))?)?;
    set("scouting/multicast/enabled", "false")?;
    set("scouting/gossip/enabled", "false")?;
    set("transport/link/tx/lease", &LEASE.as_millis().to_string())?;
    // A daemon that starts after its harness is reached within 100 ms, not the default 4 s.
    set("connect/retry", "{period_init_ms:100,period_max_ms:100,period_increase_factor:1.0}")?;
    Ok(c)
}

/// Open a session that listens on `listen` and connects to `connect`.
pub fn open(listen: &[Endpoint], connect: &[Endpoint]) -> Result<Session, SessionError> {
    let join = |e: &[Endpoint]| {
        if e.is_empty() { "nothing".to_string() } else { e.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ") }
    };
    zenoh::open(config(listen, connect)?).wait().map_err(|source| SessionError::Open {
        listen: join(listen),
        connect: join(connect),
        source,
    })
}

/// The key of `what` in run `run`'s traffic.
pub fn run_key(run: &str, what: &str) -> String {
    format!("gyreswarm/run/{run}/{what}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_on_a_taken_port_is_refused_naming_the_endpoint() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
        let at: Endpoint = format!("tcp/127.0.0.1:{port}").parse().expect("endpoint");
        let first = open(std::slice::from_ref(&at), &[]).expect("the first listener");
        let e = open(std::slice::from_ref(&at), &[]).expect_err("the port is taken");
        assert!(e.to_string().contains(&format!("listening on tcp/127.0.0.1:{port}")), "{e}");
        drop(first);
        assert_eq!(run_key("r1", "samples/2"), "gyreswarm/run/r1/samples/2");
    }
}
