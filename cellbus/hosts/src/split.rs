//! The world's side of a run across machines: one `WorldTransport` over the robots of this
//! machine (a local transport, with its own gateway for the cell buses) and those of the
//! extra hosts (reached through a `WorldCarrier`), so the one world driver runs a swarm that
//! spans machines as it runs one on a single machine.
//!
//! For an extra host the world's side keeps what its gateway holds: each robot's request, as
//! the host's last `Up::Collected` said. A phase's answers go to a host in one
//! `Down::Answer`; a `collect` sends each host with awaited robots one `Down::Collect` with
//! the time left to the deadline, waits for this machine's robots, then for each host's
//! `Up::Collected` (up to the deadline and `grace` beyond, for the way back). A reply that
//! comes later still counts: its messages are held and judged at the next `collect`, as a
//! late message on one machine is. After a tick (`end_tick`) the bids of every host make
//! each cell's set (`relay::round_sets`); this machine's gateway publishes them at once, the
//! extra hosts' get them with the next tick's answers.
//!
//! Host faults are carried out here. A `host-partition` cuts a host off on ticks: it is sent
//! nothing and nothing it sends is taken, so its robots, answered nothing, are misses (u = 0)
//! and keep their requests held. When it heals, the held requests are answered with that
//! tick's samples, which brings the robots back into step, and the host first gets the bid
//! sets it was owed when the cut began (the rounds its robots bid in last), so every robot
//! finds its set. Played on ticks, a partition gives the same files whichever hosts the other
//! robots run on. A `host-delay` holds every message to and from the host for its
//! milliseconds of wall time, in order.

use std::collections::VecDeque;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::RobotId;
use protocol::latency::WorldHops;
use protocol::msg::Bid;
use protocol::relay::{BidRelay, RoundSet, round_sets};
use protocol::tick::{Gone, HostFault, ToRobot, ToWorld, TransportError, WorldTransport};

use crate::carrier::{CarrierError, WorldCarrier};
use crate::placement::Placement;
use crate::wire::{self, Down, Gather, Up};

/// How long past a phase's deadline the world's side still waits for a host's reply by
/// default (`Split::grace`): the way back over the network.
pub const GRACE: Duration = Duration::from_millis(200);

/// How often a wait for the hosts looks up (stop flag, heartbeat, hosts gone).
const SLICE: Duration = Duration::from_millis(50);

/// How long a `host-kill` waits to find its host gone before it counts it gone anyway.
pub const KILL_PATIENCE: Duration = Duration::from_secs(5);

/// The world's side of a run over several hosts.
#[derive(Debug)]
pub struct Split<L, C> {
    local: L,
    /// This machine's robots: `0..local_len`.
    local_len: usize,
    /// Each extra host's robots, host k at k - 1.
    hosts: Vec<Range<u32>>,
    /// Each extra host found gone (killed, or its gateway's end closed): it is asked nothing
    /// more, and its robots are gone.
    dead: Vec<bool>,
    carrier: C,
    /// Each robot's request as its host's gateway holds it (extra hosts' robots only; None
    /// when not held, `Some(None)` for a message that is none of the protocol).
    held: Vec<Option<Option<ToWorld>>>,
    /// Extra hosts' robots found gone, not yet taken.
    gone: Vec<Gone>,
    /// The extra hosts' bids since the last tick's end.
    bids: Vec<Bid>,
    /// The sets for the extra hosts, sent with the next answers.
    sets: Vec<RoundSet>,
    /// The number of the latest `Down::Collect`.
    phase: u64,
    grace: Duration,
    /// A failure in `end_tick` (which cannot return one), returned by the next call.
    failed: Option<TransportError>,
    ended: bool,
    /// What crossed, for `measured`: each host's round of a phase, the same less the host's
    /// own wait, and the messages and bytes both ways.
    hops: WorldHops,
    /// Each extra host's partitions in force (they nest).
    cut: Vec<u32>,
    /// The sets a host was owed when it was cut off, sent with its first answers after.
    owed: Vec<Option<Vec<RoundSet>>>,
    /// What a cut-off host's gateway sent during the cut (sent before it, late): its
    /// requests stand once it heals, as a robot's last message stays on one machine.
    kept: Vec<Vec<Up>>,
    /// Replies of a healed host to take at the next `collect`.
    backlog: Vec<Up>,
    /// Each extra host's delays in force, in milliseconds (the longest holds).
    delays: Vec<Vec<u64>>,
    /// Messages to each extra host held back by a delay: when each is due, in order.
    outbox: Vec<VecDeque<(Instant, Vec<u8>)>>,
    /// Messages from each extra host held back by a delay.
    inbox: Vec<VecDeque<(Instant, Vec<u8>)>>,
    /// The deadline of a phase: with it, answers ask the host to gather the replies at once
    /// (`Gather`), so a phase needs no `Down::Collect`.
    deadline: Option<Duration>,
    /// Each host's gathering asked for with its answers: its phase, and when.
    gathering: Vec<Option<(u64, Instant)>>,
}

