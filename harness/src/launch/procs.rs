//! The run's processes and namespace: `Proc` (one child, reaped once: one the harness spawned,
//! or a robot forked by the launcher and adopted), `Launcher` (how the robots' processes are
//! started: all forked by one `agent --fork` at the start, `Forking` until they are released,
//! and one spawned alone for a restart) and `Swarm`, which owns them all with the namespace
//! and whose `Drop` ends every process it started, by PID, writes `processes.json` if nothing
//! has yet, and removes the namespace, so that no early return can leave a process or a
//! shared-memory file behind.
//!
//! It does not decide when the run ends or why (`follow` and `mod.rs` do), and it does not
//! carry out faults (`inject` does, through these processes' pids).

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use cellbus::ipc::RunNamespace;
use rustix::process::Signal;

use super::files::{self, Ending, ExitRecord, HostRecord, ProcessRecord};
use crate::spawn;

/// How robots' processes are started: the built-in agent's all at once by forking (`fork`),
/// the others and a restart one by one (`start`).
pub(super) struct Launcher {
    /// The built-in `agent` binary.
    pub bin: PathBuf,
    pub world_pid: u32,
    /// The programs the robots run: the first is the built-in agent with the run's own spec
    /// (`agent.json`), then one per `[[agent]]` table (or `--agent`).
    pub programs: Vec<Program>,
    /// Robot by robot, its program in `programs`; a robot past its end runs the first.
    pub of: Vec<usize>,
    /// Where the robots of a user's program write their stderr (`<dir>/<robot>.stderr`,
    /// appended to by a restart); None: the harness's own stderr.
    pub stderr_dir: Option<PathBuf>,
}

/// One program robots run: its command (None: the built-in `agent`) and the spec it reads.
pub(super) struct Program {
    pub command: Option<Vec<String>>,
    pub spec: PathBuf,
}

impl Launcher {
    /// Every robot runs the built-in agent with the spec at `spec` (a host daemon's share).
    #[cfg_attr(not(any(feature = "multi-host", test)), allow(dead_code))]
    pub fn builtin(bin: PathBuf, spec: PathBuf, world_pid: u32) -> Launcher {
        Launcher { bin, world_pid, programs: vec![Program { command: None, spec }], of: Vec::new(), stderr_dir: None }
    }

    /// Robot `robot`'s program.
    pub fn program_of(&self, robot: u32) -> &Program {
        let i = self.of.get(robot as usize).copied().unwrap_or(0);
        self.programs.get(i).unwrap_or(&self.programs[0])
    }

    /// Whether robot `robot` is one of those the built-in agent forks (`fork`): those of the
    /// first program.
    pub fn forks(&self, robot: u32) -> bool {
        self.of.get(robot as usize).copied().unwrap_or(0) == 0 && self.programs[0].command.is_none()
    }

    /// Where robot `robot` writes its stderr, if not to the harness's.
    pub fn stderr_of(&self, robot: u32) -> Option<PathBuf> {
        let dir = self.stderr_dir.as_ref()?;
        self.program_of(robot).command.as_ref()?;
        Some(dir.join(format!("{robot}.stderr")))
    }

    /// Robot `robot`'s program's command line.
    pub fn line_of(&self, robot: u32) -> String {
        self.line(self.program_of(robot))
    }

    /// A program's command line, as messages and `processes.json` name it.
    pub fn line(&self, program: &Program) -> String {
        program.command.as_ref().map_or_else(|| self.bin.display().to_string(), shell_words::join)
    }

    /// Start `agent --fork RANGES` for `robots` (ascending ids), which forks each of those
    /// robots' processes now and releases them when told (`Swarm::release`); the harness
    /// becomes a child subreaper first, so they become its children then.
    pub fn fork(&self, robots: Vec<u32>) -> anyhow::Result<Forking> {
        spawn::become_subreaper().context("cannot make the harness a child subreaper (needed to adopt the forked robots)")?;
        let ranges: Vec<String> = scenario::agents::spans(&robots).iter().map(|[a, b]| format!("{a}..{b}")).collect();
        let mut cmd = Command::new(&self.bin);
        cmd.arg("--spec")
            .arg(&self.programs[0].spec)
            .arg("--fork")
            .arg(ranges.join(","))
            .arg("--world-pid")
            .arg(self.world_pid.to_string());
        let program = self.bin.display().to_string();
        Forking::start(&mut cmd, robots, program)
            .with_context(|| format!("cannot start the robots' launcher (`{} --fork`)", self.bin.display()))
    }

