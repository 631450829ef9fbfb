//! What carries the bytes of `wire` between the world's side and the hosts: Zenoh between
//! machines (`zenoh_carrier`, feature `multi-host`), channels in memory for tests
//! (`memory`). The world's side sees every extra host (1..); a host sees the world's side.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::Duration;

/// Why a message could not be carried.
#[derive(Debug, thiserror::Error)]
pub enum CarrierError {
    /// The other end is gone for good.
    #[error("the connection to {peer} is closed")]
    Closed { peer: String },
    /// The carrier itself failed.
    #[error("the connection to {peer} failed: {source}")]
    Failed {
        peer: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// The world's side: one connection to each extra host, hosts numbered from 1 as in
/// `Placement`.
pub trait WorldCarrier {
    /// Send `bytes` to host `host`.
    fn send(&mut self, host: usize, bytes: Vec<u8>) -> Result<(), CarrierError>;
    /// The next message from any host, with the host it came from, waiting up to `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<(usize, Vec<u8>)>, CarrierError>;
    /// The hosts found gone (their gateway's end closed: the process ended, the machine or
    /// the link failed) since the last call, each once.
    fn lost(&mut self) -> Vec<usize>;
}

/// A host's side: its connection to the world's side.
pub trait HostCarrier {
    fn send(&mut self, bytes: Vec<u8>) -> Result<(), CarrierError>;
    /// The next message from the world's side, waiting up to `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, CarrierError>;
}

/// The world's side of `memory`.
#[derive(Debug)]
pub struct MemoryWorld {
    down: Vec<Sender<Vec<u8>>>,
    up: Receiver<(usize, Vec<u8>)>,
    /// Each host's end still there, and whether its loss was told.
    there: Vec<(Arc<AtomicBool>, bool)>,
}

/// A host's side of `memory`.
#[derive(Debug)]
pub struct MemoryHost {
    host: usize,
    down: Receiver<Vec<u8>>,
    up: Sender<(usize, Vec<u8>)>,
    there: Arc<AtomicBool>,
}

impl Drop for MemoryHost {
    fn drop(&mut self) {
        self.there.store(false, Ordering::Release);
    }
}

/// Channels in memory between a world's side and `hosts` hosts (numbered 1..=hosts; the
/// returned vector holds host k at k - 1).
pub fn memory(hosts: usize) -> (MemoryWorld, Vec<MemoryHost>) {
    let (up_tx, up) = channel();
    let mut down = Vec::with_capacity(hosts);
    let mut ends = Vec::with_capacity(hosts);
    let mut there = Vec::with_capacity(hosts);
    for host in 1..=hosts {
        let (tx, rx) = channel();
        down.push(tx);
        let flag = Arc::new(AtomicBool::new(true));
        there.push((Arc::clone(&flag), false));
        ends.push(MemoryHost { host, down: rx, up: up_tx.clone(), there: flag });
    }
    (MemoryWorld { down, up, there }, ends)
}

impl WorldCarrier for MemoryWorld {
    fn send(&mut self, host: usize, bytes: Vec<u8>) -> Result<(), CarrierError> {
        let closed = || CarrierError::Closed { peer: format!("host {host}") };
        let tx = host.checked_sub(1).and_then(|i| self.down.get(i)).ok_or_else(closed)?;
        tx.send(bytes).map_err(|_| closed())
    }

    /// With every host's end gone, nothing comes: as over a network, that is a wait with
    /// nothing (`lost` tells which hosts went).
    fn recv(&mut self, timeout: Duration) -> Result<Option<(usize, Vec<u8>)>, CarrierError> {
        match self.up.recv_timeout(timeout) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => {
                std::thread::sleep(timeout);
                Ok(None)
            }
        }
    }

    fn lost(&mut self) -> Vec<usize> {
        let mut lost = Vec::new();
        for (i, (there, told)) in self.there.iter_mut().enumerate() {
            if !*told && !there.load(Ordering::Acquire) {
                *told = true;
                lost.push(i + 1);
            }
        }
        lost
    }
}

impl HostCarrier for MemoryHost {
    fn send(&mut self, bytes: Vec<u8>) -> Result<(), CarrierError> {
        self.up.send((self.host, bytes)).map_err(|_| CarrierError::Closed { peer: "the world's side".into() })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, CarrierError> {
        match self.down.recv_timeout(timeout) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(CarrierError::Closed { peer: "the world's side".into() }),
        }
    }
}
