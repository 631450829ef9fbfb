//! `harness profile`: for each swarm size, a profiled multi-process run (every hop's latency
//! histogram, `latency.json`) and, in the same invocation, the machine's bare wake-up limit
//! for that size (`fanout`); then a table, `profile.json` and `profile.csv` (one row per size
//! and hop, the machine and kernel in its header).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use cellbus::latency::{LatencyReport, Percentiles};
use cellbus::procstat::Resources;
use serde::Serialize;

use crate::{fanout, launch};
use scenario::record;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Table,
    Json,
    Csv,
}

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A built-in scenario or a TOML file. Default: ring.
    pub scenario: Option<String>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Set any scenario field, as for `run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Swarm sizes, comma separated.
    #[arg(long = "robots", value_name = "N,N,..", default_value = "10,100,500,1000,2000")]
    pub sizes: String,
    /// Control ticks per run (and per bare fan-out).
    #[arg(long, default_value_t = 300)]
    pub ticks: u32,
    /// Show only this hop (besides the tick) in the table.
    #[arg(long, value_parser = ["sample", "compute", "command", "bid", "round", "integrate", "tick"])]
    pub hop: Option<String>,
    /// What to print: the table, or the JSON or CSV also written to the output directory.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Output directory. Default: runs/profile-<UTC time>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Do not draw the charts (`harness plot DIR` draws them later).
    #[arg(long)]
    pub no_plot: bool,
}

/// The machine the figures come from.
#[derive(Debug, Serialize)]
struct Machine {
    cpu: String,
    cores: usize,
    kernel: String,
}

impl Machine {
    fn here() -> Machine {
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
struct Row {
    robots: u32,
    ticks: u64,
    ticks_per_s: f64,
    startup_s: f64,
    /// The robots' peak RSS (median), from their own readings; else the harness's sample.
    agent_rss_mib: Option<f64>,
    /// The world's peak RSS.
    world_rss_mib: Option<f64>,
    /// Robot-ticks that missed the command deadline.
    misses: u64,
    /// World and robots' CPU (user + system) per tick, from their first tick, in ms.
    cpu_per_tick_ms: Option<f64>,
    /// What every process cost (`latency.json`'s `resources`).
    resources: Option<Resources>,
    /// The bare wake-up limit's tick, in microseconds.
    bare: Percentiles,
    /// The swarm's tick p50 over the bare limit's.
    ratio_p50: f64,
    hops: std::collections::BTreeMap<String, Percentiles>,
}

/// `profile.json`.
#[derive(Debug, Serialize)]
struct Profile {
    scenario: String,
    machine: Machine,
    rows: Vec<Row>,
}

/// A hop's percentiles from the bare fan-out's tick times (microseconds).
fn bare_percentiles(tick_us: &[u32]) -> Percentiles {
    let mut hop = cellbus::latency::Hop::default();
    for &us in tick_us {
        hop.record(u64::from(us) * 1000);
    }
    hop.percentiles()
}

fn sizes(text: &str) -> anyhow::Result<Vec<u32>> {
    let sizes: Option<Vec<u32>> = text.split(',').map(|v| v.trim().parse::<u32>().ok().filter(|n| *n > 0)).collect();
    match sizes {
        Some(s) if !s.is_empty() => Ok(s),
        _ => bail!("--robots `{text}`: give robot counts like 10,100,500"),
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let sizes = sizes(&args.sizes)?;
    if args.ticks == 0 {
        bail!("--ticks must be at least 1");
    }
    let overrides = || scenario::Overrides { seed: args.seed, robots: None, set: args.set.clone(), faults: Vec::new() };
    let base = scenario::resolve(args.scenario.as_deref(), &overrides())?;
    let out = args.out.clone().unwrap_or_else(|| record::default_dir("profile"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let mut rows = Vec::new();
    for n in sizes {
        if stop.load(Ordering::Relaxed) {
            return Ok(ExitCode::from(crate::exit::INTERRUPTED));
        }
        let mut overrides = overrides();
        overrides.robots = Some(n);
        overrides.set.push(format!("t_end={}", f64::from(args.ticks) * base.scenario.physics.control_dt()));
        overrides.set.push("snapshot_every_s=0".into());
        let resolved = scenario::resolve(args.scenario.as_deref(), &overrides)?;
        let dir = out.join(format!("n{n}"));
        let opts = launch::Options {
            out: dir.clone(),
            bin_dir: launch::default_bin_dir(),
            shm: PathBuf::from("/dev/shm"),
            deadline: std::time::Duration::from_secs(30),
            progress: launch::ProgressMode::Quiet,
            namespace: None,
            profile: true,
        };
        let o = launch::run(&resolved, &opts, &stop).with_context(|| format!("the swarm at N = {n} failed"))?;
        if o.summary.status != record::Status::Completed {
            return Ok(ExitCode::from(crate::exit::INTERRUPTED));
        }
        let latency: LatencyReport = read_json(&dir.join("latency.json"))?;
        let bare = fanout::measure(n, args.ticks).with_context(|| format!("the bare fan-out at N = {n} failed"))?;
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
        });
    }
    let profile = Profile { scenario: base.source.clone(), machine: Machine::here(), rows };
    let json = serde_json::to_string_pretty(&profile)?;
    let csv = to_csv(&profile);
    write(&out.join("profile.json"), &json)?;
    write(&out.join("profile.csv"), &csv)?;
    let plots = if args.no_plot { Vec::new() } else { crate::plot::profile::draw(&out).context("cannot draw the profile's charts")? };
    match args.format {
        Format::Json => println!("{json}"),
        Format::Csv => print!("{csv}"),
        Format::Table => {
            print!("{}", table(&profile, args.hop.as_deref()));
            println!("written to {} and {}", out.join("profile.json").display(), out.join("profile.csv").display());
            if !plots.is_empty() {
                println!("charts in {}", out.join("plots").display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not what a profiled run writes", path.display()))
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write `{}`", path.display()))
}

/// One row per size and hop (the bare limit as hop `bare`); the machine in `#` lines first.
fn to_csv(p: &Profile) -> String {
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
fn table(p: &Profile, hop: Option<&str>) -> String {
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
