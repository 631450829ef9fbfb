//! `harness soak`: a long multi-process run with a fault every few time units (kills,
//! restarts and stalls of a few random robots, all drawn from the seed), then the count of
//! what must never happen (`crate::soak`): processes left running, shared memory left behind,
//! rows of the population record lost, faults not carried out or killed robots not found. A benchmark,
//! not a test: its default size (N = 500, t = 600, a fault every 20 time units) takes about a
//! minute here. Writes `soak.json` into the run directory; exits 1 if anything leaked.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, bail};

use super::ScenarioArgs;
use crate::{launch, soak};
use scenario::record;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Simulated time of the run. Default 600.
    #[arg(long, default_value_t = 600.0)]
    pub t_end: f64,
    /// A fault every this many time units. Default 20.
    #[arg(long, default_value_t = 20.0)]
    pub every: f64,
    /// Output directory. Default: runs/soak-<UTC time>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if !(args.every.is_finite() && args.every > 0.0) {
        bail!("--every {}: give a positive number of time units between faults", args.every);
    }
    let mut overrides = args.scenario.overrides();
    overrides.set.push(format!("t_end={}", args.t_end));
    let mut resolved = scenario::resolve(args.scenario.scenario.as_deref(), &overrides)?;
    let s = &mut resolved.scenario;
    s.faults.extend(soak::schedule(s.seed, s.robots, s.t_end, args.every));
    scenario::validate(&resolved.source, &resolved.scenario).context("the soak's fault schedule does not fit the scenario")?;
    let s = &resolved.scenario;
    let dir = args.out.clone().unwrap_or_else(|| record::default_dir("soak"));
    let namespace = format!("soak{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let opts = launch::Options {
        out: dir.clone(),
        bin_dir: launch::default_bin_dir(),
        shm: PathBuf::from("/dev/shm"),
        deadline: Duration::from_millis(2000),
        progress: if std::io::stderr().is_terminal() { launch::ProgressMode::Bar } else { launch::ProgressMode::Lines },
        namespace: Some(namespace),
        profile: false,
        hosts: Vec::new(),
        credentials: hosts::CredentialFiles::default(),
        agent: None,
        hung_after: launch::HUNG_AFTER,
        record: false,
        world_record: false,
    };
    println!("soak: {} robots to t = {}, {} faults (kill, restart, stall) into {}", s.robots, s.t_end, s.faults.len(), dir.display());
    let (report, result) = soak::run(&resolved, &opts, &stop)?;
    if let Err(e) = &result {
        eprintln!("harness: the soak run failed: {e:#}");
    }
    println!(
        "soak: {} of {} faults injected; {} of {} killed robots found (slowest {:.0} ms), {} rejoined",
        report.faults_injected,
        report.faults_scheduled,
        report.killed_found,
        report.robots_killed,
        report.detection_ms_max,
        report.robots_rejoined
    );
    println!(
        "soak: leaked {} processes and {} shared-memory entries; {} of {} rows written ({} lost); {:.1} s wall",
        report.processes_leaked, report.shm_entries_leaked, report.rows_written, report.rows_expected, report.rows_lost, report.wall_s
    );
    let clean = report.processes_leaked == 0 && report.shm_entries_leaked == 0 && report.rows_lost == 0 && result.is_ok();
    Ok(if clean { ExitCode::SUCCESS } else { ExitCode::from(crate::exit::ERROR) })
}
