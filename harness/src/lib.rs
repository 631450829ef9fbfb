//! The `harness` binary's library: pieces that the subcommands call, and the subcommands.
//!
//! The pieces: `launch` (the multi-process run, from spawn to cleanup), `inproc` (the
//! in-process reference run), `sweep` (plans, resumable parallel runs, their tables),
//! `reproduce` (the paper's cases and `REPORT.md`), `plot` (charts, read back from the files),
//! `analysis`, `profile`, `soak`, `ftle` (the FTLE field's files), `bench` and `fanout` (speed),
//! `clean` (what dead runs left) and `spawn` (how a child is started and signalled). They
//! never call back into `command/`.
//!
//! `command/` has one module per subcommand: its arguments, and a `run` that parses what clap
//! left as text, calls the pieces and prints; `cli` assembles them. `main` parses arguments,
//! sets up logging and calls `run`, which tests can call too; `main.rs` only calls `main`,
//! and a user's crate calls `main_with` with its own policies registered.

pub mod analysis;
pub mod bench;
pub mod clean;
pub mod cli;
pub mod command;
pub mod fanout;
pub mod ftle;
pub mod inproc;
pub mod launch;
pub mod plot;
pub mod profile;
pub mod record;
pub mod replay;
pub mod reproduce;
pub mod soak;
pub mod spawn;
pub mod sweep;
pub mod view;

use std::process::ExitCode;

pub use cli::Cli;

/// Exit codes, documented in the README.
pub mod exit {
    /// The command did what was asked.
    pub const OK: u8 = 0;
    /// Bad input (scenario, flags) or a failure while running; the message says which.
    pub const ERROR: u8 = 1;
    /// Command-line usage error (clap's own code).
    pub const USAGE: u8 = 2;
    /// `harness replay`: a replayed robot's command or bid differs from the recording.
    pub const DIFFERS: u8 = crate::replay::DIFFERS;
    /// The run was stopped by SIGINT or SIGTERM; the results so far are kept.
    pub const INTERRUPTED: u8 = 130;
}

/// The `harness` program with the built-in policies: parse the command line, set up
/// logging, run, and turn an error into its message and exit code.
pub fn main() -> ExitCode {
    use clap::Parser;
    use tracing_subscriber::Layer;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;

    let cli = Cli::parse();
    // Logs go to stderr; the level comes from GYRESWARM_LOG (default: warnings and errors). A
    // host daemon also tells every connection it refuses.
    let filter = tracing_subscriber::EnvFilter::new(world_process::cli::log_filter());
    let logs = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(filter);
    #[cfg(feature = "multi-host")]
    let refusals = matches!(cli.command, cli::Command::Host(_)).then(launch::host::refusals);
    #[cfg(not(feature = "multi-host"))]
    let refusals: Option<tracing_subscriber::layer::Identity> = None;
    tracing_subscriber::registry().with(logs).with(refusals).init();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("harness: error: {e:#}");
            ExitCode::from(exit::ERROR)
        }
    }
}

/// The `harness` program with the policies of `registry` as well (a user's crate's own
/// harness: its in-process runs and sweeps run them; `agent::policy`).
pub fn main_with(registry: agent::policy::Registry) -> ExitCode {
    if let Err(e) = agent::policy::install(registry) {
        eprintln!("harness: error: {e}");
        return ExitCode::from(exit::ERROR);
    }
    main()
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        cli::Command::Run(args) => command::run::run(&args),
        cli::Command::Show(args) => command::show::run(&args),
        cli::Command::Bench(args) => command::bench::run(&args),
        cli::Command::Sweep(args) => command::sweep::run(&args),
        cli::Command::Analyse(args) => command::analyse::run(&args),
        cli::Command::Replay(args) => command::replay::run(&args),
        cli::Command::Inspect(args) => command::inspect::run(&args),
        cli::Command::View(args) => command::view::run(&args),
        cli::Command::Plot(args) => command::plot::run(&args),
        cli::Command::Clean(args) => command::clean::run(&args),
        cli::Command::Ftle(args) => command::ftle::run(&args),
        cli::Command::Flow(args) => command::flow::run(&args),
        cli::Command::Host(args) => command::host::run(&args),
        cli::Command::Soak(args) => command::soak::run(&args),
        cli::Command::Profile(args) => command::profile::run(&args),
        cli::Command::Reproduce(args) => command::reproduce::run(&args),
        cli::Command::FanoutChild => fanout::child().map(|()| ExitCode::SUCCESS),
    }
}
