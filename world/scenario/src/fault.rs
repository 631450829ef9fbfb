//! Faults as data: a scenario's `[[fault]]` tables (or the command line's `--fault`), each a
//! kind, a simulation time and the robots it hits. The world resolves a fault's robots and
//! the tick it happens at; the harness, which owns the processes, carries it out (see
//! `world_process::driver`'s `Host` for the exchange), and the in-process run plays the same
//! schedule on its robot sides. What happened is reported in `summary.json`'s `faults`.
//!
//! ```toml
//! [[fault]]
//! kind = "kill"      # kill, stall, exit, restart; kill-world, sigint, sigterm (the run as a
//!                    # whole: no robots); or a message fault (see `protocol::fault`)
//! at = 20.0          # simulation time; the fault happens before the first tick at or after it
//! fraction = 0.2     # or robots = [3, 7], or cell = 5 (the robots in that cell at `at`)
//! # for = 5.0        # stall: seconds of wall time stopped; restart: seconds until the new process
//! ```
//!
//! On the command line the same fault is `--fault kill:at=20:fraction=0.2`, and
//! `--fault stall:at=30:robots=3,7:for=5`.

use protocol::fault::{MessageFault, MessageFaultKind, MessageFaults};
use protocol::{CellId, RobotId};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use world::rng::{Purpose, stream};

/// What a fault does: to its robots' processes, to the run as a whole, or to their messages
/// (a `protocol::fault::MessageFaultKind`, declared there once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// SIGKILL: the process is gone; its vehicle drifts with u = 0 from then on.
    Kill,
    /// SIGSTOP, then SIGCONT after `for` seconds of wall time: the robot misses the ticks in
    /// between (u = 0) and rejoins.
    Stall,
    /// The agent exits cleanly, without warning (SIGUSR1): gone like a killed one.
    Exit,
    /// SIGKILL, then after `for` seconds of wall time a new process for the same robot: it
    /// rejoins at the next tick from its sample, in STAY, and bids at the next auction.
    Restart,
    /// SIGKILL to the world process: the run breaks off (the harness reports it, ends every
    /// robot and exits 1; the results so far stay).
    KillWorld,
    /// SIGINT or SIGTERM to the harness itself: the run stops as on Ctrl-C (exit 130).
    Sigint,
    Sigterm,
    /// A message fault, from `at` until `until` (`protocol::fault` says what each does).
    Message(MessageFaultKind),
    /// A run across machines: extra host `host`'s daemon and its robots die at once (SIGKILL),
    /// as when a machine fails; the world counts its robots lost and the run goes on.
    HostKill,
    /// A run across machines: from `at` until `until` nothing of the run crosses between
    /// extra host `host` and the others (samples, commands, bids, sets); its robots miss
    /// those ticks (u = 0) and are back in step when it heals. Played on ticks.
    HostPartition,
    /// A run across machines: from `at` until `until` every message between the world's side
    /// and extra host `host` takes `ms` milliseconds of wall time more, each way.
    HostDelay,
}

/// Every kind, the process and run faults first, the host faults last.
const KINDS: [FaultKind; 17] = {
    let mut kinds = [FaultKind::Kill; 17];
    let process = [FaultKind::Stall, FaultKind::Exit, FaultKind::Restart, FaultKind::KillWorld, FaultKind::Sigint, FaultKind::Sigterm];
    let mut i = 0;
    while i < process.len() {
        kinds[i + 1] = process[i];
        i += 1;
    }
    let mut m = 0;
    while m < MessageFaultKind::ALL.len() {
        kinds[1 + process.len() + m] = FaultKind::Message(MessageFaultKind::ALL[m]);
        m += 1;
    }
    let hosts = [FaultKind::HostKill, FaultKind::HostPartition, FaultKind::HostDelay];
    let mut h = 0;
    while h < hosts.len() {
        kinds[1 + process.len() + MessageFaultKind::ALL.len() + h] = hosts[h];
        h += 1;
    }
    kinds
};

/// Every kind's name, as a scenario spells it (for serde's "expected one of" message).
const KIND_NAMES: [&str; 17] = {
    let mut names = [""; 17];
    let mut i = 0;
    while i < KINDS.len() {
        names[i] = KINDS[i].name();
        i += 1;
    }
    names
};

