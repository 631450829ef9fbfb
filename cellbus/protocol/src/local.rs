//! The in-memory transport of the in-process reference run: `LocalBus`, the cell bus, and
//! `LocalSwarm`, N robots' `RobotSide`s stepped in one process behind the world's half of the
//! protocol (`protocol::WorldTransport`), so the one world driver runs them as it runs robot
//! processes.
//!
//! The auction's message semantics, which every transport honours: at auction round r each
//! robot sends one bid to the peers of its current cell i; at the next control tick it is
//! handed the set of round-r bids of cell i, its own included. Every robot of the cell thus
//! sees the same set and decides consistently, with no coordinator. Bids are delivered in
//! robot-id order, so even an order-sensitive consumer sees the same thing in every mode.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use cellmap::CellId;

use crate::ids::RobotId;
use crate::msg::Bid;
use crate::tick::{Action, Decide, Event, Gone, LaneMismatch, Quick, RobotSide, ToRobot, ToWorld, TransportError, WorldTransport};

/// Bids posted during one tick, grouped by cell, handed out at the next tick.
#[derive(Debug, Clone)]
pub struct LocalBus {
    posted: Vec<Vec<Bid>>,
    delivering: Vec<Vec<Bid>>,
}

impl LocalBus {
    pub fn new(cells: usize) -> LocalBus {
        LocalBus { posted: vec![Vec::new(); cells], delivering: vec![Vec::new(); cells] }
    }

    /// Post a bid to its cell's bus for delivery at the next tick. A bid for a cell that does
    /// not exist is dropped: a robot outside the workspace has no bus.
    pub fn post(&mut self, bid: Bid) {
        if let Some(cell) = self.posted.get_mut(bid.cell.index()) {
            cell.push(bid);
        }
    }

    /// End the tick: what was posted becomes what is delivered, sorted by robot id.
    pub fn advance(&mut self) {
        std::mem::swap(&mut self.posted, &mut self.delivering);
        for cell in &mut self.posted {
            cell.clear();
        }
        for cell in &mut self.delivering {
            cell.sort_by_key(|b| b.robot);
        }
    }

    /// The bids delivered this tick to the members of `cell`.
    pub fn delivered(&self, cell: CellId) -> &[Bid] {
        self.delivering.get(cell.index()).map_or(&[], Vec::as_slice)
    }
}

/// N robots in one process: each robot's `RobotSide` is stepped the moment the world answers
/// it (on a gang's threads when given one, `with_gang`, each thread answering and stepping
/// its share of the robots), its
/// messages are held for the world as a process's requests would be, and its bids go through
/// one `LocalBus`, in robot-id order whatever the threads. A robot whose side was ended
/// (`end`) is gone, as a dead process: the world finds it when it waits for it.
#[derive(Debug)]
pub struct LocalSwarm<'s, C> {
    sides: Vec<Option<RobotSide<C>>>,
    /// Whether the world holds robot i's message as its request.
    held: Vec<bool>,
    /// Each robot's last message: sent and not taken yet, or, once the world took it
    /// (`held[i]`), its request (a slot and a flag rather than two slots, so that taking a
    /// message moves nothing).
    msg: Vec<Option<ToWorld>>,
    bus: LocalBus,
    gang: Option<Arc<gang::Gang>>,
    /// When each ended robot was ended; it is reported gone once.
    ended: Vec<Option<Instant>>,
    gone: Vec<Gone>,
    /// Checked every 1024 robots, so even a huge tick ends promptly on a signal.
    stop: &'s AtomicBool,
    /// Where the sides' traces go, when recording (`recording`).
    tap: Option<LocalTap<'s>>,
}

/// The in-process recording: every side's trace, written at the end of each tick.
struct LocalTap<'s> {
    out: Box<dyn std::io::Write + Send + 's>,
    buf: Vec<u8>,
    /// The first write that failed: the recording stops there, the run goes on.
    failed: Option<std::io::Error>,
}

impl std::fmt::Debug for LocalTap<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalTap").field("buffered", &self.buf.len()).field("failed", &self.failed).finish_non_exhaustive()
    }
}

impl LocalTap<'_> {
    /// Write what `side` noted, stamped now (in one process, the end of the tick it was done
    /// in).
    fn take<C: Decide>(&mut self, side: &mut RobotSide<C>, now: u64) {
        let robot = side.robot();
        for t in side.drain_trace() {
            crate::trace::encode(robot, now, 0, &t, &mut self.buf);
        }
    }

    fn flush(&mut self) {
        if self.failed.is_none()
            && let Err(e) = self.out.write_all(&self.buf).and_then(|()| self.out.flush())
        {
            tracing::warn!(error = %e, "cannot write the run's recording; it records no more");
            self.failed = Some(e);
        }
        self.buf.clear();
    }
}

