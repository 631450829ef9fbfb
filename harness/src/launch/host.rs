//! `harness host`: the daemon of an extra machine in a run across machines (feature
//! `multi-host`). It takes offers of runs from harnesses (`hosts::offer`), and for each one it
//! accepts runs its share of the robots here: a namespace of its own, the run's agent spec
//! with that namespace put in, a `WorldLink` over its robots that holds every cell's
//! auctioneer role, the robots' processes forked by this machine's own `agent` binary, and the
//! gateway (`hosts::serve`) between them and the world's side over Zenoh. The robots never
//! see Zenoh: to them the daemon is their world process.
//!
//! A share ends when the world's side says the run is over, when the harness is gone (its
//! announcement went, or never came: `Presence`) or when the daemon is told to stop (SIGINT,
//! SIGTERM); each way its robots are ended by pid and its namespace removed (`Swarm`'s drop).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use agent::spec::AgentSpec;
use anyhow::{Context, bail};
use cellbus::ipc::{RunNamespace, WorldLink};
use hosts::offer::{Answer, Offer};
use hosts::orders::{FaultDone, Orders};
use hosts::serve::Served;
use hosts::session::{Presence, Session};
use hosts::zenoh_carrier::ZenohHost;
use hosts::{Endpoint, check_listen};

use super::files::{HostReport, ProcessRecord};
use super::procs::{Launcher, Swarm};
use super::{binary, namespace_id};

/// How long a share waits to see its harness's announcement before it takes the harness
/// for gone.
const PRESENCE_PATIENCE: Duration = Duration::from_secs(10);

/// How a daemon runs.
#[derive(Debug, Clone)]
pub struct DaemonOptions {
    /// Where it listens for harnesses.
    pub listen: Vec<Endpoint>,
    /// Where this machine's `agent` binary is.
    pub bin_dir: PathBuf,
    /// The tmpfs directory for the runs' namespaces.
    pub shm: PathBuf,
    /// What a harness must present (none: loopback only).
    pub credentials: hosts::Credentials,
}

/// What every share needs of the daemon.
struct Shared {
    session: Session,
    agent: PathBuf,
    shm: PathBuf,
    stop: Arc<AtomicBool>,
    /// The shares running, by run id.
    runs: Mutex<HashMap<String, JoinHandle<()>>>,
}

/// Run the daemon until `stop` is set: take runs, run each share, end them all at the end.
pub fn daemon(opts: &DaemonOptions, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let credentials = &opts.credentials;
    check_listen(&opts.listen, credentials.secret.is_some(), credentials.tls.is_some())?;
    let agent = binary(&opts.bin_dir, "agent")?;
    if !opts.shm.is_dir() {
        bail!("`{}` does not exist: the robots' shared memory needs a tmpfs there (give another with --shm)", opts.shm.display());
    }
    let session = hosts::session::open(&opts.listen, &[], credentials)?;
    let shared =
        Arc::new(Shared { session: session.clone(), agent, shm: opts.shm.clone(), stop: Arc::clone(&stop), runs: Mutex::default() });
    let taker = Arc::clone(&shared);
    let _serving = hosts::offer::serve(&session, move |offer| match start(&taker, offer) {
        Ok(()) => Answer::Accepted,
        Err(e) => {
            let reason = format!("{e:#}");
            tracing::warn!(run = %offer.run, %reason, "refused a run");
            Answer::Refused { reason }
        }
    })
    .map_err(|e| anyhow::anyhow!("cannot take offers of runs: {e}"))?;
    let at: Vec<String> = opts.listen.iter().map(ToString::to_string).collect();
    println!("harness host: listening on {} ({}); waiting for runs", at.join(", "), credentials.describe());
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
        reap(&shared, false);
    }
    println!("harness host: stopping; ending every run's robots");
    reap(&shared, true);
    Ok(())
}

/// Join the shares that have ended (all of them, waiting, with `all`).
fn reap(shared: &Shared, all: bool) {
    let done: Vec<JoinHandle<()>> = {
        let Ok(mut runs) = shared.runs.lock() else { return };
        let ended: Vec<String> = runs.iter().filter(|(_, h)| all || h.is_finished()).map(|(r, _)| r.clone()).collect();
        ended.into_iter().filter_map(|r| runs.remove(&r)).collect()
    };
    for handle in done {
        let _ = handle.join();
    }
}

