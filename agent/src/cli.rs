//! The `agent` binary's command line and its run: parsing (by hand, not with clap: every
//! robot process would carry clap's code in its resident memory, and N robots make that
//! count), signals, and the exit codes. `main.rs` only calls `main`.
//!
//! Exit codes: 0 when the world ended the run (or on SIGUSR1, the harness's `exit` fault, which
//! ends it at once without a word to anyone), 3 when a signal (SIGTERM, SIGINT) ended it,
//! 1 on any failure (the message on stderr names the robot and what failed), 2 on a usage
//! error.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

const USAGE: &str = "usage: agent --spec FILE --robot ID [--world-pid PID]

One robot of a multi-process swarm, started by `harness run`, not by hand.
  --spec FILE       the run's agent spec (JSON, written by the harness)
  --robot ID        this robot's id, 0..N
  --world-pid PID   the world process, checked whenever the world is silent for a while";

/// The command line. Parsed by hand, not with clap: every robot process would carry clap's
/// code in its resident memory, and N robots make that count.
#[derive(Debug)]
struct Args {
    spec: PathBuf,
    robot: u32,
    world_pid: Option<u32>,
}

fn parse_args() -> Result<Args, String> {
    let mut spec = None;
    let mut robot = None;
    let mut world_pid = None;
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--spec" => spec = Some(PathBuf::from(value()?)),
            "--robot" => robot = Some(value()?.parse::<u32>().map_err(|e| format!("--robot: {e}"))?),
            "--world-pid" => world_pid = Some(value()?.parse::<u32>().map_err(|e| format!("--world-pid: {e}"))?),
            "--help" | "-h" => return Err(String::new()),
            "--version" | "-V" => return Err(format!("agent {}", env!("CARGO_PKG_VERSION"))),
            other => return Err(format!("unexpected argument `{other}`")),
        }
    }
    match (spec, robot) {
        (Some(spec), Some(robot)) => Ok(Args { spec, robot, world_pid }),
        _ => Err("--spec and --robot are required".to_string()),
    }
}

/// Run the agent process from its command line; the process's exit code.
pub fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(msg) if msg.starts_with("agent ") => {
            println!("{msg}");
            return ExitCode::SUCCESS;
        }
        Err(msg) if msg.is_empty() => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(msg) => {
            eprintln!("agent: {msg}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    // A plain level, not an EnvFilter: the filter's regex engine alone would add a megabyte
    // to every robot's resident memory. GYRESWARM_LOG=debug etc. still works.
    let level = std::env::var("GYRESWARM_LOG")
        .ok()
        .and_then(|v| v.rsplit([',', '=']).next().and_then(|l| l.trim().parse::<tracing::Level>().ok()))
        .unwrap_or(tracing::Level::WARN);
    tracing_subscriber::fmt().with_max_level(level).with_writer(std::io::stderr).init();
    cellbus::ipc::init_logging();
    let stop = Arc::new(AtomicBool::new(false));
    // SIGUSR1 is the harness's `exit` fault: leave at once, cleanly and without a word.
    let vanish = Arc::new(AtomicBool::new(false));
    for (signal, flag) in [
        (signal_hook::consts::SIGINT, &stop),
        (signal_hook::consts::SIGTERM, &stop),
        (signal_hook::consts::SIGUSR1, &stop),
        (signal_hook::consts::SIGUSR1, &vanish),
    ] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(flag)) {
            eprintln!("agent {}: cannot install the signal handler: {e}", args.robot);
            return ExitCode::FAILURE;
        }
    }
    match crate::process::run(&args.spec, cellbus::RobotId(args.robot), args.world_pid, &stop) {
        Ok(crate::process::End::Stopped) => ExitCode::SUCCESS,
        Ok(crate::process::End::Signalled) if vanish.load(std::sync::atomic::Ordering::Relaxed) => ExitCode::SUCCESS,
        Ok(crate::process::End::Signalled) => ExitCode::from(3),
        Err(e) => {
            let mut msg = format!("agent: {e}");
            let mut source = std::error::Error::source(&e);
            while let Some(s) = source {
                msg.push_str(&format!(": {s}"));
                source = s.source();
            }
            eprintln!("{msg}");
            ExitCode::FAILURE
        }
    }
}
