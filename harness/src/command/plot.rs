//! `harness plot DIR...`: draw each run's or sweep's charts into `DIR/plots/`
//! (`crate::plot`); given several run directories and `--out`, also their RMSE and effort
//! over time on one chart each. `harness run` and `harness sweep` call the same code when
//! they finish, unless `--no-plot`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;

use crate::plot;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Run directories (of `harness run`, or runs of a sweep) or sweep directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// With several run directories: where to draw their comparison (`rmse` and `effort`
    /// over time, a line per run).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.out.is_some() && args.dirs.len() < 2 {
        bail!("--out draws a comparison of several run directories; give two or more, or leave --out out");
    }
    for dir in &args.dirs {
        let files = plot::plot_dir(dir)?;
        println!("{} files in {}", files.len(), dir.join("plots").display());
    }
    if let Some(out) = &args.out {
        let files = plot::compare_runs(&args.dirs, out)?;
        println!("{} files in {} (the comparison)", files.len(), out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The plots at the end of a run or sweep: a failure to draw is reported, and leaves the
/// results (already on disk) and the exit code alone.
pub fn after(dir: &Path, quiet: bool) {
    match plot::plot_dir(dir) {
        Ok(files) if !quiet => println!("  plots ({} files) in {}", files.len(), dir.join("plots").display()),
        Ok(_) => {}
        Err(e) => eprintln!("harness: warning: the results are kept, but the plots failed: {e:#}"),
    }
}
