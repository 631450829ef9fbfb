//! The `agent` binary: one robot, one process. The harness starts it; see `agent::process`.
//!
//! Exit codes: 0 when the world ended the run, 3 when a signal (SIGTERM, SIGINT) ended it,
//! 1 on any failure (the message on stderr names the robot and what failed).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;

/// One robot of a multi-process swarm. Started by `harness run`, not by hand.
#[derive(Debug, Parser)]
#[command(name = "agent", version)]
struct Args {
    /// The run's agent spec (JSON, written by the harness).
    #[arg(long, value_name = "FILE")]
    spec: PathBuf,
    /// This robot's id, 0..N.
    #[arg(long)]
    robot: u32,
    /// The world process, checked whenever the world is silent for a while.
    #[arg(long)]
    world_pid: Option<u32>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    // A plain level, not an EnvFilter: the filter's regex engine alone would add a megabyte
    // to every robot's resident memory. GYRESWARM_LOG=debug etc. still works.
    let level = std::env::var("GYRESWARM_LOG")
        .ok()
        .and_then(|v| v.rsplit([',', '=']).next().and_then(|l| l.trim().parse::<tracing::Level>().ok()))
        .unwrap_or(tracing::Level::WARN);
    tracing_subscriber::fmt().with_max_level(level).with_writer(std::io::stderr).init();
    cellbus::ipc::init_logging();
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            eprintln!("agent {}: cannot install the signal handler: {e}", args.robot);
            return ExitCode::FAILURE;
        }
    }
    match agent::process::run(&args.spec, cellbus::RobotId(args.robot), args.world_pid, &stop) {
        Ok(agent::process::End::Stopped) => ExitCode::SUCCESS,
        Ok(agent::process::End::Signalled) => ExitCode::from(3),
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
