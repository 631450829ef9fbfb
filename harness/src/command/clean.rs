//! `harness clean`: remove what dead runs left in /dev/shm (`crate::clean`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Say what would be removed and remove nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// The shared-memory directory runs use.
    #[arg(long, value_name = "DIR", default_value = "/dev/shm")]
    pub shm: PathBuf,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let found = crate::clean::clean(&args.shm, args.dry_run).with_context(|| format!("cannot clean `{}`", args.shm.display()))?;
    let verb = if args.dry_run { "would remove" } else { "removed" };
    let (mut removed, mut files) = (0, 0);
    for f in &found {
        match &f.live {
            Some(why) => println!("kept {}: {why}", f.id),
            None => {
                println!("{verb} {} ({} files)", f.id, f.files);
                removed += 1;
                files += f.files;
            }
        }
    }
    println!("{verb} {removed} dead runs' namespaces ({files} files); kept {} live ones", found.len() - removed);
    Ok(ExitCode::SUCCESS)
}