fn carried(e: impl std::error::Error + Send + Sync + 'static) -> TransportError {
    TransportError::Failed(Box::new(e))
}

impl<L: WorldTransport + BidRelay, C: WorldCarrier> Split<L, C> {
    /// The transport for the robots of `placement`: `local` serves this machine's (robots
    /// `placement.robots_on(0)`, which start at 0), `carrier` reaches the others.
    pub fn new(local: L, placement: &Placement, carrier: C) -> Split<L, C> {
        let n = (0..placement.hosts()).map(|h| placement.robots_on(h).end).max().unwrap_or(0) as usize;
        let extra = placement.hosts().saturating_sub(1);
        Split {
            local,
            local_len: placement.robots_on(0).len(),
            hosts: (1..placement.hosts()).map(|h| placement.robots_on(h)).collect(),
            dead: vec![false; extra],
            carrier,
            held: vec![None; n],
            gone: Vec::new(),
            bids: Vec::new(),
            sets: Vec::new(),
            phase: 0,
            grace: GRACE,
            failed: None,
            ended: false,
            hops: WorldHops::default(),
            cut: vec![0; extra],
            owed: vec![None; extra],
            kept: vec![Vec::new(); extra],
            backlog: Vec::new(),
            delays: vec![Vec::new(); extra],
            outbox: vec![VecDeque::new(); extra],
            inbox: vec![VecDeque::new(); extra],
            deadline: None,
            gathering: vec![None; extra],
        }
    }

    /// Answers ask each host to gather its robots' replies at once, within `deadline` of
    /// their arrival (the driver's command deadline): one message to a host per phase, not
    /// two, and the host does not wait for the second.
    pub fn gather_within(mut self, deadline: Duration) -> Self {
        self.deadline = Some(deadline);
        self
    }

    /// Send `down` to host `host`, counted (after what a delay holds for it, if any). A host
    /// whose end is closed is gone (its robots with it), not a failure of the run.
    fn send(&mut self, host: usize, down: &Down) -> Result<(), TransportError> {
        let bytes = wire::encode(down);
        self.hops.host_messages += 1;
        self.hops.host_bytes += bytes.len() as u64;
        let h = host - 1;
        let delay = self.delay(h);
        if delay.is_zero() && self.outbox[h].is_empty() {
            return self.put(host, bytes);
        }
        let due = self.outbox[h].back().map_or(Instant::now() + delay, |(last, _)| (*last).max(Instant::now() + delay));
        self.outbox[h].push_back((due, bytes));
        self.flush()
    }

    /// Hand `bytes` to the carrier for `host`.
    fn put(&mut self, host: usize, bytes: Vec<u8>) -> Result<(), TransportError> {
        match self.carrier.send(host, bytes) {
            Ok(()) => Ok(()),
            Err(CarrierError::Closed { .. }) => {
                self.mark_lost(host - 1, Instant::now());
                Ok(())
            }
            Err(e) => Err(carried(e)),
        }
    }

    /// The delay in force for extra host `h` (0-based).
    fn delay(&self, h: usize) -> Duration {
        Duration::from_millis(self.delays[h].iter().copied().max().unwrap_or(0))
    }

    /// Send the delayed messages that are due.
    fn flush(&mut self) -> Result<(), TransportError> {
        let now = Instant::now();
        for h in 0..self.outbox.len() {
            while self.outbox[h].front().is_some_and(|(due, _)| *due <= now) {
                let Some((_, bytes)) = self.outbox[h].pop_front() else { break };
                if self.dead[h] {
                    self.outbox[h].clear();
                    break;
                }
                self.put(h + 1, bytes)?;
            }
        }
        Ok(())
    }

    /// Wait until every delayed message is sent.
    fn flush_all(&mut self) -> Result<(), TransportError> {
        while let Some(due) = self.outbox.iter().filter_map(|q| q.front().map(|m| m.0)).min() {
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
            self.flush()?;
        }
        Ok(())
    }

    /// The next message from a host, waiting up to `wait`: one a delay held that is due, or
    /// one the carrier brings (held back in turn if its host is delayed). Delayed messages
    /// to the hosts go out as they fall due meanwhile.
    fn recv(&mut self, wait: Duration) -> Result<Option<(usize, Vec<u8>)>, TransportError> {
        let end = Instant::now() + wait;
        loop {
            self.flush()?;
            let now = Instant::now();
            if let Some(h) = (0..self.inbox.len()).find(|&h| self.inbox[h].front().is_some_and(|(due, _)| *due <= now)) {
                return Ok(self.inbox[h].pop_front().map(|(_, bytes)| (h + 1, bytes)));
            }
            let next = self.outbox.iter().chain(&self.inbox).filter_map(|q| q.front().map(|m| m.0)).min();
            let until = next.map_or(end, |due| due.min(end));
            match self.carrier.recv(until.saturating_duration_since(now)).map_err(carried)? {
                Some((host, bytes)) => {
                    let Some(h) = host.checked_sub(1).filter(|&h| h < self.inbox.len()) else { return Ok(Some((host, bytes))) };
                    let delay = self.delay(h);
                    if delay.is_zero() && self.inbox[h].is_empty() {
                        return Ok(Some((host, bytes)));
                    }
                    let came = Instant::now();
                    let due = self.inbox[h].back().map_or(came + delay, |(last, _)| (*last).max(came + delay));
                    self.inbox[h].push_back((due, bytes));
                }
                None if Instant::now() >= end => return Ok(None),
                None => {}
            }
        }
    }