impl FaultKind {
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Stall => "stall",
            FaultKind::Exit => "exit",
            FaultKind::Restart => "restart",
            FaultKind::KillWorld => "kill-world",
            FaultKind::Sigint => "sigint",
            FaultKind::Sigterm => "sigterm",
            FaultKind::Message(m) => m.name(),
            FaultKind::HostKill => "host-kill",
            FaultKind::HostPartition => "host-partition",
            FaultKind::HostDelay => "host-delay",
        }
    }

    /// The kind a name stands for.
    pub fn from_name(name: &str) -> Option<FaultKind> {
        KINDS.into_iter().find(|k| k.name() == name)
    }

    /// The message fault it is, if it is one (carried out by the robots' transports, not by
    /// the harness).
    pub fn message(self) -> Option<MessageFaultKind> {
        match self {
            FaultKind::Message(m) => Some(m),
            _ => None,
        }
    }

    /// Whether it ends the robots' processes (for good, but for a restart).
    pub fn ends_robots(self) -> bool {
        matches!(self, FaultKind::Kill | FaultKind::Exit | FaultKind::Restart | FaultKind::HostKill)
    }

    /// Whether it hits a host of a run across machines (`host = K`), carried out by the
    /// world's transport rather than by the harness.
    pub fn hits_host(self) -> bool {
        matches!(self, FaultKind::HostKill | FaultKind::HostPartition | FaultKind::HostDelay)
    }

    /// Whether it lasts from `at` to `until` (simulation time; the end of the run by
    /// default): message faults, a host's partition and its delay.
    pub fn spans(self) -> bool {
        matches!(self, FaultKind::Message(_) | FaultKind::HostPartition | FaultKind::HostDelay)
    }

    /// Whether it hits the run as a whole rather than chosen robots.
    pub fn whole_run(self) -> bool {
        matches!(self, FaultKind::KillWorld | FaultKind::Sigint | FaultKind::Sigterm)
    }

    /// Whether it takes a duration (`for`).
    pub fn timed(self) -> bool {
        matches!(self, FaultKind::Stall | FaultKind::Restart)
    }
}

impl Serialize for FaultKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for FaultKind {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<FaultKind, D::Error> {
        let name = String::deserialize(deserializer)?;
        FaultKind::from_name(&name).ok_or_else(|| serde::de::Error::unknown_variant(&name, &KIND_NAMES))
    }
}

/// One scheduled fault, as written in a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    pub kind: FaultKind,
    /// Simulation time; the fault happens just before the first control tick at or after it.
    pub at: f64,
    /// Robot ids.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<u32>,
    /// A fraction of the robots, picked by the seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
    /// Every robot in this cell at the fault's tick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<u32>,
    /// Stall: how long the processes stay stopped, in seconds of wall time; restart: how
    /// long until the new process.
    #[serde(default, rename = "for", skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Message faults, host-partition and host-delay: when the fault ends (simulation time).
    /// Default: the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<f64>,
    /// drop-bids, drop-commands (and the other message faults): the chance a message is hit.
    /// Default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p: Option<f64>,
    /// delay-bids: by how many control ticks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks: Option<u64>,
    /// delay-commands, host-delay: by how many milliseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ms: Option<u64>,
    /// Host faults: which extra host of a run across machines (1 for the first `--host`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<u32>,
}

impl Fault {
    /// The control tick the fault happens before.
    pub fn tick(&self, control_dt: f64) -> u64 {
        tick_at(self.at, control_dt)
    }

    /// The control tick a fault that spans ticks (`FaultKind::spans`) ends before: the first
    /// at or after `until`, or the run's end (`t_end`).
    pub fn until_tick(&self, control_dt: f64, t_end: f64) -> u64 {
        tick_at(self.until.unwrap_or(t_end), control_dt)
    }

    /// The robots it hits, in id order: the listed ones, a seeded pick of `fraction` of all
    /// (at least one), or those whose vehicle `cell_of` puts in `cell`. `index` is the fault's
    /// place in the schedule, so two faults pick independently.
    pub fn targets(&self, index: usize, seed: u64, robots: u32, cell_of: impl Fn(RobotId) -> Option<CellId>) -> Vec<RobotId> {
        let mut picked: Vec<RobotId> = if !self.robots.is_empty() {
            self.robots.iter().map(|&r| RobotId(r)).collect()
        } else if let Some(f) = self.fraction {
            let mut all: Vec<RobotId> = (0..robots).map(RobotId).collect();
            all.shuffle(&mut stream(seed, RobotId(index as u32), Purpose::Fault));
            let n = ((f * f64::from(robots)).round() as usize).clamp(1, all.len());
            all.truncate(n);
            all
        } else if let Some(c) = self.cell {
            (0..robots).map(RobotId).filter(|&r| cell_of(r) == Some(CellId(c))).collect()
        } else {
            Vec::new()
        };
        picked.sort_unstable();
        picked.dedup();
        picked
    }

