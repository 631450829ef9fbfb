//! `harness profile`: for each swarm size, a profiled multi-process run (every hop's latency
//! histogram, `latency.json`) and, in the same invocation, the machine's bare wake-up limit
//! for that size (`fanout`); then a table, `profile.json` and `profile.csv` (one row per size
//! and hop, the machine and kernel in its header): `crate::profile` measures and writes,
//! `plot::profile` draws.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};

use crate::profile;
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
    /// Also run each size split evenly over this many hosts, each extra one a local
    /// `harness host` daemon (needs the cargo feature `multi-host`); 1: this machine only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub hosts: u32,
    /// The program every robot runs instead of the built-in `agent`, as for `run` (the
    /// scenario's `[[agent]]` tables, also given with --set, are the other way).
    #[arg(long, value_name = "COMMAND", value_parser = super::run::agent_command)]
    pub agent: Option<super::run::AgentCommand>,
    /// Record every run (`harness run --record`): its ticks pay for the recording; the
    /// table gives its size per robot-tick and the time `run.mcap` took after the run.
    #[arg(long)]
    pub record: bool,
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
    let overrides = scenario::Overrides { seed: args.seed, robots: None, set: args.set.clone(), faults: Vec::new() };
    let out = args.out.clone().unwrap_or_else(|| record::default_dir("profile"));
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let Some(profile) = profile::measure(
        args.scenario.as_deref(),
        &overrides,
        &sizes,
        args.ticks,
        args.hosts,
        args.agent.as_ref().map(|a| a.0.as_slice()),
        args.record,
        &out,
        &stop,
    )?
    else {
        return Ok(ExitCode::from(crate::exit::INTERRUPTED));
    };
    let (json, csv) = profile::write_files(&profile, &out)?;
    let plots = if args.no_plot { Vec::new() } else { crate::plot::profile::draw(&out).context("cannot draw the profile's charts")? };
    match args.format {
        Format::Json => println!("{json}"),
        Format::Csv => print!("{csv}"),
        Format::Table => {
            print!("{}", profile::table(&profile, args.hop.as_deref()));
            println!("written to {} and {}", out.join("profile.json").display(), out.join("profile.csv").display());
            if !plots.is_empty() {
                println!("charts in {}", out.join("plots").display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
