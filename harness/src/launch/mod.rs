//! The multi-process run: one `world` process and N `agent` processes over iceoryx2, as one
//! sequence (`run`): check the machine's limits, make the run's private iceoryx2 namespace,
//! write the resolved scenario and the agents' spec into it, start the world and the robots'
//! launcher (which forks every robot's process meanwhile), wait until the world's services
//! exist, release the robots, wait until all are connected, follow the world to its
//! `Done`, and end every process it started, by PID, and remove the namespace, however the
//! run ends (completion, a failing process, SIGINT or SIGTERM).
//!
//! This file is the order of things and what each ending writes; each step is a module of
//! its own: `limits` (what the machine allows), `procs` (the processes and the namespace,
//! whose `Drop` ends and removes both, so no early return can leave a process or a
//! shared-memory file behind), `follow` (the world's reports, the progress display and the
//! stuck rule), `inject` (the faults the harness carries out) and `files` (`processes.json`,
//! the latency merge, the failure in `summary.json`). It holds no physics and no protocol: the
//! world process runs the run, and `world_process::control` is the channel to it.

mod files;
mod follow;
#[cfg(feature = "multi-host")]
pub mod host;
mod inject;
mod limits;
mod procs;
#[cfg(feature = "multi-host")]
mod remote;

use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use agent::spec::AgentSpec;
use anyhow::{Context, bail};
use cellbus::ipc::RunNamespace;
use rustix::process::Signal;
use world_process::control::{Ended, Report};

use crate::spawn;
use files::Ending;
pub use files::TickTimes;
pub use follow::ProgressMode;
use follow::{Broken, Follow, Followed, Progress, Waited};
pub use limits::check_limits;
use procs::{Launcher, Proc, Program, Swarm, describe};
use scenario::Resolved;
use scenario::record::Summary;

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
    /// Extra hosts and how many robots each runs (`--host ENDPOINT=COUNT`), in order.
    pub hosts: Vec<hosts::HostShare>,
    /// What the harness and the world process present to the extra hosts' daemons (a shared
    /// secret, mutual TLS); none for daemons on loopback without credentials.
    pub credentials: hosts::CredentialFiles,
    /// The robots' program and its first arguments (`--agent`), instead of the built-in
    /// `agent`: each robot is its own process of it, started with `--spec FILE --robot ID
    /// --world-pid PID` appended.
    pub agent: Option<Vec<String>>,
    /// Command deadlines a robot may miss in a row, sending nothing, before it counts as
    /// hung and is ended; 0: never.
    pub hung_after: u32,
    /// Record every message and the world's state into `run.mcap` (`crate::record`).
    pub record: bool,
    /// Have the world write its state and notes into `record/world.rec` as the run goes
    /// (what the live view reads), recording or not.
    pub world_record: bool,
}

/// Command deadlines a robot may miss in a row, sending nothing, before it counts as hung
/// (`--hung-after`'s default).
pub const HUNG_AFTER: u32 = 20;

/// What a run across machines says in a build without them.
pub const NO_MULTI_HOST: &str = "this harness was built without runs across machines: build it with the cargo feature \
     `multi-host` (`cargo build --release --workspace --bins --features multi-host`) on every machine";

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

/// The run was stopped by a signal before it produced results.
#[derive(Debug, thiserror::Error)]
#[error("interrupted before the run started")]
pub struct Interrupted;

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

/// A namespace id unique on this machine: the harness's pid and a per-process counter.
fn namespace_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    format!("gs{}x{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed))
}

/// The run's namespace: the one asked for (checked) or a new id; refused if in use.
fn namespace(opts: &Options, robots: u32, cells: u32) -> anyhow::Result<RunNamespace> {
    let id = match &opts.namespace {
        Some(id) => {
            if id.is_empty() || id.len() > 40 || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
                bail!("namespace `{id}` must be 1 to 40 ASCII letters, digits or dashes");
            }
            id.clone()
        }
        None => namespace_id(),
    };
    let ns = RunNamespace { id, shm: opts.shm.clone(), robots, cells };
    if !ns.files().is_empty() {
        bail!("namespace `{}` is in use: `{}` or files prefixed `{}` exist in /dev/shm", ns.id, ns.root().display(), ns.prefix());
    }
    Ok(ns)
}

