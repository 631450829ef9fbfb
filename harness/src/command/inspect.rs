//! `harness inspect [RUN_DIR | NAMESPACE]`: what iceoryx2 itself sees of a live run, with the
//! run's own configuration (`cellbus::ipc::inspect`): every service (its messaging pattern,
//! its nodes, alive of all) and every node (name, pid, executable, alive or dead). A run's
//! directory is found by the `run_dir` file its namespace holds. Without an argument, the
//! runs' namespaces in `--shm` and whether each is live.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use cellbus::ipc::RunNamespace;
use cellbus::ipc::inspect::{NodeLife, inspect};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A running multi-process run's directory or its namespace id; none: list the
    /// namespaces.
    pub run: Option<String>,
    /// The shared-memory directory runs use.
    #[arg(long, value_name = "DIR", default_value = "/dev/shm")]
    pub shm: PathBuf,
    /// Print the services and nodes as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The namespace id of `run`: that of the live run whose directory it is, or `run` itself.
fn namespace_of(run: &str, shm: &Path) -> anyhow::Result<String> {
    let dir = Path::new(run);
    if !dir.is_dir() {
        return Ok(run.to_string());
    }
    let want = std::path::absolute(dir).with_context(|| format!("cannot read `{run}`"))?;
    // Each live run's namespace names its run directory.
    for entry in std::fs::read_dir(shm).with_context(|| format!("cannot read `{}`", shm.display()))?.flatten() {
        let Ok(named) = std::fs::read(entry.path().join("run_dir")) else { continue };
        if Path::new(&*String::from_utf8_lossy(&named)) == want {
            return Ok(entry.file_name().to_string_lossy().into_owned());
        }
    }
    bail!(
        "no live run in {} writes into `{run}`: the run is over (its namespace goes with it), or see `harness inspect` for the live ones",
        shm.display()
    )
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let Some(run) = &args.run else {
        let found = crate::clean::clean(&args.shm, true).with_context(|| format!("cannot read `{}`", args.shm.display()))?;
        if found.is_empty() {
            println!("no run's namespace in {}", args.shm.display());
        }
        for f in &found {
            match &f.live {
                Some(why) => println!("{}: live ({why}); `harness inspect {}` lists its services and nodes", f.id, f.id),
                None => println!("{}: dead, {} files left (`harness clean` removes them)", f.id, f.files),
            }
        }
        return Ok(ExitCode::SUCCESS);
    };
    let id = namespace_of(run, &args.shm)?;
    let ns = RunNamespace { id: id.clone(), shm: args.shm.clone(), robots: 0, cells: 0 };
    if !ns.root().is_dir() {
        bail!(
            "no namespace `{id}` in {}: the run is over (its namespace goes with it), or see `harness inspect` for the live ones",
            args.shm.display()
        );
    }
    let inventory = inspect(&ns).with_context(|| format!("cannot inspect namespace `{id}`"))?;
    let mut text = String::new();
    if args.json {
        text = serde_json::to_string_pretty(&inventory)? + "\n";
    } else {
        use std::fmt::Write as _;
        let alive = inventory.nodes.iter().filter(|n| n.life == NodeLife::Alive).count();
        let _ = writeln!(text, "namespace {id}: {} services, {} nodes ({alive} alive)", inventory.services.len(), inventory.nodes.len());
        let _ = writeln!(text, "nodes:");
        for n in &inventory.nodes {
            let pid = n.pid.map_or("-".to_string(), |p| p.to_string());
            let _ = writeln!(text, "  {:<28} pid {:>8}  {:<12} {}", n.name, pid, format!("{:?}", n.life).to_lowercase(), n.executable);
        }
        let _ = writeln!(text, "services:");
        for s in &inventory.services {
            let _ = writeln!(text, "  {:<40} {:<18} nodes {}/{} alive", s.name, s.pattern, s.alive, s.nodes);
        }
    }
    // A reader that stops early (`| head`) is no error.
    let _ = std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes());
    Ok(ExitCode::SUCCESS)
}
