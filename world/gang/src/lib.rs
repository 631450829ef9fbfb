//! A gang: a fixed team of threads for the short data-parallel steps of an in-process run.
//!
//! An in-process tick has a few steps that split over the robots (the world's physics, the
//! robots' controllers), each some tens of microseconds long, 4500 ticks a run. A general
//! pool hands each step to sleeping workers and puts the caller to sleep until they are
//! done: two wake-ups a step, as long as the step itself (measured with rayon: two threads
//! were slower than one). Here the calling thread works on the step too, and between steps
//! the other members spin for a while (`SPIN`) before they sleep, so a step usually costs one
//! cache-line handoff each way.
//!
//! `Gang::each` splits the items of a slice into one lane per thread, the same split at
//! every step, so that each thread keeps working on the same data; a thread done with its lane
//! takes items from the others' (a thread the OS put aside holds up no one), and `each`
//! returns when every item is done. Which member does which item never changes what is
//! computed, so results are the same for any number of threads as long as each item's work
//! depends on that item alone.

#![allow(unsafe_code)]

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The fewest items per unit of work `chunk_len` proposes.
const MIN_CHUNK: usize = 32;

/// How long an idle member spins, looking for the next step, before it sleeps.
const SPIN: Duration = Duration::from_micros(200);

/// A step's work, with the borrow's lifetime erased while it is published: `each` does not
/// return before every member is done with it (`Shared::done`).
type Work = dyn Fn(usize) + Sync;

/// The step being worked on, as the members read it under `Shared::slot`'s lock.
#[derive(Clone, Copy)]
struct Step {
    epoch: u32,
    items: u32,
    work: *const Work,
}

// SAFETY: `work` points to a `Fn + Sync` that outlives every use of it (see `Gang::each`).
unsafe impl Send for Step {}

struct Slot {
    step: Option<Step>,
    /// Members asleep on `wake`.
    sleepers: usize,
    stop: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
    /// The epoch of the step published last.
    published: AtomicU64,
    /// One lane per thread (the caller's first): lane `p` holds the items
    /// `p * items / threads .. (p + 1) * items / threads` of the current step, so that a
    /// thread works on the same items (the same robots' data, warm in its cache) from one
    /// step to the next; a thread done with its own lane takes items from the others'. Each
    /// lane's word is the step's epoch (high 32 bits) and the lane's next unclaimed item (low
    /// 32 bits): an item is claimed by a compare-and-swap that also checks the epoch, so a
    /// thread that read an older step can never claim an item of a newer one.
    lanes: Vec<Lane>,
    /// Items of the current step finished (their work returned or panicked), added by each
    /// thread when it has no more to do.
    done: AtomicUsize,
    /// A thread's work panicked in this step: `each` panics with it once the step is over.
    panic: Mutex<Option<Box<dyn std::any::Any + Send>>>,
    panicked: AtomicBool,
}

/// A lane's word, alone on its cache lines.
#[repr(align(128))]
struct Lane(AtomicU64);

impl Shared {
    fn slot(&self) -> MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The items of lane `p` of a step of `items` items.
    fn lane_range(&self, p: usize, items: u32) -> (u32, u32) {
        let t = self.lanes.len() as u64;
        let at = |p: u64| (u64::from(items) * p / t) as u32;
        (at(p as u64), at(p as u64 + 1))
    }

    /// Claim and do items of `step`, from lane `me` first, then from the others, until none
    /// are left.
    fn work_on(&self, step: Step, me: usize) {
        // Counted once at the end rather than per item: `done` is written by every thread,
        // and a write per item would move its cache line back and forth.
        let mut did = 0;
        let t = self.lanes.len();
        for q in (0..t).map(|k| (me + k) % t) {
            let lane = &self.lanes[q].0;
            let end = self.lane_range(q, step.items).1;
            let mut word = lane.load(Ordering::Acquire);
            loop {
                let (epoch, next) = ((word >> 32) as u32, word as u32);
                if epoch != step.epoch || next >= end {
                    break;
                }
                match lane.compare_exchange_weak(word, word + 1, Ordering::AcqRel, Ordering::Acquire) {
                    Ok(_) => {
                        // SAFETY: the item was claimed in `step`'s epoch and is not done yet,
                        // so `each` is still waiting and the work it borrows is alive.
                        let work = unsafe { &*step.work };
                        if let Err(payload) = catch_unwind(AssertUnwindSafe(|| work(next as usize))) {
                            self.panicked.store(true, Ordering::Relaxed);
                            self.panic.lock().unwrap_or_else(PoisonError::into_inner).get_or_insert(payload);
                        }
                        did += 1;
                        word = lane.load(Ordering::Acquire);
                    }
                    Err(now) => word = now,
                }
            }
        }
        // After this no item of `step` is touched by this thread.
        self.done.fetch_add(did, Ordering::AcqRel);
    }
}

