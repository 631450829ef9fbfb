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

use crate::credentials::Credentials;
use crate::endpoint::Endpoint;

/// The user name a shared secret goes with in Zenoh's user/password check (one user: the
/// secret is what counts).
const SECRET_USER: &str = "gyreswarm";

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
    /// The shared secret could not be handed to Zenoh (its dictionary file).
    #[error("cannot hand the shared secret to Zenoh: {0}")]
    Secret(std::io::Error),
    /// Zenoh could not open it (the port is taken, the address is not this machine's, a
    /// certificate Zenoh cannot use, ...).
    #[error("cannot open the Zenoh session (listening on {listen}, connecting to {connect}): {source}")]
    Open {
        listen: String,
        connect: String,
        #[source]
        source: zenoh::Error,
    },
}

/// The configuration of a session that listens on `listen` and connects to `connect`,
/// presenting `credentials` where it connects and asking for them where it listens (the
/// shared secret's dictionary is the file `dictionary`, which Zenoh reads when the session
/// opens).
pub fn config(
    listen: &[Endpoint],
    connect: &[Endpoint],
    credentials: &Credentials,
    dictionary: Option<&std::path::Path>,
) -> Result<Config, SessionError> {
    let list = |e: &[Endpoint]| serde_json::to_string(&e.iter().map(ToString::to_string).collect::<Vec<_>>());
    let bad = |e: &dyn std::fmt::Display| SessionError::Config(e.to_string());
    let quoted = |v: &str| serde_json::to_string(v).map_err(|e| bad(&e));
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
    if let Some(secret) = &credentials.secret {
        set("transport/auth/usrpwd/user", &quoted(SECRET_USER)?)?;
        set("transport/auth/usrpwd/password", &quoted(secret.value())?)?;
        if let Some(d) = dictionary {
            set("transport/auth/usrpwd/dictionary_file", &quoted(&d.to_string_lossy())?)?;
        }
    }
    if let Some(tls) = &credentials.tls {
        let path = |p: &std::path::Path| quoted(&p.to_string_lossy());
        set("transport/link/tls/root_ca_certificate", &path(&tls.ca)?)?;
        set("transport/link/tls/enable_mtls", "true")?;
        set("transport/link/tls/verify_name_on_connect", "true")?;
        if !listen.is_empty() {
            set("transport/link/tls/listen_certificate", &path(&tls.cert)?)?;
            set("transport/link/tls/listen_private_key", &path(&tls.key)?)?;
        }
        if !connect.is_empty() {
            set("transport/link/tls/connect_certificate", &path(&tls.cert)?)?;
            set("transport/link/tls/connect_private_key", &path(&tls.key)?)?;
        }
    }
    Ok(c)
}