impl<'s, C: Decide> LocalSwarm<'s, C> {
    /// The swarm of `sides` (robot i's at index i) over `cells` cells; every robot has said
    /// hello.
    pub fn new(sides: Vec<RobotSide<C>>, cells: usize, stop: &'s AtomicBool) -> LocalSwarm<'s, C> {
        let n = sides.len();
        let msg = sides.iter().map(|s| Some(s.hello())).collect();
        LocalSwarm {
            sides: sides.into_iter().map(Some).collect(),
            held: vec![false; n],
            msg,
            bus: LocalBus::new(cells),
            gang: None,
            ended: vec![None; n],
            gone: Vec::new(),
            stop,
            tap: None,
        }
    }

    /// Record every robot's trace (`protocol::trace`) to `out`, which gets the file's magic
    /// now and each tick's entries at its end, robot by robot.
    pub fn recording(mut self, mut out: Box<dyn std::io::Write + Send + 's>) -> std::io::Result<Self> {
        out.write_all(&crate::trace::MAGIC)?;
        for side in &mut self.sides {
            *side = side.take().map(RobotSide::tracing);
        }
        self.tap = Some(LocalTap { out, buf: Vec::new(), failed: None });
        Ok(self)
    }

    /// The recording's write that failed, if one did.
    pub fn record_failed(&self) -> Option<&std::io::Error> {
        self.tap.as_ref().and_then(|t| t.failed.as_ref())
    }

    /// Whether robot `robot` still runs (its side was not ended).
    pub fn running(&self, robot: RobotId) -> bool {
        self.sides.get(robot.index()).is_some_and(Option::is_some)
    }

    /// End robot `robot` now, as a killed process: it answers no more.
    pub fn end(&mut self, robot: RobotId) {
        if let Some(side) = self.sides.get_mut(robot.index())
            && let Some(mut side) = side.take()
        {
            if let Some(tap) = self.tap.as_mut() {
                tap.take(&mut side, crate::trace::now_ns());
            }
            self.ended[robot.index()] = Some(Instant::now());
        }
    }

    /// Give robot `robot` a new side (a restart): it takes the world's next answer to its
    /// held request as its first sample.
    pub fn replace(&mut self, side: RobotSide<C>) {
        let i = side.robot().index();
        self.ended[i] = None;
        self.sides[i] = Some(if self.tap.is_some() { side.tracing() } else { side });
    }

    /// Answer and step the robots on `gang`'s threads (None: on the caller's). The same bits
    /// either way: a robot's answer depends on the robot alone, its step reads only that
    /// answer and the bus's delivered bids, and what it posts is gathered in robot-id order.
    pub fn with_gang(mut self, gang: Option<Arc<gang::Gang>>) -> Self {
        self.gang = gang;
        self
    }
}

/// What a lane does for each robot around its step: the world's answer, the judging of its
/// reply, and the caller's own work once the robot's turn is over (`answer_collect_then`).
trait Hooks<A> {
    /// Whether robots are answered (`answer_all`, `answer_collect`).
    fn answers(&self) -> bool;
    /// Whether replies are judged (`collect`, `answer_collect`).
    fn accepts(&self) -> bool;
    fn answer(&self, robot: RobotId, request: Option<&ToWorld>) -> Option<ToRobot>;
    fn accept(&self, robot: RobotId, reply: Option<&ToWorld>) -> Option<A>;
    /// After robot `robot`'s turn, with what was taken from it (this phase's or earlier).
    fn then(&mut self, _robot: RobotId, _taken: Option<&A>) {}
    /// Whether a lane may stop midway on a signal (not when `then` does work that must be
    /// done for every robot or none).
    fn stoppable(&self) -> bool {
        true
    }
}

/// The plain phases: `answer` and `accept` where given, nothing after.
struct Plain<'f, F, G> {
    answer: Option<&'f F>,
    accept: Option<&'f G>,
}

impl<F, G> Clone for Plain<'_, F, G> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<F, G> Copy for Plain<'_, F, G> {}