/// What every robot process knows before the run, with `[controller]`'s settings: what
/// `agent.json` holds (a table's spec differs in its controller alone).
fn spec(s: &scenario::Scenario, setup: &scenario::Setup, ns: &RunNamespace, opts: &Options) -> anyhow::Result<AgentSpec> {
    let out = std::path::absolute(&opts.out).unwrap_or_else(|_| opts.out.clone());
    Ok(AgentSpec { profile: opts.profile, record: opts.record.then(|| out.join("record")), ..agent_spec(s, setup, ns, opts.deadline)? })
}

/// `agent.json` of scenario `s` in namespace `ns`, a robot's command due within `deadline`:
/// no profiling, no recording.
pub fn agent_spec(s: &scenario::Scenario, setup: &scenario::Setup, ns: &RunNamespace, deadline: Duration) -> anyhow::Result<AgentSpec> {
    // The baseline's plan needs the initial positions: the same initial World the world
    // process builds.
    let targets: Vec<u32> = scenario::plan::targets(s, &setup.world, &setup.desired)?.into_iter().map(|c| c.0).collect();
    Ok(AgentSpec {
        targets,
        message_faults: scenario::fault::message_faults(&s.faults, s.seed, s.robots, s.physics.control_dt(), s.t_end),
        profile: false,
        record: None,
        robots: s.robots,
        control_dt: s.physics.control_dt(),
        controller: s.controller.clone(),
        auctions: s.auction_schedule()?.is_some(),
        cols: s.flow.cols,
        rows: s.flow.rows,
        bounds: s.flow.bounds(),
        cells: s.flow.cells.clone(),
        desired: setup.desired.to_vec(),
        namespace: ns.id.clone(),
        shm: ns.shm.clone(),
        // Well inside the command deadline: a member that waits in vain for its cell's set
        // still answers in time.
        set_wait_ms: (deadline / 2).as_millis() as u64,
        patience_ms: 500,
    })
}

/// The robots' programs and their specs, written into `root`: the built-in agent with
/// `agent.json` first, then each `[[agent]]` table's program with `agent-K.json` (its policy
/// and settings); and robot by robot, its program. A robot the built-in agent would run
/// with a policy it does not know is refused.
fn programs(s: &scenario::Scenario, setup: &scenario::Setup, root: &Path, base: &AgentSpec) -> anyhow::Result<(Vec<Program>, Vec<usize>)> {
    let tables = s.agent_of(setup.world.cells()).map_err(|o| {
        anyhow::anyhow!(
            "agent[{}] and agent[{}] both name robot {}: a robot runs one program; make the tables' robots disjoint",
            o.first,
            o.second,
            o.robot
        )
    })?;
    let mut programs = Vec::with_capacity(s.agents.len() + 1);
    let write = |name: String, controller: agent::ControllerConfig| -> anyhow::Result<PathBuf> {
        let path = root.join(name);
        AgentSpec { controller, ..base.clone() }.write(&path).with_context(|| format!("cannot write `{}`", path.display()))?;
        Ok(path)
    };
    programs.push(Program { command: None, spec: write("agent.json".into(), s.controller.clone())? });
    for (t, table) in s.agents.iter().enumerate() {
        let command = table.program.as_ref().map(|p| std::iter::once(p.clone()).chain(table.args.iter().cloned()).collect());
        programs.push(Program { command, spec: write(format!("agent-{t}.json"), table.controller(&s.controller))? });
    }
    let of: Vec<usize> = tables.iter().map(|t| t.map_or(0, |t| t + 1)).collect();
    for (i, program) in programs.iter().enumerate() {
        let policy = match i {
            0 => s.controller.policy.clone(),
            t => s.agents[t - 1].controller(&s.controller).policy,
        };
        let used = of.contains(&i);
        if let (agent::Policy::Named(name), None, true) = (&policy, &program.command, used) {
            match i {
                0 => bail!(
                    "policy `{name}` is not built in: a multi-process run starts the built-in `agent` program for the robots no [[agent]] table names, and it cannot run it; give the program that runs it with --agent or an [[agent]] table's `program`, or run it with --in-process (from a harness built with it registered: README, \"Your own controller\")"
                ),
                t => bail!(
                    "agent[{}] runs policy `{name}` with the built-in `agent` program, which cannot run it: give the table the `program` that runs it (README, \"Your own controller\")",
                    t - 1
                ),
            }
        }
    }
    Ok((programs, of))
}