    /// Start robot `robot`'s process on its own: its program, with `--spec FILE --robot ID
    /// --world-pid PID` appended.
    pub fn start(&self, robot: u32) -> anyhow::Result<Proc> {
        let program = self.program_of(robot);
        let mut cmd = match program.command.as_deref() {
            Some([first, args @ ..]) => {
                let mut c = Command::new(first);
                c.args(args);
                c
            }
            _ => Command::new(&self.bin),
        };
        cmd.arg("--spec")
            .arg(&program.spec)
            .arg("--robot")
            .arg(robot.to_string())
            .arg("--world-pid")
            .arg(self.world_pid.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        let line = self.line(program);
        if let Some(path) = self.stderr_of(robot) {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .with_context(|| format!("cannot open `{}` for robot {robot}'s stderr", path.display()))?;
            cmd.stderr(file);
        }
        let child = match spawn::spawn(&mut cmd) {
            Ok(child) => child,
            Err(e) => {
                // Nothing was written to it: no stderr file for a robot that never ran.
                if let Some(path) = self.stderr_of(robot)
                    && std::fs::metadata(&path).is_ok_and(|m| m.len() == 0)
                {
                    let _ = std::fs::remove_file(&path);
                }
                return Err(anyhow::Error::new(e).context(format!("cannot start robot {robot} (`{line}`)")));
            }
        };
        let mut p = Proc::new("agent", Some(robot), child);
        p.program = Some(line);
        Ok(p)
    }
}

/// The robots' launcher while its robots wait to be released: the process, its stdin (where
/// `go` is written) and its stdout's lines (`ROBOT PID`, one a robot), read on a thread.
pub(super) struct Forking {
    proc: Proc,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
    /// Its robots, ascending.
    robots: Vec<u32>,
    /// The program they run, for `processes.json`.
    program: String,
    /// The robots reported so far: (robot, pid).
    reported: Vec<(u32, u32)>,
}

/// Start `cmd` (`spawn::spawn`) with its stdin piped to us and its stdout's lines read on a
/// thread of their own; its stderr is ours.
pub(super) fn spawn_piped(cmd: &mut Command) -> std::io::Result<(Child, Option<ChildStdin>, mpsc::Receiver<String>)> {
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::inherit());
    let mut child = spawn::spawn(cmd)?;
    let stdin = child.stdin.take();
    let (tx, lines) = mpsc::channel::<String>();
    if let Some(stdout) = child.stdout.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
    }
    Ok((child, stdin, lines))
}

impl Forking {
    /// Start `cmd`, a launcher of robots `robots`, with its stdin and stdout piped.
    fn start(cmd: &mut Command, robots: Vec<u32>, program: String) -> std::io::Result<Forking> {
        let (child, stdin, lines) = spawn_piped(cmd)?;
        Ok(Forking { proc: Proc::new("launcher", None, child), stdin, lines, robots, program, reported: Vec::new() })
    }

    /// Robot `robot`'s process `pid`, as it reported it.
    fn proc(&self, robot: u32, pid: u32) -> Proc {
        let mut p = Proc::forked(robot, pid);
        p.program = Some(self.program.clone());
        p
    }

    /// Take the lines that have come, until `until` (or at once if it has passed); true once
    /// the launcher's stdout has ended. A line that is not `ROBOT PID` is an error.
    fn take_lines(&mut self, until: Instant) -> anyhow::Result<bool> {
        loop {
            let line = match self.lines.recv_timeout(until.saturating_duration_since(Instant::now())) {
                Ok(line) => line,
                Err(mpsc::RecvTimeoutError::Timeout) => return Ok(false),
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(true),
            };
            let parsed = line.split_once(' ').and_then(|(r, p)| Some((r.parse::<u32>().ok()?, p.parse::<u32>().ok()?)));
            match parsed {
                Some((robot, pid)) if self.robots.binary_search(&robot).is_ok() && pid > 0 => self.reported.push((robot, pid)),
                _ => bail!("the robots' launcher (pid {}) said `{line}`, not `ROBOT PID`", self.proc.pid()),
            }
        }
    }
}