impl<A, F, G> Hooks<A> for Plain<'_, F, G>
where
    F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot>,
    G: Fn(RobotId, Option<&ToWorld>) -> Option<A>,
{
    fn answers(&self) -> bool {
        self.answer.is_some()
    }
    fn accepts(&self) -> bool {
        self.accept.is_some()
    }
    #[inline(always)]
    fn answer(&self, robot: RobotId, request: Option<&ToWorld>) -> Option<ToRobot> {
        self.answer.and_then(|f| f(robot, request))
    }
    #[inline(always)]
    fn accept(&self, robot: RobotId, reply: Option<&ToWorld>) -> Option<A> {
        self.accept.and_then(|f| f(robot, reply))
    }
}

/// `answer_collect_then`'s lane: answers from its part of the caller's work, and that work
/// done after each robot.
struct Fused<'f, P, F, G, H> {
    part: &'f mut P,
    answer: &'f F,
    accept: &'f G,
    then: &'f H,
}

impl<A, P, F, G, H> Hooks<A> for Fused<'_, P, F, G, H>
where
    F: Fn(&P, RobotId, Option<&ToWorld>) -> Option<ToRobot>,
    G: Fn(RobotId, Option<&ToWorld>) -> Option<A>,
    H: Fn(&mut P, RobotId, Option<&A>),
{
    fn answers(&self) -> bool {
        true
    }
    fn accepts(&self) -> bool {
        true
    }
    #[inline(always)]
    fn answer(&self, robot: RobotId, request: Option<&ToWorld>) -> Option<ToRobot> {
        (self.answer)(self.part, robot, request)
    }
    #[inline(always)]
    fn accept(&self, robot: RobotId, reply: Option<&ToWorld>) -> Option<A> {
        (self.accept)(robot, reply)
    }
    #[inline(always)]
    fn then(&mut self, robot: RobotId, taken: Option<&A>) {
        (self.then)(self.part, robot, taken)
    }
    fn stoppable(&self) -> bool {
        false
    }
}

/// Consecutive robots, from robot `first` on: one thread's unit of work in `answer_all`,
/// `collect` and `answer_collect`. The parts always split the robots the same way
/// (`Gang::chunk_len`), so a robot's messages stay in the cache of the thread that steps it.
struct Lane<'a, C, A, K> {
    first: usize,
    sides: &'a mut [Option<RobotSide<C>>],
    held: &'a mut [bool],
    msg: &'a mut [Option<ToWorld>],
    /// Answered (`answer_all`), then awaited (`collect`).
    waiting: &'a mut [bool],
    /// What `collect` took (empty in `answer_all`).
    taken: &'a mut [Option<A>],
    hooks: K,
    /// Robots answered.
    answered: usize,
    /// Awaited robots that gave no taken message.
    missing: usize,
    /// Awaited robots whose side was ended: the world checks them (`check_silent`).
    ended: Vec<RobotId>,
    /// What the robots published, in robot order; or why the part stopped.
    posted: Result<Vec<Bid>, TransportError>,
}