/// The world process, with its stdin (where the harness confirms the faults it carried out)
/// and its stdout's lines, read on a thread of their own.
fn start_world(cmd: &mut Command) -> anyhow::Result<(Proc, Option<ChildStdin>, mpsc::Receiver<String>)> {
    let (child, stdin, lines) =
        procs::spawn_piped(cmd).with_context(|| format!("cannot start `{}`", Path::new(cmd.get_program()).display()))?;
    Ok((Proc::new("world", None, child), stdin, lines))
}

/// Run `resolved` as a multi-process swarm. `stop` (set by SIGINT/SIGTERM) ends it early,
/// keeping the results so far.
pub fn run(resolved: &Resolved, opts: &Options, stop: &AtomicBool) -> anyhow::Result<Outcome> {
    let s = &resolved.scenario;
    if opts.out.exists() && std::fs::read_dir(&opts.out).map(|mut d| d.next().is_some()).unwrap_or(false) {
        bail!("output directory `{}` is not empty (it may hold an earlier run); choose another --out or remove it", opts.out.display());
    }
    // `--agent` stands for one table that gives every robot its program; the scenario the world
    // reads (and the run directory keeps) says so.
    let overridden;
    let s = match &opts.agent {
        Some(words) => {
            overridden = scenario::Scenario { agents: vec![scenario::agents::AgentTable::every(words)], ..s.clone() };
            &overridden
        }
        None => s,
    };
    let placement = hosts::Placement::of(s.robots, &opts.hosts)?;
    let across = placement.hosts() > 1;
    if across && !s.agents.is_empty() {
        bail!(
            "--agent or [[agent]] tables with --host: the extra hosts' daemons start their own installed built-in `agent` program for every robot; runs across machines take no program of a user's and no [[agent]] tables yet"
        );
    }
    if across && !cfg!(feature = "multi-host") {
        bail!(NO_MULTI_HOST);
    }
    if across && (opts.record || opts.world_record) {
        bail!(
            "--record or --view with --host: the robots of the extra hosts cannot hand in their recordings yet; record or view a run on one machine"
        );
    }
    let extra = placement.hosts() - 1;
    if let Some((i, f)) = s.faults.iter().enumerate().find(|(_, f)| f.kind.hits_host() && f.host.is_none_or(|h| h as usize > extra)) {
        bail!(
            "fault {i} (`{}`) names host {}, but this run has {extra} extra host(s): host faults hit the K-th `--host ENDPOINT=COUNT` of a run across machines",
            f.kind.name(),
            f.host.unwrap_or(0)
        );
    }
    let credentials = if across {
        let credentials = hosts::Credentials::load(&opts.credentials)?;
        let endpoints: Vec<hosts::Endpoint> = opts.hosts.iter().map(|h| h.endpoint.clone()).collect();
        hosts::credentials::check_connect(&endpoints, &credentials)?;
        credentials
    } else {
        if opts.credentials != hosts::CredentialFiles::default() {
            bail!("--secret and --tls-* are for runs across machines: give them with --host");
        }
        hosts::Credentials::default()
    };
    let world_bin = binary(&opts.bin_dir, "world")?;
    let agent_bin = binary(&opts.bin_dir, "agent")?;
    check_limits(s.robots)?;
    if !opts.shm.is_dir() {
        bail!("`{}` does not exist: the multi-process run needs a tmpfs there (or use --in-process)", opts.shm.display());
    }
    let setup = s.setup()?;
    let ns = namespace(opts, s.robots, setup.map.len() as u32)?;
    let root = ns.create_root()?;
    // From here on the swarm's `Drop` removes the namespace, however the run ends.
    let mut swarm = Swarm::new(ns.clone(), Some(opts.out.clone()));
    // Who owns the namespace, so `harness clean` never touches a live run, and whose results
    // it is for (`harness inspect RUN_DIR`).
    crate::clean::write_owner(&root).with_context(|| format!("cannot write the owner of `{}`", root.display()))?;
    let out_abs = std::path::absolute(&opts.out).unwrap_or_else(|_| opts.out.clone());
    std::fs::write(root.join("run_dir"), out_abs.as_os_str().as_encoded_bytes())
        .with_context(|| format!("cannot write `{}`", root.join("run_dir").display()))?;
    swarm.hosts = (0..placement.hosts())
        .map(|h| {
            let r = placement.robots_on(h);
            files::HostRecord {
                host: h,
                endpoint: placement.endpoint(h).map(ToString::to_string),
                robots: [r.start, r.end],
                namespace: (h == 0).then(|| ns.id.clone()),
                reported: h == 0,
            }
        })
        .collect();

    let scenario_path = root.join("scenario.toml");
    std::fs::write(&scenario_path, s.to_toml()).with_context(|| format!("cannot write `{}`", scenario_path.display()))?;
    let base = spec(s, &setup, &ns, opts)?;
    let (programs, of) = programs(s, &setup, &root, &base)?;
    #[cfg(feature = "multi-host")]
    let spec_path = programs[0].spec.clone();
    // A run across machines: every extra host takes its share first, so its gateway is there
    // when the world process connects. The run's id is this machine's namespace and the
    // time, so runs of two harnesses never share a key.
    let run_id = format!("{}t{:x}", ns.id, std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
    #[cfg(feature = "multi-host")]
    let _remote = if across {
        let spec = std::fs::read_to_string(&spec_path).with_context(|| format!("cannot read `{}`", spec_path.display()))?;
        Some(remote::offer(&placement, &credentials, &run_id, s.robots, ns.cells, &spec)?)
    } else {
        None
    };
    #[cfg(feature = "multi-host")]
    if let Some(remote) = &_remote {
        swarm.remote_faults = Some(remote.faults(&run_id));
    }
    #[cfg(not(feature = "multi-host"))]
    let _ = credentials;

    // Connecting has its own limit, longer than the stuck rule's: starting N processes takes
    // a while on a loaded machine.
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
        .arg("--hung-after")
        .arg(opts.hung_after.to_string());
    if opts.record {
        world_cmd.arg("--record");
    } else if opts.world_record {
        world_cmd.arg("--record-states");
    }
    if across {
        world_cmd.arg("--run-id").arg(&run_id);
        for h in &opts.hosts {
            world_cmd.arg("--host").arg(format!("{}={}", h.endpoint, h.count));
        }
        world_cmd.args(opts.credentials.args());
    }
    let (world, mut world_stdin, lines) = start_world(&mut world_cmd)?;
    let world_pid = world.pid();
    swarm.world = Some(world);
    swarm.write_pids();
    // The robots' processes are forked from one launcher while the world makes its services,
    // and released once they exist.
    let launcher = Launcher { bin: agent_bin.clone(), world_pid, programs, of, stderr_dir: None };
    let (forked, each): (Vec<u32>, Vec<u32>) = placement.robots_on(0).partition(|&r| launcher.forks(r));
    if !forked.is_empty() {
        swarm.forking = Some(launcher.fork(forked)?);
        swarm.write_pids();
    }

    // The world's services must exist before robots open them.
    let mut follow = Follow::new(lines, Progress::new(opts.progress, s.ticks()), world_process::control::stuck_after(s.robots));
    match follow.until(&mut swarm, &mut world_stdin, Instant::now() + connect, stop, |r| matches!(r, Report::Ready))? {
        Waited::Report => {}
        Waited::Stopped => return interrupted_before_start(swarm),
        Waited::Timeout => {
            let msg = format!("the world process (pid {world_pid}) did not get ready within {} s", connect.as_secs());
            swarm.ended = Some(msg.clone());
            bail!(msg)
        }
    }
    tracing::debug!(ms = started.elapsed().as_millis() as u64, "the world is ready");
    // The forked robots are released; every other one (a program of the user's, or a table's
    // policy) is started on its own, now that the services exist, its stderr into the run
    // directory, which the world has made. One whose program cannot be started is a faulty
    // robot: the world is told not to wait for it.
    let mut launcher = launcher;
    if launcher.programs.iter().any(|p| p.command.is_some()) {
        let dir = opts.out.join("agents");
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create `{}` for the robots' stderr", dir.display()))?;
        launcher.stderr_dir = Some(dir);
    }
    swarm.launcher = Some(launcher);
    let released = match swarm.forking.is_some() {
        true => swarm.release(Instant::now() + connect, stop),
        false => Ok(true),
    }
    .map(|released| {
        let failed = if released { swarm.start_each(each, stop) } else { None };
        match failed {
            Some(failed) => {
                for (robot, why) in failed {
                    follow::absent(&mut swarm, &mut world_stdin, robot, &why);
                }
                true
            }
            None => false,
        }
    });
    match released {
        Ok(true) => {}
        Ok(false) => {
            swarm.write_pids();
            return interrupted_before_start(swarm);
        }
        Err(e) => {
            let msg = format!("the run could not start: {e:#}");
            swarm.ended = Some(msg.clone());
            bail!(msg)
        }
    }
    tracing::debug!(ms = started.elapsed().as_millis() as u64, robots = s.robots, "the robots are released");
    swarm.write_pids();
    let startup =
        match follow.until(&mut swarm, &mut world_stdin, Instant::now() + connect, stop, |r| matches!(r, Report::Connected { .. }))? {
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

    // The run itself: follow the world until it says done (or stops).
    let followed = follow.until_done(&mut swarm, world_pid, world_stdin, stop, s.ticks());
    follow.progress.finish();
    let followed = match followed {
        Ok(followed) => followed,
        Err(Broken::WorldEnded(failure)) => {
            swarm.write_processes(Ending { ended: &failure, startup: Some(startup), misses: 0, ticks: None });
            files::mark_failed(&opts.out, &failure);
            bail!("{failure}");
        }
        Err(Broken::Stuck(failure)) => {
            // Nothing of a stuck world is worth waiting for (a stopped process cannot even
            // take SIGTERM): its results so far are on disk.
            spawn::signal(world_pid, Signal::KILL);
            swarm.end_all(Duration::from_secs(2));
            swarm.write_processes(Ending { ended: &failure, startup: Some(startup), misses: 0, ticks: None });
            files::mark_failed(&opts.out, &failure);
            bail!("{failure}; every process was ended");
        }
    };
    // What the extra hosts report of their shares, for `processes.json`.
    #[cfg(feature = "multi-host")]
    let mut gather = |swarm: &mut Swarm| {
        if let Some(remote) = &_remote {
            // A killed host reports nothing: it is not waited for.
            let killed: Vec<usize> = s
                .faults
                .iter()
                .filter(|f| f.kind == scenario::fault::FaultKind::HostKill)
                .filter_map(|f| f.host.map(|h| h as usize))
                .collect();
            remote.gather(swarm, &killed);
        }
    };
    #[cfg(not(feature = "multi-host"))]
    let mut gather = |_: &mut Swarm| {};
    finish(swarm, opts, startup, followed, &mut gather)
}

/// After the world's `Done`: let every process exit on its own (bounded), end the rest, write
/// `processes.json` and the robots' hops, and read the results back; a robot that did not
/// exit cleanly at the end of a completed run is an error.
fn finish(
    mut swarm: Swarm,
    opts: &Options,
    startup: Duration,
    followed: Followed,
    gather: &mut dyn FnMut(&mut Swarm),
) -> anyhow::Result<Outcome> {
    let Followed { done, world_rss_kib, agent_rss_kib } = followed;
    // The world has written its results; it and the robots now exit on their own.
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until && swarm.world.iter_mut().chain(swarm.agents.iter_mut()).any(|p| !p.poll()) {
        std::thread::sleep(Duration::from_millis(10));
    }
    swarm.end_all(Duration::from_secs(2));
    gather(&mut swarm);
    let interrupted = done.ended == Ended::Interrupted;
    let ended = if interrupted { "interrupted by a signal" } else { "completed" };
    swarm.write_processes(Ending { ended, startup: Some(startup), misses: done.misses, ticks: Some(done.ticks) });
    if opts.profile
        && let Err(e) = files::merge_latency(&swarm.ns.root().join("latency"), &opts.out.join("latency.json"))
    {
        tracing::warn!(error = %e, "cannot add the robots' hops to latency.json");
    }
    let summary = files::read_summary(&opts.out)?;
    // Robots that did not end cleanly: the world found those that died during the run
    // (`summary.lost`); one that failed only at the end is reported here.
    let unclean: Vec<String> = swarm
        .agents
        .iter()
        .filter(|p| !p.exited_cleanly())
        .filter(|p| !summary.lost.iter().any(|l| Some(l.robot) == p.robot))
        .take(5)
        .map(|p| format!("robot {} {}", p.robot.unwrap_or(0), describe(p.exit)))
        .collect();
    if !unclean.is_empty() && !interrupted {
        bail!("the run completed and its results are in `{}`, but robots did not exit cleanly: {}", opts.out.display(), unclean.join(", "));
    }
    drop(swarm);
    Ok(Outcome { summary, startup, misses: done.misses, ticks: done.ticks, world_rss_kib, agent_rss_kib })
}

fn interrupted_before_start(mut swarm: Swarm) -> anyhow::Result<Outcome> {
    swarm.end_all(Duration::from_secs(2));
    swarm.write_processes(Ending {
        ended: "interrupted by a signal before every robot was connected",
        startup: None,
        misses: 0,
        ticks: None,
    });
    bail!(Interrupted)
}