/// Take `offer` (the version check has passed): check it, make what the share needs to be
/// reached before answering (the gateway's subscription, the watch on the harness) and start
/// the share on a thread of its own.
fn start(shared: &Arc<Shared>, offer: &Offer) -> anyhow::Result<()> {
    let share = offer.share();
    if offer.count == 0 || share.end > offer.robots {
        bail!("robots {}..{} are not a share of a run of {} robots", share.start, share.end, offer.robots);
    }
    let mut spec: AgentSpec = serde_json::from_str(&offer.spec).context("the run's agent spec cannot be read")?;
    if spec.robots != offer.robots {
        bail!("the agent spec is for {} robots, the offer for {}", spec.robots, offer.robots);
    }
    let mut runs = shared.runs.lock().map_err(|_| anyhow::anyhow!("the daemon's run table is poisoned"))?;
    if runs.contains_key(&offer.run) {
        bail!("run `{}` has a share here already", offer.run);
    }
    let carrier = ZenohHost::open(&shared.session, &offer.run, offer.host)?;
    let presence = Presence::watch(&shared.session, &offer.run).map_err(|e| anyhow::anyhow!("cannot watch the harness: {e}"))?;
    let orders = Orders::take(&shared.session, &offer.run, offer.host)
        .map_err(|e| anyhow::anyhow!("cannot take the harness's fault orders: {e}"))?;
    let ns = RunNamespace { id: namespace_id(), shm: shared.shm.clone(), robots: offer.robots, cells: offer.cells };
    if !ns.files().is_empty() {
        bail!("namespace `{}` is in use here", ns.id);
    }
    let root = ns.create_root()?;
    crate::clean::write_owner(&root).with_context(|| format!("cannot write the owner of `{}`", root.display()))?;
    spec.namespace = ns.id.clone();
    spec.shm = ns.shm.clone();
    let spec_path = root.join("agent.json");
    if let Err(e) = spec.write(&spec_path) {
        let _ = ns.remove();
        bail!("cannot write `{}`: {e}", spec_path.display());
    }
    let share_of = Share {
        run: offer.run.clone(),
        host: offer.host,
        robots: share,
        ns,
        spec: spec_path,
        agent: shared.agent.clone(),
        session: shared.session.clone(),
    };
    let stop = Arc::clone(&shared.stop);
    println!("harness host: run `{}`: robots {}..{} of {}", offer.run, share_of.robots.start, share_of.robots.end, offer.robots);
    let handle = std::thread::Builder::new()
        .name(format!("run-{}", offer.run))
        .spawn(move || {
            let run = share_of.run.clone();
            match share_of.run(carrier, &presence, &orders, &stop) {
                Ok(served) => println!("harness host: run `{run}` ended ({})", describe(served)),
                Err(e) => println!("harness host: run `{run}` failed: {e:#}"),
            }
        })
        .context("cannot start the run's thread")?;
    runs.insert(offer.run.clone(), handle);
    Ok(())
}

fn describe(served: Served) -> &'static str {
    match served {
        Served::Ended => "the world's side ended it",
        Served::Stopped => "the daemon was told to stop",
        Served::Abandoned => "its harness is gone",
        Served::Killed => "a host-kill fault",
    }
}

/// One run's share on this machine.
struct Share {
    run: String,
    host: usize,
    robots: std::ops::Range<u32>,
    session: Session,
    ns: RunNamespace,
    spec: PathBuf,
    agent: PathBuf,
}

