//! The multi-process run: one `world` process and N `agent` processes over iceoryx2.
//!
//! The harness prepares the run (checks the machine's limits, makes the run's private
//! iceoryx2 namespace, writes the resolved scenario and the agents' spec into it), starts the
//! world, waits until its services exist, starts the agents, waits until all are connected,
//! follows the world's progress, and at the end (however it comes: completion, a failing
//! process, SIGINT or SIGTERM) ends every process it started, by PID, and removes the
//! namespace. `Swarm`'s `Drop` does the ending and the removal, so no early return can leave
//! a process or a shared-memory file behind.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use agent::spec::AgentSpec;
use anyhow::{Context, bail};
use cellbus::ipc::{Limits, RunNamespace};
use rustix::process::Signal;
use serde::Serialize;

use crate::spawn;
use scenario::Resolved;
use scenario::record::Summary;
use world_process::control::{self, Answer, Ended, Report};

/// How to run the swarm.
#[derive(Debug, Clone)]
pub struct Options {
    /// The run directory (created by the world; must be empty or absent).
    pub out: PathBuf,
    /// Where the `world` and `agent` binaries are.
    pub bin_dir: PathBuf,
    /// The tmpfs directory for the run's namespace.
    pub shm: PathBuf,
    /// How long a robot's command may take in a tick before it counts as missed.
    pub deadline: Duration,
    /// Progress reports: a bar on a terminal, plain lines otherwise, or none.
    pub progress: ProgressMode,
    /// The run's namespace id (default: made from the harness's pid). Tests name it, so they
    /// can clean up after a harness they had to kill.
    pub namespace: Option<String>,
    /// Have every robot record its latency hops for `latency.json`.
    pub profile: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    Bar,
    Lines,
    Quiet,
}

/// What a finished (or stopped) multi-process run reports.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub summary: Summary,
    /// Wall time from the first spawn until every robot was connected.
    pub startup: Duration,
    /// Robot-ticks in which a command missed the deadline.
    pub misses: u64,
    /// Wall time of a control tick's exchange (first sample out to last command in).
    pub ticks: TickTimes,
    /// Resident memory halfway through the run: the world's, and the median and largest of
    /// the robots', in KiB (None where /proc could not be read).
    pub world_rss_kib: Option<u64>,
    pub agent_rss_kib: Option<(u64, u64)>,
}

/// `VmRSS` of process `pid`, in KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Percentiles of the tick times the world measured, in ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TickTimes {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// The world's `Done`: how the run ended, its missed robot-ticks and its tick times.
#[derive(Debug, Clone, Copy)]
struct Done {
    ended: Ended,
    misses: u64,
    ticks: TickTimes,
}

impl Done {
    /// The `Done` in `report`, if it is one.
    fn of(report: &Report) -> Option<Done> {
        match *report {
            Report::Done { ended, misses, tick_p50_ms, tick_p99_ms, tick_max_ms } => {
                Some(Done { ended, misses, ticks: TickTimes { p50_ms: tick_p50_ms, p99_ms: tick_p99_ms, max_ms: tick_max_ms } })
            }
            _ => None,
        }
    }
}

/// One process of the run, as `processes.json` records it.
#[derive(Debug, Clone, Serialize)]
struct ProcessRecord {
    role: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    robot: Option<u32>,
    pid: u32,
    /// `{"code": n}`, `{"signal": n}`, or null if it could not be reaped.
    exit: Option<ExitRecord>,
}

#[derive(Debug, Clone, Copy, Serialize)]
#[serde(rename_all = "lowercase")]
enum ExitRecord {
    Code(i32),
    Signal(i32),
}

/// "exited with code 1", "was killed by signal 9 (SIGKILL)".
fn describe(exit: Option<ExitStatus>) -> String {
    match exit.map(exit_record) {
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

fn exit_record(status: ExitStatus) -> ExitRecord {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => ExitRecord::Code(c),
        (None, Some(s)) => ExitRecord::Signal(s),
        (None, None) => ExitRecord::Code(-1),
    }
}

#[derive(Debug, Serialize)]
struct ProcessesFile<'a> {
    namespace: &'a str,
    /// Why the run ended.
    ended: &'a str,
    startup_ms: Option<u64>,
    misses: u64,
    /// Tick times the world measured (absent when the run did not get that far).
    #[serde(skip_serializing_if = "Option::is_none")]
    ticks: Option<TickTimes>,
    processes: Vec<ProcessRecord>,
}