    /// Wait this long past a deadline for a host's reply.
    pub fn grace(mut self, grace: Duration) -> Self {
        self.grace = grace;
        self
    }

    /// The transport of this machine's robots.
    pub fn local(&mut self) -> &mut L {
        &mut self.local
    }

    /// Tell every extra host the run is over. (A host whose world's side vanished without
    /// it ends too: its control session says so.)
    pub fn finish(&mut self) -> Result<(), TransportError> {
        if self.ended {
            return Ok(());
        }
        self.ended = true;
        // The end is the daemon's business, not the run's data: a cut-off host is told too.
        for host in 1..=self.hosts.len() {
            if !self.dead[host - 1] {
                self.send(host, &Down::End)?;
            }
        }
        self.flush_all()
    }

    /// Host `h` (0-based) is gone, found at `at`: its robots are gone then, and it is asked
    /// nothing more.
    fn mark_lost(&mut self, h: usize, at: Instant) {
        if std::mem::replace(&mut self.dead[h], true) {
            return;
        }
        tracing::warn!(host = h + 1, robots = ?self.hosts[h], "a host is gone: its robots are counted lost");
        for r in self.hosts[h].clone() {
            self.held[r as usize] = None;
            self.gone.push((RobotId(r), at));
        }
    }

    /// The hosts the carrier found gone since it was last asked, marked lost now; their
    /// numbers (0-based).
    fn poll_lost(&mut self) -> Vec<usize> {
        let now = Instant::now();
        let lost: Vec<usize> = self.carrier.lost().into_iter().filter_map(|k| k.checked_sub(1)).filter(|&h| h < self.dead.len()).collect();
        for &h in &lost {
            self.mark_lost(h, now);
        }
        lost
    }

    fn check(&mut self) -> Result<(), TransportError> {
        self.failed.take().map_or(Ok(()), Err)
    }

    /// Take one host's reply: its messages judged by `accept` (held either way), its gone
    /// robots and its bids. Returns the reply's phase and how long the host waited for its
    /// robots.
    fn take<A, G: Fn(RobotId, Option<&ToWorld>) -> Option<A>>(
        &mut self,
        up: Up,
        waiting: &mut [bool],
        taken: &mut [Option<A>],
        tally: &mut (usize, usize),
        accept: &G,
        came: Instant,
    ) -> (u64, Duration) {
        let Up::Collected { phase, messages, gone, bids, waited_us } = up;
        for (r, message) in messages {
            let i = r as usize;
            if i < self.local_len || i >= self.held.len() {
                tracing::warn!(robot = r, "a host sent a message for a robot it does not run; ignored");
                continue;
            }
            let a = accept(RobotId(r), message.as_ref());
            let took = a.is_some();
            if let (Some(a), Some(slot)) = (a, taken.get_mut(i)) {
                *slot = Some(a);
            }
            self.held[i] = Some(message);
            if waiting[i] {
                waiting[i] = false;
                tally.0 -= 1;
                tally.1 += usize::from(!took);
            }
        }
        for (r, ago_us) in gone {
            let i = r as usize;
            if i >= self.local_len && i < self.held.len() {
                if waiting[i] {
                    waiting[i] = false;
                    tally.0 -= 1;
                }
                self.held[i] = None;
                self.gone.push((RobotId(r), came.checked_sub(Duration::from_micros(ago_us)).unwrap_or(came)));
            }
        }
        self.bids.extend(bids);
        (phase, Duration::from_micros(waited_us))
    }
}