/// How the harness holds a process: one it spawned, or a robot forked by the launcher and
/// adopted once the launcher exited (a child all the same, reaped by pid).
enum Handle {
    Spawned(Child),
    Forked(u32),
}

pub(super) struct Proc {
    pub role: &'static str,
    pub robot: Option<u32>,
    handle: Handle,
    pub exit: Option<ExitStatus>,
    /// It could not be reaped (it was not this process's child): its end is unknown.
    lost: bool,
    /// A fault of the schedule was injected into it (its end is expected).
    pub faulted: bool,
    /// A robot's program (its command line), for `processes.json`.
    pub program: Option<String>,
}

impl Proc {
    pub fn new(role: &'static str, robot: Option<u32>, child: Child) -> Proc {
        Proc { role, robot, handle: Handle::Spawned(child), exit: None, lost: false, faulted: false, program: None }
    }

    /// Robot `robot`'s process `pid`, forked by the launcher, which has exited.
    fn forked(robot: u32, pid: u32) -> Proc {
        Proc { role: "agent", robot: Some(robot), handle: Handle::Forked(pid), exit: None, lost: false, faulted: false, program: None }
    }

    pub fn pid(&self) -> u32 {
        match &self.handle {
            Handle::Spawned(child) => child.id(),
            Handle::Forked(pid) => *pid,
        }
    }

    /// Reap if it has exited (waiting for it with `block`); true when it has.
    fn reap(&mut self, block: bool) -> bool {
        if self.exit.is_some() || self.lost {
            return true;
        }
        match &mut self.handle {
            Handle::Spawned(child) => {
                let status = if block { child.wait().map(Some) } else { child.try_wait() };
                if let Ok(Some(status)) = status {
                    self.exit = Some(status);
                }
            }
            Handle::Forked(pid) => {
                use std::os::unix::process::ExitStatusExt;
                let Some(id) = rustix::process::Pid::from_raw(*pid as i32) else {
                    self.lost = true;
                    return true;
                };
                let options = if block { rustix::process::WaitOptions::empty() } else { rustix::process::WaitOptions::NOHANG };
                match rustix::process::waitpid(Some(id), options) {
                    Ok(Some((_, status))) => self.exit = Some(ExitStatus::from_raw(status.as_raw())),
                    Ok(None) | Err(rustix::io::Errno::INTR) => {}
                    Err(e) => {
                        tracing::warn!(robot = ?self.robot, pid, error = %e, "cannot reap the robot's process");
                        self.lost = true;
                    }
                }
            }
        }
        self.exit.is_some() || self.lost
    }

    /// Reap if it has exited; true when it has.
    pub fn poll(&mut self) -> bool {
        self.reap(false)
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
    /// The launcher and the robots it forked, until they are released (`release`).
    pub forking: Option<Forking>,
    /// Where each robot's process comes from, once the world runs (for restarts).
    pub launcher: Option<Launcher>,
    /// Robots to start again, and when.
    pub restarts: Vec<(Instant, usize)>,
    /// The run directory, for `processes.json` (None: a host daemon's share, which records
    /// nothing of its own).
    pub out: Option<PathBuf>,
    /// Why the run ended, once known; `processes.json` is written from `Drop` if it has not
    /// been yet (a run that failed while starting has one too).
    pub ended: Option<String>,
    /// Every host of the run (this machine first) and the processes the extra hosts
    /// reported, for `processes.json`.
    pub hosts: Vec<HostRecord>,
    pub remote: Vec<ProcessRecord>,
    /// A run across machines: how a fault reaches the robots of an extra host.
    pub remote_faults: Option<super::inject::RemoteFaults>,
    /// Robots whose program could not be started (no process), for `processes.json`.
    pub unstarted: Vec<ProcessRecord>,
    /// What became of robots the run gave up on, by robot, for `processes.json`.
    pub notes: std::collections::BTreeMap<u32, String>,
    /// Robots told to the world as absent while connecting.
    pub absent: std::collections::BTreeSet<u32>,
    written: bool,
}

impl Swarm {
    /// No process yet, in namespace `ns`, writing `processes.json` into `out` if given.
    pub fn new(ns: RunNamespace, out: Option<PathBuf>) -> Swarm {
        Swarm {
            ns,
            world: None,
            agents: Vec::new(),
            retired: Vec::new(),
            forking: None,
            launcher: None,
            restarts: Vec::new(),
            out,
            ended: None,
            hosts: Vec::new(),
            remote: Vec::new(),
            remote_faults: None,
            unstarted: Vec::new(),
            notes: std::collections::BTreeMap::new(),
            absent: std::collections::BTreeSet::new(),
            written: false,
        }
    }

