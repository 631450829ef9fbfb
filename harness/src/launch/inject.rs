//! The faults of the schedule that the harness carries out itself: those done to processes
//! (kill, exit, restart, stall, kill-world) and the signals to the harness (sigint,
//! sigterm). The world announces each one (`Report::Fault`) before its tick and waits for the
//! answer; carrying it out is signalling the robots' pids and, for a restart, leaving the
//! `Swarm` a time to start the robot again.
//!
//! It does not decide when a fault is due or whom it hits (the world does, from
//! `scenario::fault`), does not answer the world (the follower does), and never touches
//! message faults, which the robots' transports carry out themselves.

use std::time::{Duration, Instant};

use anyhow::bail;
use rustix::process::Signal;

use super::procs::Swarm;
use crate::spawn;

/// A fault for the robots of an extra host, for its daemon to carry out (read only by the
/// orders of a build with `multi-host`).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(feature = "multi-host"), allow(dead_code))]
pub(super) struct RemoteFault<'a> {
    pub index: usize,
    pub kind: &'a str,
    pub tick: u64,
    pub seconds: f64,
    pub robots: &'a [u32],
}

/// Orders a fault to the daemon of host `host` (1..) and gives the robots it hit.
pub(super) type RemoteFaults = Box<dyn FnMut(usize, &RemoteFault<'_>) -> anyhow::Result<Vec<u32>>>;

/// Carry out fault `index` the world announced (`Report::Fault`: its kind, its duration in
/// seconds, its robots). Returns the robots hit: those whose process was running (a robot
/// killed earlier, or between a restart's kill and its new process, is skipped). Robots of
/// an extra host of a run across machines are that host's daemon's to hit
/// (`Swarm::remote_faults`).
pub(super) fn inject(swarm: &mut Swarm, index: usize, kind: &str, tick: u64, seconds: f64, robots: &[u32]) -> anyhow::Result<Vec<usize>> {
    let mut hit = Vec::new();
    let mut here = Vec::new();
    let mut there: std::collections::BTreeMap<usize, Vec<u32>> = std::collections::BTreeMap::new();
    for &r in robots {
        match swarm.host_of(r) {
            0 => here.push(r),
            host => there.entry(host).or_default().push(r),
        }
    }
    for (host, theirs) in there {
        let Some(order) = swarm.remote_faults.as_mut() else {
            bail!("robots {theirs:?} run on host {host}, whose daemon this run cannot reach");
        };
        hit.extend(order(host, &RemoteFault { index, kind, tick, seconds, robots: &theirs })?.into_iter().map(|r| r as usize));
    }
    let robots = here;
    let mut pids = Vec::new();
    for &r in &robots {
        if let Some(a) = swarm.agent_mut(r)
            && !a.poll()
        {
            a.faulted = true;
            pids.push(a.pid());
            hit.push(r as usize);
        }
    }
    hit.sort_unstable();
    tracing::info!(fault = index, kind, tick, robots = robots.len(), "injecting a fault");
    match kind {
        "kill" => pids.iter().for_each(|&pid| spawn::signal(pid, Signal::KILL)),
        "exit" => pids.iter().for_each(|&pid| spawn::signal(pid, Signal::USR1)),
        "restart" => {
            pids.iter().for_each(|&pid| spawn::signal(pid, Signal::KILL));
            let due = Instant::now() + Duration::from_secs_f64(seconds.clamp(0.0, 3600.0));
            swarm.restarts.extend(robots.iter().map(|&r| (due, r as usize)));
        }
        "stall" => {
            pids.iter().for_each(|&pid| spawn::signal(pid, Signal::STOP));
            // Resumed on a timer of its own; a process that ends meanwhile is simply gone
            // (and every process is ended by pid at the end of the run in any case).
            let pids = pids.clone();
            let wall = Duration::from_secs_f64(seconds.clamp(0.0, 3600.0));
            std::thread::spawn(move || {
                std::thread::sleep(wall);
                pids.iter().for_each(|&pid| spawn::signal(pid, Signal::CONT));
            });
        }
        "kill-world" => {
            if let Some(w) = swarm.world.as_ref() {
                spawn::signal(w.pid(), Signal::KILL);
            }
        }
        // The harness's own handler takes it, as it would a Ctrl-C.
        "sigint" => spawn::signal(std::process::id(), Signal::INT),
        "sigterm" => spawn::signal(std::process::id(), Signal::TERM),
        other => bail!("unknown fault kind `{other}`"),
    }
    Ok(hit)
}
