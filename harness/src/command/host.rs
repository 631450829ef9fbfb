//! `harness host --listen ENDPOINT`: the daemon of an extra machine in a run across machines
//! (README, "Across machines"). It runs until SIGINT or SIGTERM, which end every run's robots
//! here. Needs the cargo feature `multi-host`.

use std::path::PathBuf;
use std::process::ExitCode;

/// What a daemon asks of a harness, and what a harness presents to its daemons: the same
/// files on every machine of a run (README, "Across machines").
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CredentialArgs {
    /// A shared secret: a file of one line, at least 16 characters, the same on every machine
    /// of the run (make one with `head -c 32 /dev/urandom | base64 > FILE && chmod 600 FILE`).
    /// It proves the harness to the daemon; it does not encrypt the traffic.
    #[arg(long, value_name = "FILE")]
    pub secret: Option<PathBuf>,
    /// Mutual TLS: this machine's certificate (PEM), signed by --tls-ca. Needs `tls/`
    /// endpoints, --tls-key and --tls-ca.
    #[arg(long, value_name = "FILE", requires_all = ["tls_key", "tls_ca"])]
    pub tls_cert: Option<PathBuf>,
    /// Mutual TLS: the private key of --tls-cert (PEM).
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_ca"])]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: the certificate authority (PEM) that signed every machine's certificate.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
}

impl CredentialArgs {
    pub fn files(&self) -> hosts::CredentialFiles {
        hosts::CredentialFiles {
            secret: self.secret.clone(),
            tls_cert: self.tls_cert.clone(),
            tls_key: self.tls_key.clone(),
            tls_ca: self.tls_ca.clone(),
        }
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Where to listen for harnesses, as Zenoh writes endpoints (repeatable):
    /// `tcp/127.0.0.1:7447`, `tls/0.0.0.0:7447`. Without credentials only loopback addresses
    /// are allowed.
    #[arg(long, value_name = "ENDPOINT", required = true)]
    pub listen: Vec<String>,
    /// The tmpfs directory for the robots' shared memory.
    #[arg(long, value_name = "DIR", default_value = "/dev/shm")]
    pub shm: PathBuf,
    #[command(flatten)]
    pub credentials: CredentialArgs,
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
    let credentials = hosts::Credentials::load(&args.credentials.files())?;
    let opts = crate::launch::host::DaemonOptions { listen, bin_dir: crate::launch::default_bin_dir(), shm: args.shm.clone(), credentials };
    crate::launch::host::daemon(&opts, stop)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "multi-host"))]
pub fn run(_: &Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("{}", crate::launch::NO_MULTI_HOST)
}
