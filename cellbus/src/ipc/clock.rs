//! The tick clock: how the world wakes the robots and the robots tell the world they have
//! answered, with one futex each way instead of one iceoryx2 event notification per robot.
//!
//! Measured at N = 500 on two cores: with iceoryx2 events (unix datagram sockets) every wait
//! costs about seven system calls and the world's wake-up of N robots N socket sends; the
//! tick took about 3x the bare limit. Here the world bumps a generation counter and wakes
//! every waiter with one `futex_wake`; a robot waits with one `futex_wait`; each robot adds
//! one to a reply counter after sending its request, and only the one that completes the
//! count wakes the world.
//!
//! The clock is a 4 KiB file in the run's private root (`clock`), mapped by the world and by
//! every robot. It holds three counters and nothing about any robot: samples, commands and
//! bids still travel only over the robots' own iceoryx2 services. The counters are hints;
//! correctness comes from the messages, whose ticks are checked (a late robot that adds to
//! the next phase's count only makes the world look once more).

#![allow(unsafe_code)]

use std::fs::OpenOptions;
use std::path::Path;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use rustix::mm::{MapFlags, ProtFlags};
use rustix::thread::futex;

/// The mapping's size: one page.
const LEN: usize = 4096;
/// Byte offsets of the counters, a cache line apart. (Waking the robots in groups, each as
/// soon as its answers are out, was measured: no faster on two cores, so one word it is.)
const GENERATION: usize = 0;
const REPLIES: usize = 64;
const TARGET: usize = 128;
/// From here to the page's end, one word per `BATCH` robots: non-zero once the world has made
/// their `down` blackboards (`made`, `wait_made`). Robots beyond the last word's batch share it.
const MADE: usize = 192;
const BATCH: u32 = 64;
const LAST_BATCH: u32 = ((LEN - MADE) / 4 - 1) as u32;

/// The shared clock of one run.
pub struct TickClock {
    base: NonNull<u8>,
}

impl std::fmt::Debug for TickClock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TickClock")
            .field("generation", &self.generation().load(Ordering::Relaxed))
            .field("replies", &self.replies().load(Ordering::Relaxed))
            .field("target", &self.target().load(Ordering::Relaxed))
            .finish()
    }
}

impl Drop for TickClock {
    fn drop(&mut self) {
        // SAFETY: `base` is the start of a mapping of `LEN` bytes made in `map` and not
        // unmapped elsewhere; every reference into it borrows `self`, so none outlives this.
        unsafe {
            let _ = rustix::mm::munmap(self.base.as_ptr().cast(), LEN);
        }
    }
}

/// How a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// The counter moved on (or a spurious wake: look and wait again).
    Changed,
    /// The timeout passed with the counter unchanged.
    TimedOut,
    /// A signal interrupted the wait.
    Interrupted,
}

impl TickClock {
    /// Create the clock file at `path` (the world, before any robot starts).
    pub fn create(path: &Path) -> std::io::Result<TickClock> {
        let file = OpenOptions::new().read(true).write(true).create_new(true).open(path)?;
        file.set_len(LEN as u64)?;
        Self::map(&file)
    }

