//! The latency profile of the multi-process run: at each swarm size one profiled run (every
//! hop's histogram, `latency.json`) beside the machine's bare wake-up limit for that size
//! (`fanout`), gathered into a `Profile` with the machine it ran on; its files
//! (`profile.json`, and `profile.csv`, a row per size and hop with the machine in its header)
//! and its table.
//!
//! It draws nothing (`plot::profile` draws from the files) and prints nothing: `harness
//! profile` chooses what to show.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use cellbus::latency::{LatencyReport, Percentiles};
use cellbus::procstat::Resources;
use serde::Serialize;

use crate::{fanout, launch};
use scenario::{Overrides, record};

/// The machine the figures come from.
#[derive(Debug, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub kernel: String,
}

impl Machine {
    pub fn here() -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = cpuinfo
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .map_or("unknown", |v| v.trim_start_matches([' ', '\t', ':']))
            .to_string();
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").map_or_else(|_| "unknown".to_string(), |k| k.trim().to_string());
        Machine { cpu, cores: std::thread::available_parallelism().map_or(1, |n| n.get()), kernel }
    }
}

/// One swarm size's figures.
#[derive(Debug, Serialize)]
pub struct Row {
    pub robots: u32,
    pub ticks: u64,
    pub ticks_per_s: f64,
    pub startup_s: f64,
    /// The robots' peak RSS (median), from their own readings; else the harness's sample.
    pub agent_rss_mib: Option<f64>,
    /// The world's peak RSS.
    pub world_rss_mib: Option<f64>,
    /// Robot-ticks that missed the command deadline.
    pub misses: u64,
    /// World and robots' CPU (user + system) per tick, from their first tick, in ms.
    pub cpu_per_tick_ms: Option<f64>,
    /// What every process cost (`latency.json`'s `resources`).
    pub resources: Option<Resources>,
    /// The bare wake-up limit's tick, in microseconds.
    pub bare: Percentiles,
    /// The swarm's tick p50 over the bare limit's.
    pub ratio_p50: f64,
    pub hops: std::collections::BTreeMap<String, Percentiles>,
    /// The same size split over several hosts (`--hosts`), beside the one-host run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitRow>,
    /// What a robot of each program cost (a mixed swarm, `--agent`, `[[agent]]` tables).
    pub programs: Vec<ProgramCost>,
    /// The run's recording (`--record`): its size and the time to write `run.mcap` after it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingCost>,
}

/// What recording a profiled run cost besides its ticks (those are in the row's hops).
#[derive(Debug, Serialize)]
pub struct RecordingCost {
    pub bytes: u64,
    pub messages: u64,
    pub bytes_per_robot_tick: f64,
    /// Wall time to merge the raw files into `run.mcap` after the run.
    pub merge_s: f64,
}

/// What the robots of one program cost, each from its own reading (`resources.csv`).
#[derive(Debug, Serialize)]
pub struct ProgramCost {
    /// The program, as `processes.json` names it.
    pub program: String,
    /// Its robots that reported (those that ran to the end).
    pub robots: u32,
    /// One robot's CPU (user + system) per tick, from its first sample: median and largest,
    /// in ms.
    pub cpu_per_tick_ms_p50: f64,
    pub cpu_per_tick_ms_max: f64,
    /// One robot's peak RSS: median and largest, in MiB.
    pub peak_rss_mib_p50: f64,
    pub peak_rss_mib_max: f64,
}