impl Share {
    fn run(self, mut carrier: ZenohHost, presence: &Presence, orders: &Orders, stop: &AtomicBool) -> anyhow::Result<Served> {
        // From here on the swarm's drop ends every process and removes the namespace.
        let mut swarm = Swarm::new(self.ns.clone(), None);
        let mut link = WorldLink::create_for(&self.ns, self.robots.clone(), true, || {}).context("cannot make the robots' link")?;
        let launcher = Launcher::builtin(self.agent.clone(), self.spec.clone(), std::process::id());
        swarm.forking = Some(launcher.fork(self.robots.clone().collect())?);
        swarm.write_pids();
        let patience = Duration::from_secs(20) + Duration::from_millis(20 * self.robots.len() as u64);
        if !swarm.release(Instant::now() + patience, stop)? {
            return Ok(Served::Stopped);
        }
        swarm.launcher = Some(launcher);
        swarm.write_pids();
        tracing::info!(run = %self.run, robots = self.robots.len(), "the share's robots run");
        // Between phases (at least every 100 ms): the harness's fault orders, the restarts
        // they left due, and whether the harness is still there.
        let mut between = || {
            while let Some(pending) = orders.next() {
                let done = match &pending.order {
                    Ok(o) if hosts::orders::REMOTE_KINDS.contains(&o.kind.as_str()) => {
                        let mine: Vec<u32> = o.robots.iter().copied().filter(|r| self.robots.contains(r)).collect();
                        match super::inject::inject(&mut swarm, o.index, &o.kind, o.tick, o.seconds, &mine) {
                            Ok(hit) => FaultDone::Hit(hit.into_iter().map(|r| r as u32).collect()),
                            Err(e) => FaultDone::Failed(format!("{e:#}")),
                        }
                    }
                    Ok(o) => {
                        FaultDone::Failed(format!("a daemon carries out only {}, not `{}`", hosts::orders::REMOTE_KINDS.join(", "), o.kind))
                    }
                    Err(reason) => FaultDone::Failed(reason.clone()),
                };
                pending.answer(&done);
            }
            swarm.start_due_restarts();
            !presence.gone(PRESENCE_PATIENCE)
        };
        let served = hosts::serve::serve(&mut link, self.robots.clone(), &mut carrier, stop, &mut between)?;
        if served == Served::Killed {
            // A `host-kill`: this machine fails, as far as the run can tell. Every robot here
            // and the daemon itself die at once, leaving their shared memory as a crash would
            // (`harness clean` removes it).
            eprintln!("harness host: run `{}`: a host-kill fault: killing its robots and this daemon", self.run);
            for a in &mut swarm.agents {
                if !a.poll() {
                    crate::spawn::signal(a.pid(), rustix::process::Signal::KILL);
                }
            }
            crate::spawn::signal(std::process::id(), rustix::process::Signal::KILL);
        }
        if served == Served::Ended {
            // Every robot was told to stop: give them a moment to leave on their own.
            let until = Instant::now() + Duration::from_secs(5);
            while Instant::now() < until && swarm.agents.iter_mut().any(|p| !p.poll()) {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        drop(link);
        swarm.end_all(Duration::from_secs(2));
        let mut processes = swarm.records(self.host);
        processes.push(ProcessRecord {
            role: "daemon".into(),
            host: self.host,
            robot: None,
            program: None,
            pid: std::process::id(),
            exit: None,
            note: None,
        });
        let report = HostReport { namespace: self.ns.id.clone(), processes };
        match serde_json::to_vec(&report) {
            Ok(bytes) => {
                if let Err(e) = hosts::session::report(&self.session, &self.run, self.host, bytes) {
                    tracing::warn!(error = %e, "cannot report the share's processes to the harness");
                }
            }
            Err(e) => tracing::warn!(error = %e, "cannot render the share's processes"),
        }
        drop(swarm);
        Ok(served)
    }
}

/// The daemon's line for every connection it refuses (a missing or wrong shared secret, a
/// failed TLS handshake): Zenoh tells these only at its debug level, so this layer listens
/// to those few messages of Zenoh's (`hosts::session::REFUSAL_TARGETS`) and says each in
/// words on stderr, with the connection when Zenoh named it just before.
pub fn refusals<S>() -> impl tracing_subscriber::Layer<S>
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    use tracing_subscriber::Layer;
    let mut targets = tracing_subscriber::filter::Targets::new();
    for (target, level) in hosts::session::REFUSAL_TARGETS {
        targets = targets.with_target(target, level);
    }
    Refusals { link: Mutex::new(None), said: Mutex::new(HashMap::new()) }.with_filter(targets)
}

/// How often the same refusal of the same address is told: a harness retries every 100 ms.
const REFUSAL_EVERY: Duration = Duration::from_secs(10);

struct Refusals {
    /// The address Zenoh last said it was accepting a connection from.
    link: Mutex<Option<String>>,
    /// Each (refusal, address) told: when, and how many since were not.
    said: Mutex<HashMap<(String, String), Told>>,
}

/// When a refusal was last told (None: never), and how many like it since were not.
type Told = (Option<Instant>, u64);

/// An event's message, as text.
#[derive(Default)]
struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }

    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            self.0 = value.to_string();
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for Refusals {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let mut message = Message::default();
        event.record(&mut message);
        // "Accepting link... LOCAL => REMOTE"
        if let Some(link) = message.0.strip_prefix("Accepting link... ") {
            let from = link.rsplit_once("=> ").map_or(link, |(_, remote)| remote).trim();
            let address = from.split_once('/').map_or(from, |(_, a)| a);
            // The port changes at every retry: the host is what is told.
            let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
            if let Ok(mut last) = self.link.lock() {
                *last = Some(host.to_string());
            }
            return;
        }
        let Some(line) = hosts::session::refusal(event.metadata().target(), &message.0) else { return };
        let from = self.link.lock().ok().and_then(|mut l| l.take()).unwrap_or_default();
        let Ok(mut said) = self.said.lock() else { return };
        let now = Instant::now();
        let entry = said.entry((line.clone(), from.clone())).or_insert((None, 0));
        if entry.0.is_some_and(|told| now.duration_since(told) < REFUSAL_EVERY) {
            entry.1 += 1;
            return;
        }
        let again = match entry.1 {
            0 => String::new(),
            n => format!(" ({n} more times since it was last told)"),
        };
        *entry = (Some(now), 0);
        // Said directly, not through `tracing`: this runs inside the subscriber.
        match from.as_str() {
            "" => eprintln!("harness host: {line}{again}"),
            from => eprintln!("harness host: from {from}: {line}{again}"),
        }
    }
}
