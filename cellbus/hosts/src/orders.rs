//! Process faults on the robots of an extra host (feature `multi-host`): the harness cannot
//! signal another machine's processes, so it orders the host's daemon, over its control
//! session, to carry the fault out on its robots as the harness does on its own, and the
//! daemon answers with the robots it hit. The key carries the run's id and the host.

use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use crate::session::run_key;

/// A process fault for a host's robots, as the world announced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultOrder {
    /// The fault's place in the scenario's schedule.
    pub index: usize,
    /// `kill`, `stall`, `exit` or `restart`.
    pub kind: String,
    pub tick: u64,
    /// A stall's or a restart's seconds of wall time.
    pub seconds: f64,
    /// The host's robots it hits (robot ids of the run).
    pub robots: Vec<u32>,
}

/// The process faults a daemon carries out: the others hit no robots, or this machine only.
pub const REMOTE_KINDS: [&str; 4] = ["kill", "stall", "exit", "restart"];

/// The daemon's answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum FaultDone {
    /// Carried out: the robots whose process was running.
    Hit(Vec<u32>),
    /// Not carried out, and why.
    Failed(String),
}

/// Why an order came to nothing.
#[derive(Debug, thiserror::Error)]
pub enum OrderError {
    #[error("host {host}'s daemon did not answer the fault order within {waited_ms} ms")]
    NoAnswer { host: usize, waited_ms: u64 },
    #[error("host {host}'s daemon could not carry the fault out: {reason}")]
    Failed { host: usize, reason: String },
    #[error("host {host}'s daemon answered what this build cannot read ({what}): every machine needs the same gyreswarm build")]
    Unreadable { host: usize, what: String },
    #[error("cannot reach host {host}'s daemon: {source}")]
    Zenoh { host: usize, source: zenoh::Error },
}

fn key(run: &str, host: usize) -> String {
    run_key(run, &format!("host/{host}/fault"))
}

/// Order host `host`'s daemon (the one `session` reaches) to carry out `order` in run `run`;
/// wait up to `patience` for the robots it hit. Where no daemon takes it yet (its
/// declaration still on its way), it is asked again every 100 ms until then, as an offer is.
pub fn order(session: &Session, run: &str, host: usize, order: &FaultOrder, patience: Duration) -> Result<Vec<u32>, OrderError> {
    let body = serde_json::to_vec(order).map_err(|e| OrderError::Unreadable { host, what: e.to_string() })?;
    let started = std::time::Instant::now();
    let reply = loop {
        let left = patience.saturating_sub(started.elapsed()).max(Duration::from_millis(1));
        let replies =
            session.get(key(run, host)).payload(body.clone()).timeout(left).wait().map_err(|source| OrderError::Zenoh { host, source })?;
        if let Ok(reply) = replies.recv() {
            break reply;
        }
        if started.elapsed() >= patience {
            return Err(OrderError::NoAnswer { host, waited_ms: started.elapsed().as_millis() as u64 });
        }
        std::thread::sleep(Duration::from_millis(100).min(patience.saturating_sub(started.elapsed())));
    };
    let sample = reply.result().map_err(|e| OrderError::Unreadable { host, what: format!("{:?}", e.payload().try_to_string()) })?;
    match serde_json::from_slice::<FaultDone>(&sample.payload().to_bytes()) {
        Ok(FaultDone::Hit(hit)) => Ok(hit),
        Ok(FaultDone::Failed(reason)) => Err(OrderError::Failed { host, reason }),
        Err(e) => Err(OrderError::Unreadable { host, what: e.to_string() }),
    }
}

/// The fault orders that come to a daemon's share of run `run` (as host `host`), queued
/// until its own thread takes them (`next`), since carrying one out needs its processes.
pub struct Orders {
    rx: Receiver<Query>,
    _queryable: Queryable<()>,
}

impl std::fmt::Debug for Orders {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Orders").finish_non_exhaustive()
    }
}

/// An order taken: answer it with `answer`.
pub struct Pending {
    pub order: Result<FaultOrder, String>,
    query: Query,
}

impl std::fmt::Debug for Pending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pending").field("order", &self.order).finish_non_exhaustive()
    }
}

impl Pending {
    pub fn answer(self, done: &FaultDone) {
        let bytes = serde_json::to_vec(done).unwrap_or_default();
        if let Err(e) = self.query.reply(self.query.key_expr().clone(), bytes).wait() {
            // The harness hears no answer, and the world goes on without the fault.
            tracing::warn!(error = %e, "cannot answer a fault order");
        }
    }
}

impl Orders {
    /// Take the orders of host `host` in run `run` on `session` from now on.
    pub fn take(session: &Session, run: &str, host: usize) -> Result<Orders, zenoh::Error> {
        let (tx, rx) = channel();
        let queryable = session
            .declare_queryable(key(run, host))
            .callback(move |query| {
                let _ = tx.send(query);
            })
            .wait()?;
        Ok(Orders { rx, _queryable: queryable })
    }

    /// The next order that came, if any.
    pub fn next(&self) -> Option<Pending> {
        let query = self.rx.try_recv().ok()?;
        let body = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let order = serde_json::from_slice::<FaultOrder>(&body)
            .map_err(|e| format!("the order is not one this daemon reads ({e}): install the same gyreswarm build on every machine"));
        Some(Pending { order, query })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_order_reaches_its_hosts_daemon_only_and_comes_back_with_the_robots_hit() {
        let (daemon, harness) = crate::session::testing::pair();
        let one = Orders::take(&daemon, "r1", 1).expect("host 1's orders");
        let other = Orders::take(&daemon, "r2", 1).expect("another run's");
        let kill = FaultOrder { index: 3, kind: "kill".into(), tick: 200, seconds: 0.0, robots: vec![41, 44] };
        let serving = std::thread::spawn(move || {
            for _ in 0..1000 {
                if let Some(p) = one.next() {
                    let hit = p.order.as_ref().map(|o| o.robots[..1].to_vec()).unwrap_or_default();
                    p.answer(&FaultDone::Hit(hit));
                    return other.next().is_none();
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            false
        });
        // The daemon's queryable was declared after the harness connected: the order is asked
        // again until its declaration has come.
        assert_eq!(order(&harness, "r1", 1, &kill, Duration::from_secs(10)).expect("answered"), vec![41]);
        assert!(serving.join().expect("daemon thread"), "another run's orders hear nothing");
        let nobody = order(&harness, "r1", 2, &kill, Duration::from_millis(300)).expect_err("no host 2");
        assert!(matches!(nobody, OrderError::NoAnswer { host: 2, .. }), "{nobody}");
    }
}