/// How a robot's process is started (at the start, and again for a restart).
struct Launcher {
    bin: PathBuf,
    spec: PathBuf,
    world_pid: u32,
}

impl Launcher {
    fn start(&self, robot: u32) -> anyhow::Result<Proc> {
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
        Ok(Proc { role: "agent", robot: Some(robot), child, exit: None, faulted: false })
    }
}

struct Proc {
    role: &'static str,
    robot: Option<u32>,
    child: Child,
    exit: Option<ExitStatus>,
    /// A fault of the schedule was injected into it (its end is expected).
    faulted: bool,
}

impl Proc {
    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Reap if it has exited; true when it has.
    fn poll(&mut self) -> bool {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
        self.exit.is_some()
    }
}

/// The run's processes and namespace; dropping it ends and removes both.
struct Swarm {
    ns: RunNamespace,
    world: Option<Proc>,
    agents: Vec<Proc>,
    /// Earlier processes of robots that were restarted.
    retired: Vec<Proc>,
    /// Where each robot's process comes from, once the world runs (for restarts).
    launcher: Option<Launcher>,
    /// Robots to start again, and when.
    restarts: Vec<(Instant, usize)>,
    /// The run directory, for `processes.json`.
    out: PathBuf,
    /// Why the run ended, once known; `processes.json` is written from `Drop` if it has not
    /// been yet (a run that failed while starting has one too).
    ended: Option<String>,
    written: bool,
}

impl Swarm {
    /// Ask every live process to end (SIGTERM), wait up to `grace`, then SIGKILL the rest,
    /// and reap all.
    /// Every process started, the world first.
    fn all(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.world.iter_mut().chain(self.agents.iter_mut()).chain(self.retired.iter_mut())
    }

