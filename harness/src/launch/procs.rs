//! The run's processes and namespace: `Proc` (one child, reaped once), `Launcher` (how a
//! robot's process is started, at the start and again for a restart) and `Swarm`, which owns
//! them all with the namespace and whose `Drop` ends every process it started, by PID, writes
//! `processes.json` if nothing has yet, and removes the namespace, so that no early return
//! can leave a process or a shared-memory file behind.
//!
//! It does not decide when the run ends or why (`follow` and `mod.rs` do), and it does not
//! carry out faults (`inject` does, through these processes' pids).

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use cellbus::ipc::RunNamespace;
use rustix::process::Signal;

use super::files::{self, Ending, ExitRecord, ProcessRecord};
use crate::spawn;

/// How a robot's process is started (at the start, and again for a restart).
pub(super) struct Launcher {
    pub bin: PathBuf,
    pub spec: PathBuf,
    pub world_pid: u32,
}

impl Launcher {
    pub fn start(&self, robot: u32) -> anyhow::Result<Proc> {
        let mut cmd = Command::new(&self.bin);
        cmd.arg("--spec")
            .arg(&self.spec)
            .arg("--robot")
            .arg(robot.to_string())
            .arg("--world-pid")
            .arg(self.world_pid.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        let child = spawn::spawn(&mut cmd).with_context(|| format!("cannot start robot {robot} (`{}`)", self.bin.display()))?;
        Ok(Proc::new("agent", Some(robot), child))
    }
}

pub(super) struct Proc {
    pub role: &'static str,
    pub robot: Option<u32>,
    pub child: Child,
    pub exit: Option<ExitStatus>,
    /// A fault of the schedule was injected into it (its end is expected).
    pub faulted: bool,
}

impl Proc {
    pub fn new(role: &'static str, robot: Option<u32>, child: Child) -> Proc {
        Proc { role, robot, child, exit: None, faulted: false }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Reap if it has exited; true when it has.
    pub fn poll(&mut self) -> bool {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
        self.exit.is_some()
    }

    /// It exited with code 0.
    pub fn exited_cleanly(&self) -> bool {
        matches!(self.exit.map(ExitRecord::of), Some(ExitRecord::Code(0)))
    }
}

/// "exited with code 1", "was killed by signal 9 (SIGKILL)".
pub(super) fn describe(exit: Option<ExitStatus>) -> String {
    match exit.map(ExitRecord::of) {
        Some(ExitRecord::Code(c)) => format!("exited with code {c}"),
        Some(ExitRecord::Signal(s)) => {
            let name = match s {
                9 => " (SIGKILL)",
                15 => " (SIGTERM)",
                2 => " (SIGINT)",
                6 => " (SIGABRT)",
                11 => " (SIGSEGV)",
                _ => "",
            };
            format!("was killed by signal {s}{name}")
        }
        None => "is in an unknown state".to_string(),
    }
}

/// `VmRSS` of process `pid`, in KiB.
pub(super) fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// The run's processes and namespace; dropping it ends and removes both.
pub(super) struct Swarm {
    pub ns: RunNamespace,
    pub world: Option<Proc>,
    pub agents: Vec<Proc>,
    /// Earlier processes of robots that were restarted.
    pub retired: Vec<Proc>,
    /// Where each robot's process comes from, once the world runs (for restarts).
    pub launcher: Option<Launcher>,
    /// Robots to start again, and when.
    pub restarts: Vec<(Instant, usize)>,
    /// The run directory, for `processes.json`.
    pub out: PathBuf,
    /// Why the run ended, once known; `processes.json` is written from `Drop` if it has not
    /// been yet (a run that failed while starting has one too).
    pub ended: Option<String>,
    written: bool,
}

impl Swarm {
    /// No process yet, in namespace `ns`, writing `processes.json` into `out`.
    pub fn new(ns: RunNamespace, out: PathBuf) -> Swarm {
        Swarm {
            ns,
            world: None,
            agents: Vec::new(),
            retired: Vec::new(),
            launcher: None,
            restarts: Vec::new(),
            out,
            ended: None,
            written: false,
        }
    }

