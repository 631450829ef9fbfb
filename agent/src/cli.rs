//! The `agent` binary's command line and its run: parsing (by hand, not with clap: every
//! robot process would carry clap's code in its resident memory, and N robots make that
//! count), signals, and the exit codes. `main.rs` only calls `main`.
//!
//! Two ways to start: `--robot ID`, this process is that robot; `--fork FIRST..END`, this
//! process is a launcher that forks one robot process per id (`fork`; the harness starts a
//! swarm so) and exits once they are released.
//!
//! Exit codes: 0 when the world ended the run (or on SIGUSR1, the harness's `exit` fault, which
//! ends it at once without a word to anyone), 3 when a signal (SIGTERM, SIGINT) ended it,
//! 1 on any failure (the message on stderr names the robot and what failed), 2 on a usage
//! error. A launcher exits 0 once it has released its robots, 1 if it could not.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::fork::Forked;
use crate::process::End;

const USAGE: &str = "usage: agent --spec FILE --robot ID [--world-pid PID]
       agent --spec FILE --fork FIRST..END[,FIRST..END...] [--world-pid PID]

One robot of a multi-process swarm, started by `harness run`, not by hand.
  --spec FILE         the run's agent spec (JSON, written by the harness)
  --robot ID          this robot's id, 0..N
  --fork FIRST..END   fork a process for each robot FIRST to END-1 (several ranges: comma
                      separated, ascending), print `ROBOT PID` for each, wait for `go` on
                      stdin, release them and exit; the robots become children of this
                      process's parent, which must be a child subreaper
  --world-pid PID     the world process, checked whenever the world is silent for a while";

/// The command line. Parsed by hand, not with clap: every robot process would carry clap's
/// code in its resident memory, and N robots make that count.
#[derive(Debug)]
struct Args {
    spec: PathBuf,
    robots: Robots,
    world_pid: Option<u32>,
}

/// Which robots this process is.
#[derive(Debug)]
enum Robots {
    /// This one, itself.
    One(u32),
    /// These, each in a process forked from this one.
    Fork(Vec<Range<u32>>),
}

/// `FIRST..END[,FIRST..END...]`: each END above its FIRST, the ranges ascending and apart.
fn parse_ranges(text: &str) -> Result<Vec<Range<u32>>, String> {
    let bad = || {
        format!(
            "--fork: `{text}` is not FIRST..END[,FIRST..END...] (robot ids, END above FIRST, ranges ascending, e.g. 0..100 or 0..10,12..20)"
        )
    };
    let mut ranges: Vec<Range<u32>> = Vec::new();
    for part in text.split(',') {
        let (first, end) = part.split_once("..").ok_or_else(bad)?;
        let (first, end) = (first.parse::<u32>().map_err(|_| bad())?, end.parse::<u32>().map_err(|_| bad())?);
        if end <= first || ranges.last().is_some_and(|r| r.end > first) {
            return Err(bad());
        }
        ranges.push(first..end);
    }
    Ok(ranges)
}

fn parse_args() -> Result<Args, String> {
    let mut spec = None;
    let mut robot = None;
    let mut fork = None;
    let mut world_pid = None;
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--spec" => spec = Some(PathBuf::from(value()?)),
            "--robot" => robot = Some(value()?.parse::<u32>().map_err(|e| format!("--robot: {e}"))?),
            "--fork" => fork = Some(parse_ranges(&value()?)?),
            "--world-pid" => world_pid = Some(value()?.parse::<u32>().map_err(|e| format!("--world-pid: {e}"))?),
            "--help" | "-h" => return Err(String::new()),
            "--version" | "-V" => return Err(format!("agent {}", env!("CARGO_PKG_VERSION"))),
            other => return Err(format!("unexpected argument `{other}`")),
        }
    }
    match (spec, robot, fork) {
        (Some(spec), Some(robot), None) => Ok(Args { spec, robots: Robots::One(robot), world_pid }),
        (Some(spec), None, Some(range)) => Ok(Args { spec, robots: Robots::Fork(range), world_pid }),
        (_, Some(_), Some(_)) => Err("--robot and --fork exclude each other".to_string()),
        _ => Err("--spec and one of --robot or --fork are required".to_string()),
    }
}

