//! Many robot processes from one: the agent's `--fork FIRST..END` mode. One process, the
//! launcher, reads the spec and builds what every robot of the run shares (`Prepared`), then
//! forks one child per robot; each child goes on exactly as a robot started with `--robot K`
//! would after reading its spec: it makes its own iceoryx2 node and services, after the fork.
//! The launcher makes no iceoryx2 node, touches nothing of iceoryx2 that holds a process's
//! identity (it caches its process id on first use, which every child would inherit) and
//! starts no thread. What this saves, per robot, is what dominated starting 2000 of them on a
//! virtual machine: exec, dynamic loading and relocation, the C library's and Rust's start-up
//! (CPUID instructions, each a trap to the hypervisor) and reading the spec.
//!
//! The children end up children of the harness, as robots started one by one are: the harness
//! reaps them, so it has their exit status and no pid of theirs is reused while it may still
//! signal it, and their parent-death signal follows the harness, not the launcher. So:
//! - the harness is a child subreaper (`PR_SET_CHILD_SUBREAPER`); the launcher, its child,
//!   forks every robot, prints `ROBOT PID` for each on stdout, waits for a `go` line on stdin
//!   (the harness sends it once the world's services exist), puts one byte in the release
//!   pipe and exits: the kernel hands its children to the harness;
//! - each child waits until the launcher has exited (a pidfd of the launcher, readable once
//!   its children are handed on), looks for the byte (none: the launcher ended without a
//!   `go`, and the child leaves without a word), checks that its parent is now the harness
//!   (the launcher's own parent), sets its parent-death signal (SIGTERM) and checks once more,
//!   since the harness may have died in between. A parent-death signal set before the
//!   launcher's exit would have fired at it.
//! - a child holds no descriptor of the launcher's beyond stdin, stdout and stderr: its stdin
//!   and stdout are /dev/null (the launcher's are the harness's pipes), its stderr is the
//!   harness's.
//!
//! This is the agent's one module with `unsafe`: the `fork` call.

#![allow(unsafe_code)]

use std::io::{BufRead, Write};
use std::ops::Range;
use std::os::fd::OwnedFd;

use rustix::event::{PollFd, PollFlags, Timespec};
use rustix::process::{Pid, PidfdFlags, Signal};