/// A team of `threads` threads: the caller of `each` and `threads - 1` members of its own.
pub struct Gang {
    shared: Arc<Shared>,
    members: Vec<JoinHandle<()>>,
    /// Steps published so far.
    epoch: std::cell::Cell<u32>,
    /// `each` is not reentrant and not shared between callers.
    busy: AtomicBool,
}

impl std::fmt::Debug for Gang {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gang").field("threads", &self.threads()).finish()
    }
}

// SAFETY: `epoch` is only touched by the one caller that holds `busy`.
unsafe impl Sync for Gang {}

impl Gang {
    /// A gang of `threads` threads in all (at least 1: then `each` runs on the caller alone
    /// and no thread is started). Its members are named `{name}-1`, `{name}-2`, ...
    pub fn new(threads: usize, name: &str) -> std::io::Result<Gang> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot { step: None, sleepers: 0, stop: false }),
            wake: Condvar::new(),
            published: AtomicU64::new(0),
            lanes: (0..threads.max(1)).map(|_| Lane(AtomicU64::new(0))).collect(),
            done: AtomicUsize::new(0),
            panic: Mutex::new(None),
            panicked: AtomicBool::new(false),
        });
        let mut gang = Gang { shared, members: Vec::new(), epoch: std::cell::Cell::new(0), busy: AtomicBool::new(false) };
        for i in 1..threads.max(1) {
            let shared = Arc::clone(&gang.shared);
            // On an error, dropping `gang` ends the members already started.
            let member = std::thread::Builder::new().name(format!("{name}-{i}")).spawn(move || member(&shared, i))?;
            gang.members.push(member);
        }
        Ok(gang)
    }

    /// Threads in all, the caller's included.
    pub fn threads(&self) -> usize {
        self.members.len() + 1
    }

    /// How many of `items` consecutive items (robots, vehicles) one unit of `each` should
    /// take: a few units per thread, so that a thread the OS put aside holds up less, and at
    /// least `MIN_CHUNK`; None when splitting is not worth it (one thread, or too few items).
    /// Every caller that splits the same items this way gives each thread the same items, so
    /// the robots a thread steps are the vehicles it integrates.
    pub fn chunk_len(&self, items: usize) -> Option<usize> {
        (self.threads() > 1 && items >= 2 * MIN_CHUNK).then(|| items.div_ceil(8 * self.threads()).max(MIN_CHUNK))
    }

    /// `f(i, &mut items[i])` for every item, each exactly once, on the gang's threads (the
    /// caller's among them); returns when all are done. A panic in `f` is raised here once
    /// every item is done.
    pub fn each<T: Send>(&self, items: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
        if self.members.is_empty() || items.len() < 2 {
            items.iter_mut().enumerate().for_each(|(i, t)| f(i, t));
            return;
        }
        assert!(!self.busy.swap(true, Ordering::Acquire), "Gang::each called again while a step runs");
        let len = u32::try_from(items.len()).expect("fewer than 2^32 items");
        let base = Items(items.as_mut_ptr());
        let work = move |i: usize| {
            // SAFETY: every index below `len` is claimed exactly once (`Shared::work_on`), so
            // no two calls alias an item, and `items` is borrowed mutably for all of `each`.
            let item = unsafe { &mut *base.at(i) };
            f(i, item);
        };
        let work: &(dyn Fn(usize) + Sync) = &work;
        // SAFETY: only the lifetime is erased; `each` waits below until every item is done,
        // and no member dereferences the pointer after claiming fails.
        let work: *const Work = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), *const Work>(work) };
        let epoch = self.epoch.get().wrapping_add(1);
        self.epoch.set(epoch);
        let shared = &*self.shared;
        shared.done.store(0, Ordering::Relaxed);
        {
            let mut slot = shared.slot();
            slot.step = Some(Step { epoch, items: len, work });
            for (p, lane) in shared.lanes.iter().enumerate() {
                let start = shared.lane_range(p, len).0;
                lane.0.store(u64::from(epoch) << 32 | u64::from(start), Ordering::Release);
            }
            shared.published.store(u64::from(epoch), Ordering::Release);
            if slot.sleepers > 0 {
                shared.wake.notify_all();
            }
        }
        shared.work_on(Step { epoch, items: len, work }, 0);
        let mut spins = 0u32;
        while shared.done.load(Ordering::Acquire) < items.len() {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        shared.slot().step = None;
        self.busy.store(false, Ordering::Release);
        if shared.panicked.swap(false, Ordering::Relaxed)
            && let Some(payload) = shared.panic.lock().unwrap_or_else(PoisonError::into_inner).take()
        {
            resume_unwind(payload);
        }
    }
}

/// The items' base pointer, shared with the members.
struct Items<T>(*mut T);

impl<T> Clone for Items<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Items<T> {}