    /// Every process started, the world first.
    pub fn all(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.world.iter_mut().chain(self.agents.iter_mut()).chain(self.retired.iter_mut())
    }

    /// Tell the launcher to release its robots, take every robot's pid and wait for the
    /// launcher to exit (until `deadline`, or `stop`): the robots are then this process's
    /// children, in `agents` by id. Ok(false) if stopped. Every robot must be reported once
    /// and the launcher must exit with 0, or the run cannot start.
    pub fn release(&mut self, deadline: Instant, stop: &AtomicBool) -> anyhow::Result<bool> {
        let Some(forking) = self.forking.as_mut() else { bail!("no robots were forked") };
        let launcher = forking.proc.pid();
        if let Some(mut stdin) = forking.stdin.take() {
            // A launcher that is gone cannot read it: that shows below as its exit.
            let _ = writeln!(stdin, "go").and_then(|()| stdin.flush());
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            if Instant::now() >= deadline {
                bail!("the robots' launcher (pid {launcher}) did not report every robot in time");
            }
            let ended = forking.take_lines(Instant::now() + Duration::from_millis(50))?;
            if forking.proc.poll() {
                // What it wrote is in the pipe; its stdout ends with it (unless a child still
                // holds it, which a robot does not: it puts its own on /dev/null at once).
                if !ended {
                    forking.take_lines(Instant::now() + Duration::from_millis(500))?;
                }
                break;
            }
            if ended {
                // Its stdout closes a moment before it can be reaped.
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let mut forking = self.forking.take().expect("checked above");
        forking.reported.sort_unstable();
        let forked: Vec<Proc> = forking.reported.iter().map(|&(robot, pid)| forking.proc(robot, pid)).collect();
        let ids_match = forked.len() == forking.robots.len() && forked.iter().zip(&forking.robots).all(|(p, &r)| p.robot == Some(r));
        let reported = forked.len();
        self.agents.extend(forked);
        self.agents.sort_by_key(|p| p.robot);
        if !forking.proc.exited_cleanly() {
            bail!("the robots' launcher (pid {launcher}) {} (its message, if any, is above)", describe(forking.proc.exit));
        }
        if !ids_match {
            bail!("the robots' launcher (pid {launcher}) reported {reported} robots of {}, or some twice", forking.robots.len());
        }
        Ok(true)
    }

    /// End the launcher if it still runs (its robots are then never released and leave on
    /// their own), reap it, and take over the robots it reported, so they are ended and
    /// reaped with the rest.
    fn end_forking(&mut self) {
        let Some(mut forking) = self.forking.take() else { return };
        if !forking.proc.poll() {
            spawn::signal(forking.proc.pid(), Signal::KILL);
            forking.proc.reap(true);
        }
        // Its stdout ends with it (each robot put its own on /dev/null at once).
        let _ = forking.take_lines(Instant::now() + Duration::from_secs(1));
        let forked: Vec<Proc> = forking.reported.iter().map(|&(robot, pid)| forking.proc(robot, pid)).collect();
        self.agents.extend(forked);
        self.agents.sort_by_key(|p| p.robot);
    }

    /// Ask every live process to end (SIGTERM), wait up to `grace`, then SIGKILL the rest,
    /// and reap all.
    pub fn end_all(&mut self, grace: Duration) {
        self.end_forking();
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
                p.reap(true);
            }
        }
    }