impl<L: WorldTransport + BidRelay, C: WorldCarrier> WorldTransport for Split<L, C> {
    fn answer_all<F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync>(
        &mut self,
        answered: &mut [bool],
        answer: F,
    ) -> Result<usize, TransportError> {
        self.check()?;
        // The extra hosts first: their robots' way is the longer one, and this machine's
        // robots, once woken, take the cores.
        let mut count = 0;
        for h in 0..self.hosts.len() {
            let mut answers = Vec::new();
            for r in self.hosts[h].clone() {
                answered[r as usize] = false;
            }
            // A host cut off is answered nothing: its requests stay held.
            if self.dead[h] || self.cut[h] > 0 {
                continue;
            }
            for r in self.hosts[h].clone() {
                let i = r as usize;
                let Some(request) = &self.held[i] else { continue };
                if let Some(a) = answer(RobotId(r), request.as_ref()) {
                    answers.push((r, a));
                    self.held[i] = None;
                    answered[i] = true;
                }
            }
            count += answers.len();
            // Healed: the sets owed from before the cut (its robots bid in no later round).
            let sets = self.owed[h].take().unwrap_or_else(|| self.sets.clone());
            // Nothing to say: the host's robots are not woken for nothing.
            if answers.is_empty() && sets.is_empty() {
                continue;
            }
            // The replies are gathered at once, but to a `Stop` (none come).
            let gather = match self.deadline {
                Some(d) if !answers.is_empty() && !answers.iter().any(|(_, a)| matches!(a, ToRobot::Stop)) => {
                    self.phase += 1;
                    let within_us = d.as_micros().min(u128::from(u64::MAX)) as u64;
                    Some(Gather { phase: self.phase, within_us })
                }
                _ => None,
            };
            let asked = Instant::now();
            self.send(h + 1, &Down::Answer { sets, answers, gather })?;
            self.gathering[h] = gather.map(|g| (g.phase, asked));
        }
        self.sets.clear();
        count += self.local.answer_all(&mut answered[..self.local_len], &answer)?;
        Ok(count)
    }

    fn collect<A: Send, F: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync>(
        &mut self,
        waiting: &mut [bool],
        _missing: usize,
        deadline: Instant,
        stop: &AtomicBool,
        waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: F,
    ) -> Result<usize, TransportError> {
        self.check()?;
        self.phase += 1;
        let phase = self.phase;
        let within_us = deadline.saturating_duration_since(Instant::now()).as_micros().min(u128::from(u64::MAX)) as u64;
        // (awaited and not yet heard from, heard from but not taken) among the extra hosts'.
        let mut tally = (0usize, 0usize);
        // Each host asked: for which phase, and when.
        let mut pending: Vec<Option<(u64, Instant)>> = vec![None; self.hosts.len()];
        // A healed host's replies from before (its robots' requests): taken first, their
        // bids (of rounds long past) left out.
        for mut up in std::mem::take(&mut self.backlog) {
            let Up::Collected { bids, .. } = &mut up;
            bids.clear();
            self.take(up, waiting, taken, &mut tally, &accept, Instant::now());
        }
        // Robots of a host cut off are not asked: they miss.
        let mut cut_off = 0;
        for (h, asked) in pending.iter_mut().enumerate() {
            // Asked with the answers already?
            let gathering = self.gathering[h].take();
            if self.dead[h] {
                continue;
            }
            if self.cut[h] > 0 {
                for r in self.hosts[h].clone() {
                    cut_off += usize::from(std::mem::replace(&mut waiting[r as usize], false));
                }
                continue;
            }
            let awaited: Vec<u32> = self.hosts[h].clone().filter(|&r| waiting[r as usize]).collect();
            if awaited.is_empty() {
                continue;
            }
            let count = awaited.len();
            if let Some(asked_with) = gathering {
                tally.0 += count;
                *asked = Some(asked_with);
                continue;
            }
            self.send(h + 1, &Down::Collect { phase, waiting: awaited, within_us })?;
            if self.dead[h] {
                // Found gone as it was asked: its robots are not awaited.
                self.hosts[h].clone().for_each(|r| waiting[r as usize] = false);
                continue;
            }
            tally.0 += count;
            *asked = Some((phase, Instant::now()));
        }
        let local_missing = waiting[..self.local_len].iter().filter(|w| **w).count();
        let local = self.local.collect(
            &mut waiting[..self.local_len],
            local_missing,
            deadline,
            stop,
            waiting_still,
            &mut taken[..self.local_len],
            &accept,
        )?;
        let until = deadline + self.grace;
        loop {
            // Replies that are in already are taken, also once every host has answered.
            let now = Instant::now();
            let wait = if pending.iter().any(Option::is_some) && now < until { (until - now).min(SLICE) } else { Duration::ZERO };
            match self.recv(wait)? {
                Some((host, _)) if host.checked_sub(1).and_then(|h| self.dead.get(h)).is_none_or(|&dead| dead) => {
                    tracing::debug!(host, "a message from a host that is gone, or none of the run's; ignored");
                }
                Some((host, bytes)) => {
                    let came = Instant::now();
                    self.hops.host_messages += 1;
                    self.hops.host_bytes += bytes.len() as u64;
                    let up: Up = wire::decode(&bytes).map_err(carried)?;
                    if self.cut[host - 1] > 0 {
                        // Sent before the cut (nothing is asked during it): kept until it heals.
                        self.kept[host - 1].push(up);
                        continue;
                    }
                    let (replied, waited) = self.take(up, waiting, taken, &mut tally, &accept, came);
                    if let Some(p) = host.checked_sub(1).and_then(|h| pending.get_mut(h))
                        && let Some((wanted, asked)) = *p
                        && replied == wanted
                    {
                        *p = None;
                        let round = came.saturating_duration_since(asked);
                        let ns = |d: Duration| d.as_nanos().min(u128::from(u64::MAX)) as u64;
                        self.hops.host_round.record(ns(round));
                        self.hops.host_link.record(ns(round.saturating_sub(waited)));
                    }
                }
                None if wait.is_zero() => break,
                // A slice with nothing: is a host that owes a reply gone?
                None => {
                    for h in self.poll_lost() {
                        pending[h] = None;
                        for r in self.hosts[h].clone() {
                            if std::mem::replace(&mut waiting[r as usize], false) {
                                tally.0 -= 1;
                            }
                        }
                    }
                }
            }
            if stop.load(Ordering::Relaxed) {
                return Err(TransportError::Stopped);
            }
            waiting_still();
        }
        Ok(local + tally.0 + tally.1 + cut_off)
    }

