//! A host's gateway in a run across machines: it serves the host's share of the robots over
//! a local transport (the host's own iceoryx2 link, with every cell's auctioneer role) and
//! carries out what the world's side asks (`wire::Down`), one phase at a time: publish the
//! sets and answer the robots; gather their messages until the deadline and send them back
//! with the robots found gone and the bids published. The robots see a world as on one
//! machine; they never learn that the world is elsewhere.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::RobotId;
use protocol::relay::BidRelay;
use protocol::tick::{ToRobot, ToWorld, TransportError, WorldTransport};

use crate::carrier::{CarrierError, HostCarrier};
use crate::wire::{self, Down, Gather, Up, WireError};

/// How often the gateway asks `alive` whether to go on, busy or not (the world's side may
/// still send while the harness is gone).
const IDLE: Duration = Duration::from_millis(100);

/// How a gateway's run ended without error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// The world's side said the run is over.
    Ended,
    /// `stop` was set (a signal).
    Stopped,
    /// `alive` said no more (the harness is gone).
    Abandoned,
    /// The world's side carried out a `host-kill`: the caller is to kill the robots and
    /// itself at once.
    Killed,
}

/// Why a gateway's run failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("the robots' transport failed")]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Carrier(#[from] CarrierError),
    #[error(transparent)]
    Wire(#[from] WireError),
}

/// Serve robots `robots` over `link` (its slices hold them, robot `robots.start + i` at `i`)
/// for the world's side at the other end of `carrier`, until it ends the run, `stop` is set,
/// or `alive` (asked every 100 ms) says no.
pub fn serve<T: WorldTransport + BidRelay, C: HostCarrier>(
    link: &mut T,
    robots: Range<u32>,
    carrier: &mut C,
    stop: &AtomicBool,
    alive: &mut dyn FnMut() -> bool,
) -> Result<Served, ServeError> {
    let first = robots.start;
    let n = robots.len();
    let mut answers: Vec<Option<ToRobot>> = vec![None; n];
    let mut answered = vec![false; n];
    let mut waiting = vec![false; n];
    let mut taken: Vec<Option<Option<ToWorld>>> = vec![None; n];
    let mut bids = Vec::new();
    let mut asked = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Served::Stopped);
        }
        let got = carrier.recv(IDLE)?;
        if got.is_none() || asked.elapsed() >= IDLE {
            asked = Instant::now();
            if !alive() {
                return Ok(Served::Abandoned);
            }
        }
        let Some(bytes) = got else { continue };
        // A gathering's time counts from the arrival of what asked for it.
        let started = Instant::now();
        let (phase, within_us) = match wire::decode::<Down>(&bytes)? {
            Down::Answer { sets, answers: given, gather } => {
                if !sets.is_empty() {
                    link.publish_sets(&sets)?;
                }
                answers.fill(None);
                for (r, a) in given {
                    if let Some(slot) = r.checked_sub(first).and_then(|i| answers.get_mut(i as usize)) {
                        *slot = Some(a);
                    }
                }
                let answers = &answers;
                link.answer_all(&mut answered, |robot: RobotId, _: Option<&ToWorld>| {
                    robot.0.checked_sub(first).and_then(|i| answers.get(i as usize).copied().flatten())
                })?;
                // Asked to gather as well: the robots just answered.
                let Some(Gather { phase, within_us }) = gather else { continue };
                waiting.copy_from_slice(&answered);
                (phase, within_us)
            }
            Down::Collect { phase, waiting: awaited, within_us } => {
                waiting.fill(false);
                for r in awaited {
                    if let Some(w) = r.checked_sub(first).and_then(|i| waiting.get_mut(i as usize)) {
                        *w = true;
                    }
                }
                (phase, within_us)
            }
            Down::End => return Ok(Served::Ended),
            Down::Kill => return Ok(Served::Killed),
        };
        let deadline = started + Duration::from_micros(within_us);
        let missing = waiting.iter().filter(|w| **w).count();
        taken.fill(None);
        // Every message is taken as it comes: the world's side judges it. A long wait
        // still looks up: a signal, or the harness gone, ends it.
        let quit = AtomicBool::new(false);
        let mut looking = || {
            if stop.load(Ordering::Relaxed) || (asked.elapsed() >= IDLE && !alive()) {
                quit.store(true, Ordering::Relaxed);
            }
            if asked.elapsed() >= IDLE {
                asked = Instant::now();
            }
        };
        let outcome =
            link.collect(&mut waiting, missing, deadline, &quit, &mut looking, &mut taken, |_, m: Option<&ToWorld>| Some(m.copied()));
        match outcome {
            Ok(_) => {}
            Err(TransportError::Stopped) if stop.load(Ordering::Relaxed) => return Ok(Served::Stopped),
            Err(TransportError::Stopped) => return Ok(Served::Abandoned),
            Err(e) => return Err(e.into()),
        }
        let waited_us = started.elapsed().as_micros().min(u128::from(u64::MAX)) as u64;
        let mut messages = Vec::new();
        for (i, t) in taken.iter_mut().enumerate() {
            match t.take() {
                Some(m) => messages.push((first + i as u32, m)),
                // Silent and holding nothing: still running?
                None if !link.holds(RobotId(first + i as u32)) => link.check_silent(RobotId(first + i as u32)),
                None => {}
            }
        }
        let now = Instant::now();
        let gone = link
            .take_gone()
            .into_iter()
            .map(|(robot, at)| (robot.0, now.saturating_duration_since(at).as_micros().min(u128::from(u64::MAX)) as u64))
            .collect();
        bids.clear();
        link.drain_bids(&mut bids)?;
        let up = Up::Collected { phase, messages, gone, bids: std::mem::take(&mut bids), waited_us };
        carrier.send(wire::encode(&up))?;
    }
}
