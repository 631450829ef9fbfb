//! `harness bench`: time the in-process run (default: the Case I Ring run, N=500, t=450)
//! beside its arithmetic limit (`bench::bare_limit`) and its protocol-free floor
//! (`bench::floor`) on the same threads, one run of each in turn (`bench::measure`), then
//! the multi-process swarm at several N for a fixed
//! number of ticks, each beside the machine's bare wake-up limit for the same N (`fanout`).

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use super::ScenarioArgs;
use crate::{bench, fanout, launch};
use scenario::Overrides;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// How many timed in-process runs.
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Threads of the in-process run and of its limit. Default: every core.
    #[arg(long, value_parser = super::threads)]
    pub threads: Option<usize>,
    /// Swarm sizes for the multi-process part, comma separated; `none` skips it.
    #[arg(long, value_name = "N,N,..", default_value = "100,500,1000")]
    pub swarm: String,
    /// Control ticks per multi-process run (and per bare fan-out).
    #[arg(long, default_value_t = 300)]
    pub ticks: u32,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    let threads = args.threads.unwrap_or_else(crate::inproc::all_cores);
    let measured = bench::measure(&resolved, args.repeat, threads)?;
    let velocity = bench::velocity_ns(&resolved, 3)?;
    print!("{}", bench::report_with_limit(&resolved, &measured, velocity, threads));

    let sizes: Vec<u32> = if args.swarm == "none" {
        Vec::new()
    } else {
        args.swarm
            .split(',')
            .map(|v| v.trim().parse::<u32>().ok().filter(|n| *n > 0))
            .collect::<Option<Vec<u32>>>()
            .with_context(|| format!("--swarm `{}`: give robot counts like 100,500,1000, or `none`", args.swarm))?
    };
    if sizes.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    if args.ticks == 0 {
        anyhow::bail!("--ticks must be at least 1");
    }
    println!(
        "multi-process `{}`, {} ticks per N; bare = one process waking N processes per tick over eventfds (no iceoryx2)",
        resolved.source, args.ticks
    );
    println!(
        "{:>6} {:>8} {:>9} {:>9} {:>9} {:>9} {:>7} {:>9} {:>11} {:>10}",
        "N", "ticks/s", "tick p50", "tick p99", "bare p50", "bare p99", "ratio", "start-up", "agent RSS", "world RSS"
    );
    // SIGINT/SIGTERM end the swarm in order (every process, the shared memory), like `run`.
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    for n in sizes {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(ExitCode::from(crate::exit::INTERRUPTED));
        }
        let control_dt = resolved.scenario.physics.control_dt();
        let mut overrides: Overrides = args.scenario.overrides();
        overrides.robots = Some(n);
        overrides.set.push(format!("t_end={}", f64::from(args.ticks) * control_dt));
        let r = scenario::resolve(args.scenario.scenario.as_deref(), &overrides)?;
        let dir = tempfile::Builder::new().prefix("gyreswarm-bench-").tempdir().context("temporary directory")?;
        let opts = launch::Options {
            out: dir.path().join("run"),
            bin_dir: launch::default_bin_dir(),
            shm: std::path::PathBuf::from("/dev/shm"),
            deadline: std::time::Duration::from_secs(30),
            progress: launch::ProgressMode::Quiet,
            namespace: None,
            profile: false,
            hosts: Vec::new(),
            credentials: hosts::CredentialFiles::default(),
            agent: None,
            hung_after: launch::HUNG_AFTER,
            record: false,
            world_record: false,
        };
        let o = launch::run(&r, &opts, &stop).with_context(|| format!("the swarm at N = {n} failed"))?;
        if o.summary.status != scenario::record::Status::Completed {
            return Ok(ExitCode::from(crate::exit::INTERRUPTED));
        }
        let bare = fanout::measure(n, args.ticks).with_context(|| format!("the bare fan-out at N = {n} failed"))?;
        let (b50, b99) = (fanout::quantile_ms(&bare.tick_us, 0.5), fanout::quantile_ms(&bare.tick_us, 0.99));
        let mib = |k: Option<u64>| k.map_or("-".to_string(), |k| format!("{:.1} MiB", k as f64 / 1024.0));
        println!(
            "{:>6} {:>8.0} {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>6.2}x {:>7.2} s {:>11} {:>10}",
            n,
            o.summary.ticks as f64 / o.summary.wall_s.max(1e-9),
            o.ticks.p50_ms,
            o.ticks.p99_ms,
            b50,
            b99,
            o.ticks.p50_ms / b50,
            o.startup.as_secs_f64(),
            mib(o.agent_rss_kib.map(|(median, _)| median)),
            mib(o.world_rss_kib),
        );
    }
    Ok(ExitCode::SUCCESS)
}
