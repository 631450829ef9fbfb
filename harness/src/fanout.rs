//! The machine's wake-up limit: one process wakes N processes per tick and waits for all
//! their replies, with no iceoryx2 and no work, the leanest lockstep the kernel allows. Each
//! child blocks reading its own eventfd; the parent writes every child's, then blocks
//! reading one shared reply eventfd whose counter the children increment. The swarm's tick
//! time is reported as a ratio to this.
//!
//! The children are this same binary (`harness fanout-child`, hidden), with their two
//! eventfds at fds 3 (wake) and 4 (reply).

#![allow(unsafe_code)]

use std::os::fd::{AsFd, AsRawFd, BorrowedFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use rustix::event::{EventfdFlags, eventfd};

/// A tick value the child takes as "exit".
const STOP: u64 = 1 << 32;

/// Tick times of the bare fan-out, in microseconds.
#[derive(Debug, Clone)]
pub struct Fanout {
    pub robots: u32,
    pub tick_us: Vec<u32>,
}

struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn write_u64(fd: BorrowedFd<'_>, v: u64) -> std::io::Result<()> {
    rustix::io::write(fd, &v.to_ne_bytes())?;
    Ok(())
}

fn read_u64(fd: BorrowedFd<'_>) -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    rustix::io::read(fd, &mut b)?;
    Ok(u64::from_ne_bytes(b))
}

/// Measure `ticks` lockstep ticks over `robots` child processes (after a warm-up).
pub fn measure(robots: u32, ticks: u32) -> anyhow::Result<Fanout> {
    let exe = std::env::current_exe().context("cannot find the harness binary for the fan-out children")?;
    let reply = eventfd(0, EventfdFlags::CLOEXEC).context("eventfd")?;
    let mut wakes: Vec<OwnedFd> = Vec::with_capacity(robots as usize);
    let mut children = Children(Vec::with_capacity(robots as usize));
    for _ in 0..robots {
        let wake = eventfd(0, EventfdFlags::CLOEXEC).context("eventfd")?;
        let (w, r) = (wake.as_raw_fd(), reply.as_raw_fd());
        let mut cmd = Command::new(&exe);
        cmd.arg("fanout-child").stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::inherit()).process_group(0);
        // SAFETY: runs in the forked child before exec; only async-signal-safe system calls
        // on fds the parent keeps open until the child has exec'd.
        unsafe {
            cmd.pre_exec(move || {
                rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL))?;
                // Move both out of the way first: either may already be fd 3 or 4.
                let (w2, r2) = (libc::fcntl(w, libc::F_DUPFD_CLOEXEC, 10), libc::fcntl(r, libc::F_DUPFD_CLOEXEC, 10));
                if w2 < 0 || r2 < 0 || libc::dup2(w2, 3) < 0 || libc::dup2(r2, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::syscall(libc::SYS_close_range, 5u32, u32::MAX, libc::CLOSE_RANGE_CLOEXEC) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        children.0.push(cmd.spawn().context("cannot start a fan-out child")?);
        wakes.push(wake);
    }
    let warmup = 20;
    let mut tick_us = Vec::with_capacity(ticks as usize);
    for k in 0..warmup + ticks {
        let started = Instant::now();
        for w in &wakes {
            write_u64(w.as_fd(), 1)?;
        }
        let mut got = 0;
        while got < u64::from(robots) {
            // Never wait forever: a child that died would stall the count.
            let mut fds = [rustix::event::PollFd::new(&reply, rustix::event::PollFlags::IN)];
            let timeout = rustix::event::Timespec { tv_sec: 10, tv_nsec: 0 };
            if rustix::event::poll(&mut fds, Some(&timeout)).context("poll")? == 0 {
                anyhow::bail!("the bare fan-out stalled: {got} of {robots} children answered tick {k} within 10 s");
            }
            got += read_u64(reply.as_fd())?;
        }
        if k >= warmup {
            tick_us.push(started.elapsed().as_micros().min(u128::from(u32::MAX)) as u32);
        }
    }
    for w in &wakes {
        write_u64(w.as_fd(), STOP)?;
    }
    let until = Instant::now() + Duration::from_secs(5);
    for c in &mut children.0 {
        while c.try_wait().ok().flatten().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(Fanout { robots, tick_us })
}

/// The child's side: block on fd 3, answer on fd 4, until told to stop.
pub fn child() -> anyhow::Result<()> {
    // SAFETY: `measure` put an eventfd at fds 3 and 4 of this process before exec; nothing
    // else in this process owns or closes them.
    let (wake, reply) = unsafe { (BorrowedFd::borrow_raw(3), BorrowedFd::borrow_raw(4)) };
    loop {
        let v = read_u64(wake).context("the fan-out child's wake fd (run only by `harness bench`)")?;
        if v >= STOP {
            return Ok(());
        }
        write_u64(reply, 1)?;
    }
}

/// The `q`-quantile (nearest rank) of `us`, in ms.
pub fn quantile_ms(us: &[u32], q: f64) -> f64 {
    if us.is_empty() {
        return f64::NAN;
    }
    let mut ms: Vec<f64> = us.iter().map(|&u| f64::from(u) / 1000.0).collect();
    ms.sort_unstable_by(f64::total_cmp);
    world::percentile(&ms, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_use_the_nearest_rank() {
        let us = [5000, 1000, 3000, 2000, 4000];
        assert_eq!(quantile_ms(&us, 0.5), 3.0);
        assert_eq!(quantile_ms(&us, 0.99), 5.0);
        assert_eq!(quantile_ms(&us, 0.0), 1.0);
        assert!(quantile_ms(&[], 0.5).is_nan());
    }
}