    /// Check the fault against the scenario; the message names the field and the fix.
    pub fn check(&self, robots: u32, cells: usize, t_end: f64) -> Result<(), (String, String, String)> {
        let bad = |field: &str, value: String, allowed: &str| Err((field.to_string(), value, allowed.to_string()));
        if !(self.at.is_finite() && self.at >= 0.0 && self.at < t_end) {
            return bad("at", self.at.to_string(), &format!("a simulation time in [0, t_end = {t_end})"));
        }
        self.check_message(t_end)?;
        let given = usize::from(!self.robots.is_empty()) + usize::from(self.fraction.is_some()) + usize::from(self.cell.is_some());
        if self.kind.hits_host() {
            self.check_host(t_end)?;
            return match (self.host, given, self.duration_s) {
                (Some(h), 0, None) if h >= 1 => Ok(()),
                (Some(h), 0, None) => bad("host", h.to_string(), "extra hosts are numbered from 1, in the order of --host"),
                (None, _, _) => {
                    bad("host", "missing".into(), &format!("a {} needs host = K: the K-th --host of the run", self.kind.name()))
                }
                (_, 0, Some(d)) => bad("for", d.to_string(), &format!("a {} has no duration; remove `for`", self.kind.name())),
                (_, given, _) => bad(
                    "robots/fraction/cell",
                    format!("{given} given"),
                    &format!("a {} hits every robot of its host: give only host = K", self.kind.name()),
                ),
            };
        }
        if let Some(h) = self.host {
            return bad("host", h.to_string(), &format!("only host faults take `host`; a {} does not", self.kind.name()));
        }
        if self.kind.whole_run() {
            return if given == 0 && self.duration_s.is_none() {
                Ok(())
            } else {
                bad("robots/fraction/cell", format!("{given} given"), &format!("a {} hits the whole run: give only at", self.kind.name()))
            };
        }
        if self.kind == FaultKind::Message(MessageFaultKind::Partition) && (self.cell.is_none() || given != 1) {
            return bad("cell", format!("{:?}", self.cell), "a partition cuts off one cell: give cell = id, and no robots or fraction");
        }
        if given != 1 {
            return bad("robots/fraction/cell", format!("{given} given"), "give exactly one of robots = [ids], fraction = 0..1, cell = id");
        }
        if let Some(&r) = self.robots.iter().find(|&&r| r >= robots) {
            return bad("robots", r.to_string(), &format!("robot ids run from 0 to {}", robots.saturating_sub(1)));
        }
        if let Some(f) = self.fraction
            && !(f > 0.0 && f <= 1.0)
        {
            return bad("fraction", f.to_string(), "a fraction in (0, 1]");
        }
        if let Some(c) = self.cell
            && c as usize >= cells
        {
            return bad("cell", c.to_string(), &format!("cell ids run from 0 to {}", cells.saturating_sub(1)));
        }
        match (self.kind.timed(), self.duration_s) {
            (true, Some(d)) if d.is_finite() && d > 0.0 && d <= 3600.0 => Ok(()),
            (true, Some(d)) => bad("for", d.to_string(), "seconds of wall time, in (0, 3600]"),
            (true, None) => bad("for", "missing".into(), &format!("a {} needs its duration: for = seconds of wall time", self.kind.name())),
            (false, Some(d)) => bad("for", d.to_string(), "only a stall or a restart has a duration; remove `for`"),
            (false, None) => Ok(()),
        }
    }
}

impl Fault {
    /// The fields of a host fault: `until` for a partition and a delay, `ms` for a delay.
    fn check_host(&self, t_end: f64) -> Result<(), (String, String, String)> {
        let bad = |field: &str, value: String, allowed: &str| Err((field.to_string(), value, allowed.to_string()));
        self.check_until(t_end)?;
        for (field, given) in [("p", self.p.is_some()), ("ticks", self.ticks.is_some())] {
            if given {
                return bad(field, "given".into(), &format!("a {} does not take `{field}`", self.kind.name()));
            }
        }
        match (self.kind, self.ms) {
            (FaultKind::HostDelay, Some(1..=60_000)) => Ok(()),
            (FaultKind::HostDelay, m) => bad("ms", format!("{m:?}"), "host-delay needs ms = 1..60000: milliseconds added each way"),
            (_, Some(_)) => bad("ms", "given".into(), &format!("only host-delay takes `ms`; a {} does not", self.kind.name())),
            (_, None) => Ok(()),
        }
    }

