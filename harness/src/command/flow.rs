//! `harness flow`: flow records. `harness flow synth-tank OUT` writes the SYNTHETIC stand-in
//! for the paper's tank PIV record (`world::tank`) as PIV text files, with a manifest, its
//! parameters, and a scenario that runs on the files.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum What {
    /// Write the synthetic tank record (3 x 4 cylinder gyres in a 0.6 m tank, 39 x 39 nodes
    /// at 7.5 Hz for 60 s, PIV-like noise; SYNTHETIC, not measured) as PIV text into OUT,
    /// with frames.csv, tank.json and tank.toml (a scenario on the files).
    SynthTank(SynthTank),
}

#[derive(Debug, Clone, clap::Args)]
pub struct SynthTank {
    /// The directory to write into (created; it must not hold a record yet).
    pub out: PathBuf,
    /// The seed of the measurement noise and the spurious vectors.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Record length in seconds.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Frames per second.
    #[arg(long, default_value_t = 7.5)]
    pub rate: f64,
    /// Grid nodes per axis.
    #[arg(long, default_value_t = 39)]
    pub nodes: u32,
}

/// The scenario written beside the record: the built-in `tank` on the files.
fn scenario_text() -> String {
    let builtin = world::scenario::BUILTIN.iter().find(|(n, _)| *n == "tank").map_or("", |(_, t)| *t);
    builtin.replace(
        "format = \"synthetic-tank\"",
        "# The PIV files beside this scenario (paths are taken from this file's directory).\nformat = \"piv\"\nframes = \"frames.csv\"",
    )
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    match &args.what {
        What::SynthTank(a) => {
            let params =
                world::tank::TankParams { seed: a.seed, duration_s: a.duration, rate_hz: a.rate, nodes: a.nodes, ..Default::default() };
            let record = params.generate().map_err(|e| anyhow::anyhow!("the tank record: {e} (set by --duration, --rate and --nodes)"))?;
            let manifest = record.write(&a.out)?;
            let scenario = a.out.join("tank.toml");
            std::fs::write(&scenario, scenario_text()).with_context(|| format!("cannot write `{}`", scenario.display()))?;
            let flagged = record.flags.iter().flatten().filter(|f| **f).count();
            println!(
                "SYNTHETIC tank record: {} frames of {} x {} vectors ({flagged} flagged as spurious) in {}",
                record.frames.len(),
                record.x.len(),
                record.y.len(),
                a.out.display()
            );
            println!("  manifest {}, parameters tank.json; run it with: harness run {}", manifest.display(), scenario.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}
