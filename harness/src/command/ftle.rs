//! `harness ftle`: the finite-time Lyapunov exponent field of a scenario's flow
//! (`world::ftle`), written as `ftle.csv`, `ftle.npy` and `ftle.json` (`crate::ftle`), and
//! drawn with the scenario's cell boundaries over it as `ftle.png` and `ftle.svg` (the paper's
//! Fig. 1b and 12, `plot::ftle`). It takes the scenario's flow only: robots, noise and
//! controller play no part.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use world::ftle::{self, Direction, FtleParams};

use super::ScenarioArgs;
use crate::plot;
use scenario::record;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Grid nodes along x and y, at least 3 each; the outer nodes lie on the flow's bounds.
    #[arg(long, value_name = "NX,NY", default_value = "201,201")]
    pub grid: String,
    /// Start time, in the flow's time units.
    #[arg(long, value_name = "T0", default_value_t = 0.0, allow_negative_numbers = true)]
    pub t0: f64,
    /// Integration time |T| (positive), in the flow's time units.
    #[arg(long, value_name = "T", default_value_t = 20.0, allow_negative_numbers = true)]
    pub horizon: f64,
    /// Integrate backward in time (attracting structures) instead of forward (repelling).
    #[arg(long)]
    pub backward: bool,
    /// RK4 step, in time units. Default: horizon / 200. Rounded down so that a whole number of
    /// steps spans the horizon.
    #[arg(long, value_name = "DT", allow_negative_numbers = true)]
    pub step: Option<f64>,
    /// A gridded flow: take the temporal mean of its record (a steady flow), as the paper
    /// does for its tank's cells (Fig. 12). Same as `--set flow.data.mean=true`.
    #[arg(long)]
    pub mean: bool,
    /// Output directory. Default: runs/ftle-<UTC time>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `--grid NX,NY`, each at least 3.
fn parse_grid(text: &str) -> anyhow::Result<(usize, usize)> {
    let fix = "give two whole numbers of at least 3, e.g. --grid 201,201";
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [nx, ny] = parts[..] else { bail!("--grid `{text}` is not NX,NY: {fix}") };
    let number = |s: &str| s.parse::<usize>().with_context(|| format!("--grid `{text}`: `{s}` is not a whole number: {fix}"));
    let (nx, ny) = (number(nx)?, number(ny)?);
    if nx < 3 || ny < 3 {
        bail!("--grid {nx},{ny} is too small for finite differences: {fix}");
    }
    if nx.saturating_mul(ny) > 100_000_000 {
        bail!("--grid {nx},{ny} has more than 10^8 nodes: choose a coarser grid");
    }
    Ok((nx, ny))
}

/// The field's parameters from the flags, each checked with the flag's name and the fix.
fn params(args: &Args) -> anyhow::Result<FtleParams> {
    let (nx, ny) = parse_grid(&args.grid)?;
    if !args.t0.is_finite() {
        bail!("--t0 {} is not a finite time: give a number, e.g. --t0 0", args.t0);
    }
    if !(args.horizon.is_finite() && args.horizon > 0.0) {
        bail!("--horizon {} must be a positive time (use --backward for backward integration), e.g. --horizon 20", args.horizon);
    }
    let direction = if args.backward { Direction::Backward } else { Direction::Forward };
    let p = FtleParams { direction, step: args.step, ..FtleParams::new(nx, ny, args.t0, args.horizon) };
    if let Some(step) = args.step {
        if !(step.is_finite() && step > 0.0) {
            bail!("--step {step} must be a positive time, e.g. --step {}", args.horizon / f64::from(ftle::DEFAULT_STEPS));
        }
        p.steps().map_err(|e| anyhow::anyhow!("--step {step}: {e}"))?;
    }
    Ok(p)
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let params = params(args)?;
    let mut resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    if args.mean {
        if resolved.scenario.flow.kind != scenario::FlowKind::Gridded {
            anyhow::bail!("--mean: `{}` is not a gridded flow (flow.kind = \"gridded\"), so it has no record to average", resolved.source);
        }
        let mut overrides = args.scenario.overrides();
        overrides.set.push("flow.data.mean=true".into());
        resolved = scenario::resolve(args.scenario.scenario.as_deref(), &overrides)?;
    }
    let s = &resolved.scenario;
    let flow = s.build_flow().with_context(|| format!("cannot build the flow of `{}`", resolved.source))?;
    let map = s.cell_map().with_context(|| format!("cannot build the cell map of `{}`", resolved.source))?;

    let started = Instant::now();
    let field = ftle::ftle(flow.as_ref(), &params).context("cannot compute the FTLE field")?;
    let wall_s = started.elapsed().as_secs_f64();

    let dir = args.out.clone().unwrap_or_else(|| record::default_dir("ftle"));
    crate::ftle::write(&dir, &field, &s.name, &resolved.source, wall_s)?;
    let range = field.min_max();
    let drawn = plot::ftle::draw(&field, map, &s.name, plot::units(s), &dir)?;

    let (lo, hi) = range.unwrap_or((f64::NAN, f64::NAN));
    let mut report = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        report,
        "ftle {}: {} x {} grid, {}, t0 = {}, T = {}, step {} ({} steps): {wall_s:.2} s on {} threads",
        s.name,
        field.nx,
        field.ny,
        field.direction.name(),
        field.t0,
        field.horizon,
        field.step,
        field.steps,
        field.threads
    );
    let _ = writeln!(report, "  FTLE from {lo:.4} to {hi:.4} per time unit");
    let _ = writeln!(report, "  wrote ftle.csv, ftle.npy, ftle.json and {} charts into {}", drawn.len(), dir.display());
    // The files are written; a closed stdout (`| head`) is no reason to fail or panic.
    let _ = std::io::stdout().lock().write_all(report.as_bytes());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_grids_name_the_flag_and_the_fix() {
        for bad in ["2,5", "5", "a,b", "5,5,5", "-3,4"] {
            let e = parse_grid(bad).expect_err(bad).to_string();
            assert!(e.contains("--grid") && e.contains("at least 3"), "{bad}: {e}");
        }
        assert_eq!(parse_grid(" 41, 21").expect("valid"), (41, 21));
    }
}