/// Each program's robots' costs in the profiled run in `dir`, over `ticks` ticks.
fn program_costs(dir: &Path, ticks: u64) -> anyhow::Result<Vec<ProgramCost>> {
    let processes: serde_json::Value = read_json(&dir.join("processes.json"))?;
    let program_of: std::collections::HashMap<u64, String> = processes["processes"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|p| p["role"] == "agent")
        .filter_map(|p| Some((p["robot"].as_u64()?, p["program"].as_str()?.to_string())))
        .collect();
    let csv = std::fs::read_to_string(dir.join("resources.csv"))
        .with_context(|| format!("cannot read `{}`", dir.join("resources.csv").display()))?;
    let mut by: std::collections::BTreeMap<String, (Vec<f64>, Vec<f64>)> = std::collections::BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(&"agent"), Some(robot), Some(cpu), Some(peak)) = (f.first(), f.get(1), f.get(4), f.get(5)) else { continue };
        let (Ok(robot), Ok(cpu), Ok(peak)) = (robot.parse::<u64>(), cpu.parse::<f64>(), peak.parse::<f64>()) else { continue };
        let program = program_of.get(&robot).cloned().unwrap_or_else(|| "(unknown)".into());
        let entry = by.entry(program).or_default();
        entry.0.push(cpu * 1000.0 / ticks.max(1) as f64);
        entry.1.push(peak / 1024.0);
    }
    let median_max = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() - 1])
    };
    Ok(by
        .into_iter()
        .map(|(program, (cpu, rss))| {
            let robots = cpu.len() as u32;
            let (cpu_per_tick_ms_p50, cpu_per_tick_ms_max) = median_max(cpu);
            let (peak_rss_mib_p50, peak_rss_mib_max) = median_max(rss);
            ProgramCost { program, robots, cpu_per_tick_ms_p50, cpu_per_tick_ms_max, peak_rss_mib_p50, peak_rss_mib_max }
        })
        .collect())
}

/// One swarm size split over several hosts: each extra host a local `harness host` daemon
/// (in a mount namespace of its own with a private /dev/shm when run as root, else only in
/// an iceoryx2 namespace of its own), reached over loopback TCP.
#[derive(Debug, Serialize)]
pub struct SplitRow {
    /// Robots per host, this machine first.
    pub shares: Vec<u32>,
    pub ticks_per_s: f64,
    pub tick: Percentiles,
    /// The split run's tick p50 less the one-host run's, in ms.
    pub added_p50_ms: f64,
    /// A host's gathering, from the world's side asking to its reply, and the same less the
    /// host's own wait for its robots (the way there and back and both ends' handling).
    pub host_round: Option<Percentiles>,
    pub host_link: Option<Percentiles>,
    /// Messages and bytes over Zenoh, both ways.
    pub traffic: Option<cellbus::latency::HostTraffic>,
    pub misses: u64,
    pub startup_s: f64,
}

/// The extra hosts' daemons of a split profile, on this machine; ended (SIGTERM, then
/// SIGKILL after 10 s) by their PIDs on drop.
struct Daemons {
    children: Vec<std::process::Child>,
    shares: Vec<String>,
}

impl Daemons {
    /// `count` daemons, each listening on a free loopback port.
    fn start(count: u32) -> anyhow::Result<Daemons> {
        let harness = std::env::current_exe().context("cannot find the harness's own binary")?;
        let root = std::fs::read_to_string("/proc/self/status")
            .ok()
            .and_then(|s| s.lines().find(|l| l.starts_with("Uid:")).map(|l| l.split_whitespace().nth(1) == Some("0")))
            .unwrap_or(false);
        let mut daemons = Daemons { children: Vec::new(), shares: Vec::new() };
        for _ in 0..count {
            let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).context("no free loopback port")?.port();
            let endpoint = format!("tcp/127.0.0.1:{port}");
            let mut cmd = if root {
                let mut c = std::process::Command::new("unshare");
                c.args(["--mount", "--propagation", "private", "--", "sh", "-c"])
                    .arg(r#"mount -t tmpfs -o size=2g gyreswarm-host /dev/shm && exec "$0" host --listen "$1""#)
                    .arg(&harness)
                    .arg(&endpoint);
                c
            } else {
                let mut c = std::process::Command::new(&harness);
                c.arg("host").arg("--listen").arg(&endpoint);
                c
            };
            cmd.stdin(std::process::Stdio::null()).stdout(std::process::Stdio::null());
            let child = crate::spawn::spawn(&mut cmd).with_context(|| format!("cannot start a host daemon on {endpoint}"))?;
            daemons.children.push(child);
            daemons.shares.push(endpoint);
        }
        Ok(daemons)
    }

