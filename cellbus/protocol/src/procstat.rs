//! What a process costs the machine, read from `/proc/self`: CPU time (user and system), peak
//! and current resident memory, open file descriptors and memory maps. The world and every
//! profiled robot take one reading when their first tick starts and one at the end, so a
//! run's CPU per tick leaves out start-up.

#![allow(unsafe_code)]

use serde::{Deserialize, Serialize};

/// One reading of this process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcStats {
    /// CPU time in user mode, in seconds (`getrusage`, microseconds).
    pub user_s: f64,
    /// CPU time in the kernel on this process's behalf, in seconds.
    pub system_s: f64,
    /// User plus system, precise (`CLOCK_PROCESS_CPUTIME_ID`), in seconds.
    pub cpu_s: f64,
    /// Peak resident set size (`VmHWM`), in KiB.
    pub peak_rss_kib: u64,
    /// Resident set size now (`VmRSS`), in KiB.
    pub rss_kib: u64,
    /// Open file descriptors now.
    pub fds: u64,
    /// Memory mappings now (lines of `/proc/self/maps`).
    pub maps: u64,
}

impl ProcStats {
    /// Read this process's figures. Fields `/proc` does not give (another OS) stay zero.
    pub fn own() -> ProcStats {
        let mut s = ProcStats::default();
        // SAFETY: `getrusage` fills the zeroed struct we own and pass by pointer; RUSAGE_SELF
        // is always valid.
        let usage = unsafe {
            let mut u: libc::rusage = std::mem::zeroed();
            (libc::getrusage(libc::RUSAGE_SELF, &mut u) == 0).then_some(u)
        };
        if let Some(u) = usage {
            let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            s.user_s = secs(u.ru_utime);
            s.system_s = secs(u.ru_stime);
        }
        let cpu = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
        s.cpu_s = cpu.tv_sec as f64 + cpu.tv_nsec as f64 * 1e-9;
        if let Ok(status) = std::fs::read_to_string("/proc/self/status") {
            s.peak_rss_kib = status_kib(&status, "VmHWM:").unwrap_or(0);
            s.rss_kib = status_kib(&status, "VmRSS:").unwrap_or(0);
        }
        // The directory handle itself is one of the entries read.
        s.fds = std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count().saturating_sub(1) as u64);
        s.maps = std::fs::read_to_string("/proc/self/maps").map_or(0, |m| m.lines().count() as u64);
        s
    }

    /// This reading with its CPU counted from `start` (an earlier reading of the same
    /// process); memory, fds and maps stay this reading's.
    pub fn since(&self, start: &ProcStats) -> ProcStats {
        ProcStats {
            user_s: (self.user_s - start.user_s).max(0.0),
            system_s: (self.system_s - start.system_s).max(0.0),
            cpu_s: (self.cpu_s - start.cpu_s).max(0.0),
            ..*self
        }
    }
}

/// The KiB value of a `/proc/<pid>/status` line such as `VmHWM:   5820 kB`.
fn status_kib(status: &str, key: &str) -> Option<u64> {
    status.lines().find_map(|l| l.strip_prefix(key)).and_then(|v| v.split_whitespace().next()).and_then(|v| v.parse().ok())
}

/// The run's processes, as the harness sums them up in `latency.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Resources {
    /// The world process over the run (CPU from its first tick).
    pub world: ProcStats,
    /// How many robots reported.
    pub agents: u32,
    /// Every reporting robot's CPU added up, from its first sample, in seconds.
    pub agents_cpu_s: f64,
    pub agents_user_s: f64,
    pub agents_system_s: f64,
    /// The robots' peak RSS: median and largest, in KiB.
    pub agent_peak_rss_kib_p50: u64,
    pub agent_peak_rss_kib_max: u64,
    /// Open fds and memory maps per robot at its end: median and largest.
    pub agent_fds_p50: u64,
    pub agent_fds_max: u64,
    pub agent_maps_p50: u64,
    pub agent_maps_max: u64,
    /// (World + every robot) CPU over the ticks, per tick, in milliseconds.
    pub cpu_per_tick_ms: f64,
}

impl Resources {
    /// Sum up the world's reading and the robots' over `ticks` ticks.
    pub fn of(world: ProcStats, agents: &[ProcStats], ticks: u64) -> Resources {
        let median_max = |mut v: Vec<u64>| {
            v.sort_unstable();
            (v.get(v.len() / 2).copied().unwrap_or(0), v.last().copied().unwrap_or(0))
        };
        let (rss_p50, rss_max) = median_max(agents.iter().map(|a| a.peak_rss_kib).collect());
        let (fds_p50, fds_max) = median_max(agents.iter().map(|a| a.fds).collect());
        let (maps_p50, maps_max) = median_max(agents.iter().map(|a| a.maps).collect());
        let agents_cpu_s: f64 = agents.iter().map(|a| a.cpu_s).sum();
        Resources {
            world,
            agents: agents.len() as u32,
            agents_cpu_s,
            agents_user_s: agents.iter().map(|a| a.user_s).sum(),
            agents_system_s: agents.iter().map(|a| a.system_s).sum(),
            agent_peak_rss_kib_p50: rss_p50,
            agent_peak_rss_kib_max: rss_max,
            agent_fds_p50: fds_p50,
            agent_fds_max: fds_max,
            agent_maps_p50: maps_p50,
            agent_maps_max: maps_max,
            cpu_per_tick_ms: if ticks == 0 { 0.0 } else { (world.cpu_s + agents_cpu_s) * 1000.0 / ticks as f64 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_reads_as_running_with_memory_files_and_maps() {
        let before = ProcStats::own();
        let mut x = 0u64;
        for i in 0..2_000_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let after = ProcStats::own();
        assert!(after.cpu_s > before.cpu_s, "{before:?} {after:?}");
        assert!(after.peak_rss_kib >= after.rss_kib && after.rss_kib > 0, "{after:?}");
        assert!(after.fds >= 3 && after.maps > 5, "{after:?}");
        let run = after.since(&before);
        assert!(run.cpu_s > 0.0 && run.cpu_s < after.cpu_s);
        assert_eq!(run.peak_rss_kib, after.peak_rss_kib);
    }

    #[test]
    fn resources_add_cpu_and_take_medians() {
        let p = |cpu_s: f64, rss: u64, fds: u64| ProcStats { cpu_s, peak_rss_kib: rss, fds, maps: fds * 2, ..ProcStats::default() };
        let r = Resources::of(p(1.0, 9000, 50), &[p(0.5, 5000, 20), p(0.25, 6000, 30), p(0.25, 5500, 90)], 100);
        assert_eq!(r.agents, 3);
        assert!((r.agents_cpu_s - 1.0).abs() < 1e-12);
        assert!((r.cpu_per_tick_ms - 20.0).abs() < 1e-9, "(1 + 1) s over 100 ticks");
        assert_eq!((r.agent_peak_rss_kib_p50, r.agent_peak_rss_kib_max), (5500, 6000));
        assert_eq!((r.agent_fds_p50, r.agent_fds_max), (30, 90));
        assert_eq!((r.agent_maps_p50, r.agent_maps_max), (60, 180));
        assert_eq!(Resources::of(p(0.0, 0, 0), &[], 0).cpu_per_tick_ms, 0.0);
    }
}