impl<C: Decide, A, K: Hooks<A>> Lane<'_, C, A, K> {
    /// Every robot of the lane: answered if the hooks answer its held request, its messages
    /// taken if they judge replies, then the hooks' work after it.
    fn run(&mut self, bus: &LocalBus, stop: &AtomicBool) {
        let mut posted = Vec::new();
        let mut set = Vec::new();
        let (answers, accepts, stoppable) = (self.hooks.answers(), self.hooks.accepts(), self.hooks.stoppable());
        for j in 0..self.held.len() {
            let i = self.first + j;
            if stoppable && i % 1024 == 1023 && stop.load(Ordering::Relaxed) {
                self.posted = Err(TransportError::Stopped);
                return;
            }
            if answers
                && accepts
                && self.held[j]
                && let Some(side) = self.sides[j].as_mut()
            {
                // One pass over a running robot whose request is held (most robot-ticks): as
                // below, with its reply judged on the spot.
                self.waiting[j] = false;
                let robot = RobotId(i as u32);
                if let Some(message) = self.hooks.answer(robot, self.msg[j].as_ref()) {
                    self.answered += 1;
                    let sent = &mut self.msg[j];
                    *sent = None;
                    if let Err(e) = deliver(side, message, sent, &mut posted, &mut set, bus) {
                        self.posted = Err(e);
                        return;
                    }
                    match sent {
                        Some(m) => {
                            let a = self.hooks.accept(robot, Some(m));
                            self.missing += usize::from(a.is_none());
                            if a.is_some() {
                                self.taken[j] = a;
                            }
                        }
                        None => {
                            self.held[j] = false;
                            self.missing += 1;
                        }
                    }
                }
                let taken = self.taken.get(j).and_then(Option::as_ref);
                self.hooks.then(robot, taken);
                continue;
            }
            if answers {
                self.waiting[j] = false;
                if self.held[j]
                    && let Some(message) = self.hooks.answer(RobotId(i as u32), self.msg[j].as_ref())
                {
                    // The request is used up; what the robot sends next takes its place.
                    self.held[j] = false;
                    self.msg[j] = None;
                    self.waiting[j] = true;
                    self.answered += 1;
                    if let Some(side) = self.sides[j].as_mut()
                        && let Err(e) = deliver(side, message, &mut self.msg[j], &mut posted, &mut set, bus)
                    {
                        self.posted = Err(e);
                        return;
                    }
                }
            }
            if accepts {
                self.take(j);
            }
            let taken = self.taken.get(j).and_then(Option::as_ref);
            self.hooks.then(RobotId(i as u32), taken);
        }
        self.posted = Ok(posted);
    }

    /// Take what robot `first + j` sent, if the hooks take it; hold it either way.
    #[inline(always)]
    fn take(&mut self, j: usize) {
        let robot = RobotId((self.first + j) as u32);
        if !self.held[j]
            && let Some(m) = &self.msg[j]
        {
            let a = self.hooks.accept(robot, Some(m));
            self.held[j] = true;
            let took = a.is_some();
            if a.is_some() {
                self.taken[j] = a;
            }
            if self.waiting[j] {
                self.waiting[j] = false;
                self.missing += usize::from(!took);
            }
        }
        if self.waiting[j] {
            self.waiting[j] = false;
            if self.sides[j].is_none() {
                self.ended.push(robot);
            } else {
                self.missing += 1;
            }
        }
    }
}

/// The gang and how many consecutive robots each lane has, for `n` robots (None: one lane).
fn split(gang: Option<&gang::Gang>, n: usize) -> Option<(&gang::Gang, usize)> {
    gang.and_then(|g| Some((g, g.chunk_len(n)?)))
}

/// What one `answer_all`, `collect` or `answer_collect` did, over all lanes.
#[derive(Default)]
struct Done {
    answered: usize,
    missing: usize,
    ended: Vec<RobotId>,
    posted: Vec<Bid>,
}

/// Hand `message` to `side` and carry out what it does.
#[inline(always)]
fn deliver<C: Decide>(
    side: &mut RobotSide<C>,
    message: ToRobot,
    sent: &mut Option<ToWorld>,
    posted: &mut Vec<Bid>,
    set: &mut Vec<Bid>,
    bus: &LocalBus,
) -> Result<(), TransportError> {
    let mut event = Event::World(message);
    loop {
        let actions = match event {
            // Most ticks: a sample, stepped with no action list.
            Event::World(ToRobot::Sample(sample)) => match side.quick(&sample) {
                Quick::Send(command) => {
                    *sent = Some(ToWorld::Command(command));
                    return Ok(());
                }
                Quick::Acted(actions) => actions,
                Quick::No => side.handle(event).map_err(|e| TransportError::Failed(Box::new(e)))?,
            },
            _ => side.handle(event).map_err(|e| TransportError::Failed(Box::new(e)))?,
        };
        let mut fetch = None;
        for action in actions {
            match *action {
                Action::Send(m) => *sent = Some(m),
                Action::FetchSet { cell, round } => fetch = Some((cell, round)),
                Action::Publish(bid) | Action::PublishLate(bid) => posted.push(bid),
                // Membership and wall-clock delays are the process transport's.
                Action::Locate { .. } | Action::Quarantined { .. } | Action::Join(_) | Action::Delay(_) | Action::Stopped => {}
            }
        }
        match fetch {
            // The set as the cell's auctioneer publishes it (`ipc::cell`): the round's bids of
            // the cell, posted at the previous tick, one per robot (its first), sorted by
            // robot id.
            Some((cell, round)) => {
                set.clear();
                set.extend(bus.delivered(cell).iter().filter(|b| b.round == round && b.cell == cell));
                set.dedup_by_key(|b| b.robot);
                event = Event::Set(Some(set));
            }
            None => return Ok(()),
        }
    }
}

