//! Which robots run where: the rule the README states and `processes.json` records.
//!
//! With N robots and extra hosts given in order with COUNT robots each (`--host
//! ENDPOINT=COUNT`), robots `0 .. N - (sum of COUNT)` run on this machine, beside the world,
//! and each extra host in the order given takes the next COUNT ids. So the split depends on
//! the command line alone, never on timing, and a scenario stays the same for any split.

use std::ops::Range;
use std::str::FromStr;

use protocol::RobotId;

use crate::endpoint::{Endpoint, EndpointError};

/// One `--host ENDPOINT=COUNT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostShare {
    pub endpoint: Endpoint,
    pub count: u32,
}

/// Why a placement cannot be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    /// `--host` without `=COUNT`.
    #[error("`--host {given}`: expected ENDPOINT=COUNT, as in `--host tcp/192.168.1.20:7447=250`")]
    NoCount { given: String },
    /// The endpoint part is not an endpoint.
    #[error("`--host {given}`: {source}")]
    Endpoint {
        given: String,
        #[source]
        source: EndpointError,
    },
    /// The count is not a whole number of at least 1.
    #[error("`--host {given}`: the robot count `{count}` must be a whole number of at least 1")]
    Count { given: String, count: String },
    /// The same endpoint twice.
    #[error("`--host {endpoint}` is given twice: give each host once, with all its robots")]
    Twice { endpoint: String },
    /// More robots placed on other hosts than the run has.
    #[error("the hosts take {placed} robots, but the run has only {robots}: lower the counts or raise `robots`")]
    TooMany { placed: u64, robots: u32 },
}

impl FromStr for HostShare {
    type Err = PlacementError;

    fn from_str(given: &str) -> Result<HostShare, PlacementError> {
        let (endpoint, count) = given.rsplit_once('=').ok_or_else(|| PlacementError::NoCount { given: given.to_string() })?;
        let endpoint = endpoint.parse().map_err(|source| PlacementError::Endpoint { given: given.to_string(), source })?;
        let count = match count.parse::<u32>() {
            Ok(c) if c >= 1 => c,
            _ => return Err(PlacementError::Count { given: given.to_string(), count: count.to_string() }),
        };
        Ok(HostShare { endpoint, count })
    }
}

/// Where each robot of a run runs: host 0 is this machine, host k (1..) the k-th extra host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Placement {
    /// The first robot id of each host, and one past the last robot: host k runs
    /// `starts[k] .. starts[k + 1]`.
    starts: Vec<u32>,
    hosts: Vec<HostShare>,
}

impl Placement {
    /// The placement of `robots` robots with the extra hosts `hosts`, in the order given.
    pub fn of(robots: u32, hosts: &[HostShare]) -> Result<Placement, PlacementError> {
        for (i, h) in hosts.iter().enumerate() {
            if hosts[..i].iter().any(|o| o.endpoint == h.endpoint) {
                return Err(PlacementError::Twice { endpoint: h.endpoint.to_string() });
            }
        }
        let placed: u64 = hosts.iter().map(|h| u64::from(h.count)).sum();
        if placed > u64::from(robots) {
            return Err(PlacementError::TooMany { placed, robots });
        }
        let mut starts = vec![0, robots - placed as u32];
        for h in hosts {
            let last = starts[starts.len() - 1];
            starts.push(last + h.count);
        }
        Ok(Placement { starts, hosts: hosts.to_vec() })
    }

    /// How many hosts run robots or the world: this machine and the extra hosts.
    pub fn hosts(&self) -> usize {
        self.starts.len() - 1
    }

    /// The robots of host `host` (0: this machine).
    pub fn robots_on(&self, host: usize) -> Range<u32> {
        match (self.starts.get(host), self.starts.get(host + 1)) {
            (Some(&a), Some(&b)) => a..b,
            _ => 0..0,
        }
    }

    /// The host robot `robot` runs on (0: this machine); None past the run's robots.
    pub fn host_of(&self, robot: RobotId) -> Option<usize> {
        let r = robot.0;
        (r < *self.starts.last()?).then(|| self.starts.partition_point(|&s| s <= r) - 1)
    }

    /// The endpoint of extra host `host` (1..); None for this machine.
    pub fn endpoint(&self, host: usize) -> Option<&Endpoint> {
        host.checked_sub(1).and_then(|k| self.hosts.get(k)).map(|h| &h.endpoint)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn share(s: &str) -> HostShare {
        s.parse().unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn this_machine_keeps_the_first_robots_and_each_host_takes_the_next_in_the_order_given() {
        let hosts = [share("tcp/10.0.0.2:7447=100"), share("tcp/10.0.0.3:7447=150")];
        let p = Placement::of(500, &hosts).expect("fits");
        assert_eq!(p.hosts(), 3);
        assert_eq!((p.robots_on(0), p.robots_on(1), p.robots_on(2)), (0..250, 250..350, 350..500));
        assert_eq!(p.robots_on(3), 0..0);
        let hosts_of: Vec<Option<usize>> = [0, 249, 250, 349, 350, 499, 500].iter().map(|&r| p.host_of(RobotId(r))).collect();
        assert_eq!(hosts_of, vec![Some(0), Some(0), Some(1), Some(1), Some(2), Some(2), None]);
        assert_eq!(p.endpoint(0), None);
        assert_eq!(p.endpoint(2).map(ToString::to_string).as_deref(), Some("tcp/10.0.0.3:7447"));
        // Every robot elsewhere: this machine runs the world alone.
        let all = Placement::of(8, &[share("tcp/10.0.0.2:7447=8")]).expect("fits");
        assert_eq!((all.robots_on(0), all.robots_on(1)), (0..0, 0..8));
        assert_eq!(all.host_of(RobotId(0)), Some(1));
        // No extra host: everything here.
        assert_eq!(Placement::of(5, &[]).expect("fits").robots_on(0), 0..5);
    }

    #[test]
    fn bad_host_shares_are_refused_naming_the_fix() {
        let err = |s: &str| s.parse::<HostShare>().expect_err(s);
        assert!(matches!(err("tcp/10.0.0.2:7447"), PlacementError::NoCount { .. }));
        assert!(matches!(err("10.0.0.2:7447=5"), PlacementError::Endpoint { .. }));
        assert!(matches!(err("tcp/10.0.0.2:7447=0"), PlacementError::Count { .. }));
        assert!(matches!(err("tcp/10.0.0.2:7447=-3"), PlacementError::Count { .. }));
        assert!(err("tcp/10.0.0.2:7447=x").to_string().contains("at least 1"));
        let twice = [share("tcp/10.0.0.2:7447=1"), share("tcp/10.0.0.2:7447=2")];
        assert!(matches!(Placement::of(10, &twice), Err(PlacementError::Twice { .. })));
        let many = [share("tcp/10.0.0.2:7447=6"), share("tcp/10.0.0.3:7447=5")];
        let e = Placement::of(10, &many).expect_err("11 of 10");
        assert_eq!(e, PlacementError::TooMany { placed: 11, robots: 10 });
        assert!(e.to_string().contains("raise `robots`"));
    }
}
