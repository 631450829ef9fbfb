//! `harness soak`: a long multi-process run with a fault every few time units (kills,
//! restarts and stalls of a few random robots, all drawn from the seed), then the count of
//! what must never happen: processes left running, shared memory left behind, rows of the
//! population record lost, faults not carried out or killed robots not found. A benchmark,
//! not a test: its default size (N = 500, t = 600, a fault every 20 time units) takes about a
//! minute here. Writes `soak.json` into the run directory; exits 1 if anything leaked.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, bail};
use cellbus::ipc::{RunNamespace, process_running};
use rand::{RngExt, SeedableRng};
use scenario::fault::{Fault, FaultKind};
use serde::Serialize;

use super::ScenarioArgs;
use crate::launch;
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

/// `soak.json`.
#[derive(Debug, Serialize)]
struct Soak {
    robots: u32,
    t_end: f64,
    faults_scheduled: usize,
    faults_injected: usize,
    robots_killed: usize,
    killed_found: usize,
    detection_ms_max: f64,
    robots_rejoined: usize,
    processes_leaked: usize,
    shm_entries_leaked: usize,
    rows_expected: usize,
    rows_written: usize,
    rows_lost: usize,
    wall_s: f64,
}

/// A fault every `every` time units from `every` on: a kill of 1 to 3 robots, a restart of 1
/// to 3 (new processes after 0.5 s), or a stall of 1 or 2 (for 0.3 s).
fn schedule(seed: u64, robots: u32, t_end: f64, every: f64) -> Vec<Fault> {
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x50A4);
    let mut faults = Vec::new();
    let mut at = every;
    // Robots killed for good are not picked again, nor those of the fault before (a restart
    // may not have its new process yet), so every fault hits running robots.
    let mut dead: Vec<u32> = Vec::new();
    let mut last: Vec<u32> = Vec::new();
    while at < t_end {
        let (kind, most, duration) = match rng.random_range(0..3) {
            0 => (FaultKind::Kill, 3, None),
            1 => (FaultKind::Restart, 3, Some(0.5)),
            _ => (FaultKind::Stall, 2, Some(0.3)),
        };
        let mut picked: Vec<u32> = (0..rng.random_range(1..=most))
            .map(|_| rng.random_range(0..robots))
            .filter(|r| !dead.contains(r) && !last.contains(r))
            .collect();
        picked.sort_unstable();
        picked.dedup();
        if picked.is_empty() {
            at += every;
            continue;
        }
        if kind == FaultKind::Kill {
            dead.extend(&picked);
        }
        last.clone_from(&picked);
        faults.push(Fault {
            kind,
            at,
            robots: picked,
            fraction: None,
            cell: None,
            duration_s: duration,
            until: None,
            p: None,
            ticks: None,
            ms: None,
        });
        at += every;
    }
    faults
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if !(args.every.is_finite() && args.every > 0.0) {
        bail!("--every {}: give a positive number of time units between faults", args.every);
    }
    let mut overrides = args.scenario.overrides();
    overrides.set.push(format!("t_end={}", args.t_end));
    let mut resolved = scenario::resolve(args.scenario.scenario.as_deref(), &overrides)?;
    let s = &mut resolved.scenario;
    s.faults.extend(schedule(s.seed, s.robots, s.t_end, args.every));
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
        namespace: Some(namespace.clone()),
        profile: false,
    };
    println!("soak: {} robots to t = {}, {} faults (kill, restart, stall) into {}", s.robots, s.t_end, s.faults.len(), dir.display());
    let started = std::time::Instant::now();
    let result = launch::run(&resolved, &opts, &stop);
    let wall_s = started.elapsed().as_secs_f64();
    if let Err(e) = &result {
        eprintln!("harness: the soak run failed: {e:#}");
    }

    // What must be zero, whatever happened to the run.
    let processes: serde_json::Value = std::fs::read_to_string(dir.join("processes.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    let pids: Vec<u32> = processes["processes"]
        .as_array()
        .map(|list| list.iter().filter_map(|p| p["pid"].as_u64()).map(|p| p as u32).collect())
        .unwrap_or_default();
    std::thread::sleep(Duration::from_millis(200));
    let processes_leaked = pids.iter().filter(|&&p| process_running(p)).count();
    let ns = RunNamespace { id: namespace, shm: opts.shm.clone(), robots: s.robots, cells: 0 };
    let shm_entries_leaked = ns.files().len();
    let rows_written = std::fs::read_to_string(dir.join("population.csv")).map_or(0, |t| t.lines().count().saturating_sub(1));
    let summary: Option<record::Summary> =
        std::fs::read_to_string(dir.join("summary.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let ticks_done = summary.as_ref().map_or(0, |x| x.ticks);
    let every = s.record_every_ticks();
    let rows_expected = (ticks_done / every + 1 + u64::from(!ticks_done.is_multiple_of(every))) as usize;
    let faults = summary.as_ref().map(|x| x.faults.clone()).unwrap_or_default();
    let killed: Vec<&Option<f64>> = faults.iter().filter(|f| f.kind.ends_robots()).flat_map(|f| f.detection_ms.iter()).collect();
    let report = Soak {
        robots: s.robots,
        t_end: s.t_end,
        faults_scheduled: s.faults.len(),
        faults_injected: faults.iter().filter(|f| f.injected).count(),
        robots_killed: killed.len(),
        killed_found: killed.iter().filter(|d| d.is_some()).count(),
        detection_ms_max: killed.iter().filter_map(|d| **d).fold(0.0, f64::max),
        robots_rejoined: summary.as_ref().map_or(0, |x| x.lost.iter().filter(|l| l.rejoined_tick.is_some()).count()),
        processes_leaked,
        shm_entries_leaked,
        rows_expected,
        rows_written,
        rows_lost: rows_expected.saturating_sub(rows_written),
        wall_s,
    };
    std::fs::write(dir.join("soak.json"), serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write into `{}`", dir.display()))?;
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
