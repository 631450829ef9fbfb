//! `harness`: launch a swarm, inspect scenarios, benchmark. See `harness --help`.

use std::process::ExitCode;

use clap::Parser;

use tracing_subscriber::Layer;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

fn main() -> ExitCode {
    let cli = harness::Cli::parse();
    // Logs go to stderr; the level comes from GYRESWARM_LOG (default: warnings and errors). A
    // host daemon also tells every connection it refuses.
    let filter = tracing_subscriber::EnvFilter::new(world_process::cli::log_filter());
    let logs = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(filter);
    #[cfg(feature = "multi-host")]
    let refusals = matches!(cli.command, harness::cli::Command::Host(_)).then(harness::launch::host::refusals);
    #[cfg(not(feature = "multi-host"))]
    let refusals: Option<tracing_subscriber::layer::Identity> = None;
    tracing_subscriber::registry().with(logs).with(refusals).init();
    match harness::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("harness: error: {e:#}");
            ExitCode::from(harness::exit::ERROR)
        }
    }
}
