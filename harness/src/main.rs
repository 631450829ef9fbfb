//! `harness`: launch a swarm, inspect scenarios, benchmark. See `harness --help`.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = harness::Cli::parse();
    // Logs go to stderr; the level comes from GYRESWARM_LOG (default: warnings and errors).
    let filter = tracing_subscriber::EnvFilter::new(world_process::cli::log_filter());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match harness::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("harness: error: {e:#}");
            ExitCode::from(harness::exit::ERROR)
        }
    }
}