impl<T> Items<T> {
    /// Item `i`'s address. A method, so that closures capture the whole `Items` (which is
    /// `Sync`) rather than its raw pointer field.
    fn at(self, i: usize) -> *mut T {
        // SAFETY (of the caller): `i` is below the slice's length.
        self.0.wrapping_add(i)
    }
}

// SAFETY: the pointer is only used for disjoint items, each by one thread (see `Gang::each`).
unsafe impl<T: Send> Sync for Items<T> {}
unsafe impl<T: Send> Send for Items<T> {}

impl Drop for Gang {
    fn drop(&mut self) {
        {
            let mut slot = self.shared.slot();
            slot.stop = true;
            self.shared.wake.notify_all();
        }
        for m in self.members.drain(..) {
            let _ = m.join();
        }
    }
}

/// A member's life: look for a step with work left, spinning for `SPIN` after the last one,
/// then sleep until the next is published.
fn member(shared: &Shared, me: usize) {
    let mut last = 0u32;
    let mut idle_since = Instant::now();
    let mut spins = 0u32;
    loop {
        let epoch = shared.published.load(Ordering::Acquire) as u32;
        if epoch != last {
            let step = {
                let slot = shared.slot();
                if slot.stop {
                    return;
                }
                slot.step
            };
            if let Some(step) = step {
                shared.work_on(step, me);
                last = step.epoch;
            } else {
                last = epoch;
            }
            idle_since = Instant::now();
            continue;
        }
        // The clock is read once per 64 looks (a read costs as much as the look).
        spins = spins.wrapping_add(1);
        if !spins.is_multiple_of(64) || idle_since.elapsed() < SPIN {
            std::hint::spin_loop();
            continue;
        }
        let mut slot = shared.slot();
        loop {
            if slot.stop {
                return;
            }
            if shared.published.load(Ordering::Acquire) as u32 != last {
                break;
            }
            slot.sleepers += 1;
            slot = shared.wake.wait(slot).unwrap_or_else(PoisonError::into_inner);
            slot.sleepers -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_is_done_exactly_once_whatever_the_threads() {
        for threads in [1, 2, 3, 5] {
            let gang = Gang::new(threads, "test").expect("gang");
            assert_eq!(gang.threads(), threads);
            for step in 0..2000u64 {
                let mut items: Vec<(u64, u32)> = (0..(step % 13) + 1).map(|i| (i, 0)).collect();
                gang.each(&mut items, |i, item| {
                    assert_eq!(item.0, i as u64);
                    item.1 += 1;
                    item.0 = item.0 * 3 + step;
                });
                for (i, item) in items.iter().enumerate() {
                    assert_eq!(*item, (i as u64 * 3 + step, 1), "threads {threads} step {step}");
                }
            }
        }
    }

    #[test]
    fn chunks_are_a_few_per_thread_and_none_for_one_thread_or_few_items() {
        let two = Gang::new(2, "test").expect("gang");
        assert_eq!(two.chunk_len(500), Some(32));
        assert_eq!(two.chunk_len(4000), Some(250));
        assert_eq!(two.chunk_len(63), None);
        assert_eq!(Gang::new(1, "test").expect("gang").chunk_len(4000), None);
    }

    #[test]
    fn the_members_do_share_the_work() {
        let gang = Gang::new(2, "test").expect("gang");
        let seen = Mutex::new(std::collections::BTreeSet::new());
        for _ in 0..200 {
            let mut items = vec![0u8; 8];
            gang.each(&mut items, |_, _| {
                seen.lock().expect("lock").insert(std::thread::current().name().map(str::to_string));
                std::thread::sleep(Duration::from_micros(200));
            });
            if seen.lock().expect("lock").len() == 2 {
                return;
            }
        }
        panic!("only {:?} ever worked", seen.lock().expect("lock"));
    }

    #[test]
    fn a_panic_in_the_work_is_raised_by_each_after_every_item_is_done() {
        let gang = Gang::new(3, "test").expect("gang");
        let done = AtomicUsize::new(0);
        let mut items = vec![0u32; 40];
        let result = catch_unwind(AssertUnwindSafe(|| {
            gang.each(&mut items, |i, _| {
                done.fetch_add(1, Ordering::Relaxed);
                assert!(i != 17, "item 17 fails");
            })
        }));
        assert!(result.is_err());
        assert_eq!(done.load(Ordering::Relaxed), 40);
        // The gang still works afterwards.
        let mut items = vec![1u32; 10];
        gang.each(&mut items, |_, x| *x += 1);
        assert!(items.iter().all(|x| *x == 2));
    }

    #[test]
    fn a_sleeping_gang_wakes_for_the_next_step() {
        let gang = Gang::new(2, "test").expect("gang");
        std::thread::sleep(SPIN * 5);
        let mut items = vec![0u32; 64];
        gang.each(&mut items, |i, x| *x = i as u32);
        assert!(items.iter().enumerate().all(|(i, x)| *x == i as u32));
    }
}