/// Open a session that listens on `listen` and connects to `connect` with `credentials`.
pub fn open(listen: &[Endpoint], connect: &[Endpoint], credentials: &Credentials) -> Result<Session, SessionError> {
    let join = |e: &[Endpoint]| {
        if e.is_empty() { "nothing".to_string() } else { e.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ") }
    };
    // Where it listens with a secret, Zenoh reads the secret from a dictionary file: a
    // private one (mode 600), removed once the session is open.
    let dictionary = match (&credentials.secret, listen.is_empty()) {
        (Some(secret), false) => {
            use std::io::Write;
            let mut file = tempfile::Builder::new().prefix("gyreswarm-secret-").tempfile().map_err(SessionError::Secret)?;
            writeln!(file, "{SECRET_USER}:{}", secret.value()).and_then(|()| file.flush()).map_err(SessionError::Secret)?;
            Some(file)
        }
        _ => None,
    };
    let config = config(listen, connect, credentials, dictionary.as_ref().map(|f| f.path()))?;
    let opened = zenoh::open(config).wait().map_err(|source| SessionError::Open { listen: join(listen), connect: join(connect), source });
    drop(dictionary);
    opened
}

/// Where Zenoh says it refused a connection (a daemon turns these into a line of its own,
/// since Zenoh keeps them below its default log level): the log targets and the least level
/// of each.
pub const REFUSAL_TARGETS: [(&str, tracing::Level); 3] = [
    // "UsrPwd extension - ...": the shared secret was missing or another.
    ("zenoh_transport::unicast::establishment::accept", tracing::Level::DEBUG),
    // "Accepting link... LINK": which connection the next refusal is about.
    ("zenoh_transport::unicast::manager", tracing::Level::TRACE),
    // A failed TLS handshake.
    ("zenoh_link_tls", tracing::Level::WARN),
];

/// What Zenoh's log message `message` (from `target`) says about a connection this side
/// refused, in words for the user of a daemon; None for any other message.
pub fn refusal(target: &str, message: &str) -> Option<String> {
    // Zenoh ends its messages with " at FILE:LINE.": the place in its sources is not for users.
    let message = message.rsplit_once(" at /").map_or(message, |(m, _)| m).trim();
    if target.starts_with("zenoh_transport::unicast::establishment") && message.contains("UsrPwd extension") {
        let why = if message.contains("Expected extension") {
            "it presented no shared secret: start the harness with `--secret` and the file this daemon was given"
        } else if message.contains("Invalid password") || message.contains("Invalid user") {
            "it presented another shared secret than this daemon's: give the harness the same file as the daemon"
        } else {
            "its shared secret could not be checked"
        };
        return Some(format!("refused a connection: {why} ({message})"));
    }
    if target.starts_with("zenoh_link_tls") && message.contains("Hint: increase the system open file limit") {
        let error = message.split(". Hint:").next().unwrap_or(message).trim();
        return Some(format!(
            "refused a connection: the TLS handshake failed ({error}): a harness must connect to a `tls/` endpoint and present a certificate signed by this daemon's --tls-ca"
        ));
    }
    None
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

/// Sessions for the crate's tests.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;

    /// A free TCP port on loopback.
    pub(crate) fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port()
    }

    /// A daemon's session listening on a free loopback port, and a harness's connected to it
    /// (no credentials).
    pub(crate) fn pair() -> (Session, Session) {
        let at: Endpoint = format!("tcp/127.0.0.1:{}", free_port()).parse().expect("endpoint");
        let daemon = open(std::slice::from_ref(&at), &[], &Credentials::default()).expect("daemon session");
        let harness = open(&[], &[at], &Credentials::default()).expect("harness session");
        (daemon, harness)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::free_port;
    use super::*;

    #[test]
    fn a_session_on_a_taken_port_is_refused_naming_the_endpoint() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
        let at: Endpoint = format!("tcp/127.0.0.1:{port}").parse().expect("endpoint");
        let first = open(std::slice::from_ref(&at), &[], &Credentials::default()).expect("the first listener");
        let e = open(std::slice::from_ref(&at), &[], &Credentials::default()).expect_err("the port is taken");
        assert!(e.to_string().contains(&format!("listening on tcp/127.0.0.1:{port}")), "{e}");
        drop(first);
        assert_eq!(run_key("r1", "samples/2"), "gyreswarm/run/r1/samples/2");
    }

    #[test]
    fn zenoh_refusals_are_told_in_words_and_other_messages_are_not() {
        let accept = REFUSAL_TARGETS[0].0;
        let none =
            refusal(accept, "UsrPwd extension - Recv InitSyn. Expected extension. at /root/.cargo/x/usrpwd.rs:380.").expect("refusal");
        assert!(none.contains("presented no shared secret") && none.contains("--secret"), "{none}");
        assert!(none.ends_with("(UsrPwd extension - Recv InitSyn. Expected extension.)"), "no place in Zenoh's sources: {none}");
        let other = refusal(accept, "UsrPwd extension - Recv OpenSyn. Invalid password.").expect("refusal");
        assert!(other.contains("another shared secret"), "{other}");
        let tls =
            refusal("zenoh_link_tls::unicast", "peer sent no certificates. Hint: increase the system open file limit.").expect("refusal");
        assert!(tls.contains("(peer sent no certificates)") && tls.contains("--tls-ca") && !tls.contains("Hint"), "{tls}");
        assert_eq!(refusal(accept, "Received a close message"), None);
        assert_eq!(refusal("zenoh::net::runtime", "UsrPwd extension - whatever"), None);
    }

    #[test]
    fn a_daemon_sees_its_harness_come_and_go_and_one_that_never_came() {
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
        let at: Endpoint = format!("tcp/127.0.0.1:{port}").parse().expect("endpoint");
        let daemon = open(std::slice::from_ref(&at), &[], &Credentials::default()).expect("daemon");
        let harness = open(&[], &[at], &Credentials::default()).expect("harness");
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
    /// A scratch directory, removed on drop.
    fn dir() -> tempfile::TempDir {
        tempfile::Builder::new().prefix("gs-session-").tempdir().expect("scratch dir")
    }

    /// Which of the harness sessions `harnesses` (each announcing run `rK` for its index K)
    /// the daemon `daemon` sees, once the first of them is seen or 10 s have passed, and a
    /// second more (a refused one is never let in, so this is not a race).
    fn seen(daemon: &Session, harnesses: &[Option<Session>]) -> Vec<bool> {
        let watches: Vec<Presence> = (0..harnesses.len()).map(|k| Presence::watch(daemon, &format!("r{k}")).expect("watch")).collect();
        let _tokens: Vec<_> = harnesses
            .iter()
            .enumerate()
            .filter_map(|(k, h)| h.as_ref().map(|h| announce(h, &format!("r{k}")).expect("announce")))
            .collect();
        let until = Instant::now() + Duration::from_secs(10);
        while !watches[0].seen.load(Ordering::Acquire) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_secs(1));
        watches.iter().map(|w| w.seen.load(Ordering::Acquire)).collect()
    }

    #[test]
    fn a_daemon_with_a_shared_secret_lets_in_only_harnesses_that_present_it() {
        let d = dir();
        let ours = Credentials::load(&crate::credentials::testing::secret(&d.path().join("ours"))).expect("our secret");
        let theirs = Credentials::load(&crate::credentials::testing::secret(&d.path().join("theirs"))).expect("another secret");
        let at: Endpoint = format!("tcp/127.0.0.1:{}", free_port()).parse().expect("endpoint");
        let daemon = open(std::slice::from_ref(&at), &[], &ours).expect("daemon");
        let connect = |c: &Credentials| Some(open(&[], std::slice::from_ref(&at), c).expect("harness session"));
        let got = seen(&daemon, &[connect(&ours), connect(&theirs), connect(&Credentials::default())]);
        assert_eq!(got, [true, false, false], "only the harness with the daemon's secret gets in");
        // The dictionary file Zenoh read is gone once the session is open.
        let left: Vec<_> = std::fs::read_dir(std::env::temp_dir())
            .expect("temp dir")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with("gyreswarm-secret-"))
            .collect();
        assert!(left.is_empty(), "no secret is left in the temp dir: {left:?}");
    }

    #[test]
    fn a_daemon_with_mutual_tls_lets_in_only_harnesses_with_a_certificate_of_its_ca() {
        let d = dir();
        let ours = crate::credentials::testing::pki(&d.path().join("ours"), &["daemon", "harness"], &["127.0.0.1"]);
        let strangers = crate::credentials::testing::pki(&d.path().join("strangers"), &["harness"], &["127.0.0.1"]);
        let with = |tls: &crate::credentials::Tls| Credentials { secret: None, tls: Some(tls.clone()) };
        let at: Endpoint = format!("tls/127.0.0.1:{}", free_port()).parse().expect("endpoint");
        let daemon = open(std::slice::from_ref(&at), &[], &with(&ours[0])).expect("daemon");
        let connect = |c: &Credentials| Some(open(&[], std::slice::from_ref(&at), c).expect("harness session"));
        // A harness whose certificate another CA signed, though it trusts the daemon's.
        let stranger = crate::credentials::Tls { ca: ours[1].ca.clone(), ..strangers[0].clone() };
        let got = seen(&daemon, &[connect(&with(&ours[1])), connect(&with(&stranger))]);
        assert_eq!(got, [true, false], "only the harness with a certificate of the daemon's CA gets in");
    }
}
