//! `harness replay RUN_DIR --robot K` (or `--check`): feed a recorded robot's inputs (its
//! samples and delivered bid sets, from `run.mcap`) into this build's controller, with the
//! run's scenario changed by `--set`, and report the first tick whose command or bid differs
//! from the recording (`crate::replay`). Exit 0 if none differs, `replay::DIFFERS` (3) if one
//! does.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::bail;

use crate::replay::{self, DIFFERS};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A run directory of a run made with `harness run --record`.
    pub run_dir: PathBuf,
    /// The robot to replay.
    #[arg(long, value_name = "K", required_unless_present = "check", conflicts_with = "check")]
    pub robot: Option<u32>,
    /// Replay every robot with a record of its own, and report how many differ.
    #[arg(long)]
    pub check: bool,
    /// Change the run's scenario for the replay, as `harness run --set` (e.g. a controller
    /// setting: `--set controller.d_min=2`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// With --robot: replay it in this program instead of this build's controller, run as
    /// the robot's process over iceoryx2 (its words as for `harness run --agent`, started
    /// with `--spec FILE --robot ID --world-pid PID` appended).
    #[arg(long, value_name = "COMMAND", value_parser = super::run::agent_command, requires = "robot")]
    pub agent: Option<super::run::AgentCommand>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let run = replay::Recorded::read(&args.run_dir, &args.set)?;
    let found = match (&args.agent, args.robot) {
        (Some(program), Some(robot)) => {
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))?;
            }
            match replay::replay_program(&run, robot, &program.0, &stop) {
                Ok(found) => found,
                Err(_) if stop.load(std::sync::atomic::Ordering::Relaxed) => {
                    eprintln!("harness: replay interrupted");
                    return Ok(ExitCode::from(crate::exit::INTERRUPTED));
                }
                Err(e) => return Err(e),
            }
        }
        _ => replay::replay(&run, args.robot.map(|r| vec![r]).as_deref(), !args.check)?,
    };
    if let (Some(r), true) = (args.robot, found.robots == 0) {
        bail!(
            "robot {r} of `{}` keeps no record of its own (a program of a user's runs it, or it never got a sample): only the commands the world took from it are recorded, nothing to replay",
            args.run_dir.display()
        );
    }
    // One robot in full; of many, the first few.
    const SHOWN: usize = 10;
    for d in found.differences.iter().take(SHOWN) {
        println!("robot {} differs first at tick {}:", d.robot, d.tick);
        println!("  recorded: {}", d.recorded);
        println!("  replayed: {}", d.replayed);
    }
    if found.differences.len() > SHOWN {
        let rest: Vec<String> = found.differences[SHOWN..].iter().map(|d| format!("{} (tick {})", d.robot, d.tick)).collect();
        println!("and robots {}", rest.join(", "));
    }
    match args.robot {
        Some(r) if found.differences.is_empty() => {
            println!("robot {r}: {} ticks replayed, every command and bid as recorded", found.robot_ticks)
        }
        Some(_) => {}
        None => {
            println!(
                "{} of {} robots differ ({} robot-ticks replayed){}",
                found.differences.len(),
                found.robots,
                found.robot_ticks,
                match found.unrecorded.len() {
                    0 => String::new(),
                    n => format!("; {n} robots keep no record of their own and were not replayed"),
                }
            );
        }
    }
    Ok(if found.differences.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(DIFFERS) })
}
