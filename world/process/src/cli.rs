//! The `world` binary's command line and its run: the arguments the harness passes, the
//! signals, and `Pipes`, the harness at the other end of stdout (reports) and stdin (fault
//! confirmations), over the control channel (`control`). `main.rs` only calls `main`.
//!
//! Exit codes: 0 when the run completed, 130 when a signal stopped it (results so far are
//! kept), 1 on any failure (the message on stderr says what failed).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use cellbus::RobotId;
use clap::Parser;
use scenario::record::Status;

use crate::control::{Answer, HEARTBEAT_EVERY, Report};
use crate::driver::{Deadlines, Host, Injection};

/// The world process of a swarm run. Started by `harness run`, not by hand.
#[derive(Debug, Parser)]
#[command(name = "world", version)]
struct Args {
    /// The resolved scenario (TOML, written by the harness).
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Where the scenario came from, for the summary.
    #[arg(long)]
    source: String,
    /// The run directory to write (must be empty or absent).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The run's iceoryx2 namespace id.
    #[arg(long)]
    namespace: String,
    /// The tmpfs directory the namespace's root is in.
    #[arg(long, default_value = "/dev/shm")]
    shm: PathBuf,
    /// How long to wait for every robot to connect, in ms.
    #[arg(long, default_value_t = 30_000)]
    connect_ms: u64,
    /// How long to wait for a robot's command in a tick, in ms.
    #[arg(long, default_value_t = 5_000)]
    deadline_ms: u64,
    /// Command deadlines a robot may miss in a row, sending nothing, before it counts as
    /// hung (the harness then ends it); 0: never.
    #[arg(long, default_value_t = 20)]
    hung_after: u32,
    /// Record the commands taken and the world's state into `<out>/record/world.rec`.
    #[arg(long, conflicts_with = "run_id")]
    record: bool,
    /// Write only the world's state and notes there (what the live view reads).
    #[arg(long, conflicts_with_all = ["run_id", "record"])]
    record_states: bool,
    /// A run across machines: the run's id, which every key of its traffic carries.
    #[arg(long, requires = "hosts")]
    run_id: Option<String>,
    /// A run across machines: an extra host and its robots, ENDPOINT=COUNT, in the harness's
    /// order (repeatable; needs the cargo feature `multi-host`).
    #[arg(long = "host", value_name = "ENDPOINT=COUNT", requires = "run_id")]
    hosts: Vec<String>,
    /// A run across machines: the shared secret the hosts' daemons ask for.
    #[arg(long, value_name = "FILE", requires = "run_id")]
    secret: Option<PathBuf>,
    /// A run across machines: mutual TLS, this machine's certificate, its key and the CA.
    #[arg(long, value_name = "FILE", requires_all = ["run_id", "tls_key", "tls_ca"])]
    tls_cert: Option<PathBuf>,
    #[arg(long, value_name = "FILE", requires_all = ["run_id", "tls_cert", "tls_ca"])]
    tls_key: Option<PathBuf>,
    #[arg(long, value_name = "FILE", requires_all = ["run_id", "tls_cert", "tls_key"])]
    tls_ca: Option<PathBuf>,
}

/// The log filter of the project's binaries: `GYRESWARM_LOG` (default: warnings and errors).
/// Zenoh's own messages (runs across machines) count from errors up unless it names Zenoh: a
/// session with scouting off, as ours are on purpose, warns at every start. Its error at each
/// refused connection is left out too: a connecting side retries every 100 ms, and the
/// harness says once what to check when no daemon answers.
pub fn log_filter() -> String {
    let asked = std::env::var("GYRESWARM_LOG").unwrap_or_else(|_| "warn".into());
    if asked.contains("zenoh") { asked } else { format!("{asked},zenoh=error,zenoh_transport::unicast::establishment::open=off") }
}

/// Run the world process from its command line; the process's exit code.
pub fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt().with_env_filter(tracing_subscriber::EnvFilter::new(log_filter())).with_writer(std::io::stderr).init();
    cellbus::ipc::init_logging();
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("world: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> anyhow::Result<ExitCode> {
    use anyhow::Context;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the signal handler")?;
    }
    let text = std::fs::read_to_string(&args.scenario).with_context(|| format!("cannot read `{}`", args.scenario.display()))?;
    let path = args.scenario.display().to_string();
    let scenario = scenario::parse(&path, &text, &scenario::Overrides::default())?;
    scenario::validate(&path, &scenario)?;
    let cells = scenario.cell_map()?.len() as u32;
    let ns = cellbus::ipc::RunNamespace { id: args.namespace.clone(), shm: args.shm.clone(), robots: scenario.robots, cells };
    let deadlines = Deadlines {
        connect: Duration::from_millis(args.connect_ms),
        command: Duration::from_millis(args.deadline_ms),
        hung_after: args.hung_after,
    };
    // Faults: the harness carries them out and answers `go <index>` on stdin.
    let mut harness = Pipes { answers: read_lines(std::io::stdin()), last_said: Instant::now() };
    let ran = match &args.run_id {
        None => {
            let record = if args.record { Some(true) } else { args.record_states.then_some(false) };
            crate::driver::run_world(&scenario, &args.source, &args.out, &ns, deadlines, record, &stop, &mut harness)
        }
        Some(run_id) => across(&scenario, args, run_id, &ns, deadlines, &stop, &mut harness)?,
    };
    let (summary, _stats) = ran.with_context(|| format!("run of `{}` into `{}` failed", args.source, args.out.display()))?;
    Ok(if summary.status == Status::Interrupted { ExitCode::from(130) } else { ExitCode::SUCCESS })
}

