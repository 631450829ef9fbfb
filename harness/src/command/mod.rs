//! One module per subcommand: its arguments (clap derive) and its `run`, which parses what
//! clap left as text, calls the library's pieces and prints; and `ScenarioArgs`, the
//! scenario arguments several of them share. `crate::cli` assembles them into the command line.

pub mod analyse;
pub mod bench;
pub mod clean;
pub mod flow;
pub mod ftle;
pub mod host;
pub mod inspect;
pub mod plot;
pub mod profile;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod show;
pub mod soak;
pub mod sweep;
pub mod view;

use scenario::Overrides;

/// `--threads N`: a whole number of threads, at least 1.
pub fn threads(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!(
            "give a whole number of threads, at least 1 (1 runs everything on one thread; this machine has {})",
            crate::inproc::all_cores()
        )),
    }
}

/// Which scenario, and what the command line changes in it.
#[derive(Debug, Clone, clap::Args)]
pub struct ScenarioArgs {
    /// A built-in scenario (ring, block, l-shape, passive, baseline, tank) or a TOML file. Default: ring.
    pub scenario: Option<String>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the number of robots N (built-in patterns are rescaled to it).
    #[arg(long)]
    pub robots: Option<u32>,
    /// Set any scenario field, dotted for nested tables: --set t_end=60 --set controller.T_c=5.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Inject a fault (repeatable): KIND:at=TIME plus robots=3,7 | fraction=0.2 | cell=5, and
    /// for=SECONDS for a stall or restart. Kinds: kill, stall, exit, restart, kill-world,
    /// sigint, sigterm and the message faults (README, "Faults").
    /// Example: --fault kill:at=20:fraction=0.2.
    #[arg(long = "fault", value_name = "FAULT")]
    pub faults: Vec<String>,
}

impl ScenarioArgs {
    pub fn overrides(&self) -> Overrides {
        Overrides { seed: self.seed, robots: self.robots, set: self.set.clone(), faults: self.faults.clone() }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn threads_are_a_whole_number_from_one() {
        assert_eq!(super::threads("3"), Ok(3));
        for bad in ["0", "-1", "two", ""] {
            let e = super::threads(bad).expect_err(bad);
            assert!(e.contains("at least 1"), "{e}");
        }
    }
}