    /// `<root>/pids`: every process started so far, one pid per line, for whoever has to clean
    /// up after a harness that was killed (`processes.json` is written only at the end).
    /// The launcher and the robots it has reported come last, while it runs.
    pub fn write_pids(&self) {
        let forking = self.forking.iter().flat_map(|f| std::iter::once(f.proc.pid()).chain(f.reported.iter().map(|&(_, pid)| pid)));
        let pids: String = self
            .world
            .iter()
            .chain(self.agents.iter())
            .chain(self.retired.iter())
            .map(Proc::pid)
            .chain(forking)
            .map(|pid| format!("{pid}\n"))
            .collect();
        let path = self.ns.root().join("pids");
        if let Err(e) = std::fs::write(&path, pids) {
            tracing::warn!(path = %path.display(), error = %e, "cannot record the run's pids");
        }
    }

    /// Every process started and how it ended, as host `host` of a run.
    pub fn records(&self, host: usize) -> Vec<ProcessRecord> {
        self.world
            .iter()
            .chain(self.agents.iter())
            .chain(self.retired.iter())
            .map(|p| ProcessRecord {
                role: p.role.to_string(),
                host,
                robot: p.robot,
                program: p.program.clone(),
                pid: p.pid(),
                exit: p.exit.map(ExitRecord::of),
                note: p.robot.filter(|_| p.role == "agent").and_then(|r| self.notes.get(&r).cloned()),
            })
            .chain(self.unstarted.iter().map(|u| ProcessRecord { note: u.robot.and_then(|r| self.notes.get(&r).cloned()), ..u.clone() }))
            .collect()
    }

    /// Note what became of robot `robot`, naming its program and where its stderr is; the
    /// note, also logged as a warning.
    pub fn note(&mut self, robot: u32, what: &str) -> String {
        let (line, stderr) = match self.launcher.as_ref() {
            Some(l) => (l.line_of(robot), l.stderr_of(robot)),
            None => (String::from("agent"), None),
        };
        let stderr = match stderr {
            None => "its stderr went to the harness's".to_string(),
            Some(p) if p.exists() => format!("its stderr is in `{}`", p.display()),
            Some(_) => "it wrote no stderr".to_string(),
        };
        let note = format!("robot {robot} (`{line}`) {what}; {stderr}");
        tracing::warn!("{note}");
        self.notes.insert(robot, note.clone());
        note
    }

    /// Robots whose process ended before the run started, not told to the world yet: each
    /// with how it ended.
    pub fn ended_before_start(&mut self) -> Vec<(u32, String)> {
        let mut out = Vec::new();
        for a in &mut self.agents {
            let Some(robot) = a.robot else { continue };
            if !self.absent.contains(&robot) && a.poll() {
                out.push((robot, format!("ended before it said hello: it {}", describe(a.exit))));
            }
        }
        out
    }

    /// `processes.json`, with every host and every process started and how it ended.
    pub fn write_processes(&mut self, ending: Ending<'_>) {
        self.written = true;
        let mut records = self.records(0);
        records.extend(self.remote.iter().cloned());
        if self.hosts.is_empty() {
            // A run on this machine alone.
            self.hosts.push(HostRecord {
                host: 0,
                endpoint: None,
                robots: [0, self.ns.robots],
                namespace: Some(self.ns.id.clone()),
                reported: true,
            });
        }
        if let Some(out) = &self.out {
            files::write_processes(out, &self.ns.id, ending, &self.hosts, records);
        }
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
        // Before `go` the launcher only waits: any end of it is early.
        if let Some(f) = self.forking.as_mut()
            && f.proc.poll()
        {
            return Some(format!("the robots' launcher (pid {}) ended early: it {}", f.proc.pid(), describe(f.proc.exit)));
        }
        None
    }

    /// Start each robot of `robots` as a process of its own with the swarm's launcher (a
    /// program of the user's, which need not fork): the robots are this process's children,
    /// in `agents` by id. A robot whose program cannot be started is no failure of the run:
    /// it is in `unstarted`, and returned with why. None if stopped (or there is no launcher).
    pub fn start_each(&mut self, robots: impl IntoIterator<Item = u32>, stop: &AtomicBool) -> Option<Vec<(u32, String)>> {
        let launcher = self.launcher.take()?;
        let failed = self.start_each_with(&launcher, robots, stop);
        self.launcher = Some(launcher);
        failed
    }

