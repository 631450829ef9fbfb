//! The files the harness itself writes into a multi-process run's directory, beside the
//! world's: `processes.json` (every process, how it ended, why the run ended), the robots'
//! hops merged into `latency.json` with `resources.csv`, and the failure recorded in
//! `summary.json`; and reading the world's summary back.
//!
//! It deliberately holds no process and no namespace: callers hand it plain records, so it
//! can be read (and tested) as the definition of those files' formats.

use std::path::Path;
use std::process::ExitStatus;
use std::time::Duration;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use scenario::record::Summary;

/// Percentiles of the tick times the world measured, in ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TickTimes {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// One process of the run, as `processes.json` records it (and a host daemon reports its
/// share's to the harness).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct ProcessRecord {
    /// `world`, `agent`, `launcher` or, on an extra host, `daemon`.
    pub role: String,
    /// The host it ran on: 0 this machine, 1.. the extra hosts in `--host` order.
    #[serde(default)]
    pub host: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<u32>,
    /// A robot's program: the built-in `agent` binary's path, or the command line of its
    /// `[[agent]]` table (or `--agent`), before the arguments the harness appends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<String>,
    /// Its pid on its host.
    pub pid: u32,
    /// `{"code": n}`, `{"signal": n}`, or null if it could not be reaped (or never ran).
    pub exit: Option<ExitRecord>,
    /// What became of a robot the run gave up on (its program did not start, it ended before
    /// it said hello, it spoke another protocol version, it hung), and where its stderr is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// What a host daemon reports of its share once it has ended: its namespace there and its
/// processes (the daemon's own among them).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[cfg_attr(not(feature = "multi-host"), allow(dead_code))]
pub(super) struct HostReport {
    pub namespace: String,
    pub processes: Vec<ProcessRecord>,
}