impl<C: Decide + Send> LocalSwarm<'_, C> {
    /// Run the lanes, lane c with `hooks[c]` (one entry per lane), robot by robot, on the
    /// gang's threads when there is a gang; `taken` may be empty when the hooks judge no
    /// replies. Bids posted go to the bus, ended robots are checked.
    fn lanes<A: Send, K: Hooks<A> + Send>(
        &mut self,
        waiting: &mut [bool],
        taken: &mut [Option<A>],
        hooks: Vec<K>,
    ) -> Result<Done, TransportError> {
        let accepts = hooks.first().is_some_and(Hooks::accepts);
        let mut n = self.held.len().min(waiting.len());
        if accepts {
            n = n.min(taken.len());
        }
        let taken_len = if accepts { n } else { 0 };
        let (bus, stop) = (&self.bus, self.stop);
        let lane = |first, sides, held, msg, waiting, taken, hooks| Lane {
            first,
            sides,
            held,
            msg,
            waiting,
            taken,
            hooks,
            answered: 0,
            missing: 0,
            ended: Vec::new(),
            posted: Ok(Vec::new()),
        };
        let split = split(self.gang.as_deref(), n);
        let lanes_wanted = split.map_or(1, |(_, chunk)| n.div_ceil(chunk).max(1));
        if hooks.len() != lanes_wanted {
            return Err(TransportError::Failed(Box::new(LaneMismatch { parts: hooks.len(), lanes: lanes_wanted })));
        }
        let lanes: Vec<Lane<'_, C, A, K>> = match split {
            // The same split as the world's (`Gang::chunk_len`); it never changes a result.
            Some((gang, chunk)) => {
                let taken_chunks = taken[..taken_len].chunks_mut(chunk).map(Some).chain(std::iter::repeat_with(|| None));
                let mut lanes: Vec<Lane<'_, C, A, K>> = self.sides[..n]
                    .chunks_mut(chunk)
                    .zip(self.held[..n].chunks_mut(chunk))
                    .zip(self.msg[..n].chunks_mut(chunk))
                    .zip(waiting[..n].chunks_mut(chunk))
                    .zip(taken_chunks)
                    .zip(hooks)
                    .enumerate()
                    .map(|(c, (((((sides, held), msg), waiting), taken), hooks))| {
                        lane(c * chunk, sides, held, msg, waiting, taken.unwrap_or_default(), hooks)
                    })
                    .collect();
                gang.each(&mut lanes, |_, l| l.run(bus, stop));
                lanes
            }
            _ => {
                let Some(hooks) = hooks.into_iter().next() else { return Ok(Done::default()) };
                let mut l = lane(
                    0,
                    &mut self.sides[..n],
                    &mut self.held[..n],
                    &mut self.msg[..n],
                    &mut waiting[..n],
                    &mut taken[..taken_len],
                    hooks,
                );
                l.run(bus, stop);
                vec![l]
            }
        };
        let mut done = Done::default();
        for l in lanes {
            done.answered += l.answered;
            done.missing += l.missing;
            done.ended.extend(l.ended);
            done.posted.extend(l.posted?);
        }
        for bid in std::mem::take(&mut done.posted) {
            self.bus.post(bid);
        }
        for &robot in &done.ended {
            self.check_silent(robot);
        }
        Ok(done)
    }

    /// `lanes` with the same plain hooks in every lane.
    fn plain<A: Send, F, G>(
        &mut self,
        waiting: &mut [bool],
        taken: &mut [Option<A>],
        answer: Option<&F>,
        accept: Option<&G>,
    ) -> Result<Done, TransportError>
    where
        F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync,
        G: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync,
    {
        let mut n = self.held.len().min(waiting.len());
        if accept.is_some() {
            n = n.min(taken.len());
        }
        let count = split(self.gang.as_deref(), n).map_or(1, |(_, chunk)| n.div_ceil(chunk).max(1));
        self.lanes(waiting, taken, vec![Plain { answer, accept }; count])
    }
}

/// No message is taken (`answer_all` alone).
type TakeNothing = fn(RobotId, Option<&ToWorld>) -> Option<()>;
/// No robot is answered (`collect` alone).
type AnswerNothing = fn(RobotId, Option<&ToWorld>) -> Option<ToRobot>;