    /// Open the clock the world created at `path`.
    pub fn open(path: &Path) -> std::io::Result<TickClock> {
        let file = OpenOptions::new().read(true).write(true).open(path)?;
        if file.metadata()?.len() < LEN as u64 {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, format!("`{}` is not a tick clock", path.display())));
        }
        Self::map(&file)
    }

    fn map(file: &std::fs::File) -> std::io::Result<TickClock> {
        // SAFETY: a fresh shared mapping of a file we hold open, at an address the kernel
        // chooses; nothing else in this process aliases it. The file is only ever accessed
        // through the atomics below, which are valid for any bit pattern.
        let ptr = unsafe { rustix::mm::mmap(std::ptr::null_mut(), LEN, ProtFlags::READ | ProtFlags::WRITE, MapFlags::SHARED, file, 0)? };
        let base = NonNull::new(ptr.cast::<u8>()).ok_or_else(|| std::io::Error::other("mmap returned null"))?;
        Ok(TickClock { base })
    }

    fn counter(&self, offset: usize) -> &AtomicU32 {
        // SAFETY: `offset + 4 <= LEN`, 4-aligned (the mapping is page-aligned), inside the
        // mapping that lives as long as `self`; AtomicU32 has the layout of u32 and shared
        // memory is what atomics are for.
        unsafe { &*self.base.as_ptr().add(offset).cast::<AtomicU32>() }
    }

    fn generation(&self) -> &AtomicU32 {
        self.counter(GENERATION)
    }

    fn replies(&self) -> &AtomicU32 {
        self.counter(REPLIES)
    }

    fn target(&self) -> &AtomicU32 {
        self.counter(TARGET)
    }

    /// The current generation (a robot notes it when it has read its answer).
    pub fn now(&self) -> u32 {
        self.generation().load(Ordering::Acquire)
    }

    /// World: expect `target` replies in the coming phase. Call before waking the robots.
    pub fn expect(&self, target: u32) {
        self.replies().store(0, Ordering::Release);
        self.target().store(target.max(1), Ordering::Release);
    }

    fn batch(&self, robot: u32) -> &AtomicU32 {
        self.counter(MADE + 4 * (robot / BATCH).min(LAST_BATCH) as usize)
    }

    /// World: the `down` blackboards of robots `0..made` of `robots` exist. Wakes the robots
    /// of every batch this completes (robots start while the world still makes the
    /// blackboards, and each waits for its own with `wait_made`).
    pub fn made(&self, made: u32, robots: u32) {
        let done = |b: u32| if b == LAST_BATCH { made >= robots } else { made >= ((b + 1) * BATCH).min(robots) };
        let last = robots.saturating_sub(1) / BATCH;
        for b in 0..=last.min(LAST_BATCH) {
            let word = self.counter(MADE + 4 * b as usize);
            if word.load(Ordering::Acquire) == 0 && done(b) {
                word.store(1, Ordering::Release);
                let _ = futex::wake(word, futex::Flags::empty(), i32::MAX as u32);
            }
        }
    }

    /// Robot: sleep until the world has made robot `robot`'s `down` blackboard (`made`), or
    /// `timeout` passes; whether it has.
    pub fn wait_made(&self, robot: u32, timeout: Duration) -> bool {
        let word = self.batch(robot);
        let started = std::time::Instant::now();
        while word.load(Ordering::Acquire) == 0 {
            let Some(left) = timeout.checked_sub(started.elapsed()) else { return false };
            let _ = wait(word, 0, left);
        }
        true
    }

    /// World: the answers are out; wake every robot.
    pub fn wake_all(&self) {
        let word = self.generation();
        word.fetch_add(1, Ordering::AcqRel);
        // The kernel reads the count as an int: i32::MAX means every waiter.
        let _ = futex::wake(word, futex::Flags::empty(), i32::MAX as u32);
    }

    /// World: the reply count now (note it before looking at the requests, then `wait_replies`
    /// with it, so no reply can slip between the look and the wait).
    pub fn replies_now(&self) -> u32 {
        self.replies().load(Ordering::Acquire)
    }

    /// World: sleep until the reply count differs from `seen` (and the robot that completes
    /// the count has woken us), or `timeout` passes.
    pub fn wait_replies(&self, seen: u32, timeout: Duration) -> Waited {
        wait(self.replies(), seen, timeout)
    }

    /// Robot: sleep until the generation differs from `seen`, or `timeout` passes.
    pub fn wait_generation(&self, seen: u32, timeout: Duration) -> Waited {
        wait(self.generation(), seen, timeout)
    }

    /// Robot: my request is sent. Wakes the world if this completes the expected count.
    pub fn replied(&self) {
        let count = self.replies().fetch_add(1, Ordering::AcqRel).wrapping_add(1);
        if count >= self.target().load(Ordering::Acquire) {
            let _ = futex::wake(self.replies(), futex::Flags::empty(), 1);
        }
    }
}