    /// Every process started, the world first.
    pub fn all(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.world.iter_mut().chain(self.agents.iter_mut()).chain(self.retired.iter_mut())
    }

    /// Ask every live process to end (SIGTERM), wait up to `grace`, then SIGKILL the rest,
    /// and reap all.
    pub fn end_all(&mut self, grace: Duration) {
        for p in self.all() {
            if !p.poll() {
                spawn::signal(p.pid(), Signal::TERM);
            }
        }
        let until = Instant::now() + grace;
        while Instant::now() < until && self.all().any(|p| !p.poll()) {
            std::thread::sleep(Duration::from_millis(10));
        }
        for p in self.all() {
            if !p.poll() {
                tracing::warn!(role = p.role, robot = ?p.robot, pid = p.pid(), "did not end in time; killing it");
                spawn::signal(p.pid(), Signal::KILL);
                if let Ok(status) = p.child.wait() {
                    p.exit = Some(status);
                }
            }
        }
    }

    /// `<root>/pids`: every process started so far, one pid per line, for whoever has to clean
    /// up after a harness that was killed (`processes.json` is written only at the end).
    pub fn write_pids(&self) {
        let pids: String =
            self.world.iter().chain(self.agents.iter()).chain(self.retired.iter()).map(|p| format!("{}\n", p.pid())).collect();
        let path = self.ns.root().join("pids");
        if let Err(e) = std::fs::write(&path, pids) {
            tracing::warn!(path = %path.display(), error = %e, "cannot record the run's pids");
        }
    }

    /// `processes.json`, with every process started and how it ended.
    pub fn write_processes(&mut self, ending: Ending<'_>) {
        self.written = true;
        let records = self
            .world
            .iter()
            .chain(self.agents.iter())
            .chain(self.retired.iter())
            .map(|p| ProcessRecord { role: p.role, robot: p.robot, pid: p.pid(), exit: p.exit.map(ExitRecord::of) })
            .collect();
        files::write_processes(&self.out, &self.ns.id, ending, records);
    }

    /// The world process, if it ended before its time, as a message naming it.
    pub fn world_ended(&mut self) -> Option<String> {
        let w = self.world.as_mut()?;
        w.poll().then(|| format!("the world process (pid {}) ended early: it {}", w.pid(), describe(w.exit)))
    }

    /// A process that ended before its time, as a message naming it.
    pub fn first_ended(&mut self) -> Option<String> {
        if let Some(failure) = self.world_ended() {
            return Some(failure);
        }
        for a in &mut self.agents {
            if a.poll() {
                return Some(format!("robot {} (pid {}) ended early: it {}", a.robot.unwrap_or(0), a.pid(), describe(a.exit)));
            }
        }
        None
    }

    /// Start again the robots of `restart` faults whose delay is over; the old process
    /// (killed, and found dead by the world) is kept in the records.
    pub fn start_due_restarts(&mut self) {
        let now = Instant::now();
        let due: Vec<usize> = self.restarts.iter().filter(|(at, _)| *at <= now).map(|(_, r)| *r).collect();
        if due.is_empty() {
            return;
        }
        self.restarts.retain(|(at, _)| *at > now);
        for r in due {
            let Some(launcher) = self.launcher.as_ref() else { return };
            match launcher.start(r as u32) {
                Ok(new) => {
                    if let Some(slot) = self.agents.get_mut(r) {
                        let mut old = std::mem::replace(slot, new);
                        old.poll();
                        self.retired.push(old);
                    }
                    tracing::info!(robot = r, "robot restarted");
                }
                Err(e) => tracing::warn!(robot = r, "cannot restart the robot: {e:#}"),
            }
        }
        self.write_pids();
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        self.end_all(Duration::from_secs(2));
        if !self.written {
            let ended = self.ended.take().unwrap_or_else(|| "the run failed: see the harness's error message".to_string());
            self.write_processes(Ending { ended: &ended, startup: None, misses: 0, ticks: None });
        }
        if let Err(e) = self.ns.remove() {
            eprintln!(
                "harness: cannot remove the run's shared memory: {e}; `rm -rf {0}/{1} {0}/{1}_*` removes it",
                self.ns.shm.display(),
                self.ns.id
            );
        }
    }
}
