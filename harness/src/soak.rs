//! The soak: a long multi-process run with a fault every few time units (kills, restarts and
//! stalls of a few random robots, all drawn from the seed), then the count of what must never
//! happen: processes left running, shared memory left behind, rows of the population record
//! lost, faults not carried out or killed robots not found (`soak.json`).
//!
//! It counts from the files and /dev/shm after the run, never from the harness's memory of
//! it, so a leak the harness did not see is counted too. Printing is `harness soak`'s.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context;
use cellbus::ipc::{RunNamespace, process_running};
use rand::{RngExt, SeedableRng};
use scenario::Resolved;
use scenario::fault::{Fault, FaultKind};
use serde::Serialize;

use crate::launch;
use scenario::record;

/// `soak.json`.
#[derive(Debug, Serialize)]
pub struct Soak {
    pub robots: u32,
    pub t_end: f64,
    pub faults_scheduled: usize,
    pub faults_injected: usize,
    pub robots_killed: usize,
    pub killed_found: usize,
    pub detection_ms_max: f64,
    pub robots_rejoined: usize,
    pub processes_leaked: usize,
    pub shm_entries_leaked: usize,
    pub rows_expected: usize,
    pub rows_written: usize,
    pub rows_lost: usize,
    pub wall_s: f64,
}

/// A fault every `every` time units from `every` on: a kill of 1 to 3 robots, a restart of 1
/// to 3 (new processes after 0.5 s), or a stall of 1 or 2 (for 0.3 s).
pub fn schedule(seed: u64, robots: u32, t_end: f64, every: f64) -> Vec<Fault> {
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
            host: None,
        });
        at += every;
    }
    faults
}

/// Run `resolved` (its fault schedule in place) with `opts` (a namespace named, so what it
/// leaves can be found), then count what it left and lost; write `soak.json` into the run
/// directory. The run's own result comes back beside the count: a failed run is counted too.
pub fn run(resolved: &Resolved, opts: &launch::Options, stop: &AtomicBool) -> anyhow::Result<(Soak, anyhow::Result<launch::Outcome>)> {
    let s = &resolved.scenario;
    let dir = &opts.out;
    let Some(namespace) = opts.namespace.clone() else { anyhow::bail!("a soak names its run's namespace, to find what it leaves") };
    let started = std::time::Instant::now();
    let result = launch::run(resolved, opts, stop);
    let wall_s = started.elapsed().as_secs_f64();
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
    Ok((report, result))
}