fn wait(word: &AtomicU32, seen: u32, timeout: Duration) -> Waited {
    if word.load(Ordering::Acquire) != seen {
        return Waited::Changed;
    }
    let ts = rustix::time::Timespec { tv_sec: timeout.as_secs() as i64, tv_nsec: i64::from(timeout.subsec_nanos()) };
    match futex::wait(word, futex::Flags::empty(), seen, Some(&ts)) {
        Ok(()) => Waited::Changed,
        Err(rustix::io::Errno::AGAIN) => Waited::Changed,
        Err(rustix::io::Errno::TIMEDOUT) => {
            if word.load(Ordering::Acquire) != seen {
                Waited::Changed
            } else {
                Waited::TimedOut
            }
        }
        Err(rustix::io::Errno::INTR) => Waited::Interrupted,
        Err(_) => Waited::Changed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_waiting_on_the_generation_wakes_when_the_world_bumps_it() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("clock");
        let world = TickClock::create(&path).expect("create");
        let seen = world.now();
        let robot = std::thread::spawn({
            let path = path.clone();
            move || {
                let clock = TickClock::open(&path).expect("open");
                let woke = clock.wait_generation(seen, Duration::from_secs(10));
                clock.replied();
                woke
            }
        });
        world.expect(1);
        std::thread::sleep(Duration::from_millis(20));
        world.wake_all();
        let mut waited = Waited::TimedOut;
        for _ in 0..100 {
            let seen = world.replies_now();
            if seen >= 1 {
                waited = Waited::Changed;
                break;
            }
            waited = world.wait_replies(seen, Duration::from_millis(100));
        }
        assert_eq!(robot.join().expect("robot"), Waited::Changed);
        assert_eq!(waited, Waited::Changed);
        assert_eq!(world.replies_now(), 1);
        assert_eq!(world.wait_generation(world.now(), Duration::from_millis(5)), Waited::TimedOut);
        assert!(TickClock::create(&path).is_err(), "a clock is created once");
    }

    #[test]
    fn robots_wait_for_their_own_batch_of_links_and_no_longer() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("clock");
        let world = TickClock::create(&path).expect("create");
        let robots = 3 * BATCH + 5;
        let short = Duration::from_millis(5);
        world.made(BATCH - 1, robots);
        assert!(!world.wait_made(0, short), "the first batch is not complete");
        world.made(BATCH, robots);
        assert!(world.wait_made(0, short) && world.wait_made(BATCH - 1, short));
        assert!(!world.wait_made(BATCH, short), "the second batch is not made");
        // A robot asleep on its batch wakes when the world completes it.
        let waiter = std::thread::spawn({
            let path = path.clone();
            move || TickClock::open(&path).expect("open").wait_made(3 * BATCH + 4, Duration::from_secs(10))
        });
        std::thread::sleep(Duration::from_millis(20));
        world.made(3 * BATCH + 4, robots);
        assert!(!world.wait_made(3 * BATCH, short), "the last, short batch waits for its last robot");
        world.made(robots, robots);
        assert!(waiter.join().expect("waiter"));
        assert!((0..robots).all(|r| world.wait_made(r, short)));
        // Beyond the page's last word, robots share it: it is set once all are made.
        let many = (LAST_BATCH + 2) * BATCH;
        let path = dir.path().join("clock-many");
        let world = TickClock::create(&path).expect("create");
        world.made(many - 1, many);
        assert!(world.wait_made(LAST_BATCH * BATCH - 1, short));
        assert!(!world.wait_made(LAST_BATCH * BATCH, short) && !world.wait_made(many - 1, short));
        world.made(many, many);
        assert!(world.wait_made(many - 1, short));
    }
}