type Ran = Result<(scenario::record::Summary, crate::driver::LinkStats), crate::driver::SwarmError>;

/// The world of a run across machines.
#[cfg(feature = "multi-host")]
fn across(
    scenario: &scenario::Scenario,
    args: &Args,
    run_id: &str,
    ns: &cellbus::ipc::RunNamespace,
    deadlines: Deadlines,
    stop: &AtomicBool,
    harness: &mut Pipes,
) -> anyhow::Result<Ran> {
    let shares = args
        .hosts
        .iter()
        .map(|h| h.parse::<hosts::HostShare>().map_err(|e| anyhow::anyhow!("`--host {h}`: {e}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let placement = hosts::Placement::of(scenario.robots, &shares)?;
    let credentials = hosts::Credentials::load(&hosts::CredentialFiles {
        secret: args.secret.clone(),
        tls_cert: args.tls_cert.clone(),
        tls_key: args.tls_key.clone(),
        tls_ca: args.tls_ca.clone(),
    })?;
    Ok(crate::driver::run_world_across(scenario, &args.source, &args.out, ns, run_id, &placement, &credentials, deadlines, stop, harness))
}

#[cfg(not(feature = "multi-host"))]
fn across(
    _: &scenario::Scenario,
    _: &Args,
    _: &str,
    _: &cellbus::ipc::RunNamespace,
    _: Deadlines,
    _: &AtomicBool,
    _: &mut Pipes,
) -> anyhow::Result<Ran> {
    anyhow::bail!("this world was built without runs across machines: build it with the cargo feature `multi-host`")
}

/// The harness at the other end of stdout (reports, fault announcements) and stdin (fault
/// confirmations).
struct Pipes {
    answers: std::sync::mpsc::Receiver<String>,
    /// When the world last said something.
    last_said: Instant,
}

impl<T> Host<T> for Pipes {
    fn report(&mut self, report: Report) {
        say(&report.encode());
        self.last_said = Instant::now();
    }

    fn waiting(&mut self) {
        if self.last_said.elapsed() >= HEARTBEAT_EVERY {
            <Self as Host<T>>::report(self, Report::Heartbeat);
        }
    }

    fn absent(&mut self) -> Vec<(RobotId, String)> {
        let mut out = Vec::new();
        while let Ok(line) = self.answers.try_recv() {
            match Answer::decode(&line) {
                Ok(Answer::Absent { robot, why }) => out.push((RobotId(robot), why)),
                // No fault is awaited while the robots connect.
                Ok(Answer::Go { .. }) => {}
                Err(e) => tracing::warn!(error = %e, "the harness sent a line the world does not understand; ignored"),
            }
        }
        out
    }

    fn inject(&mut self, _: &mut T, i: &Injection) -> Option<Vec<RobotId>> {
        let robots = i.robots.iter().map(|r| r.0).collect();
        let kind = i.fault.kind.name().to_string();
        say(&Report::Fault { index: i.index, kind, tick: i.tick, seconds: i.fault.duration_s.unwrap_or(0.0), robots }.encode());
        let until = Instant::now() + FAULT_ANSWER;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match self.answers.recv_timeout(left) {
                Ok(line) => match Answer::decode(&line) {
                    Ok(Answer::Go { index, hit }) if index == i.index => return Some(hit.into_iter().map(RobotId).collect()),
                    Ok(Answer::Go { .. } | Answer::Absent { .. }) => {}
                    Err(e) => tracing::warn!(error = %e, "the harness sent a line the world does not understand; ignored"),
                },
                Err(_) => break,
            }
        }
        tracing::warn!(fault = i.index, tick = i.tick, "the harness did not confirm the fault; it is reported as not injected");
        None
    }
}

/// How long the world waits for the harness to carry out a fault.
const FAULT_ANSWER: Duration = Duration::from_secs(30);

/// A line to the harness; if it is gone, the run goes on and the results stay.
fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}").and_then(|()| out.flush());
}

/// The lines of `input`, read on a thread of their own.
fn read_lines(input: impl std::io::Read + Send + 'static) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(input)) {
            let Ok(line) = line else { return };
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    rx
}
