//! `harness sweep FILE`: run a sweep (`crate::sweep::execute`), resuming what an earlier
//! invocation left, with a progress bar; `--dry-run` prints the plan.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use crate::{exit, sweep};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The sweep file (TOML: base, seeds, [set], [grid]; see the README).
    pub file: PathBuf,
    /// Output directory. Default: runs/sweep-<name>/ (the same each time, so running again
    /// resumes).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the plan (points, seeds, runs to do and done) and run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Runs at once. Default: the number of cores.
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Print nothing but errors and the final line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not draw the sweep's charts at the end (`harness plot DIR` draws them later).
    #[arg(long)]
    pub no_plot: bool,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    // The plan names its directories from `out`, which needs the sweep's name: read once for
    // the name, then plan for real.
    let name = sweep::plan(&args.file, &PathBuf::from("."))?.name;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{name}")));
    let plan = sweep::plan(&args.file, &out)?;
    let done_before = plan.jobs.iter().filter(|j| sweep::completed(&j.dir).is_some()).count();
    if args.dry_run || !args.quiet {
        println!(
            "sweep `{}`: {} points x {} seeds = {} runs into {} ({} done, {} to run)",
            plan.name,
            plan.points.len(),
            plan.jobs.len() / plan.points.len().max(1),
            plan.jobs.len(),
            out.display(),
            done_before,
            plan.jobs.len() - done_before
        );
    }
    if args.dry_run {
        for (i, p) in plan.points.iter().enumerate() {
            let at: Vec<String> = plan.keys.iter().zip(p).map(|(k, v)| format!("{k} = {v}")).collect();
            println!("  p{i:03}: {}", at.join(", "));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let workers = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let done = sweep::execute(&plan, &out, workers, args.quiet, &stop)?;
    println!(
        "sweep `{}`: {} run, {} already done, {} failed; tables in {}",
        plan.name,
        done.ran,
        done.skipped,
        done.failed,
        out.join("sweep.csv").display()
    );
    if !args.no_plot && !done.interrupted {
        super::plot::after(&out, args.quiet);
    }
    Ok(if done.interrupted {
        eprintln!("harness: sweep interrupted; run it again to finish it");
        ExitCode::from(exit::INTERRUPTED)
    } else if done.failed > 0 {
        ExitCode::from(exit::ERROR)
    } else {
        ExitCode::SUCCESS
    })
}
