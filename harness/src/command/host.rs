//! `harness host --listen ENDPOINT`: the daemon of an extra machine in a run across machines
//! (README, "Across machines"). It runs until SIGINT or SIGTERM, which end every run's robots
//! here. Needs the cargo feature `multi-host`.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Where to listen for harnesses, as Zenoh writes endpoints (repeatable):
    /// `tcp/127.0.0.1:7447`. Without credentials only loopback addresses are allowed.
    #[arg(long, value_name = "ENDPOINT", required = true)]
    pub listen: Vec<String>,
    /// The tmpfs directory for the robots' shared memory.
    #[arg(long, value_name = "DIR", default_value = "/dev/shm")]
    pub shm: PathBuf,
}

#[cfg(feature = "multi-host")]
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    use anyhow::Context;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    let listen = args
        .listen
        .iter()
        .map(|e| e.parse::<hosts::Endpoint>().map_err(|err| anyhow::anyhow!("`--listen {e}`: {err}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let opts = crate::launch::host::DaemonOptions { listen, bin_dir: crate::launch::default_bin_dir(), shm: args.shm.clone() };
    crate::launch::host::daemon(&opts, stop)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "multi-host"))]
pub fn run(_: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("{}", crate::launch::NO_MULTI_HOST)
}
