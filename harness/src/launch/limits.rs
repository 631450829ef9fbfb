//! What the machine must allow before a multi-process run starts: open files and memory maps
//! for the world process of a run of N robots (`cellbus::ipc::Limits` says how many).
//!
//! It only checks and, where the hard limit allows, raises the soft open-files limit; it starts
//! nothing, and it knows nothing of namespaces or processes.

use anyhow::{Context, bail};
use cellbus::ipc::Limits;

/// Check that this machine lets a run of `robots` robots open what it needs; raise the soft
/// open-files limit to the hard one when that is enough.
pub fn check_limits(robots: u32) -> anyhow::Result<()> {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    let need = Limits::for_robots(robots);
    let fds = need.world_fds.max(need.auctioneer_fds);
    let lim = getrlimit(Resource::Nofile);
    let soft = lim.current.unwrap_or(u64::MAX);
    let hard = lim.maximum.unwrap_or(u64::MAX);
    if soft < fds {
        if hard < fds {
            bail!(
                "{robots} robots need about {fds} open files in the world process, but this machine allows {hard} \
                 (`ulimit -Hn`); raise the hard limit (limits.conf, or `ulimit -n {fds}` as root) or run fewer robots"
            );
        }
        setrlimit(Resource::Nofile, Rlimit { current: Some(fds.max(soft)), maximum: lim.maximum })
            .with_context(|| format!("cannot raise the open-files limit from {soft} to {fds} (`ulimit -n {fds}` does it)"))?;
    }
    if let Ok(text) = std::fs::read_to_string("/proc/sys/vm/max_map_count")
        && let Ok(maps) = text.trim().parse::<u64>()
        && maps < need.world_maps
    {
        bail!(
            "{robots} robots need about {} memory maps in the world process, but vm.max_map_count is {maps}; \
             raise it with `sysctl -w vm.max_map_count={}` or run fewer robots",
            need.world_maps,
            need.world_maps
        );
    }
    Ok(())
}
