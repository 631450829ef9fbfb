//! A run's namespace and the iceoryx2 configuration derived from it.
//!
//! Every run gets a private root directory on tmpfs (`/dev/shm/<id>/`) and a file prefix
//! (`<id>_`) for the shared-memory segments iceoryx2 creates directly in `/dev/shm`. Nothing of
//! one run is visible to another, and `remove` wipes a run completely once none of its
//! processes lives. The settings below are the ones the measurements in
//! `../shared/notes/iceoryx2-at-swarm-scale.md` showed a swarm of hundreds of processes needs:
//! the root on tmpfs, no dead-node scans on every node creation and service open, a small
//! expired-connection buffer, and service limits sized from N.

use std::path::PathBuf;

use iceoryx2::prelude::*;

/// What an iceoryx2 call failed with, kept as the source of our errors.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Where a run's iceoryx2 files live, and the sizes its services are made for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunNamespace {
    /// A short id, unique on this machine: `gs<harness pid>x<counter>` unless given.
    pub id: String,
    /// The parent of the private root, `/dev/shm` unless a test says otherwise.
    pub shm: PathBuf,
    /// Number of robots N.
    pub robots: u32,
    /// Number of cells.
    pub cells: u32,
}

impl RunNamespace {
    pub fn new(id: &str, robots: u32, cells: u32) -> RunNamespace {
        RunNamespace { id: id.to_string(), shm: PathBuf::from("/dev/shm"), robots, cells }
    }

    /// The private root directory: iceoryx2's node and service files, and the run's own
    /// files for its processes (the agents' spec).
    pub fn root(&self) -> PathBuf {
        self.shm.join(&self.id)
    }

    /// The prefix of every file iceoryx2 creates for this run outside the root.
    pub fn prefix(&self) -> String {
        format!("{}_", self.id)
    }

    /// The iceoryx2 configuration every process of the run uses.
    pub fn config(&self) -> Result<Config, super::names::NameError> {
        let mut config = Config::default();
        let bad = |name: String| move |e| super::names::NameError { name, source: Box::new(e) as Cause };
        let root = format!("{}/", self.root().display());
        let root = iceoryx2::prelude::Path::new(root.as_bytes()).map_err(bad(root.clone()))?;
        config.global.set_root_path(&root);
        let prefix = self.prefix();
        config.global.prefix = FileName::new(prefix.as_bytes()).map_err(bad(prefix.clone()))?;
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        // Hundreds of processes open services at once on two cores: a service being created
        // may take a while to become openable.
        config.global.creation_timeout = std::time::Duration::from_secs(10);
        // Each unit of an expired-connection buffer costs heap in every port that receives
        // (about 468 KiB per port at the default 128): 4 is plenty for a peer that left.
        // (The run has no request-response service since the tick link became blackboards.)
        config.defaults.publish_subscribe.subscriber_expired_connection_buffer = 4;
        Ok(config)
    }

