//! The Zenoh sessions of a run across machines (feature `multi-host`): peer mode with the
//! endpoints given and nothing found by itself (no multicast or gossip scouting), so a host
//! talks only to the addresses a user named.
//!
//! Every key a run uses starts with `gyreswarm/`; a daemon's offers come on `OFFER_KEY`, and
//! a run's own traffic will carry the run's id (`run_key`), so one run's messages never
//! reach another run.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use zenoh::Session;
use zenoh::{Config, Wait};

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

/// Say what a daemon's share of run `run` (host `host`) left: its processes and how they
/// ended, as the harness records them (`Reports`).
pub fn report(session: &Session, run: &str, host: usize, bytes: Vec<u8>) -> Result<(), zenoh::Error> {
    session.put(run_key(run, &format!("host/{host}/processes")), bytes).congestion_control(zenoh::qos::CongestionControl::Block).wait()
}

/// A harness's watch for what host `host`'s daemon reports of its share (`report`), from
/// the moment it is made.
#[derive(Debug)]
pub struct Reports {
    rx: std::sync::mpsc::Receiver<Vec<u8>>,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Reports {
    pub fn watch(session: &Session, run: &str, host: usize) -> Result<Reports, zenoh::Error> {
        let (tx, rx) = std::sync::mpsc::channel();
        let watch = session
            .declare_subscriber(run_key(run, &format!("host/{host}/processes")))
            .callback(move |sample| {
                let _ = tx.send(sample.payload().to_bytes().into_owned());
            })
            .wait()?;
        Ok(Reports { rx, _watch: watch })
    }

    /// The report, if it comes within `timeout`.
    pub fn recv(&self, timeout: Duration) -> Option<Vec<u8>> {
        self.rx.recv_timeout(timeout).ok()
    }
}

/// A harness's presence in run `run`, held while it runs the run: its daemons watch it
/// (`Presence`) and end the run's robots once it is gone.
#[derive(Debug)]
pub struct Announced(#[allow(dead_code)] zenoh::liveliness::LivelinessToken);

/// Announce the harness of run `run` on `session`.
pub fn announce(session: &Session, run: &str) -> Result<Announced, zenoh::Error> {
    session.liveliness().declare_token(run_key(run, "harness")).wait().map(Announced)
}

/// Whether the harness of a run is there, as a daemon sees it: there once its announcement
/// was seen, gone when it goes (its process ended, or its session fell silent for `LEASE`).
#[derive(Debug)]
pub struct Presence {
    seen: Arc<AtomicBool>,
    gone: Arc<AtomicBool>,
    since: Instant,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Presence {
    /// Watch run `run`'s harness on `session`.
    pub fn watch(session: &Session, run: &str) -> Result<Presence, zenoh::Error> {
        let (seen, gone) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let (s, g) = (Arc::clone(&seen), Arc::clone(&gone));
        let watch = session
            .liveliness()
            .declare_subscriber(run_key(run, "harness"))
            .history(true)
            .callback(move |sample| match sample.kind() {
                zenoh::sample::SampleKind::Put => s.store(true, Ordering::Release),
                zenoh::sample::SampleKind::Delete => g.store(true, Ordering::Release),
            })
            .wait()?;
        Ok(Presence { seen, gone, since: Instant::now(), _watch: watch })
    }

    /// Whether the harness is gone: it went, or it was never seen within `patience` of
    /// the watch's start.
    pub fn gone(&self, patience: Duration) -> bool {
        self.gone.load(Ordering::Acquire) || (!self.seen.load(Ordering::Acquire) && self.since.elapsed() >= patience)
    }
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

    #[test]
    fn a_daemon_sees_its_harness_come_and_go_and_one_that_never_came() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
        let at: Endpoint = format!("tcp/127.0.0.1:{port}").parse().expect("endpoint");
        let daemon = open(std::slice::from_ref(&at), &[]).expect("daemon");
        let harness = open(&[], &[at]).expect("harness");
        let token = announce(&harness, "r7").expect("announce");
        let presence = Presence::watch(&daemon, "r7").expect("watch");
        let never = Presence::watch(&daemon, "r8").expect("watch");
        let patience = Duration::from_secs(30);
        let until = Instant::now() + Duration::from_secs(10);
        while !presence.seen.load(Ordering::Acquire) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(!presence.gone(patience), "there while announced");
        drop(token);
        while !presence.gone(patience) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(presence.gone(patience), "gone once the announcement is");
        assert!(!never.gone(patience) && never.gone(Duration::ZERO), "a harness never seen is gone after the patience");
    }
}
