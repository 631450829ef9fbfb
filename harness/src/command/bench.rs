//! `harness bench`: time the in-process run (default: the Case I Ring run, N=500, t=450).

use std::process::ExitCode;

use crate::cli::ScenarioArgs;
use crate::{bench, scenario};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// How many timed runs.
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    let timings = bench::time_runs(&resolved, args.repeat)?;
    print!("{}", bench::report(&resolved, &timings));
    Ok(ExitCode::SUCCESS)
}