/// Run the agent process from its command line with the built-in policies; the process's
/// exit code.
pub fn main() -> ExitCode {
    run_cli()
}

/// Run the agent process from its command line with the policies of `registry` (the
/// built-in ones and a user's crate's own): a user's agent program's whole `main`.
pub fn main_with(registry: crate::policy::Registry) -> ExitCode {
    if let Err(e) = crate::policy::install(registry) {
        eprintln!("agent: {e}");
        return ExitCode::from(1);
    }
    run_cli()
}

fn run_cli() -> ExitCode {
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
    match args.robots {
        Robots::One(robot) => run_robot(robot, |stop| crate::process::run(&args.spec, cellbus::RobotId(robot), args.world_pid, stop)),
        Robots::Fork(range) => launch(&args.spec, range, args.world_pid),
    }
}

/// The launcher: read the spec once, fork the robots, and run the one this process turns out
/// to be (in a child) or exit (in the launcher).
fn launch(spec: &Path, ranges: Vec<Range<u32>>, world_pid: Option<u32>) -> ExitCode {
    let prepared = match crate::process::Prepared::read(spec) {
        Ok(p) => p,
        Err(e) => return failed(&e),
    };
    if let Some(range) = ranges.iter().find(|r| r.end > prepared.robots()) {
        eprintln!("agent: --fork {}..{}: the run has robots 0..{} only\n{USAGE}", range.start, range.end, prepared.robots());
        return ExitCode::from(2);
    }
    match crate::fork::fork_robots(&ranges) {
        Ok(Forked::Launcher) => ExitCode::SUCCESS,
        Ok(Forked::Robot(robot)) => run_robot(robot, |stop| prepared.run(cellbus::RobotId(robot), world_pid, stop)),
        Ok(Forked::Abandoned { robot, why }) => {
            if let Some(why) = why {
                eprintln!("agent {robot}: {why}");
            }
            ExitCode::FAILURE
        }
        Err(e) => failed(&e),
    }
}

/// Run one robot with `run` under the signal handlers; its exit code.
fn run_robot(robot: u32, run: impl FnOnce(&AtomicBool) -> Result<End, crate::process::AgentError>) -> ExitCode {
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
            eprintln!("agent {robot}: cannot install the signal handler: {e}");
            return ExitCode::FAILURE;
        }
    }
    match run(&stop) {
        Ok(End::Stopped) => ExitCode::SUCCESS,
        Ok(End::Signalled) if vanish.load(std::sync::atomic::Ordering::Relaxed) => ExitCode::SUCCESS,
        Ok(End::Signalled) => ExitCode::from(3),
        Err(e) => failed(&e),
    }
}

/// Print `e` with its causes on stderr; exit code 1.
fn failed(e: &dyn std::error::Error) -> ExitCode {
    let mut msg = format!("agent: {e}");
    let mut source = e.source();
    while let Some(s) = source {
        msg.push_str(&format!(": {s}"));
        source = s.source();
    }
    eprintln!("{msg}");
    ExitCode::FAILURE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fork_range_is_first_dot_dot_end_with_end_above_first() {
        let one = |r: Range<u32>| Ok(std::iter::once(r).collect::<Vec<_>>());
        assert_eq!(parse_ranges("0..2000"), one(0..2000));
        assert_eq!(parse_ranges("7..8"), one(7..8));
        assert_eq!(parse_ranges("0..10,12..13,13..20"), Ok(vec![0..10, 12..13, 13..20]));
        for bad in ["", "5", "3..3", "4..2", "a..b", "-1..3", "0..", "..9", "0...9", "0..10,5..12", "0..3,", "4..6,0..2"] {
            let err = parse_ranges(bad).expect_err(bad);
            assert!(err.contains("--fork") && err.contains("FIRST..END"), "{bad}: {err}");
        }
    }
}
