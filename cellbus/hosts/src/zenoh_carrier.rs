//! The carrier between machines (feature `multi-host`): Zenoh publish-subscribe on keys that
//! carry the run's id, so one run's messages never reach another run. Host k's gateway takes
//! `gyreswarm/run/<run>/host/<k>/down` and puts on `.../up`; the world's side the reverse.
//! Puts block rather than drop under congestion (a phase's message is never lost on a
//! working link) and go out at once (`express`), not batched with later ones. What comes in
//! is queued by Zenoh's own thread and taken with a timeout.

use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use crate::carrier::{CarrierError, HostCarrier, WorldCarrier};
use crate::session::run_key;

/// The key host `host`'s messages of direction `way` (`down` or `up`) take in run `run`.
fn key(run: &str, host: usize, way: &str) -> String {
    run_key(run, &format!("host/{host}/{way}"))
}

fn failed(peer: &str) -> impl Fn(zenoh::Error) -> CarrierError + '_ {
    move |source| CarrierError::Failed { peer: peer.to_string(), source }
}

fn publisher(session: &Session, key: String, peer: &str) -> Result<Publisher<'static>, CarrierError> {
    session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::InteractiveHigh)
        .express(true)
        .wait()
        .map_err(failed(peer))
}

/// A subscriber whose samples go, tagged `tag`, into `tx`.
fn subscriber<T: Copy + Send + Sync + 'static>(
    session: &Session,
    key: String,
    tx: Sender<(T, Vec<u8>)>,
    tag: T,
    peer: &str,
) -> Result<Subscriber<()>, CarrierError> {
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            let _ = tx.send((tag, sample.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(failed(peer))
}

/// The world's side over Zenoh.
pub struct ZenohWorld {
    down: Vec<Publisher<'static>>,
    _up: Vec<Subscriber<()>>,
    rx: Receiver<(usize, Vec<u8>)>,
    /// The hosts whose loss was told.
    told: Vec<bool>,
}

impl std::fmt::Debug for ZenohWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohWorld").field("hosts", &self.down.len()).finish()
    }
}

impl ZenohWorld {
    /// The world's side of run `run` with `hosts` extra hosts, on `session`. Waits up to
    /// `patience` until every host's gateway takes its messages (a put before that would be
    /// lost): an error names the hosts that did not.
    pub fn open(session: &Session, run: &str, hosts: usize, patience: Duration) -> Result<ZenohWorld, CarrierError> {
        let (tx, rx) = channel();
        let mut down = Vec::with_capacity(hosts);
        let mut up = Vec::with_capacity(hosts);
        for host in 1..=hosts {
            let peer = format!("host {host}");
            up.push(subscriber(session, key(run, host, "up"), tx.clone(), host, &peer)?);
            down.push(publisher(session, key(run, host, "down"), &peer)?);
        }
        let until = Instant::now() + patience;
        for (i, p) in down.iter().enumerate() {
            let peer = format!("host {}", i + 1);
            while !p.matching_status().wait().map_err(failed(&peer))?.matching() {
                if Instant::now() >= until {
                    return Err(CarrierError::Closed {
                        peer: format!("{peer}: its gateway did not subscribe to `{}` within {} ms", p.key_expr(), patience.as_millis()),
                    });
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        let told = vec![false; down.len()];
        Ok(ZenohWorld { down, _up: up, rx, told })
    }
}

impl WorldCarrier for ZenohWorld {
    fn send(&mut self, host: usize, bytes: Vec<u8>) -> Result<(), CarrierError> {
        let peer = format!("host {host}");
        let p = host.checked_sub(1).and_then(|i| self.down.get(i)).ok_or_else(|| CarrierError::Closed { peer: peer.clone() })?;
        p.put(bytes).wait().map_err(failed(&peer))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<(usize, Vec<u8>)>, CarrierError> {
        match self.rx.recv_timeout(timeout) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(CarrierError::Closed { peer: "every host".into() }),
        }
    }

    /// A host is gone once its gateway's subscription is: Zenoh drops it when the host's
    /// session closes, at once for an ended process (its TCP connection closes), within the
    /// lease (`session::LEASE`) for a machine or link that went silent.
    fn lost(&mut self) -> Vec<usize> {
        let mut lost = Vec::new();
        for (i, p) in self.down.iter().enumerate() {
            if !self.told[i] && p.matching_status().wait().is_ok_and(|m| !m.matching()) {
                self.told[i] = true;
                lost.push(i + 1);
            }
        }
        lost
    }
}

/// Host k's gateway over Zenoh.
pub struct ZenohHost {
    up: Publisher<'static>,
    _down: Subscriber<()>,
    rx: Receiver<((), Vec<u8>)>,
}

impl std::fmt::Debug for ZenohHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohHost").field("up", &self.up.key_expr().as_str()).finish()
    }
}

impl ZenohHost {
    /// Host `host`'s side of run `run`, on `session`: it takes the world's messages from now
    /// on (declare it before the world's side opens).
    pub fn open(session: &Session, run: &str, host: usize) -> Result<ZenohHost, CarrierError> {
        let peer = "the world's side";
        let (tx, rx) = channel();
        let down = subscriber(session, key(run, host, "down"), tx, (), peer)?;
        let up = publisher(session, key(run, host, "up"), peer)?;
        Ok(ZenohHost { up, _down: down, rx })
    }
}

impl HostCarrier for ZenohHost {
    fn send(&mut self, bytes: Vec<u8>) -> Result<(), CarrierError> {
        self.up.put(bytes).wait().map_err(failed("the world's side"))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, CarrierError> {
        match self.rx.recv_timeout(timeout) {
            Ok((_, m)) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(CarrierError::Closed { peer: "the world's side".into() }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_cross_between_the_world_and_two_hosts_in_order_and_only_within_their_run() {
        // Both hosts' gateways in one daemon session; the world's session connects to it.
        let (daemon, harness) = crate::session::testing::pair();
        let mut one = ZenohHost::open(&daemon, "r1", 1).expect("host 1");
        let mut two = ZenohHost::open(&daemon, "r1", 2).expect("host 2");
        let mut other_run = ZenohHost::open(&daemon, "r2", 1).expect("another run's host 1");
        let mut world = ZenohWorld::open(&harness, "r1", 2, Duration::from_secs(10)).expect("world side");
        for i in 0..50u8 {
            world.send(1, vec![1, i]).expect("send");
            world.send(2, vec![2, i]).expect("send");
        }
        let t = Duration::from_secs(5);
        for i in 0..50u8 {
            assert_eq!(one.recv(t).expect("recv"), Some(vec![1, i]));
            assert_eq!(two.recv(t).expect("recv"), Some(vec![2, i]));
        }
        assert_eq!(other_run.recv(Duration::from_millis(200)).expect("recv"), None, "another run hears nothing");
        two.send(vec![9]).expect("send");
        assert_eq!(world.recv(t).expect("recv"), Some((2, vec![9])));
        let _ = other_run.send(vec![7]);
        assert_eq!(world.recv(Duration::from_millis(200)).expect("recv"), None, "nothing of another run comes in");
    }
}