/// One host of the run, as `processes.json` records it.
#[derive(Debug, Clone, Serialize)]
pub(super) struct HostRecord {
    /// 0 this machine, 1.. the extra hosts in `--host` order.
    pub host: usize,
    /// Where its daemon was reached (None: this machine).
    pub endpoint: Option<String>,
    /// Its robots, `[first, end)`.
    pub robots: [u32; 2],
    /// Its iceoryx2 namespace there, once known.
    pub namespace: Option<String>,
    /// Whether its processes are listed (an extra host that never reported is not).
    pub reported: bool,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum ExitRecord {
    Code(i32),
    Signal(i32),
}

impl ExitRecord {
    pub fn of(status: ExitStatus) -> ExitRecord {
        use std::os::unix::process::ExitStatusExt;
        match (status.code(), status.signal()) {
            (Some(c), _) => ExitRecord::Code(c),
            (None, Some(s)) => ExitRecord::Signal(s),
            (None, None) => ExitRecord::Code(-1),
        }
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
    hosts: &'a [HostRecord],
    processes: Vec<ProcessRecord>,
}

/// How the run went, for `processes.json`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Ending<'a> {
    /// Why the run ended.
    pub ended: &'a str,
    /// Wall time until every robot was connected, if they all were.
    pub startup: Option<Duration>,
    pub misses: u64,
    pub ticks: Option<TickTimes>,
}

/// Write `out/processes.json` (if the run directory exists: a run that failed before the
/// world made it has none). A failure to write is reported and not fatal: the run's results
/// are the world's files.
pub(super) fn write_processes(out: &Path, namespace: &str, ending: Ending<'_>, hosts: &[HostRecord], processes: Vec<ProcessRecord>) {
    if !out.is_dir() {
        return;
    }
    let file = ProcessesFile {
        namespace,
        ended: ending.ended,
        startup_ms: ending.startup.map(|d| d.as_millis() as u64),
        misses: ending.misses,
        ticks: ending.ticks,
        hosts,
        processes,
    };
    let path = out.join("processes.json");
    match serde_json::to_string_pretty(&file) {
        Ok(json) => {
            if let Err(e) = std::fs::write(&path, json) {
                eprintln!("harness: cannot write `{}`: {e}", path.display());
            }
        }
        Err(e) => eprintln!("harness: cannot render processes.json: {e}"),
    }
}

/// Add the robots' hops (each robot's stored buckets in `dir`, merged) to the world's
/// `latency.json` at `path`. Robots that ended early (faults) left none.
pub(super) fn merge_latency(dir: &Path, path: &Path) -> anyhow::Result<()> {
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
pub(super) fn mark_failed(out: &Path, why: &str) {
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

/// The summary the world wrote, as the in-process run returns it.
pub(super) fn read_summary(out: &Path) -> anyhow::Result<Summary> {
    let path = out.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("the world wrote no `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("cannot read `{}`", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failure_is_recorded_in_the_summary_and_everything_else_is_kept() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("summary.json"), r#"{"status": "running", "ticks": 42}"#).expect("write");
        mark_failed(dir.path(), "the world process (pid 7) ended early");
        let text = std::fs::read_to_string(dir.path().join("summary.json")).expect("read");
        let summary: serde_json::Value = serde_json::from_str(&text).expect("json");
        assert_eq!(summary["status"], "failed");
        assert_eq!(summary["ended"], "the world process (pid 7) ended early");
        assert_eq!(summary["ticks"], 42);
        assert!(!dir.path().join(".summary.json.tmp").exists());
    }

    #[test]
    fn processes_json_lists_every_process_and_how_it_ended() {
        let dir = tempfile::tempdir().expect("tempdir");
        let record =
            |role: &str, host, robot, pid, exit| ProcessRecord { role: role.into(), host, robot, program: None, pid, exit, note: None };
        let processes = vec![
            record("world", 0, None, 10, Some(ExitRecord::Signal(9))),
            record("agent", 0, Some(0), 11, Some(ExitRecord::Code(0))),
            record("agent", 1, Some(1), 12, None),
        ];
        let hosts = [
            HostRecord { host: 0, endpoint: None, robots: [0, 1], namespace: Some("gs1x0".into()), reported: true },
            HostRecord { host: 1, endpoint: Some("tcp/127.0.0.1:7447".into()), robots: [1, 2], namespace: None, reported: false },
        ];
        let ending = Ending { ended: "completed", startup: Some(Duration::from_millis(1500)), misses: 3, ticks: None };
        write_processes(dir.path(), "gs1x0", ending, &hosts, processes);
        let text = std::fs::read_to_string(dir.path().join("processes.json")).expect("read");
        let file: serde_json::Value = serde_json::from_str(&text).expect("json");
        assert_eq!(file["namespace"], "gs1x0");
        assert_eq!(file["startup_ms"], 1500);
        assert!(file.get("ticks").is_none());
        let list = file["processes"].as_array().expect("array");
        assert_eq!(list[0]["exit"]["signal"], 9);
        assert!(list[0].get("robot").is_none());
        assert_eq!(list[1]["exit"]["code"], 0);
        assert!(list[2]["exit"].is_null());
        assert_eq!((list[0]["host"].as_u64(), list[2]["host"].as_u64()), (Some(0), Some(1)));
        assert_eq!(file["hosts"][1]["endpoint"], "tcp/127.0.0.1:7447");
        assert_eq!(file["hosts"][1]["robots"], serde_json::json!([1, 2]));
        assert_eq!(file["hosts"][1]["reported"], false);
        // A daemon's report reads back as the records it sent.
        let back: Vec<ProcessRecord> = serde_json::from_value(file["processes"].clone()).expect("records");
        assert_eq!(back[1].robot, Some(0));
        // No run directory, no file.
        write_processes(&dir.path().join("absent"), "gs1x0", ending, &hosts, Vec::new());
        assert!(!dir.path().join("absent").exists());
    }
}
