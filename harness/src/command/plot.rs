//! `harness plot DIR`: draw a run's or a sweep's charts into `DIR/plots/` (`crate::plot`).
//! `harness run` and `harness sweep` call the same code when they finish, unless `--no-plot`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::plot;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A run directory (of `harness run`, or one run of a sweep) or a sweep directory.
    pub dir: PathBuf,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let files = plot::plot_dir(&args.dir)?;
    println!("{} files in {}", files.len(), args.dir.join("plots").display());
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