    /// `until`, where the kind spans ticks; refused where it does not.
    fn check_until(&self, t_end: f64) -> Result<(), (String, String, String)> {
        let bad = |field: &str, value: String, allowed: &str| Err((field.to_string(), value, allowed.to_string()));
        match self.until {
            Some(_) if !self.kind.spans() => {
                bad("until", "given".into(), &format!("a {} happens at once; remove `until`", self.kind.name()))
            }
            Some(u) if !(u.is_finite() && u > self.at && u <= t_end) => {
                bad("until", u.to_string(), &format!("a simulation time after at = {} and at most t_end = {t_end}", self.at))
            }
            _ => Ok(()),
        }
    }

    /// The fields only message faults have, checked.
    fn check_message(&self, t_end: f64) -> Result<(), (String, String, String)> {
        let bad = |field: &str, value: String, allowed: &str| Err((field.to_string(), value, allowed.to_string()));
        if self.kind.hits_host() {
            return Ok(());
        }
        let Some(kind) = self.kind.message() else {
            for (field, given) in
                [("until", self.until.is_some()), ("p", self.p.is_some()), ("ticks", self.ticks.is_some()), ("ms", self.ms.is_some())]
            {
                if given {
                    return bad(field, "given".into(), &format!("only message faults take `{field}`; a {} does not", self.kind.name()));
                }
            }
            return Ok(());
        };
        self.check_until(t_end)?;
        if let Some(p) = self.p
            && !(p > 0.0 && p <= 1.0)
        {
            return bad("p", p.to_string(), "a chance in (0, 1]");
        }
        match (kind, self.ticks, self.ms) {
            (MessageFaultKind::DelayBids, Some(1..=1000), None) => Ok(()),
            (MessageFaultKind::DelayBids, t, _) => bad("ticks", format!("{t:?}"), "delay-bids needs ticks = 1..1000 (and no ms)"),
            (MessageFaultKind::DelayCommands, None, Some(1..=60_000)) => Ok(()),
            (MessageFaultKind::DelayCommands, _, m) => bad("ms", format!("{m:?}"), "delay-commands needs ms = 1..60000 (and no ticks)"),
            (_, None, None) => Ok(()),
            (_, _, _) => bad("ticks/ms", "given".into(), &format!("a {} takes neither ticks nor ms", self.kind.name())),
        }
    }
}

/// The first control tick at or after simulation time `t` (a time that is a whole number of
/// periods up to rounding is that tick).
fn tick_at(t: f64, control_dt: f64) -> u64 {
    let ticks = t / control_dt;
    if (ticks - ticks.round()).abs() < 1e-9 { ticks.round() as u64 } else { ticks.ceil() as u64 }
}

/// The message faults of a scenario, resolved for the robots' transports.
pub fn message_faults(faults: &[Fault], seed: u64, robots: u32, control_dt: f64, t_end: f64) -> MessageFaults {
    let faults = faults
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let kind = f.kind.message()?;
            let until = tick_at(f.until.unwrap_or(t_end), control_dt);
            let robots = if f.cell.is_some() { Vec::new() } else { f.targets(i, seed, robots, |_| None).iter().map(|r| r.0).collect() };
            Some(MessageFault {
                kind,
                index: i as u32,
                from: f.tick(control_dt),
                until,
                robots,
                cell: f.cell,
                p: f.p.unwrap_or(1.0),
                delay: f.ticks.or(f.ms).unwrap_or(0),
            })
        })
        .collect();
    MessageFaults { seed, faults }
}