    fn start_each_with(
        &mut self,
        launcher: &Launcher,
        robots: impl IntoIterator<Item = u32>,
        stop: &AtomicBool,
    ) -> Option<Vec<(u32, String)>> {
        let mut failed = Vec::new();
        for r in robots {
            if stop.load(Ordering::Relaxed) {
                self.agents.sort_by_key(|p| p.robot);
                return None;
            }
            match launcher.start(r) {
                Ok(p) => self.agents.push(p),
                Err(e) => {
                    let why = format!("could not be started: {e:#}");
                    self.unstarted.push(ProcessRecord {
                        role: "agent".into(),
                        host: 0,
                        robot: Some(r),
                        program: Some(launcher.line_of(r)),
                        pid: 0,
                        exit: None,
                        note: None,
                    });
                    failed.push((r, why));
                }
            }
        }
        self.agents.sort_by_key(|p| p.robot);
        Some(failed)
    }

    /// Robot `robot`'s process (`agents` holds this machine's robots in id order, from the
    /// first id it runs).
    pub fn agent_mut(&mut self, robot: u32) -> Option<&mut Proc> {
        agent_in(&mut self.agents, robot)
    }

    /// The host robot `robot` runs on: 0 for this machine (also where no hosts are listed).
    pub fn host_of(&self, robot: u32) -> usize {
        self.hosts.iter().find(|h| (h.robots[0]..h.robots[1]).contains(&robot)).map_or(0, |h| h.host)
    }