    /// Every file of this run: the root directory, and the prefixed shared-memory segments,
    /// which POSIX puts in `/dev/shm` whatever the root.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        let root = self.root();
        if root.exists() {
            out.push(root);
        }
        let prefix = self.prefix();
        let mut dirs = vec![PathBuf::from("/dev/shm")];
        if self.shm != dirs[0] {
            dirs.push(self.shm.clone());
        }
        for dir in dirs {
            if let Ok(entries) = std::fs::read_dir(&dir) {
                for e in entries.flatten() {
                    if e.file_name().to_string_lossy().starts_with(&prefix) {
                        out.push(e.path());
                    }
                }
            }
        }
        out
    }

    /// Remove everything of this run. Call only when none of its processes lives.
    pub fn remove(&self) -> std::io::Result<()> {
        let mut first_error = None;
        for path in self.files() {
            let result = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
            if let Err(e) = result
                && e.kind() != std::io::ErrorKind::NotFound
            {
                first_error.get_or_insert(std::io::Error::new(e.kind(), format!("cannot remove `{}`: {e}", path.display())));
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Create the private root (it must not exist yet: ids are unique).
    pub fn create_root(&self) -> std::io::Result<PathBuf> {
        let root = self.root();
        std::fs::create_dir(&root).map_err(|e| std::io::Error::new(e.kind(), format!("cannot create `{}`: {e}", root.display())))?;
        Ok(root)
    }
}

/// What a run of N robots needs from the machine, per process, as measured for this layout
/// (`ARCHITECTURE.md`, "Cost").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Open files the world process needs.
    pub world_fds: u64,
    /// Memory maps the world process needs.
    pub world_maps: u64,
    /// Open files the auctioneer of a cell holding every robot needs.
    pub auctioneer_fds: u64,
}

impl Limits {
    pub fn for_robots(robots: u32) -> Limits {
        let n = u64::from(robots);
        // Measured (`harness profile`, N = 100-2000): the world holds 9 files and 6 maps per
        // robot (its two link blackboards: static config, dynamic config, management and data
        // segments each, and the reader's port tag) and about 100 files besides.
        Limits { world_fds: 128 + 9 * n, world_maps: 256 + 7 * n, auctioneer_fds: 64 + 6 * n }
    }
}

/// `CLOCK_MONOTONIC` in nanoseconds: comparable across the processes of one machine, used for
/// every message's `sent_ns`.
pub fn now_ns() -> u64 {
    crate::trace::now_ns()
}

/// Quiet iceoryx2's own logging (its warnings print whole port structs) unless
/// `IOX2_LOG_LEVEL` asks for more. Call once at process start.
pub fn init_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Whether process `pid` still exists (a zombie counts as existing until reaped).
pub fn process_alive(pid: u32) -> bool {
    let Some(pid) = rustix::process::Pid::from_raw(pid as i32) else { return false };
    rustix::process::test_kill_process(pid).is_ok()
}

/// Whether process `pid` is running: it exists and is not a zombie (a robot killed but not
/// yet reaped by the harness still exists as a zombie, and can never answer).
pub fn process_running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the first field after the parenthesised command name.
        Ok(stat) => {
            stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()).is_some_and(|state| state != "Z" && state != "X")
        }
        Err(_) => false,
    }
}

/// A watch on another process that tells, in one system call, whether it still runs: a pidfd
/// turns readable once the process has exited, reaped or not (a zombie has exited). Where no
/// pidfd can be had (an old kernel), it falls back to `process_running`.
#[derive(Debug)]
pub struct ProcessWatch {
    pid: u32,
    fd: Option<std::os::fd::OwnedFd>,
}

impl ProcessWatch {
    pub fn new(pid: u32) -> ProcessWatch {
        let fd = rustix::process::Pid::from_raw(pid as i32)
            .and_then(|p| rustix::process::pidfd_open(p, rustix::process::PidfdFlags::empty()).ok());
        ProcessWatch { pid, fd }
    }

    pub fn running(&self) -> bool {
        let Some(fd) = &self.fd else { return process_running(self.pid) };
        let mut fds = [rustix::event::PollFd::new(fd, rustix::event::PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&rustix::event::Timespec { tv_sec: 0, tv_nsec: 0 })) {
            Ok(0) => true,
            Ok(_) => false,
            // An interrupted look says nothing: ask /proc.
            Err(_) => process_running(self.pid),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_watched_child_runs_until_it_exits_and_counts_as_gone_before_it_is_reaped() {
        let mut child = std::process::Command::new("sleep").arg("30").spawn().expect("sleep");
        let watch = ProcessWatch::new(child.id());
        assert!(watch.fd.is_some(), "this kernel gives pidfds");
        assert!(watch.running());
        child.kill().expect("kill");
        // Not reaped yet: a zombie, which has exited.
        let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while watch.running() && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(!watch.running(), "a killed child is gone before it is reaped");
        assert!(process_alive(child.id()), "still a zombie");
        child.wait().expect("reap");
        assert!(!ProcessWatch::new(u32::MAX / 2).running(), "no such process");
    }
}
