//! The `world` binary: the world process of a multi-process swarm. It owns the flow, the
//! physics, the clock and the metrics, and writes the run's results as it goes
//! (`world::swarm`). The harness starts it; its stdout is a line protocol for the harness:
//! `ready`, `connected <ms>`, `progress <tick> <ticks> <t> <rmse>`, `done <status> <misses> <tick p50 ms> <tick p99 ms> <tick max ms>`.
//!
//! Exit codes: 0 when the run completed, 130 when a signal stopped it (results so far are
//! kept), 1 on any failure (the message on stderr says what failed).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use cellbus::RobotId;
use clap::Parser;
use scenario::record::Status;
use world_process::driver::{Deadlines, Harness, Injection, Progress};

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
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("GYRESWARM_LOG").unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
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
    let deadlines = Deadlines { connect: Duration::from_millis(args.connect_ms), command: Duration::from_millis(args.deadline_ms) };
    // Faults: the harness carries them out and answers `go <index>` on stdin.
    let mut harness = Pipes { answers: read_lines(std::io::stdin()) };
    let (summary, _stats) = world_process::driver::run_world(&scenario, &args.source, &args.out, &ns, deadlines, &stop, &mut harness)
        .with_context(|| format!("run of `{}` into `{}` failed", args.source, args.out.display()))?;
    Ok(if summary.status == Status::Interrupted { ExitCode::from(130) } else { ExitCode::SUCCESS })
}

/// The harness at the other end of stdout (reports, fault announcements) and stdin (fault
/// confirmations).
struct Pipes {
    answers: std::sync::mpsc::Receiver<String>,
}

impl Harness for Pipes {
    fn report(&mut self, p: Progress) {
        let line = match p {
            Progress::Ready => "ready".to_string(),
            Progress::Connected { ms } => format!("connected {ms}"),
            Progress::Lost { robot, tick } => format!("lost {robot} {tick}"),
            Progress::Tick { tick, ticks, t, rmse } => format!("progress {tick} {ticks} {t} {rmse}"),
            Progress::Done { status, misses, tick_p50_ms, tick_p99_ms, tick_max_ms } => {
                let status = if status == Status::Interrupted { "interrupted" } else { "completed" };
                format!("done {status} {misses} {tick_p50_ms} {tick_p99_ms} {tick_max_ms}")
            }
        };
        say(&line);
    }

    fn inject(&mut self, i: &Injection) -> Option<Vec<RobotId>> {
        let robots: Vec<String> = i.robots.iter().map(|r| r.0.to_string()).collect();
        let duration = i.fault.duration_s.unwrap_or(0.0);
        say(&format!("fault {} {} {} {} {}", i.index, i.fault.kind.name(), i.tick, duration, robots.join(",")));
        // The answer: `go <index> <robots hit, comma-separated, or ->`.
        let want = format!("go {}", i.index);
        let until = std::time::Instant::now() + FAULT_ANSWER;
        while let Some(left) = until.checked_duration_since(std::time::Instant::now()) {
            match self.answers.recv_timeout(left) {
                Ok(line) => {
                    let line = line.trim();
                    let Some(rest) = line.strip_prefix(&want) else { continue };
                    let hit = rest.trim();
                    if hit.is_empty() || hit == "-" {
                        return Some(Vec::new());
                    }
                    return Some(hit.split(',').filter_map(|r| r.parse().ok()).map(RobotId).collect());
                }
                Err(_) => break,
            }
        }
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