impl<C: Decide + Send> WorldTransport for LocalSwarm<'_, C> {
    const ANSWERS_AT_ONCE: bool = true;

    fn answer_all<F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync>(
        &mut self,
        answered: &mut [bool],
        answer: F,
    ) -> Result<usize, TransportError> {
        Ok(self.plain::<(), F, TakeNothing>(answered, &mut [], Some(&answer), None)?.answered)
    }

    fn collect<A: Send, F: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync>(
        &mut self,
        waiting: &mut [bool],
        _missing: usize,
        _deadline: Instant,
        _stop: &AtomicBool,
        _waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: F,
    ) -> Result<usize, TransportError> {
        // Every robot has answered by now (each was stepped when it was answered): take what
        // they sent, then give up on awaited robots that are gone.
        Ok(self.plain::<A, AnswerNothing, F>(waiting, taken, None, Some(&accept))?.missing)
    }

    fn answer_collect<A: Send, F, G>(
        &mut self,
        waiting: &mut [bool],
        answer: F,
        _deadline: Instant,
        _stop: &AtomicBool,
        _waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: G,
    ) -> Result<(usize, usize), TransportError>
    where
        F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync,
        G: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync,
    {
        // Each robot is answered, stepped and its reply taken before the next one's turn:
        // one pass, the same as answering them all and then taking all their replies, since
        // what a robot does this tick depends on it and on the bus's delivered bids alone.
        let done = self.plain(waiting, taken, Some(&answer), Some(&accept))?;
        Ok((done.answered, done.missing))
    }

    fn lane_len(&self, robots: usize) -> Option<usize> {
        split(self.gang.as_deref(), robots).map(|(_, chunk)| chunk)
    }

    fn answer_collect_then<A: Send, P: Send + Sync, F, G, H>(
        &mut self,
        waiting: &mut [bool],
        parts: &mut [P],
        answer: F,
        _deadline: Instant,
        _stop: &AtomicBool,
        _waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: G,
        then: H,
    ) -> Result<(usize, usize), TransportError>
    where
        F: Fn(&P, RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync,
        G: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync,
        H: Fn(&mut P, RobotId, Option<&A>) + Sync,
    {
        // Each robot is answered, stepped, its reply taken and the caller's work for it done
        // before the next one's turn.
        let hooks = parts.iter_mut().map(|part| Fused { part, answer: &answer, accept: &accept, then: &then }).collect();
        let done = self.lanes(waiting, taken, hooks)?;
        Ok((done.answered, done.missing))
    }

    fn holds(&self, robot: RobotId) -> bool {
        self.held.get(robot.index()).copied().unwrap_or(false)
    }

    fn check_silent(&mut self, robot: RobotId) {
        let i = robot.index();
        if !self.held[i]
            && let Some(at) = self.ended[i].take()
        {
            self.gone.push((robot, at));
        }
    }

    fn gone_pending(&self) -> usize {
        self.gone.len()
    }

    fn take_gone(&mut self) -> Vec<Gone> {
        std::mem::take(&mut self.gone)
    }

    fn end_tick(&mut self) {
        self.bus.advance();
        if let Some(tap) = self.tap.as_mut() {
            let now = crate::trace::now_ns();
            for side in self.sides.iter_mut().flatten() {
                tap.take(side, now);
            }
            tap.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{self, Log, ROBOTS};

    #[test]
    fn the_in_memory_transport_passes_the_conformance_suite() {
        let log = Log::default();
        let stop = AtomicBool::new(false);
        let sides = (0..ROBOTS).map(|r| testing::side(r, &log)).collect();
        let mut swarm = LocalSwarm::new(sides, 2, &stop);
        testing::play(&mut swarm, &log, std::time::Duration::from_secs(10)).unwrap_or_else(|e| panic!("{e}"));
        assert!(swarm.sides.iter().all(|s| s.as_ref().is_some_and(RobotSide::stopped)), "every robot ends at Stop");
    }

    fn bid(robot: u32, cell: u32) -> Bid {
        Bid { tick: 0, robot: RobotId(robot), cell: CellId(cell), round: 0, distance: 1.0 }
    }

    #[test]
    fn bids_posted_in_one_tick_are_delivered_at_the_next_to_their_cell_only() {
        let mut bus = LocalBus::new(2);
        bus.post(bid(3, 1));
        bus.post(bid(1, 1));
        bus.post(bid(2, 0));
        bus.post(bid(9, 7)); // no such cell: dropped
        assert!(bus.delivered(CellId(1)).is_empty());
        bus.advance();
        let robots: Vec<u32> = bus.delivered(CellId(1)).iter().map(|b| b.robot.0).collect();
        assert_eq!(robots, vec![1, 3]);
        assert_eq!(bus.delivered(CellId(0)).len(), 1);
        bus.advance();
        assert!(bus.delivered(CellId(1)).is_empty());
    }
}