    fn end_all(&mut self, grace: Duration) {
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
    fn write_pids(&self) {
        let pids: String =
            self.world.iter().chain(self.agents.iter()).chain(self.retired.iter()).map(|p| format!("{}\n", p.pid())).collect();
        let path = self.ns.root().join("pids");
        if let Err(e) = std::fs::write(&path, pids) {
            tracing::warn!(path = %path.display(), error = %e, "cannot record the run's pids");
        }
    }

    fn records(&self) -> Vec<ProcessRecord> {
        self.world
            .iter()
            .chain(self.agents.iter())
            .chain(self.retired.iter())
            .map(|p| ProcessRecord { role: p.role, robot: p.robot, pid: p.pid(), exit: p.exit.map(exit_record) })
            .collect()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        self.end_all(Duration::from_secs(2));
        if !self.written {
            let ended = self.ended.take().unwrap_or_else(|| "the run failed: see the harness's error message".to_string());
            write_processes(self, &ended, None, 0, None);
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

/// A namespace id unique on this machine: the harness's pid and a per-process counter.
fn namespace_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    format!("gs{}x{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed))
}

/// The directory of the running executable, where `cargo build` puts the sibling binaries.
pub fn default_bin_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("GYRESWARM_BIN_DIR") {
        return PathBuf::from(dir);
    }
    std::env::current_exe().ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_else(|| PathBuf::from("."))
}

fn binary(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    if !path.is_file() {
        bail!(
            "cannot find the `{name}` binary in `{}`: build every binary with `cargo build --release --workspace --bins` \
             (or set GYRESWARM_BIN_DIR), or use --in-process",
            dir.display()
        );
    }
    Ok(path)
}

/// Check that this machine lets a run of `robots` robots open what it needs; raise the soft
/// open-files limit to the hard one when that is enough.
pub fn check_limits(robots: u32) -> anyhow::Result<()> {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    let need = Limits::for_robots(robots);
    let fds = need.world_fds.max(need.auctioneer_fds);
    let lim = getrlimit(Resource::Nofile);
    let soft = lim.current.unwrap_or(u64::MAX);
    let hard = lim.maximum.unwrap_or(u64::MAX);
    if soft < fds {
        if hard < fds {
            bail!(
                "{robots} robots need about {fds} open files in the world process, but this machine allows {hard} \
                 (`ulimit -Hn`); raise the hard limit (limits.conf, or `ulimit -n {fds}` as root) or run fewer robots"
            );
        }
        setrlimit(Resource::Nofile, Rlimit { current: Some(fds.max(soft)), maximum: lim.maximum })
            .with_context(|| format!("cannot raise the open-files limit from {soft} to {fds} (`ulimit -n {fds}` does it)"))?;
    }
    if let Ok(text) = std::fs::read_to_string("/proc/sys/vm/max_map_count")
        && let Ok(maps) = text.trim().parse::<u64>()
        && maps < need.world_maps
    {
        bail!(
            "{robots} robots need about {} memory maps in the world process, but vm.max_map_count is {maps}; \
             raise it with `sysctl -w vm.max_map_count={}` or run fewer robots",
            need.world_maps,
            need.world_maps
        );
    }
    Ok(())
}

/// Run `resolved` as a multi-process swarm. `stop` (set by SIGINT/SIGTERM) ends it early,
/// keeping the results so far.
pub fn run(resolved: &Resolved, opts: &Options, stop: &AtomicBool) -> anyhow::Result<Outcome> {
    let s = &resolved.scenario;
    if opts.out.exists() && std::fs::read_dir(&opts.out).map(|mut d| d.next().is_some()).unwrap_or(false) {
        bail!("output directory `{}` is not empty (it may hold an earlier run); choose another --out or remove it", opts.out.display());
    }
    let world_bin = binary(&opts.bin_dir, "world")?;
    let agent_bin = binary(&opts.bin_dir, "agent")?;
    check_limits(s.robots)?;
    if !opts.shm.is_dir() {
        bail!("`{}` does not exist: the multi-process run needs a tmpfs there (or use --in-process)", opts.shm.display());
    }
    let setup = s.setup()?;
    let id = match &opts.namespace {
        Some(id) => {
            if id.is_empty() || id.len() > 40 || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
                bail!("namespace `{id}` must be 1 to 40 ASCII letters, digits or dashes");
            }
            id.clone()
        }
        None => namespace_id(),
    };
    let ns = RunNamespace { id, shm: opts.shm.clone(), robots: s.robots, cells: setup.map.len() as u32 };
    if !ns.files().is_empty() {
        bail!("namespace `{}` is in use: `{}` or files prefixed `{}` exist in /dev/shm", ns.id, ns.root().display(), ns.prefix());
    }
    let root = ns.create_root()?;
    // Who owns the namespace, so `harness clean` never touches a live run.
    crate::clean::write_owner(&root).with_context(|| format!("cannot write the owner of `{}`", root.display()))?;
    let mut swarm = Swarm {
        ns: ns.clone(),
        world: None,
        agents: Vec::new(),
        retired: Vec::new(),
        launcher: None,
        restarts: Vec::new(),
        out: opts.out.clone(),
        ended: None,
        written: false,
    };

    let scenario_path = root.join("scenario.toml");
    std::fs::write(&scenario_path, s.to_toml()).with_context(|| format!("cannot write `{}`", scenario_path.display()))?;
    let spec_path = root.join("agent.json");
    // The baseline's plan needs the initial positions: the same initial World the world
    // process builds.
    let targets: Vec<u32> = scenario::plan::targets(s.controller.policy, &setup.world, &setup.desired)?.into_iter().map(|c| c.0).collect();
    let spec = AgentSpec {
        targets,
        message_faults: scenario::fault::message_faults(&s.faults, s.seed, s.robots, s.physics.control_dt(), s.t_end),
        profile: opts.profile,
        robots: s.robots,
        control_dt: s.physics.control_dt(),
        controller: s.controller.clone(),
        cols: s.flow.cols,
        rows: s.flow.rows,
        bounds: s.flow.bounds(),
        cells: s.flow.cells.clone(),
        desired: setup.desired.to_vec(),
        namespace: ns.id.clone(),
        shm: ns.shm.clone(),
        // Well inside the command deadline: a member that waits in vain for its cell's set
        // still answers in time.
        set_wait_ms: (opts.deadline / 2).as_millis() as u64,
        patience_ms: 500,
    };
    spec.write(&spec_path).with_context(|| format!("cannot write `{}`", spec_path.display()))?;

    let connect = Duration::from_secs(20) + Duration::from_millis(20 * u64::from(s.robots));
    let started = Instant::now();
    let mut world_cmd = Command::new(&world_bin);
    world_cmd
        .arg("--scenario")
        .arg(&scenario_path)
        .arg("--source")
        .arg(&resolved.source)
        .arg("--out")
        .arg(&opts.out)
        .arg("--namespace")
        .arg(&ns.id)
        .arg("--shm")
        .arg(&ns.shm)
        .arg("--connect-ms")
        .arg(connect.as_millis().to_string())
        .arg("--deadline-ms")
        .arg(opts.deadline.as_millis().to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut child = spawn::spawn(&mut world_cmd).with_context(|| format!("cannot start `{}`", world_bin.display()))?;
    let world_pid = child.id();
    // Where the harness confirms the faults it carried out.
    let mut world_stdin = child.stdin.take();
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
    swarm.world = Some(Proc { role: "world", robot: None, child, exit: None, faulted: false });
    swarm.write_pids();

    // The world's services must exist before robots open them.
    let mut follow = Follow::new(lines, Progress::new(opts.progress, s.ticks()));
    match follow.until(&mut swarm, Instant::now() + connect, stop, |r| matches!(r, Report::Ready))? {
        Waited::Report => {}
        Waited::Stopped => return interrupted_before_start(swarm),
        Waited::Timeout => {
            let msg = format!("the world process (pid {world_pid}) did not get ready within {} s", connect.as_secs());
            swarm.ended = Some(msg.clone());
            bail!(msg)
        }
    }
    let launcher = Launcher { bin: agent_bin.clone(), spec: spec_path.clone(), world_pid };
    for r in 0..s.robots {
        if stop.load(Ordering::Relaxed) {
            swarm.write_pids();
            return interrupted_before_start(swarm);
        }
        let proc = launcher.start(r)?;
        swarm.agents.push(proc);
    }
    swarm.launcher = Some(launcher);
    swarm.write_pids();
    let startup = match follow.until(&mut swarm, Instant::now() + connect, stop, |r| matches!(r, Report::Connected { .. }))? {
        Waited::Report => started.elapsed(),
        Waited::Stopped => return interrupted_before_start(swarm),
        Waited::Timeout => {
            let msg = format!("the robots did not all connect within {} s", connect.as_secs());
            swarm.ended = Some(msg.clone());
            bail!(msg)
        }
    };
    tracing::info!(startup_ms = startup.as_millis() as u64, robots = s.robots, "all robots connected");
    follow.progress.start();

    // The run itself: follow progress until the world says done (or stops).
    let (mut world_rss_kib, mut agent_rss_kib) = (None, None);
    follow.heard_now();
    let mut stop_sent_at: Option<Instant> = None;
    let done = loop {
        start_due_restarts(&mut swarm);
        if stop.load(Ordering::Relaxed) && stop_sent_at.is_none() {
            stop_sent_at = Some(Instant::now());
            spawn::signal(world_pid, Signal::TERM);
        }
        if stop_sent_at.is_some_and(|t| t.elapsed() > Duration::from_secs(30)) {
            let failure = format!("the world process (pid {world_pid}) did not end within 30 s of SIGTERM");
            return Err(give_up(&mut swarm, &mut follow, opts, startup, failure));
        }
        let heard = follow.next(Duration::from_millis(100));
        if let Some(done) = heard.as_ref().and_then(Done::of) {
            break done;
        }
        match heard {
            Some(Report::Fault { index, kind, tick, seconds, robots }) => {
                match inject(&mut swarm, index, &kind, tick, seconds, &robots) {
                    Ok(hit) => {
                        let answer = Answer::Go { index, hit: hit.iter().map(|&r| r as u32).collect() };
                        if let Some(stdin) = world_stdin.as_mut() {
                            // If the world is gone, its end is noticed below.
                            let _ = writeln!(stdin, "{}", answer.encode()).and_then(|()| stdin.flush());
                        }
                        // The time the harness took to carry it out is not the world's silence.
                        follow.heard_now();
                    }
                    Err(e) => {
                        tracing::warn!(fault = index, kind, "cannot carry out the fault: {e:#}");
                        // Unanswered, the world waits for the answer in vain, silently, and
                        // then goes on with the fault not injected.
                        follow.expect_silence(UNANSWERED_FAULT);
                    }
                }
            }
            Some(Report::Tick { .. }) => {
                if world_rss_kib.is_none() && follow.progress.tick >= s.ticks() / 2 {
                    world_rss_kib = swarm.world.as_ref().and_then(|w| rss_kib(w.pid()));
                    let mut agents: Vec<u64> = swarm.agents.iter().filter_map(|a| rss_kib(a.pid())).collect();
                    agents.sort_unstable();
                    agent_rss_kib = agents.last().map(|&max| (agents[agents.len() / 2], max));
                }
            }
            Some(Report::Lost { robot, tick }) => tracing::debug!(robot, tick, "the world found the robot's process gone"),
            Some(Report::Heartbeat | Report::Ready | Report::Connected { .. } | Report::Done { .. }) => {}
            None => {
                // A robot process that ends is the world's to handle (its vehicle drifts on);
                // the harness only says so. Only the world ending early ends the run.
                for a in swarm.agents.iter_mut().filter(|a| a.exit.is_none()) {
                    if a.poll() {
                        let (robot, pid, how) = (a.robot.unwrap_or(0), a.pid(), describe(a.exit));
                        if a.faulted {
                            tracing::info!(robot, pid, "robot process ended by a fault: it {how}");
                        } else if matches!(a.exit.map(exit_record), Some(ExitRecord::Code(0))) {
                            // Told to stop by the world at the end (its `done` may still be on
                            // its way): the usual end, not news.
                            tracing::debug!(robot, pid, "robot process ended cleanly");
                        } else {
                            tracing::warn!(robot, pid, "robot process {how}; the run goes on without it");
                        }
                    }
                }
                if let Some(failure) = check_world(&mut swarm) {
                    // The world may have ended just after writing `done`: that line may still
                    // be on its way through the pipe.
                    if let Some(done) = follow.wait_for_done(Duration::from_secs(2)) {
                        break done;
                    }
                    follow.progress.finish();
                    write_processes(&mut swarm, &failure, Some(startup), 0, None);
                    mark_failed(&opts.out, &failure);
                    bail!("{failure}");
                }
                // A connected world speaks at least every `control::HEARTBEAT_EVERY`, also
                // while it waits for the robots, so silence means it is stuck (stopped, hung),
                // whatever the deadlines.
                if let Some(silent) = follow.stuck() {
                    // Nothing of it is worth waiting for: its results so far are on disk.
                    if let Some(w) = swarm.world.as_ref() {
                        spawn::signal(w.pid(), Signal::KILL);
                    }
                    let failure =
                        format!("the world process (pid {world_pid}) has reported nothing for {} s: it is stuck", silent.as_secs_f64());
                    return Err(give_up(&mut swarm, &mut follow, opts, startup, failure));
                }
            }
        }
    };
    let Done { ended, misses, ticks } = done;
    follow.progress.finish();
    // The world has written its results; it and the robots now exit on their own.
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until && swarm.world.iter_mut().chain(swarm.agents.iter_mut()).any(|p| !p.poll()) {
        std::thread::sleep(Duration::from_millis(10));
    }
    swarm.end_all(Duration::from_secs(2));
    let interrupted = ended == Ended::Interrupted;
    let ended = if interrupted { "interrupted by a signal" } else { "completed" };
    write_processes(&mut swarm, ended, Some(startup), misses, Some(ticks));
    if opts.profile
        && let Err(e) = merge_latency(&swarm.ns.root().join("latency"), &opts.out.join("latency.json"))
    {
        tracing::warn!(error = %e, "cannot add the robots' hops to latency.json");
    }
    let summary = read_summary(&opts.out)?;
    // Robots that did not end cleanly: the world found those that died during the run
    // (`summary.lost`); one that failed only at the end is reported here.
    let unclean: Vec<String> = swarm
        .agents
        .iter()
        .filter(|p| !matches!(p.exit.map(exit_record), Some(ExitRecord::Code(0))))
        .filter(|p| !summary.lost.iter().any(|l| Some(l.robot) == p.robot))
        .take(5)
        .map(|p| format!("robot {} {}", p.robot.unwrap_or(0), describe(p.exit)))
        .collect();
    if !unclean.is_empty() && !interrupted {
        bail!("the run completed and its results are in `{}`, but robots did not exit cleanly: {}", opts.out.display(), unclean.join(", "));
    }
    drop(swarm);
    Ok(Outcome { summary, startup, misses, ticks, world_rss_kib, agent_rss_kib })
}

fn interrupted_before_start(mut swarm: Swarm) -> anyhow::Result<Outcome> {
    swarm.end_all(Duration::from_secs(2));
    write_processes(&mut swarm, "interrupted by a signal before every robot was connected", None, 0, None);
    bail!(Interrupted)
}

/// End a run that cannot go on because of `failure`: every process ended, `processes.json`
/// and the summary say why; the error to return.
fn give_up(swarm: &mut Swarm, follow: &mut Follow, opts: &Options, startup: Duration, failure: String) -> anyhow::Error {
    follow.progress.finish();
    swarm.end_all(Duration::from_secs(2));
    write_processes(swarm, &failure, Some(startup), 0, None);
    mark_failed(&opts.out, &failure);
    anyhow::anyhow!("{failure}; every process was ended")
}

/// How long the world waits in silence for the answer to a fault before it goes on without
/// it (30 s, in the world binary), with room to spare: the silence allowed after a fault the
/// harness could not carry out.
const UNANSWERED_FAULT: Duration = Duration::from_secs(35);

/// The run was stopped by a signal before it produced results.
#[derive(Debug, thiserror::Error)]
#[error("interrupted before the run started")]
pub struct Interrupted;

/// Start again the robots of `restart` faults whose delay is over; the old process (killed,
/// and found dead by the world) is kept in the records.
fn start_due_restarts(swarm: &mut Swarm) {
    let now = Instant::now();
    let due: Vec<usize> = swarm.restarts.iter().filter(|(at, _)| *at <= now).map(|(_, r)| *r).collect();
    if due.is_empty() {
        return;
    }
    swarm.restarts.retain(|(at, _)| *at > now);
    for r in due {
        let Some(launcher) = swarm.launcher.as_ref() else { return };
        match launcher.start(r as u32) {
            Ok(new) => {
                if let Some(slot) = swarm.agents.get_mut(r) {
                    let mut old = std::mem::replace(slot, new);
                    old.poll();
                    swarm.retired.push(old);
                }
                tracing::info!(robot = r, "robot restarted");
            }
            Err(e) => tracing::warn!(robot = r, "cannot restart the robot: {e:#}"),
        }
    }
    swarm.write_pids();
}

/// Carry out fault `index` the world announced (`Report::Fault`: its kind, its duration in
/// seconds, its robots). Returns the robots hit: those whose process was running (a robot
/// killed earlier, or between a restart's kill and its new process, is skipped).
fn inject(swarm: &mut Swarm, index: usize, kind: &str, tick: u64, seconds: f64, robots: &[u32]) -> anyhow::Result<Vec<usize>> {
    let robots: Vec<usize> = robots.iter().map(|&r| r as usize).collect();
    let mut pids = Vec::new();
    let mut hit = Vec::new();
    for &r in &robots {
        if let Some(a) = swarm.agents.get_mut(r)
            && !a.poll()
        {
            a.faulted = true;
            pids.push(a.pid());
            hit.push(r);
        }
    }
    tracing::info!(fault = index, kind, tick, robots = robots.len(), "injecting a fault");
    match kind {
        "kill" => pids.iter().for_each(|&pid| spawn::signal(pid, Signal::KILL)),
        "exit" => pids.iter().for_each(|&pid| spawn::signal(pid, Signal::USR1)),
        "restart" => {
            pids.iter().for_each(|&pid| spawn::signal(pid, Signal::KILL));
            let due = Instant::now() + Duration::from_secs_f64(seconds.clamp(0.0, 3600.0));
            swarm.restarts.extend(robots.iter().map(|&r| (due, r)));
        }
        "stall" => {
            pids.iter().for_each(|&pid| spawn::signal(pid, Signal::STOP));
            // Resumed on a timer of its own; a process that ends meanwhile is simply gone
            // (and every process is ended by pid at the end of the run in any case).
            let pids = pids.clone();
            let wall = Duration::from_secs_f64(seconds.clamp(0.0, 3600.0));
            std::thread::spawn(move || {
                std::thread::sleep(wall);
                pids.iter().for_each(|&pid| spawn::signal(pid, Signal::CONT));
            });
        }
        "kill-world" => {
            if let Some(w) = swarm.world.as_ref() {
                spawn::signal(w.pid(), Signal::KILL);
            }
        }
        // The harness's own handler takes it, as it would a Ctrl-C.
        "sigint" => spawn::signal(std::process::id(), Signal::INT),
        "sigterm" => spawn::signal(std::process::id(), Signal::TERM),
        other => bail!("unknown fault kind `{other}`"),
    }
    Ok(hit)
}

/// Add the robots' hops (each robot's stored buckets in `dir`, merged) to the world's
/// `latency.json` at `path`. Robots that ended early (faults) left none.
fn merge_latency(dir: &Path, path: &Path) -> anyhow::Result<()> {
    use cellbus::latency::{Hop, LatencyReport, StoredHops};
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut report: LatencyReport = serde_json::from_str(&text).with_context(|| format!("`{}` is not a latency report", path.display()))?;
    let mut merged: std::collections::BTreeMap<String, Hop> = std::collections::BTreeMap::new();
    let mut robots = 0;
    let mut each: Vec<(u32, cellbus::procstat::ProcStats)> = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot list `{}`", dir.display()))?.flatten() {
        let Ok(text) = std::fs::read_to_string(entry.path()) else { continue };
        let Ok(stored) = serde_json::from_str::<StoredHops>(&text) else { continue };
        robots += 1;
        let robot = entry.path().file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u32>().ok());
        if let (Some(r), Some(p)) = (robot, stored.process) {
            each.push((r, p));
        }
        for (name, buckets) in &stored.hops {
            merged.entry(name.clone()).or_default().merge(&Hop::from_buckets(buckets));
        }
    }
    for (name, hop) in merged {
        report.hops.insert(name, hop.percentiles());
    }
    report.robots_reporting = Some(robots);
    let world = report.resources.as_ref().map(|r| r.world).unwrap_or_default();
    let processes: Vec<cellbus::procstat::ProcStats> = each.iter().map(|(_, p)| *p).collect();
    report.resources = Some(cellbus::procstat::Resources::of(world, &processes, report.ticks));
    // Every process's own reading, a row each, beside the summary.
    each.sort_by_key(|(r, _)| *r);
    let mut csv = String::from("process,robot,user_s,system_s,cpu_s,peak_rss_kib,rss_kib,fds,maps\n");
    let mut row = |name: &str, robot: Option<u32>, p: &cellbus::procstat::ProcStats| {
        use std::fmt::Write as _;
        let robot = robot.map_or(String::new(), |r| r.to_string());
        let _ =
            writeln!(csv, "{name},{robot},{},{},{},{},{},{},{}", p.user_s, p.system_s, p.cpu_s, p.peak_rss_kib, p.rss_kib, p.fds, p.maps);
    };
    row("world", None, &world);
    for (r, p) in &each {
        row("agent", Some(*r), p);
    }
    let resources = path.with_file_name("resources.csv");
    std::fs::write(&resources, csv).with_context(|| format!("cannot write `{}`", resources.display()))?;
    std::fs::write(path, serde_json::to_string_pretty(&report)?).with_context(|| format!("cannot write `{}`", path.display()))
}

/// Record in the run's `summary.json` (the world's last checkpoint) that the run failed and
/// why, keeping everything else in it; written atomically. A run with no summary yet keeps
/// none.
fn mark_failed(out: &Path, why: &str) {
    let path = out.join("summary.json");
    let Ok(text) = std::fs::read_to_string(&path) else { return };
    let Ok(mut summary) = serde_json::from_str::<serde_json::Value>(&text) else { return };
    let Some(fields) = summary.as_object_mut() else { return };
    fields.insert("status".into(), "failed".into());
    fields.insert("ended".into(), why.into());
    let tmp = out.join(".summary.json.tmp");
    let written = serde_json::to_string_pretty(&summary)
        .map_err(std::io::Error::other)
        .and_then(|json| std::fs::write(&tmp, json))
        .and_then(|()| std::fs::rename(&tmp, &path));
    if let Err(e) = written {
        tracing::warn!(path = %path.display(), error = %e, "cannot record the failure in the summary");
    }
}

/// The world process, if it ended before its time, as a message naming it.
fn check_world(swarm: &mut Swarm) -> Option<String> {
    let w = swarm.world.as_mut()?;
    w.poll().then(|| format!("the world process (pid {}) ended early: it {}", w.pid(), describe(w.exit)))
}

/// A process that ended before its time, as a message naming it.
fn check_processes(swarm: &mut Swarm) -> Option<String> {
    if let Some(failure) = check_world(swarm) {
        return Some(failure);
    }
    for a in &mut swarm.agents {
        if a.poll() {
            return Some(format!("robot {} (pid {}) ended early: it {}", a.robot.unwrap_or(0), a.pid(), describe(a.exit)));
        }
    }
    None
}

fn write_processes(swarm: &mut Swarm, ended: &str, startup: Option<Duration>, misses: u64, ticks: Option<TickTimes>) {
    swarm.written = true;
    if !swarm.out.is_dir() {
        return;
    }
    let file = ProcessesFile {
        namespace: &swarm.ns.id,
        ended,
        startup_ms: startup.map(|d| d.as_millis() as u64),
        misses,
        ticks,
        processes: swarm.records(),
    };
    let path = swarm.out.join("processes.json");
    match serde_json::to_string_pretty(&file) {
        Ok(json) => {
            if let Err(e) = std::fs::write(&path, json) {
                eprintln!("harness: cannot write `{}`: {e}", path.display());
            }
        }
        Err(e) => eprintln!("harness: cannot render processes.json: {e}"),
    }
}

/// The summary the world wrote, as the in-process run returns it.
fn read_summary(out: &Path) -> anyhow::Result<Summary> {
    let path = out.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("the world wrote no `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("cannot read `{}`", path.display()))
}

enum Waited {
    Report,
    Stopped,
    Timeout,
}

/// The world's stdout, read line by line on a thread and decoded, the progress display it
/// drives, and when the world last said anything (the stuck rule).
struct Follow {
    lines: mpsc::Receiver<String>,
    progress: Progress,
    last_heard: Instant,
    /// How long the world may be silent now: `control::STUCK_AFTER`, or longer while it
    /// waits for an answer the harness did not give.
    silence: Duration,
}

impl Follow {
    fn new(lines: mpsc::Receiver<String>, progress: Progress) -> Follow {
        Follow { lines, progress, last_heard: Instant::now(), silence: control::STUCK_AFTER }
    }

    /// The next report within `wait`. A line that does not decode is warned about and
    /// skipped; it still shows the world is alive.
    fn next(&mut self, wait: Duration) -> Option<Report> {
        let until = Instant::now() + wait;
        loop {
            let line = self.lines.recv_timeout(until.saturating_duration_since(Instant::now())).ok()?;
            self.heard_now();
            match Report::decode(&line) {
                Ok(report) => {
                    if let Report::Tick { tick, t, rmse, .. } = report {
                        self.progress.update(tick, t, rmse);
                    }
                    return Some(report);
                }
                Err(e) => tracing::warn!("the world said something the harness does not understand; ignored: {e}"),
            }
        }
    }

    /// Count silence from now (after the harness itself was busy on the world's behalf).
    fn heard_now(&mut self) {
        self.last_heard = Instant::now();
        self.silence = control::STUCK_AFTER;
    }

    /// Allow `silence` from now until the world next speaks.
    fn expect_silence(&mut self, silence: Duration) {
        self.last_heard = Instant::now();
        self.silence = silence;
    }

    /// The silence allowed, if the world has now been silent longer.
    fn stuck(&self) -> Option<Duration> {
        (self.last_heard.elapsed() > self.silence).then_some(self.silence)
    }

    /// The world's `Done` if it comes within `grace` (other reports are consumed).
    fn wait_for_done(&mut self, grace: Duration) -> Option<Done> {
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if let Some(done) = self.next(Duration::from_millis(50)).as_ref().and_then(Done::of) {
                return Some(done);
            }
        }
        None
    }

    /// Wait for a report matching `want`, watching the processes.
    fn until(&mut self, swarm: &mut Swarm, deadline: Instant, stop: &AtomicBool, want: impl Fn(&Report) -> bool) -> anyhow::Result<Waited> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Waited::Stopped);
            }
            if Instant::now() >= deadline {
                return Ok(Waited::Timeout);
            }
            match self.next(Duration::from_millis(50)) {
                Some(report) if want(&report) => return Ok(Waited::Report),
                Some(_) => {}
                None => {
                    if let Some(failure) = check_processes(swarm) {
                        let msg = format!("the run could not start: {failure}");
                        swarm.ended = Some(msg.clone());
                        bail!(msg);
                    }
                }
            }
        }
    }
}

