//! `harness view RUN_DIR`: a finished run played back in the live view's page (`crate::view`),
//! from its `run.mcap` where there is one, else from `population.csv` and `snapshots.csv`;
//! served until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A run directory.
    pub run_dir: PathBuf,
    /// Where to serve the page (`--view` alone: 127.0.0.1:8080; port 0: any free port).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true, default_value = crate::view::DEFAULT_ADDR, default_missing_value = crate::view::DEFAULT_ADDR, value_parser = crate::view::parse_addr)]
    pub view: std::net::SocketAddr,
    /// Simulated time units per wall second. Default: the whole run in 20 s.
    #[arg(long, value_name = "X")]
    pub pace: Option<f64>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let dir = &args.run_dir;
    let path = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read `{}`: give a run directory", path.display()))?;
    let scenario = scenario::parse(&path.display().to_string(), &text, &scenario::Overrides::default())?;
    let (frames, notes, from) = crate::view::load(dir, &scenario)?;
    if frames.is_empty() {
        anyhow::bail!("`{}` holds no state of the run to show", dir.display());
    }
    let span = frames.last().map_or(0.0, |f| f.t) - frames.first().map_or(0.0, |f| f.t);
    let pace = match args.pace {
        Some(p) if (1e-3..=1e9).contains(&p) => p,
        Some(p) => anyhow::bail!("--pace {p}: give the pace in simulated time units per wall second, from 0.001 to 1e9"),
        None => (span / 20.0).max(1e-3),
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    let (meta, flow) = crate::view::meta(&scenario, false)?;
    let mut view = crate::view::View::start(args.view, meta, flow)?;
    println!(
        "{}: {} states from {from}, played at {pace} time units per second, at {} (Ctrl-C ends)",
        dir.display(),
        frames.len(),
        view.url
    );
    view.play(frames, notes, pace)?;
    view.wait(&stop);
    Ok(ExitCode::SUCCESS)
}