    /// Start again the robots of `restart` faults whose delay is over; the old process
    /// (killed, and found dead by the world) is kept in the records. A robot whose process
    /// runs (a later restart of it came first) is not started twice: two processes of one
    /// robot cannot share its link.
    pub fn start_due_restarts(&mut self) {
        let now = Instant::now();
        let due: Vec<usize> = self.restarts.iter().filter(|(at, _)| *at <= now).map(|(_, r)| *r).collect();
        if due.is_empty() {
            return;
        }
        self.restarts.retain(|(at, _)| *at > now);
        for r in due {
            let Some(launcher) = self.launcher.as_ref() else { return };
            if let Some(running) = agent_in(&mut self.agents, r as u32)
                && !running.poll()
            {
                tracing::warn!(robot = r, pid = running.pid(), "a restart is due but the robot runs already; not started twice");
                continue;
            }
            match launcher.start(r as u32) {
                Ok(new) => {
                    if let Some(slot) = agent_in(&mut self.agents, r as u32) {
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

/// Robot `robot`'s process in `agents` (in id order).
fn agent_in(agents: &mut [Proc], robot: u32) -> Option<&mut Proc> {
    let i = agents.binary_search_by_key(&Some(robot), |p| p.robot).ok()?;
    agents.get_mut(i)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A swarm in a scratch namespace under a temporary directory (its `processes.json` there too).
    fn scratch_swarm(tag: &str) -> (tempfile::TempDir, Swarm) {
        let dir = tempfile::tempdir().expect("tempdir");
        let ns = RunNamespace { id: format!("procs{}{tag}", std::process::id()), shm: dir.path().to_path_buf(), robots: 2, cells: 1 };
        ns.create_root().expect("root");
        let swarm = Swarm::new(ns, Some(dir.path().join("out")));
        std::fs::create_dir(dir.path().join("out")).expect("out");
        (dir, swarm)
    }

    /// A stand-in launcher: `sh` forks `sleep`s as its robots and reports them as the agent
    /// does, then runs `then`.
    fn fake_launcher(swarm: &mut Swarm, then: &str) {
        spawn::become_subreaper().expect("subreaper");
        let script = format!("sleep 30 & echo \"0 $!\"; sleep 30 & echo \"1 $!\"; {then}");
        let forking = Forking::start(Command::new("sh").arg("-c").arg(script), vec![0, 1], "sh".into()).expect("sh");
        swarm.forking = Some(forking);
    }

    /// A scratch swarm whose two stand-in robots the fake launcher forked and `release` let go.
    fn released_swarm(tag: &str) -> (tempfile::TempDir, Swarm) {
        let (dir, mut swarm) = scratch_swarm(tag);
        fake_launcher(&mut swarm, "read line; [ \"$line\" = go ]");
        let stop = AtomicBool::new(false);
        assert!(swarm.release(Instant::now() + Duration::from_secs(20), &stop).expect("released"));
        (dir, swarm)
    }

    fn processes(dir: &tempfile::TempDir) -> serde_json::Value {
        let text = std::fs::read_to_string(dir.path().join("out/processes.json")).expect("processes.json");
        serde_json::from_str(&text).expect("json")
    }

    #[test]
    fn released_robots_are_adopted_by_the_harness_ended_and_reaped_by_pid() {
        let (dir, mut swarm) = released_swarm("go");
        let pids: Vec<u32> = swarm.agents.iter().map(Proc::pid).collect();
        assert_eq!(swarm.agents.iter().map(|p| p.robot).collect::<Vec<_>>(), [Some(0), Some(1)]);
        // Children of this process now: running, and reapable by pid.
        let parent = |pid: u32| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
            stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().nth(1).map(str::to_string)).expect("ppid")
        };
        for (p, &pid) in swarm.agents.iter_mut().zip(&pids) {
            assert!(!p.poll(), "robot {pid} still runs");
            assert_eq!(parent(pid), std::process::id().to_string(), "robot {pid} was adopted");
        }
        drop(swarm);
        let records = processes(&dir);
        let agents: Vec<_> = records["processes"].as_array().expect("array").iter().filter(|p| p["role"] == "agent").cloned().collect();
        assert_eq!(agents.len(), 2, "{records}");
        for a in &agents {
            assert_eq!(a["exit"]["signal"], 15, "ended by SIGTERM and reaped: {a}");
        }
        for pid in pids {
            assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists(), "{pid} is gone");
        }
    }

    #[test]
    fn a_due_restart_starts_a_dead_robot_again_and_never_a_second_process_of_a_live_one() {
        let (_dir, mut swarm) = released_swarm("restart");
        // `true --spec .. --robot 1 ..` stands in for a restarted agent.
        swarm.launcher = Some(Launcher::builtin(PathBuf::from("true"), PathBuf::from("spec.json"), 0));
        let before: Vec<u32> = swarm.agents.iter().map(Proc::pid).collect();
        spawn::signal(before[1], Signal::KILL);
        assert!(wait_for(|| swarm.agents[1].poll()), "robot 1 ended");
        swarm.restarts = vec![(Instant::now(), 0), (Instant::now(), 1)];
        swarm.start_due_restarts();
        assert!(swarm.restarts.is_empty());
        assert_eq!(swarm.agents[0].pid(), before[0], "robot 0 runs: not started twice");
        assert_ne!(swarm.agents[1].pid(), before[1], "robot 1 was dead: started again");
        assert_eq!(swarm.retired.iter().map(Proc::pid).collect::<Vec<_>>(), [before[1]]);
    }

    /// Poll `done` for up to 10 s.
    fn wait_for(mut done: impl FnMut() -> bool) -> bool {
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until {
            if done() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    #[test]
    fn a_launcher_that_fails_before_go_fails_the_start_naming_it_and_its_robots_are_ended() {
        let (dir, mut swarm) = scratch_swarm("fail");
        fake_launcher(&mut swarm, "exit 3");
        let stop = AtomicBool::new(false);
        let err = swarm.release(Instant::now() + Duration::from_secs(20), &stop).expect_err("no start");
        assert!(err.to_string().contains("launcher") && err.to_string().contains("exited with code 3"), "{err}");
        let pids: Vec<u32> = swarm.agents.iter().map(Proc::pid).collect();
        assert_eq!(pids.len(), 2);
        drop(swarm);
        assert_eq!(processes(&dir)["processes"].as_array().map(Vec::len), Some(2));
        for pid in pids {
            assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists(), "{pid} is gone");
        }
    }

    #[test]
    fn a_launcher_that_says_anything_but_robot_and_pid_is_an_error() {
        let (_dir, mut swarm) = scratch_swarm("bad");
        spawn::become_subreaper().expect("subreaper");
        swarm.forking =
            Some(Forking::start(Command::new("sh").arg("-c").arg("echo hello; read line"), vec![0, 1], "sh".into()).expect("sh"));
        let stop = AtomicBool::new(false);
        let err = swarm.release(Instant::now() + Duration::from_secs(20), &stop).expect_err("no start");
        assert!(err.to_string().contains("said `hello`, not `ROBOT PID`"), "{err}");
    }
}