/// Progress: an indicatif bar on a terminal, a plain line every tenth of the run otherwise.
struct Progress {
    mode: ProgressMode,
    ticks: u64,
    bar: Option<indicatif::ProgressBar>,
    started: Instant,
    next_line: u64,
    last_line: Instant,
    /// The last tick the world reported.
    tick: u64,
}

impl Progress {
    fn new(mode: ProgressMode, ticks: u64) -> Progress {
        Progress { mode, ticks, bar: None, started: Instant::now(), next_line: 0, last_line: Instant::now(), tick: 0 }
    }

    fn start(&mut self) {
        self.started = Instant::now();
        if self.mode == ProgressMode::Bar {
            let bar = indicatif::ProgressBar::new(self.ticks);
            let style = indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} ticks  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style.progress_chars("=> "));
            self.bar = Some(bar);
        }
    }

    fn update(&mut self, tick: u64, t: f64, rmse: f64) {
        self.tick = tick;
        let rate = tick as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        match self.mode {
            ProgressMode::Bar => {
                if let Some(bar) = &self.bar {
                    bar.set_position(tick);
                    bar.set_message(format!("t = {t:.1}  {rate:.0} ticks/s  RMSE {rmse:.2}"));
                }
            }
            ProgressMode::Lines => {
                // Every tenth of the run, and at least every 10 s.
                if tick >= self.next_line || self.last_line.elapsed() >= Duration::from_secs(10) {
                    eprintln!("harness: t = {t:.1} ({tick}/{} ticks), {rate:.0} ticks/s, RMSE {rmse:.2}", self.ticks);
                    self.next_line = tick + (self.ticks / 10).max(1);
                    self.last_line = Instant::now();
                }
            }
            ProgressMode::Quiet => {}
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}