    /// The `--host` shares that split `n` robots evenly (this machine keeps the rest).
    fn shares(&self, n: u32) -> Vec<hosts::HostShare> {
        let each = n / (self.shares.len() as u32 + 1);
        if each == 0 {
            return Vec::new();
        }
        self.shares.iter().filter_map(|e| format!("{e}={each}").parse().ok()).collect()
    }
}

impl Drop for Daemons {
    fn drop(&mut self) {
        for c in &self.children {
            crate::spawn::signal(c.id(), rustix::process::Signal::TERM);
        }
        let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
        for c in &mut self.children {
            while std::time::Instant::now() < until && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// `profile.json`.
#[derive(Debug, Serialize)]
pub struct Profile {
    pub scenario: String,
    pub machine: Machine,
    pub rows: Vec<Row>,
}

/// A hop's percentiles from the bare fan-out's tick times (microseconds).
fn bare_percentiles(tick_us: &[u32]) -> Percentiles {
    let mut hop = cellbus::latency::Hop::default();
    for &us in tick_us {
        hop.record(u64::from(us) * 1000);
    }
    hop.percentiles()
}

/// Profile `scenario` (with `overrides`) at each of `sizes` robots, `ticks` control ticks
/// per run and per bare fan-out, the runs' directories under `out` (created). With `hosts`
/// above 1, each size also runs split evenly over that many hosts (`hosts - 1` local
/// daemons). `agent` is `--agent`'s program for every robot (the scenario's `[[agent]]`
/// tables otherwise). With `record`, every run records (`harness run --record`). None if
/// `stop` was set (SIGINT, SIGTERM) before every size was done.
#[allow(clippy::too_many_arguments)]
pub fn measure(
    scenario: Option<&str>,
    overrides: &Overrides,
    sizes: &[u32],
    ticks: u32,
    hosts: u32,
    agent: Option<&[String]>,
    record: bool,
    out: &Path,
    stop: &AtomicBool,
) -> anyhow::Result<Option<Profile>> {
    let base = scenario::resolve(scenario, overrides)?;
    if hosts > 1 && !cfg!(feature = "multi-host") {
        anyhow::bail!("--hosts {hosts}: {}", launch::NO_MULTI_HOST);
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let daemons = if hosts > 1 { Some(Daemons::start(hosts - 1)?) } else { None };
    let mut rows = Vec::new();
    for &n in sizes {
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let mut overrides = overrides.clone();
        overrides.robots = Some(n);
        overrides.set.push(format!("t_end={}", f64::from(ticks) * base.scenario.physics.control_dt()));
        overrides.set.push("snapshot_every_s=0".into());
        let resolved = scenario::resolve(scenario, &overrides)?;
        let dir = out.join(format!("n{n}"));
        let opts = launch::Options {
            out: dir.clone(),
            bin_dir: launch::default_bin_dir(),
            shm: PathBuf::from("/dev/shm"),
            deadline: std::time::Duration::from_secs(30),
            progress: launch::ProgressMode::Quiet,
            namespace: None,
            profile: true,
            hosts: Vec::new(),
            credentials: hosts::CredentialFiles::default(),
            agent: agent.map(<[String]>::to_vec),
            hung_after: launch::HUNG_AFTER,
            record,
            world_record: false,
        };
        let o = launch::run(&resolved, &opts, stop).with_context(|| format!("the swarm at N = {n} failed"))?;
        if o.summary.status != record::Status::Completed {
            return Ok(None);
        }
        let recording = match record {
            true => {
                let merging = std::time::Instant::now();
                let w = crate::record::write_mcap(&dir).with_context(|| format!("the recording at N = {n}"))?;
                Some(RecordingCost {
                    bytes: w.bytes,
                    messages: w.messages.values().sum(),
                    bytes_per_robot_tick: w.bytes as f64 / w.robot_ticks.max(1) as f64,
                    merge_s: merging.elapsed().as_secs_f64(),
                })
            }
            false => None,
        };
        let one_p50 = o.ticks.p50_ms;
        let split = match daemons.as_ref().map(|d| d.shares(n)).filter(|s| !s.is_empty()) {
            Some(shares) => {
                let dir = out.join(format!("n{n}-hosts{hosts}"));
                let opts = launch::Options { out: dir.clone(), hosts: shares.clone(), record: false, ..opts.clone() };
                let s = launch::run(&resolved, &opts, stop).with_context(|| format!("the swarm at N = {n} over {hosts} hosts failed"))?;
                if s.summary.status != record::Status::Completed {
                    return Ok(None);
                }
                let latency: LatencyReport = read_json(&dir.join("latency.json"))?;
                let placed: u32 = shares.iter().map(|h| h.count).sum();
                Some(SplitRow {
                    shares: std::iter::once(n - placed).chain(shares.iter().map(|h| h.count)).collect(),
                    ticks_per_s: s.summary.ticks as f64 / s.summary.wall_s.max(1e-9),
                    tick: latency.hops.get("tick").cloned().unwrap_or_else(|| cellbus::latency::Hop::default().percentiles()),
                    added_p50_ms: s.ticks.p50_ms - one_p50,
                    host_round: latency.hops.get("host_round").cloned(),
                    host_link: latency.hops.get("host_link").cloned(),
                    traffic: latency.hosts,
                    misses: latency.misses,
                    startup_s: s.startup.as_secs_f64(),
                })
            }
            None => None,
        };
        let latency: LatencyReport = read_json(&dir.join("latency.json"))?;
        let bare = fanout::measure(n, ticks).with_context(|| format!("the bare fan-out at N = {n} failed"))?;
        let bare = bare_percentiles(&bare.tick_us);
        let tick_p50 = latency.hops.get("tick").map_or(f64::NAN, |t| t.p50_us);
        let mib = |k: Option<u64>| k.map(|k| k as f64 / 1024.0);
        let resources = latency.resources.clone().filter(|r| r.agents > 0);
        rows.push(Row {
            robots: n,
            ticks: o.summary.ticks,
            ticks_per_s: o.summary.ticks as f64 / o.summary.wall_s.max(1e-9),
            startup_s: o.startup.as_secs_f64(),
            agent_rss_mib: mib(resources.as_ref().map(|r| r.agent_peak_rss_kib_p50).or(o.agent_rss_kib.map(|(median, _)| median))),
            world_rss_mib: mib(resources.as_ref().map(|r| r.world.peak_rss_kib).or(o.world_rss_kib)),
            misses: latency.misses,
            cpu_per_tick_ms: resources.as_ref().map(|r| r.cpu_per_tick_ms),
            resources,
            ratio_p50: tick_p50 / bare.p50_us.max(1e-9),
            bare,
            hops: latency.hops,
            split,
            programs: program_costs(&dir, o.summary.ticks)?,
            recording,
        });
    }
    Ok(Some(Profile { scenario: base.source.clone(), machine: Machine::here(), rows }))
}

/// Write `profile.json` and `profile.csv` into `out`; their texts.
pub fn write_files(profile: &Profile, out: &Path) -> anyhow::Result<(String, String)> {
    let json = serde_json::to_string_pretty(profile)?;
    let csv = to_csv(profile);
    write(&out.join("profile.json"), &json)?;
    write(&out.join("profile.csv"), &csv)?;
    Ok((json, csv))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not what a profiled run writes", path.display()))
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write `{}`", path.display()))
}

/// One row per size and hop (the bare limit as hop `bare`); the machine in `#` lines first.
pub fn to_csv(p: &Profile) -> String {
    let mut csv =
        format!("# scenario: {}\n# cpu: {}\n# cores: {}\n# kernel: {}\n", p.scenario, p.machine.cpu, p.machine.cores, p.machine.kernel);
    csv.push_str("robots,hop,count,mean_us,p50_us,p90_us,p99_us,p999_us,max_us,ticks_per_s,ratio_p50,misses,cpu_per_tick_ms\n");
    for r in &p.rows {
        for (name, h) in r.hops.iter().map(|(n, h)| (n.as_str(), h)).chain(std::iter::once(("bare", &r.bare))) {
            let _ = writeln!(
                csv,
                "{},{name},{},{},{},{},{},{},{},{},{},{},{}",
                r.robots,
                h.count,
                h.mean_us,
                h.p50_us,
                h.p90_us,
                h.p99_us,
                h.p999_us,
                h.max_us,
                r.ticks_per_s,
                r.ratio_p50,
                r.misses,
                r.cpu_per_tick_ms.map_or(String::new(), |c| c.to_string())
            );
        }
    }
    csv
}

/// The human table: per size the tick's percentiles, the bare limit, the ratio, and each
/// hop's p50 and p99 (or only `hop`'s).
pub fn table(p: &Profile, hop: Option<&str>) -> String {
    let mut t = format!("profile of `{}` on {} ({} cores, kernel {})\n", p.scenario, p.machine.cpu, p.machine.cores, p.machine.kernel);
    let _ = writeln!(
        t,
        "{:>6} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7} {:>8} {:>9} {:>9} {:>9} {:>7}",
        "N",
        "ticks/s",
        "tick p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "bare p50",
        "ratio",
        "start-up",
        "CPU/tick",
        "agent RSS",
        "world RSS",
        "misses"
    );
    let ms = |us: f64| if us < 1000.0 { format!("{us:.1} us") } else { format!("{:.2} ms", us / 1000.0) };
    let mib = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} MiB"));
    for r in &p.rows {
        let Some(tick) = r.hops.get("tick") else { continue };
        let _ = writeln!(
            t,
            "{:>6} {:>8.0} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6.2}x {:>6.2} s {:>9} {:>9} {:>9} {:>7}",
            r.robots,
            r.ticks_per_s,
            ms(tick.p50_us),
            ms(tick.p90_us),
            ms(tick.p99_us),
            ms(tick.p999_us),
            ms(tick.max_us),
            ms(r.bare.p50_us),
            r.ratio_p50,
            r.startup_s,
            r.cpu_per_tick_ms.map_or("-".to_string(), |c| ms(c * 1000.0)),
            mib(r.agent_rss_mib),
            mib(r.world_rss_mib),
            r.misses
        );
    }
    for r in &p.rows {
        if let Some(rec) = &r.recording {
            let _ = writeln!(
                t,
                "{:>6} recording: {:.1} MiB, {} messages, {:.0} B per robot-tick; run.mcap written in {:.2} s after the run",
                r.robots,
                rec.bytes as f64 / f64::from(1 << 20),
                rec.messages,
                rec.bytes_per_robot_tick,
                rec.merge_s
            );
        }
    }
    let _ = writeln!(t, "per process (peak RSS; open fds and memory maps at the end; CPU from the first tick):");
    let _ = writeln!(
        t,
        "{:>6} {:>10} {:>9} {:>10} {:>14} {:>12} {:>11} {:>16} {:>16}",
        "N", "world RSS", "world fds", "world maps", "world CPU u/s", "agent RSS", "agent fds", "agent maps", "agents CPU u/s"
    );
    for r in &p.rows {
        let Some(res) = &r.resources else { continue };
        let w = &res.world;
        let _ = writeln!(
            t,
            "{:>6} {:>10} {:>9} {:>10} {:>14} {:>12} {:>11} {:>16} {:>16}",
            r.robots,
            mib(Some(w.peak_rss_kib as f64 / 1024.0)),
            w.fds,
            w.maps,
            format!("{:.2}/{:.2} s", w.user_s, w.system_s),
            format!("{:.1}/{:.1} MiB", res.agent_peak_rss_kib_p50 as f64 / 1024.0, res.agent_peak_rss_kib_max as f64 / 1024.0),
            format!("{}/{}", res.agent_fds_p50, res.agent_fds_max),
            format!("{}/{}", res.agent_maps_p50, res.agent_maps_max),
            format!("{:.2}/{:.2} s", res.agents_user_s, res.agents_system_s)
        );
    }
    let _ = writeln!(t, "(agent columns: median/largest over the robots)");
    let _ = writeln!(t, "per program (one robot, median/largest; CPU from its first sample):");
    let _ = writeln!(t, "{:>6} {:>7} {:>20} {:>20}  program", "N", "robots", "CPU/tick", "peak RSS");
    for r in &p.rows {
        for c in &r.programs {
            let _ = writeln!(
                t,
                "{:>6} {:>7} {:>20} {:>20}  {}",
                r.robots,
                c.robots,
                format!("{} / {}", ms(c.cpu_per_tick_ms_p50 * 1000.0), ms(c.cpu_per_tick_ms_max * 1000.0)),
                format!("{:.1} / {:.1} MiB", c.peak_rss_mib_p50, c.peak_rss_mib_max),
                c.program
            );
        }
    }
    if p.rows.iter().any(|r| r.split.is_some()) {
        let _ = writeln!(t, "split over hosts (each extra host a local daemon; round trips, since two machines' clocks never compare):");
        let _ = writeln!(
            t,
            "{:>6} {:>14} {:>9} {:>9} {:>10} {:>20} {:>20} {:>9} {:>10} {:>7}",
            "N",
            "robots/host",
            "tick p50",
            "p99",
            "added p50",
            "host round p50/p99",
            "host link p50/p99",
            "msgs/tick",
            "KiB/tick",
            "misses"
        );
        for r in &p.rows {
            let Some(s) = &r.split else { continue };
            let pair = |h: &Option<Percentiles>| h.as_ref().map_or("-".to_string(), |h| format!("{} / {}", ms(h.p50_us), ms(h.p99_us)));
            let _ = writeln!(
                t,
                "{:>6} {:>14} {:>9} {:>9} {:>10} {:>20} {:>20} {:>9} {:>10} {:>7}",
                r.robots,
                s.shares.iter().map(u32::to_string).collect::<Vec<_>>().join("/"),
                ms(s.tick.p50_us),
                ms(s.tick.p99_us),
                format!("{:+.2} ms", s.added_p50_ms),
                pair(&s.host_round),
                pair(&s.host_link),
                s.traffic.map_or("-".to_string(), |x| format!("{:.1}", x.messages_per_tick)),
                s.traffic.map_or("-".to_string(), |x| format!("{:.1}", x.bytes_per_tick / 1024.0)),
                s.misses
            );
        }
    }
    let _ = writeln!(t, "per hop, p50 / p99:");
    let names: Vec<&String> =
        p.rows.first().map(|r| r.hops.keys().filter(|k| hop.is_none_or(|h| h == k.as_str())).collect()).unwrap_or_default();
    let _ = writeln!(t, "{:>6} {}", "N", names.iter().map(|n| format!("{n:>22}")).collect::<String>());
    for r in &p.rows {
        let cells: String = names
            .iter()
            .map(|n| r.hops.get(*n).map_or(format!("{:>22}", "-"), |h| format!("{:>22}", format!("{} / {}", ms(h.p50_us), ms(h.p99_us)))))
            .collect();
        let _ = writeln!(t, "{:>6} {cells}", r.robots);
    }
    t
}