    fn holds(&self, robot: RobotId) -> bool {
        let i = robot.index();
        if i < self.local_len { self.local.holds(robot) } else { self.held.get(i).is_some_and(Option::is_some) }
    }

    fn check_silent(&mut self, robot: RobotId) {
        // An extra host's gateway checks its silent robots itself, at the end of each phase.
        if robot.index() < self.local_len {
            self.local.check_silent(robot);
        }
    }

    fn gone_pending(&self) -> usize {
        self.local.gone_pending() + self.gone.len()
    }

    fn take_gone(&mut self) -> Vec<Gone> {
        let mut gone = self.local.take_gone();
        gone.append(&mut self.gone);
        gone.sort_by_key(|g| g.1);
        gone
    }

    fn end_tick(&mut self) {
        self.local.end_tick();
        let mut bids = Vec::new();
        if let Err(e) = self.local.drain_bids(&mut bids) {
            self.failed = Some(e);
            return;
        }
        bids.append(&mut self.bids);
        if bids.is_empty() {
            return;
        }
        let sets = round_sets(&bids);
        if let Err(e) = self.local.publish_sets(&sets) {
            self.failed = Some(e);
        }
        self.sets = sets;
    }

    /// A `host-kill`: tell the host to die, then wait (up to `KILL_PATIENCE`) until the
    /// carrier finds it gone; its robots are gone from then on. A `host-partition` and a
    /// `host-delay` start or end (see the module's account).
    fn host_fault(&mut self, fault: HostFault) -> Result<Option<Vec<RobotId>>, TransportError> {
        self.check()?;
        let (HostFault::Kill { host }
        | HostFault::Partition { host }
        | HostFault::Heal { host }
        | HostFault::Delay { host, .. }
        | HostFault::DelayEnd { host, .. }) = fault;
        let Some(h) = (host as usize).checked_sub(1).filter(|&h| h < self.hosts.len()) else { return Ok(None) };
        if self.dead[h] {
            return Ok(Some(Vec::new()));
        }
        let robots = || self.hosts[h].clone().map(RobotId).collect();
        match fault {
            HostFault::Kill { .. } => {}
            HostFault::Partition { .. } => {
                self.cut[h] += 1;
                if self.cut[h] == 1 {
                    // What the end of the tick before made for it, the host gets when it heals.
                    self.owed[h] = Some(self.sets.clone());
                    tracing::info!(host, "the host is cut off");
                }
                return Ok(Some(robots()));
            }
            HostFault::Heal { .. } => {
                self.cut[h] = self.cut[h].saturating_sub(1);
                if self.cut[h] == 0 {
                    self.backlog.append(&mut self.kept[h]);
                    tracing::info!(host, "the host's partition heals");
                }
                return Ok(Some(Vec::new()));
            }
            HostFault::DelayEnd { ms, .. } => {
                if let Some(i) = self.delays[h].iter().position(|&d| d == ms) {
                    self.delays[h].remove(i);
                }
                return Ok(Some(Vec::new()));
            }
            HostFault::Delay { ms, .. } => {
                self.delays[h].push(ms);
                return Ok(Some(robots()));
            }
        }
        self.send(h + 1, &Down::Kill)?;
        let until = Instant::now() + KILL_PATIENCE;
        while !self.dead[h] {
            self.flush()?;
            self.poll_lost();
            if !self.dead[h] && Instant::now() >= until {
                tracing::warn!(
                    host,
                    "the killed host was not found gone within {} s; its robots are counted lost",
                    KILL_PATIENCE.as_secs()
                );
                self.mark_lost(h, Instant::now());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(Some(self.hosts[h].clone().map(RobotId).collect()))
    }

    fn measured(&mut self, hops: &mut WorldHops) {
        self.local.measured(hops);
        hops.host_round.merge(&self.hops.host_round);
        hops.host_link.merge(&self.hops.host_link);
        hops.host_messages += self.hops.host_messages;
        hops.host_bytes += self.hops.host_bytes;
        self.hops = WorldHops::default();
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicBool;
    use std::time::Duration;

    use cellbus::ipc::robot::{End, conformance_robot};
    use cellbus::ipc::{RunNamespace, WorldLink};
    use cellbus::testing::{self, Log, ROBOTS};

    use super::*;
    use crate::carrier::memory;
    use crate::placement::HostShare;
    use crate::serve::{Served, serve};

    /// A host's namespace, removed on drop (also when the test fails).
    struct Scratch(RunNamespace);

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = self.0.remove();
        }
    }

    fn scratch(tag: &str) -> Scratch {
        let ns = RunNamespace::new(&format!("hst{}{tag}", std::process::id()), ROBOTS, 2);
        let _ = ns.remove();
        ns.create_root().expect("root");
        Scratch(ns)
    }

    #[test]
    fn a_swarm_split_over_two_hosts_passes_the_conformance_suite_with_cells_spanning_both() {
        // Robots 0..3 here and 3..6 on the other host: each cell (even ids, odd ids) has
        // members on both, so every bid set is made of both hosts' bids.
        let placement = Placement::of(ROBOTS, &["tcp/127.0.0.1:7447=3".parse::<HostShare>().expect("share")]).expect("placement");
        let (here, there) = (scratch("a"), scratch("b"));
        let (world_end, mut host_ends) = memory(1);
        let mut host_end = host_ends.remove(0);
        let local = WorldLink::create_for(&here.0, placement.robots_on(0), true, || {}).expect("this machine's link");
        let log = Log::default();
        let stop = AtomicBool::new(false);
        let (played, served, ends) = std::thread::scope(|scope| {
            let other = placement.robots_on(1);
            let (stop_ref, there_ns) = (&stop, &there.0);
            // The robots start once both links exist, as a host daemon starts them.
            let (made, ready) = std::sync::mpsc::channel();
            let gateway = scope.spawn(move || {
                let mut link = WorldLink::create_for(there_ns, other.clone(), true, || {}).expect("the other host's link");
                let _ = made.send(());
                serve(&mut link, other, &mut host_end, stop_ref, &mut || !stop_ref.load(Ordering::Relaxed)).map_err(|e| e.to_string())
            });
            ready.recv_timeout(Duration::from_secs(20)).expect("the other host's link is made");
            let robots: Vec<_> = (0..ROBOTS)
                .map(|r| {
                    let ns = if placement.host_of(RobotId(r)) == Some(0) { &here.0 } else { &there.0 };
                    let (log, stop) = (&log, &stop);
                    scope.spawn(move || conformance_robot(ns, r, log, stop))
                })
                .collect();
            // Answers ask the other host to gather the replies at once, as in a real run.
            let mut world = Split::new(local, &placement, world_end).gather_within(Duration::from_secs(20));
            let played = testing::play(&mut world, &log, Duration::from_secs(20));
            let finished = world.finish();
            if played.is_err() || finished.is_err() {
                stop.store(true, Ordering::Relaxed);
            }
            let ends: Vec<_> = robots.into_iter().map(|t| t.join().expect("robot thread").map_err(|e| e.to_string())).collect();
            let served = gateway.join().expect("gateway thread");
            (played, served, ends)
        });
        played.unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(served, Ok(Served::Ended), "the other host's gateway ends when the run does");
        assert!(ends.iter().all(|e| matches!(e, Ok(End::Stopped))), "every robot ends at Stop: {ends:?}");
    }
    /// A transport of no robots of its own, for tests of what the hosts do.
    struct Nobody;

    impl WorldTransport for Nobody {
        fn answer_all<F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync>(
            &mut self,
            _: &mut [bool],
            _: F,
        ) -> Result<usize, TransportError> {
            Ok(0)
        }

        fn collect<A: Send, F: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync>(
            &mut self,
            _: &mut [bool],
            _: usize,
            _: Instant,
            _: &AtomicBool,
            _: &mut dyn FnMut(),
            _: &mut [Option<A>],
            _: F,
        ) -> Result<usize, TransportError> {
            Ok(0)
        }

        fn holds(&self, _: RobotId) -> bool {
            false
        }

        fn check_silent(&mut self, _: RobotId) {}

        fn gone_pending(&self) -> usize {
            0
        }

        fn take_gone(&mut self) -> Vec<Gone> {
            Vec::new()
        }
    }

    impl BidRelay for Nobody {
        fn drain_bids(&mut self, _: &mut Vec<Bid>) -> Result<(), TransportError> {
            Ok(())
        }

        fn publish_sets(&mut self, _: &[RoundSet]) -> Result<(), TransportError> {
            Ok(())
        }
    }

    #[test]
    fn a_killed_host_and_one_that_vanished_have_their_robots_gone_and_are_asked_nothing_more() {
        use crate::carrier::HostCarrier;
        // Robots 0..3 here (none of them runs), 3..6 on host 1, 6..9 on host 2.
        let shares: Vec<HostShare> = ["tcp/127.0.0.1:1=3", "tcp/127.0.0.1:2=3"].iter().map(|s| s.parse().expect("share")).collect();
        let placement = Placement::of(9, &shares).expect("placement");
        let (world_end, mut host_ends) = memory(2);
        let (mut two, mut one) = (host_ends.pop().expect("host 2"), host_ends.pop().expect("host 1"));
        // Host 1's gateway: it dies at Kill, saying what it was told.
        let gateway = std::thread::spawn(move || {
            loop {
                match one.recv(Duration::from_secs(20)) {
                    Ok(Some(bytes)) => {
                        if wire::decode::<Down>(&bytes).ok() == Some(Down::Kill) {
                            return true;
                        }
                    }
                    _ => return false,
                }
            }
        });
        let mut split = Split::new(Nobody, &placement, world_end);
        assert_eq!(split.host_fault(HostFault::Kill { host: 3 }).expect("no error"), None, "there is no host 3");
        let hit = split.host_fault(HostFault::Kill { host: 1 }).expect("the kill");
        assert!(gateway.join().expect("gateway"), "host 1 was told to die");
        assert_eq!(hit, Some((3..6).map(RobotId).collect::<Vec<_>>()));
        assert_eq!(split.host_fault(HostFault::Kill { host: 1 }).expect("again"), Some(Vec::new()), "a dead host hits nobody");
        let gone: Vec<u32> = split.take_gone().iter().map(|g| g.0.0).collect();
        assert_eq!(gone, [3, 4, 5]);
        // Host 1 is answered nothing, host 2 still is.
        split.held[4] = Some(None);
        split.held[7] = Some(None);
        let mut answered = vec![false; 9];
        let stop = AtomicBool::new(false);
        let count = split.answer_all(&mut answered, |_: RobotId, _: Option<&ToWorld>| Some(ToRobot::Stop)).expect("answers");
        assert_eq!((count, answered[4], answered[7]), (1, false, true));
        assert!(matches!(two.recv(Duration::from_secs(5)).ok().flatten().map(|b| wire::decode::<Down>(&b)), Some(Ok(Down::Answer { .. }))));
        // Host 2 vanishes while its robots are awaited: the wait ends with them gone.
        drop(two);
        let mut waiting = vec![true; 9];
        let mut taken: Vec<Option<()>> = vec![None; 9];
        let deadline = Instant::now() + Duration::from_secs(2);
        let missing = split
            .collect(&mut waiting, 9, deadline, &stop, &mut || {}, &mut taken, |_: RobotId, _: Option<&ToWorld>| Some(()))
            .expect("collect");
        assert_eq!(missing, 0, "no host's robot is awaited any more");
        assert!(waiting[6..].iter().all(|w| !w));
        let gone: Vec<u32> = split.take_gone().iter().map(|g| g.0.0).collect();
        assert_eq!(gone, [6, 7, 8]);
        assert!(split.finish().is_ok(), "the end goes to no dead host");
    }

    /// Host 1's next message, if one comes within `wait`.
    fn next(host: &mut crate::carrier::MemoryHost, wait: Duration) -> Option<Down> {
        use crate::carrier::HostCarrier;
        host.recv(wait).ok().flatten().map(|b| wire::decode::<Down>(&b).expect("a Down"))
    }

    #[test]
    fn a_host_cut_off_is_told_nothing_misses_and_on_healing_gets_the_sets_it_was_owed_and_its_answers() {
        use crate::carrier::HostCarrier;
        use protocol::CellId;
        use protocol::msg::Command;
        // Robots 0..3 here (none of them runs), 3..6 on host 1, 6..9 on host 2.
        let shares: Vec<HostShare> = ["tcp/127.0.0.1:1=3", "tcp/127.0.0.1:2=3"].iter().map(|s| s.parse().expect("share")).collect();
        let placement = Placement::of(9, &shares).expect("placement");
        let (world_end, mut host_ends) = memory(2);
        let (mut two, mut one) = (host_ends.pop().expect("host 2"), host_ends.pop().expect("host 1"));
        let mut split = Split::new(Nobody, &placement, world_end);
        let set = |round| RoundSet { cell: CellId(1), round, bids: Vec::new() };
        let command = |robot, tick| Some(ToWorld::Command(Command::quiet(RobotId(robot), tick)));
        // The end of tick 9 made round 9's set; host 1 is cut off from tick 10.
        split.sets = vec![set(9)];
        assert_eq!(split.host_fault(HostFault::Partition { host: 1 }).expect("cut"), Some((3..6).map(RobotId).collect()));
        for r in 3..9 {
            split.held[r] = Some(command(r as u32, 9));
        }
        let stop = AtomicBool::new(false);
        let sample = |_: RobotId, _: Option<&ToWorld>| Some(ToRobot::Idle { tick: 10 });
        let mut answered = vec![false; 9];
        assert_eq!(split.answer_all(&mut answered, sample).expect("answers"), 3, "host 2's robots only");
        assert_eq!(answered, [false, false, false, false, false, false, true, true, true]);
        assert!(matches!(next(&mut two, Duration::from_secs(5)), Some(Down::Answer { sets, .. }) if sets == vec![set(9)]));
        // Host 1's robots are not awaited: they miss at once, and host 1 is asked nothing.
        let mut waiting = vec![false, false, false, true, true, true, false, false, false];
        let mut taken: Vec<Option<()>> = vec![None; 9];
        let deadline = Instant::now() + Duration::from_secs(60);
        let missing =
            split.collect(&mut waiting, 3, deadline, &stop, &mut || {}, &mut taken, |_, _: Option<&ToWorld>| Some(())).expect("collect");
        assert_eq!((missing, waiting.contains(&true)), (3, false));
        assert_eq!(next(&mut one, Duration::ZERO), None, "a host cut off is sent nothing");
        // A reply host 1 sent before the cut comes during it: kept, not taken.
        let late = Up::Collected { phase: 0, messages: vec![(5, command(5, 10))], gone: Vec::new(), bids: Vec::new(), waited_us: 0 };
        one.send(wire::encode(&late)).expect("send");
        split.sets = vec![set(12)];
        let mut waiting = vec![false; 9];
        split.collect(&mut waiting, 0, Instant::now(), &stop, &mut || {}, &mut taken, |_, _: Option<&ToWorld>| Some(())).expect("collect");
        assert_eq!(split.held[5], Some(command(5, 9)), "what came during the cut is not taken");
        // Healed: its robots' requests are answered, and it gets round 9's set, not round 12's.
        assert_eq!(split.host_fault(HostFault::Heal { host: 1 }).expect("heal"), Some(Vec::new()));
        let mut waiting = vec![false; 9];
        split.collect(&mut waiting, 0, Instant::now(), &stop, &mut || {}, &mut taken, |_, _: Option<&ToWorld>| Some(())).expect("collect");
        assert_eq!(split.held[5], Some(command(5, 10)), "the kept reply stands once the host heals");
        let mut answered = vec![false; 9];
        assert_eq!(split.answer_all(&mut answered, sample).expect("answers"), 3, "host 1's robots (host 2's asked nothing new)");
        match next(&mut one, Duration::from_secs(5)) {
            Some(Down::Answer { sets, answers, .. }) => {
                assert_eq!(sets, vec![set(9)], "the sets owed from before the cut");
                assert_eq!(answers.iter().map(|a| a.0).collect::<Vec<_>>(), [3, 4, 5]);
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(next(&mut two, Duration::from_secs(5)), Some(Down::Answer { sets, .. }) if sets == vec![set(12)]));
    }

    #[test]
    fn a_host_delay_holds_every_message_each_way_in_order_and_ends() {
        use crate::carrier::HostCarrier;
        let shares: Vec<HostShare> = ["tcp/127.0.0.1:1=3"].iter().map(|s| s.parse().expect("share")).collect();
        let placement = Placement::of(6, &shares).expect("placement");
        let (world_end, mut host_ends) = memory(1);
        let mut one = host_ends.pop().expect("host 1");
        let mut split = Split::new(Nobody, &placement, world_end);
        let delay = Duration::from_millis(300);
        assert_eq!(split.host_fault(HostFault::Delay { host: 1, ms: 300 }).expect("delay"), Some((3..6).map(RobotId).collect()));
        let sent = Instant::now();
        split.send(1, &Down::Collect { phase: 1, waiting: vec![3], within_us: 0 }).expect("send");
        split.send(1, &Down::Collect { phase: 2, waiting: vec![4], within_us: 0 }).expect("send");
        assert_eq!(next(&mut one, Duration::ZERO), None, "held back");
        // Messages to the host go out as they fall due while the world's side waits.
        let up = |phase| wire::encode(&Up::Collected { phase, messages: Vec::new(), gone: Vec::new(), bids: Vec::new(), waited_us: 0 });
        one.send(up(1)).expect("send");
        let first = split.recv(Duration::from_secs(5)).expect("recv").expect("a reply");
        assert!(sent.elapsed() >= delay, "the reply is held back as well");
        assert_eq!(wire::decode::<Up>(&first.1).expect("up"), wire::decode::<Up>(&up(1)).expect("up"));
        assert!(matches!(next(&mut one, Duration::ZERO), Some(Down::Collect { phase: 1, .. })));
        assert!(matches!(next(&mut one, Duration::ZERO), Some(Down::Collect { phase: 2, .. })), "in order");
        // Ended: messages go at once again.
        split.host_fault(HostFault::DelayEnd { host: 1, ms: 300 }).expect("end");
        split.send(1, &Down::End).expect("send");
        assert_eq!(next(&mut one, Duration::ZERO), Some(Down::End));
    }
}
