//! `harness show`: the effective scenario, every default filled in, as the run would use it.

use std::process::ExitCode;

use super::ScenarioArgs;
use scenario;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    print!("# resolved from {}\n{}", resolved.source, resolved.scenario.to_toml());
    Ok(ExitCode::SUCCESS)
}