/// Why the launcher could not start the robots.
#[derive(Debug, thiserror::Error)]
pub enum ForkError {
    /// Something the forking needs could not be made (a pipe, /dev/null, a pidfd).
    #[error("cannot {what}")]
    Setup {
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The launcher has threads: a fork would copy only the calling one, and the state the
    /// others hold (locks, buffers) would be inconsistent in every child.
    #[error("the launcher runs {threads} threads and forks only while it runs one")]
    Threads { threads: usize },
    #[error("cannot fork robot {robot}'s process")]
    Fork {
        robot: u32,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot tell the harness robot {robot}'s pid on stdout")]
    Report {
        robot: u32,
        #[source]
        source: std::io::Error,
    },
    /// Stdin ended, or said something else, before `go`: the robots leave unreleased.
    #[error("no `go` from the harness on stdin (read {read:?}); the robots leave")]
    NoGo { read: String },
}

/// Which process returns from `fork_robots`, and what it is to do.
#[derive(Debug)]
pub enum Forked {
    /// The launcher, its work done: every robot forked, reported and released.
    Launcher,
    /// A child, released and adopted by the harness: it runs as robot `robot`.
    Robot(u32),
    /// A child that must not run (its launcher ended without a `go`, or the harness is gone);
    /// with what to tell, if anything.
    Abandoned { robot: u32, why: Option<String> },
}

fn setup(what: &'static str) -> impl FnOnce(std::io::Error) -> ForkError {
    move |source| ForkError::Setup { what, source }
}

/// The number of threads this process runs.
fn threads() -> std::io::Result<usize> {
    Ok(std::fs::read_dir("/proc/self/task")?.count())
}

/// Fork one process per robot of `robots` (ranges of ids), as described above. Returns in the launcher once
/// every child is reported and released, and in each child once it may run (or must not).
pub fn fork_robots(robots: &[Range<u32>]) -> Result<Forked, ForkError> {
    let harness = rustix::process::getppid().ok_or_else(|| setup("find the parent process")(std::io::ErrorKind::NotFound.into()))?;
    let threads = threads().map_err(setup("count the launcher's threads in /proc/self/task"))?;
    if threads != 1 {
        return Err(ForkError::Threads { threads });
    }
    // Readable once the launcher has exited and its children have been handed on.
    let launcher = rustix::process::pidfd_open(rustix::process::getpid(), PidfdFlags::empty())
        .map_err(|e| setup("open a pidfd of the launcher")(e.into()))?;
    let null = std::fs::OpenOptions::new().read(true).write(true).open("/dev/null").map_err(setup("open /dev/null"))?;
    let (release, mut release_in) = std::io::pipe().map_err(setup("make the release pipe"))?;
    let mut stdout = std::io::stdout();
    let mut forked = 0usize;
    for robot in robots.iter().flat_map(Clone::clone) {
        // Nothing buffered may be copied into a child, which would write it out again.
        stdout.flush().map_err(|source| ForkError::Report { robot, source })?;
        // SAFETY: this process runs one thread (checked above, and nothing since has started
        // one), so the child is a consistent copy of it: no lock is held by a thread that does
        // not exist in the child, and glibc's `fork` resets its own state (its thread id,
        // robust-futex list, stdio locks) for the child. The child then runs ordinary code,
        // not only async-signal-safe calls, which a single-threaded parent allows.
        let pid = unsafe { libc::fork() };
        match pid {
            -1 => return Err(ForkError::Fork { robot, source: std::io::Error::last_os_error() }),
            0 => {
                drop(release_in);
                return Ok(child(robot, harness, launcher, null, release));
            }
            pid => {
                forked += 1;
                writeln!(stdout, "{robot} {pid}").map_err(|source| ForkError::Report { robot, source })?;
            }
        }
    }
    stdout.flush().map_err(|source| ForkError::Report { robot: 0, source })?;
    drop((launcher, null, release));
    let mut line = String::new();
    std::io::stdin().lock().read_line(&mut line).map_err(setup("read the harness's `go` on stdin"))?;
    if line.trim_end() != "go" {
        return Err(ForkError::NoGo { read: line });
    }
    if forked > 0 {
        // One byte for all: the children only look whether the pipe holds something, none
        // takes it.
        release_in.write_all(&[1]).map_err(setup("release the robots"))?;
    }
    Ok(Forked::Launcher)
}

/// In the child of robot `robot`: stdin and stdout on /dev/null, then wait for the launcher's
/// exit and the release, and take the parent-death signal of the harness.
fn child(robot: u32, harness: Pid, launcher: OwnedFd, null: std::fs::File, release: std::io::PipeReader) -> Forked {
    let abandoned = |why: String| Forked::Abandoned { robot, why: Some(why) };
    if let Err(e) = rustix::stdio::dup2_stdin(&null).and_then(|()| rustix::stdio::dup2_stdout(&null)) {
        return abandoned(format!("cannot put stdin and stdout on /dev/null: {e}"));
    }
    drop(null);
    loop {
        let mut fds = [PollFd::new(&launcher, PollFlags::IN)];
        match rustix::event::poll(&mut fds, None) {
            Ok(_) => break,
            Err(rustix::io::Errno::INTR) => continue,
            Err(e) => return abandoned(format!("cannot wait for the launcher to hand this robot to the harness: {e}")),
        }
    }
    drop(launcher);
    // The byte is there if the launcher was told `go`; the pipe is only hung up if not.
    let mut fds = [PollFd::new(&release, PollFlags::IN)];
    let released =
        rustix::event::poll(&mut fds, Some(&Timespec { tv_sec: 0, tv_nsec: 0 })).is_ok_and(|_| fds[0].revents().contains(PollFlags::IN));
    drop(release);
    if !released {
        return Forked::Abandoned { robot, why: None };
    }
    if rustix::process::getppid() != Some(harness) {
        return abandoned(format!(
            "the process that started the swarm (pid {}) is gone or did not adopt its robots (it must be a child subreaper)",
            harness.as_raw_nonzero()
        ));
    }
    if let Err(e) = rustix::process::set_parent_process_death_signal(Some(Signal::TERM)) {
        return abandoned(format!("cannot set the parent-death signal: {e}"));
    }
    // The harness may have died before the signal was set: then none will come.
    if rustix::process::getppid() != Some(harness) {
        return Forked::Abandoned { robot, why: None };
    }
    Forked::Robot(robot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_running_threads_refuses_to_fork() {
        // A second thread, alive for the whole call, so this test can never fork the test
        // process, however the test runner runs it.
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let other = std::thread::spawn(move || rx.recv());
        let result = fork_robots(std::slice::from_ref(&(0..1)));
        let _ = tx.send(());
        let _ = other.join();
        match result {
            Err(ForkError::Threads { threads }) => assert!(threads >= 2, "{threads}"),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }
}