/// Read `--fault KIND:at=T[:key=value...]` into the TOML table of a `[[fault]]`; the values
/// are then checked like a scenario file's. `robots=3,7` is a list.
pub fn parse_cli(text: &str) -> Result<toml::Table, String> {
    let usage = || {
        format!(
            "--fault `{text}`: expected KIND:at=TIME[:key=value...], for example --fault kill:at=20:fraction=0.2 or \
             --fault stall:at=30:robots=3,7:for=5 (kinds: kill, stall, exit, restart, kill-world, sigint, sigterm, drop-bids, delay-bids, duplicate-bids, reorder-bids, drop-commands, \
             delay-commands, partition, host-kill, host-partition, host-delay; keys: at, robots, fraction, cell, for, until, p, ticks, ms, host)"
        )
    };
    let mut parts = text.split(':');
    let kind = parts.next().filter(|k| !k.is_empty()).ok_or_else(usage)?;
    let mut table = toml::Table::new();
    table.insert("kind".into(), toml::Value::String(kind.to_string()));
    for part in parts {
        let (key, value) = part.split_once('=').filter(|(k, v)| !k.is_empty() && !v.is_empty()).ok_or_else(usage)?;
        let number = |v: &str| -> Result<toml::Value, String> {
            if let Ok(i) = v.parse::<i64>() {
                Ok(toml::Value::Integer(i))
            } else if let Ok(f) = v.parse::<f64>() {
                Ok(toml::Value::Float(f))
            } else {
                Err(format!("--fault `{text}`: `{key}` = `{v}` is not a number"))
            }
        };
        let value =
            if key == "robots" { toml::Value::Array(value.split(',').map(number).collect::<Result<_, _>>()?) } else { number(value)? };
        if table.insert(key.to_string(), value).is_some() {
            return Err(format!("--fault `{text}`: `{key}` is given twice"));
        }
    }
    if !table.contains_key("at") {
        return Err(usage());
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(text: &str) -> Fault {
        toml::Value::Table(parse_cli(text).expect("parses")).try_into().expect("a fault")
    }

    #[test]
    fn the_command_line_form_reads_like_a_scenario_table() {
        let f = fault("stall:at=30:robots=3,7:for=5");
        assert_eq!((f.kind, f.at, f.robots.clone(), f.duration_s), (FaultKind::Stall, 30.0, vec![3, 7], Some(5.0)));
        assert_eq!(f.check(10, 16, 100.0), Ok(()));
        let f = fault("kill:at=20.5:fraction=0.2");
        assert_eq!((f.kind, f.fraction), (FaultKind::Kill, Some(0.2)));
        for bad in ["", "kill", "kill:at", "kill:at=", "kill:at=1:at=2", "kill:at=x", ":at=1", "kill:robots=1"] {
            assert!(parse_cli(bad).is_err(), "`{bad}` was accepted");
        }
    }

    #[test]
    fn checks_name_the_field_at_fault() {
        let field = |text: &str| fault(text).check(10, 16, 100.0).expect_err("refused").0;
        assert_eq!(field("kill:at=100:robots=1"), "at");
        assert_eq!(field("kill:at=-1:robots=1"), "at");
        assert_eq!(field("kill:at=1"), "robots/fraction/cell");
        assert_eq!(field("kill:at=1:robots=1:cell=2"), "robots/fraction/cell");
        assert_eq!(field("kill:at=1:robots=10"), "robots");
        assert_eq!(field("kill:at=1:fraction=0"), "fraction");
        assert_eq!(field("kill:at=1:fraction=1.5"), "fraction");
        assert_eq!(field("kill:at=1:cell=16"), "cell");
        assert_eq!(field("stall:at=1:robots=1"), "for");
        assert_eq!(field("stall:at=1:robots=1:for=0"), "for");
        assert_eq!(field("kill:at=1:robots=1:for=2"), "for");
        assert_eq!(field("host-kill:at=1"), "host");
        assert_eq!(field("host-kill:at=1:host=0"), "host");
        assert_eq!(field("host-kill:at=1:host=1:robots=2"), "robots/fraction/cell");
        assert_eq!(field("host-kill:at=1:host=1:for=2"), "for");
        assert_eq!(field("kill:at=1:robots=1:host=1"), "host");
        assert_eq!(fault("host-kill:at=1:host=2").check(10, 16, 100.0), Ok(()));
        assert!(fault("host-kill:at=1:host=2").kind.hits_host() && FaultKind::HostKill.ends_robots());
        assert_eq!(field("host-kill:at=1:host=1:until=5"), "until");
        assert_eq!(field("host-partition:at=5:until=5:host=1"), "until");
        assert_eq!(field("host-partition:at=5:until=200:host=1"), "until");
        assert_eq!(field("host-partition:at=5:host=1:ms=20"), "ms");
        assert_eq!(field("host-partition:at=5:host=1:p=0.5"), "p");
        assert_eq!(field("host-delay:at=5:host=1"), "ms");
        assert_eq!(field("host-delay:at=5:host=1:ms=0"), "ms");
        assert_eq!(field("host-delay:at=5:until=9:ms=20"), "host");
        assert_eq!(fault("host-partition:at=5:until=9:host=1").check(10, 16, 100.0), Ok(()));
        assert_eq!(fault("host-delay:at=5:host=1:ms=20").check(10, 16, 100.0), Ok(()));
        let cut = fault("host-partition:at=5:until=9:host=1");
        assert_eq!((cut.tick(0.1), cut.until_tick(0.1, 100.0)), (50, 90));
        assert_eq!(fault("host-delay:at=5:host=1:ms=20").until_tick(0.1, 100.0), 1000);
        assert!(!FaultKind::HostPartition.ends_robots() && FaultKind::HostDelay.hits_host());
    }

    #[test]
    fn message_faults_check_their_own_fields_and_resolve_to_tick_windows() {
        let field = |text: &str| fault(text).check(10, 16, 100.0).err().map(|e| e.0);
        assert_eq!(field("drop-bids:at=1:fraction=1:p=0.3"), None);
        assert_eq!(field("drop-bids:at=1:fraction=1:p=0"), Some("p".into()));
        assert_eq!(field("drop-bids:at=10:until=5:fraction=1"), Some("until".into()));
        assert_eq!(field("drop-bids:at=10:until=101:fraction=1"), Some("until".into()));
        assert_eq!(field("delay-bids:at=1:fraction=1"), Some("ticks".into()));
        assert_eq!(field("delay-bids:at=1:fraction=1:ticks=2"), None);
        assert_eq!(field("delay-commands:at=1:robots=1:ticks=2"), Some("ms".into()));
        assert_eq!(field("delay-commands:at=1:robots=1:ms=30"), None);
        assert_eq!(field("drop-bids:at=1:fraction=1:ms=3"), Some("ticks/ms".into()));
        assert_eq!(field("partition:at=1:robots=1"), Some("cell".into()));
        assert_eq!(field("partition:at=1:cell=3"), None);
        assert_eq!(field("kill:at=1:robots=1:p=0.5"), Some("p".into()));
        let f: Vec<Fault> =
            ["drop-bids:at=2:until=5:robots=3,1:p=0.5", "partition:at=1:cell=3", "kill:at=1:robots=1"].iter().map(|t| fault(t)).collect();
        let m = message_faults(&f, 9, 10, 0.1, 100.0);
        assert_eq!(m.seed, 9);
        assert_eq!(m.faults.len(), 2, "the kill is no message fault");
        assert_eq!((m.faults[0].from, m.faults[0].until, m.faults[0].robots.clone(), m.faults[0].p), (20, 50, vec![1, 3], 0.5));
        assert_eq!((m.faults[1].index, m.faults[1].cell, m.faults[1].until), (1, Some(3), 1000));
    }

    #[test]
    fn targets_are_the_listed_robots_a_seeded_fraction_or_a_cell() {
        let f = fault("kill:at=1:robots=7,3,7");
        assert_eq!(f.targets(0, 1, 10, |_| None), vec![RobotId(3), RobotId(7)]);
        let f = fault("kill:at=1:fraction=0.2");
        let a = f.targets(0, 1, 500, |_| None);
        assert_eq!(a.len(), 100);
        assert_eq!(a, f.targets(0, 1, 500, |_| None), "the same seed picks the same robots");
        assert_ne!(a, f.targets(0, 2, 500, |_| None), "another seed picks others");
        assert_ne!(a, f.targets(1, 1, 500, |_| None), "another fault picks others");
        assert_eq!(fault("kill:at=1:fraction=0.0001").targets(0, 1, 10, |_| None).len(), 1);
        let f = fault("kill:at=1:cell=2");
        assert_eq!(f.targets(0, 1, 6, |r| Some(CellId(r.0 % 3))), vec![RobotId(2), RobotId(5)]);
    }

    #[test]
    fn a_fault_happens_before_the_first_tick_at_or_after_its_time() {
        assert_eq!(fault("kill:at=2:robots=1").tick(0.1), 20);
        assert_eq!(fault("kill:at=0.3:robots=1").tick(0.1), 3);
        assert_eq!(fault("kill:at=2.05:robots=1").tick(0.1), 21);
        assert_eq!(fault("kill:at=0:robots=1").tick(0.1), 0);
    }
}
