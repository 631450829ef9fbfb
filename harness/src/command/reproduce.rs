//! `harness reproduce`: the paper's Cases I, II and III and their report (`crate::reproduce`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use crate::{exit, reproduce};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The small version (N = 100, t = 60, 2 seeds, a reduced grid): checks the pipeline in
    /// seconds; its numbers are not the paper's.
    #[arg(long)]
    pub quick: bool,
    /// Output directory. Default: runs/reproduce/ (runs/reproduce-quick/ with --quick); the
    /// same each time, so running again resumes.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Runs at once. Default: the number of cores.
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Print nothing but errors and the final line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Which of the paper's cases: 1 (time-invariant), 2 (time-periodic), 3 (the synthetic
    /// tank); comma separated or repeated. Default: all three. The report covers every case
    /// with results in the output directory.
    #[arg(long = "case", value_name = "N", value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=3))]
    pub cases: Vec<u32>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let mut study = if args.quick { reproduce::Study::quick() } else { reproduce::Study::full() };
    if !args.cases.is_empty() {
        study.cases = args.cases.clone();
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(if args.quick { "runs/reproduce-quick" } else { "runs/reproduce" }));
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let workers = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let started = std::time::Instant::now();
    match reproduce::run(&study, &out, workers, args.quiet, &stop)? {
        Some(report) => {
            println!("reproduce: report in {} ({:.0} s)", report.display(), started.elapsed().as_secs_f64());
            Ok(ExitCode::SUCCESS)
        }
        None => {
            eprintln!("harness: reproduce interrupted; run it again to finish (what is done is kept in {})", out.display());
            Ok(ExitCode::from(exit::INTERRUPTED))
        }
    }
}
